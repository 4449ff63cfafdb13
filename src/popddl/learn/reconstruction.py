"""Stage 3, reconstruction: effects, completed initial states, replayed trajectories.

Every fact's value along an episode comes from forward-backward inference over its
readings (:func:`segment_values`), priced by the perceiver's misreading rates
(:mod:`popddl.learn.misreading`), then checked against the episode goal.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from popddl.learn.artifacts import (
    Concepts,
    EpisodeGrounding,
    EpisodeTrajectory,
    Grounding,
    GroundLiteral,
    Reconstruction,
    Revision,
)
from popddl.learn.data import fact_key, learn_error
from popddl.learn.evidence import MisreadRates
from popddl.learn.misreading import RATE_SAMPLE, condition_templates, misread_rates, rate_sample
from popddl.learn.options import LearnOptions
from popddl.learn.readings import episode_arrays, states_from, visual_keys


def reconstruct(
    grounding: Grounding, concepts: Concepts, options: LearnOptions
) -> Reconstruction:
    """Stage 3 offline: every episode reconstructed, then again with the misreading rates
    measured against that reconstruction (re-estimated until they settle, at most
    ``EM_PASSES`` times)."""
    episodes = []
    revisions: list[Revision] = []
    hidden_preds = _sometimes_unknown(grounding)
    for ep in grounding.episodes:
        if ep.initial_visual is None and all(st.visual is None for st in ep.steps):
            # a text-only episode in a run with scene data (--extend across the two
            # kinds): nothing to reconstruct; later stages use its durations only
            revisions.append(Revision(
                stage="reconstruction", episode=ep.name, kind="not reconstructed",
                detail="no scene data: the episode counts for operator rewards only"))
            continue
        traj, revs = reconstruct_episode(ep, hidden_preds)
        episodes.append(traj)
        revisions += revs
    # then each predicate's misreading rates against the reconstruction price the
    # readings, and a segment takes the value its readings make likelier (one sighting
    # of a block in an open drawer outweighs later misses when a block is never seen
    # where it is not). The rates are re-estimated on the first RATE_SAMPLE episodes
    # until they settle (at most EM_PASSES times: the first reconstruction's errors
    # bias them), then every episode is reconstructed once more with them.
    by_name = {t.name: t for t in episodes}
    sample = [ep for ep in grounding.episodes if ep.name in by_name][:RATE_SAMPLE]
    rates = _evidence_rates(grounding, by_name, hidden_preds, concepts)
    for _ in range(EM_PASSES - 1):
        redo = {ep.name: reconstruct_episode(ep, hidden_preds, rates)[0] for ep in sample}
        new = _evidence_rates(grounding, redo, hidden_preds, concepts)
        settled = (new.wrong, new.total) == (rates.wrong, rates.total)
        rates = new
        if settled:
            break
    episodes, revisions = [], []
    for ep in grounding.episodes:
        if ep.initial_visual is None and all(st.visual is None for st in ep.steps):
            revisions.append(Revision(
                stage="reconstruction", episode=ep.name, kind="not reconstructed",
                detail="no scene data: the episode counts for operator rewards only"))
            continue
        traj, revs = reconstruct_episode(ep, hidden_preds, rates)
        episodes.append(traj)
        revisions += revs
    return Reconstruction(
        episodes=episodes,
        revisions=revisions,
        conditions={p: [q, list(idx)] for p, (q, idx) in rates.conditions.items()},
    )


def reconstruct_episode(
    ep: EpisodeGrounding, hidden_preds: set[str] = frozenset(), rates=None
) -> tuple[EpisodeTrajectory, list[Revision]]:
    """One episode's trajectory from its readings (:func:`segment_values`), checked
    against its goal, and the revisions that check made."""
    goal_facts = [g.fact for g in ep.goal]
    arr = episode_arrays(ep, goal_facts if any(g not in visual_keys(ep) for g in goal_facts) else ())
    R = arr.readings
    T, F = len(ep.steps), len(arr.facts)
    manip = np.array([s.kind == "manipulation" for s in ep.steps], dtype=bool)
    # Forward-backward inference per fact. Only a manipulation step whose arguments
    # include every object of the fact can change it, so the fact is constant between
    # two such steps: each of those segments takes one value, voted by its readings
    # (readings right after a look that touches the fact win). A segment with no reading
    # keeps the value before it; leading ones take the first later value (backward
    # pass); an effect is a change of value between segments.
    known = R >= 0
    changed = known[:-1] & known[1:] & (R[:-1] != R[1:])
    unexplained = [
        f"step {ep.steps[t].index}: {arr.facts[j]} {R[t, j]}->{R[t + 1, j]}"
        for t, j in zip(*np.nonzero(changed & ~(arr.covers & manip[:, None])), strict=True)
    ]
    perception = ~manip
    # a step labelled failure left the state as it was (the paper's failure mode): it
    # neither cuts a segment nor carries an effect
    failed = np.array([s.failed for s in ep.steps], dtype=bool)
    effects: list[dict[int, bool]] = [{} for _ in range(T)]
    initial = np.zeros(F, dtype=bool)
    source: dict[str, str] = {}
    can_change = arr.covers & (manip & ~failed)[:, None]
    reveal = arr.touches & perception[:, None]
    latest = np.array([p in hidden_preds for p, _ in arr.parsed], dtype=bool)
    err = None
    if rates is not None:
        table = rates.table()
        base = np.array([table[p][0] for p, _ in arr.parsed]).T.reshape(2, F)
        err = np.broadcast_to(base[:, None, :], (2, T + 1, F)).copy()
        for j, (p, fargs) in enumerate(arr.parsed):
            cond = rates.conditions.get(p)
            if cond is None:
                continue
            q, idx = cond
            jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
            if jc is None:
                continue
            # the condition atom's reading at each row (a visible fact: drawer open)
            c = R[:, jc]
            _, by_c = table[p]
            for row in (0, 1):
                err[row, :, j] = np.where(
                    c < 0, base[row, j], np.where(c == 1, by_c[1][row], by_c[0][row]))
    margin = None
    if rates is not None:
        margin = np.array([p in rates.conditions for p, _ in arr.parsed], dtype=bool)
    initial, seen, eff = segment_values(R, can_change, reveal, latest, err, margin)
    for t, j in zip(*np.nonzero(eff >= 0), strict=True):
        effects[int(t)][int(j)] = bool(eff[t, j])
    for j in range(F):
        if not seen[j]:
            source[arr.facts[j]] = "default"
        elif R[0, j] >= 0 and bool(R[0, j]) == initial[j]:
            source[arr.facts[j]] = "observed"
        else:
            source[arr.facts[j]] = "backward"
    revisions: list[Revision] = []
    dropped: list[GroundLiteral] = []
    # goal consistency: s_T must satisfy the goal; revise s_0 or the effects, else fail
    for lit in ep.goal:
        j = arr.index[lit.fact]
        states = states_from(initial, effects)
        if states[T, j] == lit.value:
            continue
        eff_steps = [t for t in range(T) if j in effects[t]]
        last = eff_steps[-1] if eff_steps else -1
        if last < 0 and source[lit.fact] == "default":
            initial[j] = lit.value
            revisions.append(
                Revision(
                    stage="reconstruction",
                    episode=ep.name,
                    kind="initial state revised",
                    detail=f"{lit.fact} set to {int(lit.value)} in s_0 (no reading; goal)",
                )
            )
            continue
        # a step after the last effect that touches the fact and whose after-reading
        # agrees with the goal, seen after a gap in the readings, carries the effect
        gap = [
            t
            for t in range(last + 1, T)
            if arr.covers[t, j]
            and manip[t]
            and R[t, j] < 0
            and (R[t + 1, j] < 0 or bool(R[t + 1, j]) == lit.value)
        ]
        if gap:
            t = gap[-1]
            effects[t][j] = lit.value
            revisions.append(
                Revision(
                    stage="reconstruction",
                    episode=ep.name,
                    step=ep.steps[t].index,
                    kind="effect revised",
                    detail=f"effect {lit.fact}={int(lit.value)} added (unseen before; goal)",
                )
            )
            continue
        if last >= 0:
            s = ep.steps[last]
            raise learn_error(
                "L301",
                "a step's observed effect contradicts the episode goal",
                episode=ep.name,
                step=s.index,
                expected=f"{lit.fact} = {int(lit.value)} at the end (goal)",
                found=f"step {s.index} ({s.text!r}) sets {lit.fact} = "
                f"{int(not lit.value)} and no later step changes it",
            )
        # nothing changed the fact and s_0 saw it: the goal literal is the suspect
        # (a misread final scene); revise the goal
        dropped.append(lit)
        revisions.append(
            Revision(
                stage="reconstruction",
                episode=ep.name,
                kind="goal revised",
                detail=f"dropped {lit.fact}={int(lit.value)}: no step changes it and "
                f"s_0 observed {int(not lit.value)}",
            )
        )
    states = states_from(initial, effects)
    traj = EpisodeTrajectory(
        name=ep.name,
        facts=arr.facts,
        initial=[arr.facts[j] for j in np.nonzero(initial)[0]],
        initial_source=source,
        effects=[
            # built here from validated data: skip pydantic's per-object validation
            [GroundLiteral.model_construct(fact=arr.facts[j], value=v) for j, v in sorted(eff.items())]
            for eff in effects
        ],
        states=[[arr.facts[j] for j in np.nonzero(row)[0]] for row in states],
        unexplained=unexplained,
        goal=[g for g in ep.goal if g not in dropped],
    )
    return traj, revisions


def _sometimes_unknown(grounding: Grounding) -> set[str]:
    """Predicates with an unknown reading somewhere in the data."""
    hidden = set()
    for ep in grounding.episodes:
        for v in [ep.initial_visual] + [st.visual for st in ep.steps]:
            for key, val in (v or {}).items():
                if val is None:
                    hidden.add(key.split("(", 1)[0])
    return hidden


def reading_conditions(grounding: Grounding, trajectories, concepts) -> dict[str, list]:
    """``Reconstruction.conditions`` for trajectories reconstructed another way (the LLM
    backend's): for each sometimes-unknown predicate, the condition atom its misreading
    rates are split by, chosen by the same test against these trajectories."""
    trajs = {t.name: t for t in trajectories}
    rates = _evidence_rates(grounding, trajs, _sometimes_unknown(grounding), concepts)
    return {p: [q, list(idx)] for p, (q, idx) in rates.conditions.items()}


def _evidence_rates(grounding: Grounding, trajs, hidden, concepts) -> MisreadRates:
    """Misreading rates, split for each sometimes-unknown predicate by the condition atom
    that changes its readings most (chosen by the test of :func:`condition_templates`)."""
    sample = rate_sample(grounding, trajs)
    conditions, _tests = condition_templates(
        [(ep, trajs[ep.name], episode_arrays(ep)) for ep in sample.episodes],
        hidden, lambda ep, t: t == 0 or ep.steps[t - 1].kind == "manipulation", concepts,
    )
    return misread_rates(sample, trajs, conditions)


EM_PASSES = 4


# a segment's readings decide its value only with a likelihood ratio of at least 3 (log 3:
# "positive" evidence); below it they are no evidence, and the fact keeps its neighbours'
# value (a block in a closed drawer, reported absent whatever the truth, stays unknown)
EVIDENCE = math.log(3.0)


def segment_values(R, can_change, reveal, latest, rates=None, margin=None):
    """Forward-backward values of every fact of an episode at once.

    ``R`` int8 (T+1, F) readings (-1 unknown); ``can_change`` bool (T, F): step t may change
    fact f; ``reveal`` bool (T, F): step t is a look touching f; ``latest`` bool (F,): vote
    by the latest reading. ``rates`` float (2, F) or (2, T+1, F), when given, are each
    fact's (each reading's) misreading rates ([1]: P(read 0 | true), [0]: P(read 1 |
    false)): a segment without a look then takes the maximum-likelihood value of its
    readings, when its likelihood ratio is at least 3 (``EVIDENCE``; ``margin`` bool (F,),
    when given, says which facts need it: those whose rates are split by a condition, so
    that the uninformative readings are priced apart; the others need only a strict
    majority of likelihood); weaker evidence is none, so uninformative readings leave a
    fact unknown.
    Returns the initial values, which facts had any evidence, and the effects int8 (T, F)
    (-1 none, else the new value). :func:`segment_values_naive` is the per-fact twin the
    tests compare against.
    """
    S, F = R.shape
    cols = np.arange(F)
    seg = np.zeros((S, F), dtype=np.int64)
    seg[1:] = np.cumsum(can_change, axis=0)
    known = R >= 0
    rev = np.zeros((S, F), dtype=bool)
    rev[1:] = reveal & known[1:]
    cc = np.broadcast_to(cols, (S, F))
    tt = np.broadcast_to(np.arange(S)[:, None], (S, F))
    cnt = np.zeros((2, S, F), dtype=np.int64)
    ones = np.zeros((2, S, F), dtype=np.int64)
    last = np.full((2, S, F), -1, dtype=np.int64)
    for k, mask in ((0, known), (1, rev)):
        np.add.at(cnt[k], (seg, cc), mask)
        np.add.at(ones[k], (seg, cc), mask & (R == 1))
        # the latest reading of each segment: the largest time with a reading
        when = np.full((S, F), -1, dtype=np.int64)
        np.maximum.at(when, (seg, cc), np.where(mask, tt, -1))
        last[k] = np.where(when >= 0, R[np.maximum(when, 0), cc], -1)
    use = (cnt[1] > 0).astype(np.int64)
    c = np.take_along_axis(cnt, use[None], 0)[0]
    o = np.take_along_axis(ones, use[None], 0)[0]
    lst = np.take_along_axis(last, use[None], 0)[0]
    majority = np.where(2 * o > c, 1, np.where(2 * o < c, 0, -1))
    val = np.where(c == 0, -1, np.where(latest[None, :], lst, majority))
    if rates is not None:
        r = rates if rates.ndim == 3 else np.broadcast_to(rates[:, None, :], (2, S, F))
        one = R == 1
        l1 = np.where(known, np.where(one, np.log1p(-r[1]), np.log(r[1])), 0.0)
        l0 = np.where(known, np.where(one, np.log(r[0]), np.log1p(-r[0])), 0.0)
        flat = (seg * F + cc).ravel()
        ll1 = np.bincount(flat, weights=l1.ravel(), minlength=S * F).reshape(S, F)
        ll0 = np.bincount(flat, weights=l0.ravel(), minlength=S * F).reshape(S, F)
        need = np.where(margin, EVIDENCE, 1e-9)[None, :] if margin is not None else EVIDENCE
        ml = np.where(ll1 > ll0 + need, 1, np.where(ll0 > ll1 + need, 0, -1))
        val = np.where(use == 1, val, np.where(cnt[0] == 0, -1, ml))
    first_idx = np.argmax(val >= 0, axis=0)
    seen = (val >= 0).any(axis=0)
    first = val[first_idx, cols]
    for k in range(1, S):
        val[k] = np.where(val[k] < 0, val[k - 1], val[k])
    val = np.where(val < 0, first[None, :], val)
    initial = seen & (val[0] == 1)
    after = seg[1:]
    new = val[after, cols]
    old = val[after - 1, cols]
    eff = np.where(can_change & seen[None, :] & (new != old), new, -1).astype(np.int8)
    return initial, seen, eff


def segment_values_naive(R, can_change, reveal, latest, rates=None, margin=None):
    """Fact by fact, segment by segment: the reference for :func:`segment_values`."""
    S, F = R.shape
    T = S - 1
    initial = np.zeros(F, dtype=bool)
    seen = np.zeros(F, dtype=bool)
    eff = np.full((T, F), -1, dtype=np.int8)
    for j in range(F):
        col = R[:, j]
        cuts = np.nonzero(can_change[:, j])[0]
        bounds = [0, *(int(t) + 1 for t in cuts), T + 1]
        values: list[bool | None] = []
        for a, b in itertools.pairwise(bounds):
            revealed = [int(col[t]) for t in range(max(a, 1), b) if reveal[t - 1, j] and col[t] >= 0]
            pool = revealed or [int(v) for v in col[a:b] if v >= 0]
            if rates is not None and not revealed:
                r = rates if rates.ndim == 3 else np.broadcast_to(rates[:, None, :], (2, S, F))
                rows = [t for t in range(a, b) if col[t] >= 0]
                values.append(_ml_vote([int(col[t]) for t in rows],
                                       [float(r[0, t, j]) for t in rows],
                                       [float(r[1, t, j]) for t in rows],
                                       EVIDENCE if margin is None or margin[j] else 1e-9))
            else:
                values.append(_vote(pool, latest=bool(latest[j])))
        first = next((v for v in values if v is not None), None)
        if first is None:
            continue
        seen[j] = True
        prev = first
        filled = []
        for v in values:
            prev = prev if v is None else v
            filled.append(prev)
        initial[j] = filled[0]
        for i in range(1, len(filled)):
            if filled[i] != filled[i - 1]:
                eff[int(cuts[i - 1]), j] = int(filled[i])
    return initial, seen, eff


def _vote(pool: list[int], latest: bool) -> bool | None:
    """A segment's value from its readings.

    For a predicate the perceiver sometimes cannot see (some reading is unknown), the
    latest reading: such readings are wrong mostly early (a closed drawer reported empty)
    and right later (after opening or looking), so later evidence wins, as in the paper's
    backward pass. For a predicate always seen, the majority (a tie to the latest), so an
    isolated misreading does not flip the segment."""
    if not pool:
        return None
    if latest:
        return bool(pool[-1])
    ones = sum(pool)
    if 2 * ones == len(pool):
        return None  # no clear evidence: the segment keeps its neighbour's value (no change)
    return 2 * ones > len(pool)


def _ml_vote(pool: list[int], e0: list[float], e1: list[float], need: float = EVIDENCE) -> bool | None:
    """The value under which the readings are likelier (per reading: misreading rates
    ``e0`` of a false fact, ``e1`` of a true one); None for no readings or a tie."""
    if not pool:
        return None
    ll1 = ll0 = 0.0
    for v, a, b in zip(pool, e0, e1, strict=True):
        ll1 += math.log1p(-b) if v else math.log(b)
        ll0 += math.log(a) if v else math.log1p(-a)
    if ll1 <= ll0 + need and ll0 <= ll1 + need:
        return None
    return ll1 > ll0
