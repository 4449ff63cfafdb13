"""How often the perceiver misreads each predicate, measured against a reconstruction.

Stage 3 (:mod:`popddl.learn.reconstruction`) prices the readings with these rates, stage 4
(:mod:`popddl.learn.operators`) tests mode splits with them, and stage 7
(:mod:`popddl.learn.observation_model`) splits its passive rules by the condition atom
chosen here (:func:`condition_templates`).
"""

from __future__ import annotations

import itertools
from collections import Counter, defaultdict

import numpy as np

from popddl.learn.artifacts import Grounding
from popddl.learn.data import fact_key
from popddl.learn.evidence import MisreadRates
from popddl.learn.readings import episode_arrays, truth_array

# rates and condition choices rest on at most this many episodes (the first ones, in dataset
# order): a few thousand readings settle them, and larger datasets then cost nothing more
RATE_SAMPLE = 300


def rate_sample(grounding: Grounding, trajs) -> Grounding:
    """The first ``RATE_SAMPLE`` episodes that have a trajectory in ``trajs``."""
    eps = [ep for ep in grounding.episodes if ep.name in trajs][:RATE_SAMPLE]
    return Grounding.model_construct(episodes=eps)


def misread_rates(grounding: Grounding, trajs, conditions=None) -> MisreadRates:
    """Per predicate and truth value: known readings, and those that contradict the
    reconstructed state (the price of calling a reading a misreading). ``conditions``
    (predicate -> (q, positions)) adds rates split by the condition atom's reading at the
    same step (a block in a closed drawer is misread far more often than in an open one)."""
    rates = MisreadRates(conditions or {})
    wrong: Counter = Counter()
    total: Counter = Counter()
    # predicates the perceiver sometimes cannot read: their readings change with what is
    # visible (a drawer opened), so a differing reading between two agreeing ones is no
    # sign of a glitch there
    sometimes_unknown = set()
    for ep in grounding.episodes:
        if ep.name in trajs:
            arr = episode_arrays(ep)
            for j in np.nonzero((arr.readings < 0).any(axis=0))[0]:
                sometimes_unknown.add(arr.parsed[j][0])
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        if traj is None:
            continue
        arr = episode_arrays(ep)
        if not arr.facts:
            continue
        truth = truth_array(arr, traj)
        R = arr.readings
        known = R >= 0
        if R.shape[0] >= 3:
            # an isolated reading that disagrees with its two agreeing neighbours is taken
            # as a misreading of their value, even where the reconstruction followed it
            # (otherwise a glitch the reconstruction accepted would price itself at zero)
            manip = np.array([st.kind == "manipulation" and not st.failed for st in ep.steps])
            cut = arr.covers & manip[:, None]  # (T, F): step t may change fact f
            mid = known[1:-1] & known[:-2] & known[2:] & (R[:-2] == R[2:]) & (R[1:-1] != R[:-2])
            # within one segment, or across two steps that would each have to change the
            # fact (there and straight back); not where only one of the two steps could
            # (a real change next to a reading that differs for another reason)
            mid &= cut[:-1] == cut[1:]
            mid &= np.array([p not in sometimes_unknown for p, _ in arr.parsed], dtype=bool)
            truth = truth.copy()
            truth[1:-1] = np.where(mid, R[:-2].astype(bool), truth[1:-1])
        bad = known & (R.astype(bool) != truth)
        for v in (True, False):
            side = known & (truth == v)
            n_side = side.sum(axis=0)
            n_bad = (bad & side).sum(axis=0)
            for j, (p, fargs) in enumerate(arr.parsed):
                if not n_side[j]:
                    continue
                total[p, v, None] += int(n_side[j])
                wrong[p, v, None] += int(n_bad[j])
                cond = rates.conditions.get(p)
                if cond is None:
                    continue
                q, idx = cond
                jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
                if jc is None:
                    continue
                c = arr.readings[:, jc]
                for cv in (0, 1):
                    m = side[:, j] & (c == cv)
                    if m.any():
                        total[p, v, bool(cv)] += int(m.sum())
                        wrong[p, v, bool(cv)] += int((bad[:, j] & m).sum())
    for (p, v, c), n in total.items():
        rates.add(p, v, wrong[p, v, c], n, c)
    return rates


# chi-square quantiles at 95% by degrees of freedom
CHI2_95 = {1: 3.841459, 2: 5.991465, 3: 7.814728, 4: 9.487729}


def condition_templates(replayed, hidden, passive, concepts):
    """Per hidden predicate, the condition atom (another predicate over the fact's own
    arguments, e.g. ``open`` of the drawer for ``in(block, drawer)``) whose value changes
    the passive readings' distribution most, if the change is significant.

    Samples: every passive report (the initial scene and after manipulation steps) against
    the replayed state, as (truth, condition value) -> (reported true, reported false).
    For each candidate the likelihood-ratio statistic of the split binomials against the
    pooled ones is compared with the chi-square quantile at 95% (one degree of freedom per
    truth value with reports on both sides of the condition).
    Returns ``({predicate: (q, positions)}, {predicate: figures for the report})``."""
    arity = {p.name: len(p.param_types) for p in concepts.predicates}
    cands: dict[str, list[tuple[str, tuple[int, ...]]]] = {}
    for p in hidden:
        k = arity.get(p, 0)
        cands[p] = [
            (q, idx)
            for q, n in sorted(arity.items())
            if q != p and 1 <= n <= k
            for idx in itertools.permutations(range(k), n)
        ]
    counts: dict = defaultdict(lambda: np.zeros((2, 2, 3), dtype=np.int64))
    for ep, traj, arr in replayed:
        cols = [j for j, (p, _) in enumerate(arr.parsed) if p in hidden]
        if not cols:
            continue
        truth = truth_array(arr, traj)
        R = arr.readings
        rows = np.array([passive(ep, t) for t in range(R.shape[0])], dtype=bool)
        for j in cols:
            p, fargs = arr.parsed[j]
            # only reports are compared: when a report is missing depends on when the
            # perceiver is asked (the initial overview, say), not on the state
            use = rows & (R[:, j] >= 0)
            if not use.any():
                continue
            tr = truth[use, j].astype(np.int64)
            col = (R[use, j] == 0).astype(np.int64)  # 0: reported true, 1: reported false
            base = tr * 6 + col
            for q, idx in cands[p]:
                jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
                code = base + 3 * truth[use, jc] if jc is not None else base
                counts[p, q, idx] += np.bincount(code, minlength=12).reshape(2, 2, 3)
    from popddl.learn.evidence import multinomial_ll

    chosen, tests = {}, {}
    for p in sorted(hidden):
        best = None
        for q, idx in cands[p]:
            m = counts.get((p, q, idx))
            if m is None:
                continue
            stat, df = 0.0, 0
            for truth in (0, 1):
                split = [list(map(int, m[truth, c, :2])) for c in (0, 1)]
                if sum(split[0]) and sum(split[1]):
                    df += 1
                    stat += 2.0 * (multinomial_ll(split[0]) + multinomial_ll(split[1])
                                   - multinomial_ll([a + b for a, b in zip(*split, strict=True)]))
            if not df:
                continue
            key = (stat - CHI2_95[df], stat, q, idx)
            if best is None or key > best[0]:
                best = (key, q, idx, stat, df, m)
        if best is None:
            continue
        (margin, stat, _, _), q, idx, stat, df, m = best
        names = ",".join(f"?x{i}" for i in idx)
        tests[p] = {
            "condition": f"{q}({names})",
            "statistic": round(stat, 3),
            "df": df,
            "threshold": CHI2_95[df],
            "chosen": margin > 0,
            "samples": int(m.sum()),
        }
        if margin > 0:
            chosen[p] = (q, idx)
    return chosen, tests
