"""Stage 6, observability: which predicates are partially observable.

A predicate is partially observable when its readings contradict the reviewed
trajectories often enough, or when an active-perception operator is used to reveal it
(:func:`_perception_intents`). :func:`observation_samples` counts readings against the
replayed states per operator and pattern; stage 7 estimates its rules from the same counts.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from popddl.learn.artifacts import (
    Concepts,
    Grounding,
    Observability,
    PredicateObservability,
    Review,
)
from popddl.learn.data import fact_key, parse_fact
from popddl.learn.lifting import fact_pattern, ground_literal
from popddl.learn.options import LearnOptions
from popddl.learn.readings import replayed_episodes, truth_array


def decide_observability(
    grounding: Grounding, review: Review, concepts: Concepts, options: LearnOptions
) -> Observability:
    """Stage 6 offline: the contradiction rate of every predicate's readings against the
    reviewed trajectories (or the raw readings with ``open_pass``), and the observables."""
    readings = Counter()
    unknown = Counter()
    contra = Counter()
    for _ep, traj, arr in replayed_episodes(grounding, review):
        pred = np.array([p for p, _ in arr.parsed] or [""], dtype=object)[: len(arr.parsed)]
        R = arr.readings
        if options.open_pass:
            # one stage, no reconstruction: the raw readings are the evidence; a
            # predicate is suspect when a reading is unknown or changes where no step
            # touches it
            known = R >= 0
            flips = known[:-1] & known[1:] & (R[:-1] != R[1:]) & ~arr.covers
            bad = flips.sum(axis=0)
            for j, p in enumerate(pred):
                readings[p] += int(known[:, j].sum())
                unknown[p] += int((~known[:, j]).sum())
                contra[p] += int(bad[j])
            continue
        truth = truth_array(arr, traj)
        known = R >= 0
        wrong = known & (R.astype(bool) != truth)
        for j, p in enumerate(pred):
            readings[p] += int(known[:, j].sum())
            unknown[p] += int((~known[:, j]).sum())
            contra[p] += int(wrong[:, j].sum())
    suspect = {p for p in readings if unknown[p] or contra[p]}
    intents = (
        {} if options.open_pass else _perception_intents(grounding, review, options, suspect)
    )
    intent_preds = {v[0]: op for op, v in intents.items()}
    stats = []
    observables = []
    for spec in concepts.predicates:
        p = spec.name
        n, c, u = readings[p], contra[p], unknown[p]
        rate = c / n if n else 0.0
        reason = ""
        if options.open_pass:
            obs = u > 0 or c > 0
            reason = "open-pass: raw readings unknown or inconsistent" if obs else ""
        else:
            obs = c >= options.min_contradictions and rate >= options.observability_threshold
            if obs:
                reason = f"{c} contradictions in {n} readings"
            elif p in intent_preds:
                obs = True
                reason = f"what {intent_preds[p]} is used to reveal"
        if options.deterministic:
            obs, reason = False, ""
        stats.append(
            PredicateObservability(
                predicate=p,
                readings=n,
                unknown=u,
                contradictions=c,
                rate=round(rate, 6),
                observable=obs,
                reason=reason,
            )
        )
        if obs:
            observables.append(p)
    return Observability(
        method="open-pass" if options.open_pass else "contradiction",
        threshold=options.observability_threshold,
        min_contradictions=options.min_contradictions,
        predicates=stats,
        observables=observables,
        intents={op: list(v) for op, v in intents.items()},
    )


def observation_samples(grounding, review, preds, raw_truth=False, contexts=None, conditions=None,
                        verified=None):
    """Per (operator or None for s_0, predicate, pattern): [steps, known readings,
    {truth: [n_reported, n_reported_true, n_unreported]}], from the visual readings
    against the replayed states. A failed step with no reading is not counted among the
    steps (for the known fraction) but is an unreported sample. ``contexts(op, pattern)``,
    when given, lists literals a sample's replayed state must satisfy to count.
    ``conditions`` (predicate -> (q, positions)) adds a fourth item: the same counts split
    by the value of the condition atom ``q(fact args at positions)`` in the state.
    ``verified(ep, arr)``, when given, returns the mask of readings whose truth is
    established independently of them (:func:`popddl.learn.verification.verified_mask`);
    a fifth and sixth item then hold the counts (as the third and fourth) of those
    readings only."""
    samples: dict[tuple, list] = {}
    for ep, traj, arr in replayed_episodes(grounding, review):
        vmask = verified(ep, arr) if verified is not None else None
        for t in range(len(ep.steps) + 1):
            step = ep.steps[t - 1] if t else None
            args = step.args if step else []
            op = step.operator if step else None
            state = set(traj.states[t])
            applies: dict[tuple, bool] = {}
            for j, (p, fargs) in enumerate(arr.parsed):
                if p not in preds:
                    continue
                pattern = fact_pattern(fargs, args)
                if contexts is not None and op is not None:
                    ok = applies.get(pattern)
                    if ok is None:
                        ok = applies[pattern] = all(
                            (fact_key(ground_literal(lit, args)) in state) == lit.value
                            for lit in contexts(op, pattern)
                        )
                    if not ok:
                        continue
                entry = samples.get((op, p, pattern))
                if entry is None:
                    entry = samples[op, p, pattern] = [
                        0, 0, {True: [0, 0, 0], False: [0, 0, 0]},
                        {c: {True: [0, 0, 0], False: [0, 0, 0]} for c in (True, False)},
                        {True: [0, 0, 0], False: [0, 0, 0]},
                        {c: {True: [0, 0, 0], False: [0, 0, 0]} for c in (True, False)},
                    ]
                cond = None
                if conditions and p in conditions:
                    q, idx = conditions[p]
                    cond = fact_key((q, tuple(fargs[i] for i in idx))) in state
                r = int(arr.readings[t, j])
                # a failed step's missing reading is part of its failure (a look that did
                # not happen), not a sign that the pattern goes unseen: it does not count
                # against the known fraction
                failed = step is not None and step.failed
                if not (failed and r < 0):
                    entry[0] += 1
                ver = vmask is not None and bool(vmask[t, j])
                if r < 0:
                    if not raw_truth:  # no report at all: the rule's "unreported" branch
                        truth = arr.facts[j] in state
                        entry[2][truth][2] += 1
                        if cond is not None:
                            entry[3][cond][truth][2] += 1
                        if ver:
                            entry[4][truth][2] += 1
                            if cond is not None:
                                entry[5][cond][truth][2] += 1
                    continue
                entry[1] += 1
                truth = bool(r) if raw_truth else (arr.facts[j] in state)
                entry[2][truth][0] += 1
                entry[2][truth][1] += r
                if cond is not None:
                    entry[3][cond][truth][0] += 1
                    entry[3][cond][truth][1] += r
                if ver:
                    entry[4][truth][0] += 1
                    entry[4][truth][1] += r
                    if cond is not None:
                        entry[5][cond][truth][0] += 1
                        entry[5][cond][truth][1] += r
    return samples


def _perception_intents(grounding, review, options, suspect) -> dict[str, tuple[str, ...]]:
    """What each active-perception operator is used to reveal.

    Candidates: patterns that mention one of the operator's arguments, whose readings after
    the operator are known (``known_fraction``), that are not fixed by its precondition,
    and whose predicate either gave the perceiver trouble somewhere (an unknown reading or a
    contradiction: ``suspect``) or is changed by no operator (a property the robot can only
    find out, not bring about). The intent is the candidate whose true value varies most
    across the demonstrations (highest entropy; a look whose outcome was predictable reveals
    nothing), provided it varies at all.
    """
    models = {m.name: m for m in review.operators}
    perception = {name for name, m in models.items() if m.kind == "perception"}
    if not perception:
        return {}
    preds = {parse_fact(f)[0] for t in review.trajectories for f in t.facts}
    changed = {lit.predicate for m in models.values() for mode in m.modes for lit in mode.effect}
    preds = {p for p in preds if p in suspect or p not in changed}
    samples = observation_samples(grounding, review, preds)
    out = {}
    for op in sorted(perception):
        fixed = {(lit.predicate, tuple(lit.args)) for lit in models[op].precondition}
        best = None
        for (o, p, pattern), (n, k, by, *_) in samples.items():
            if o != op or not any(a.startswith("?arg") for a in pattern) or (p, pattern) in fixed:
                continue
            if not n or k / n < options.known_fraction:
                continue
            n1, n0 = by[True][0], by[False][0]
            if not n1 or not n0:
                continue
            q = n1 / (n1 + n0)
            entropy = -(q * np.log2(q) + (1 - q) * np.log2(1 - q))
            key = (entropy, sum(a.startswith("?arg") for a in pattern), p)
            if best is None or key > best[0]:
                best = (key, (p, *pattern))
        if best is not None:
            out[op] = best[1]
    return out
