"""Which readings have a truth established independently of themselves.

A reading compared with the reconstructed state says nothing about the perceiver's error
rate when the reconstruction took its value *from that reading*: a cup whose dark liquid the
first glance missed, and that nobody looks into later, is reconstructed as dry from that
glance, and the miss counts as a correct reading. Estimating detection rates from such
samples biases them upwards (and more data make the bias more confident, not smaller).

A reading of fact ``f`` at state ``t`` is **verified** when the fact's value there rests on
evidence other than the reading itself, found in the same *segment* of ``f`` (the steps
between two successful manipulation steps whose arguments include every object of ``f``,
the only steps that can change it; the whole episode for a predicate no operator changes):

* an **active reading**: a known reading of ``f`` right after a successful perception step
  whose arguments touch ``f`` (a look), at another state of the segment; or
* a **precondition**: a successful step taken from a state of the segment whose operator's
  precondition (``preconditions``, when given) contains ``f`` or its negation (a block
  picked from a drawer was in it).

Whether a reading is verified depends only on the steps, their outcome labels, the presence
of *other* readings and the learned preconditions, never on the value of the reading itself,
so keeping only verified readings selects samples independently of whether they are right.
Passive re-readings do not verify: a perceiver that repeats its judgement on the same scene
would confirm its own miss.
"""

from __future__ import annotations

import numpy as np

from popddl.learn.data import fact_key
from popddl.learn.lifting import ground_literal
from popddl.learn.readings import EpisodeArrays


def verified_mask(
    ep,
    arr: EpisodeArrays,
    columns,
    static: set[str] = frozenset(),
    preconditions: dict | None = None,
) -> np.ndarray:
    """bool ``(T+1, F)``: which readings of ``columns`` (fact indices) are verified.

    ``static``: predicates no operator changes (one segment per episode).
    ``preconditions``: operator name -> its lifted precondition literals (or None)."""
    R = arr.readings
    T1, F = R.shape
    out = np.zeros((T1, F), dtype=bool)
    cols = list(columns)
    if not cols or T1 == 0:
        return out
    steps = ep.steps
    ok = np.array([not s.failed for s in steps], dtype=bool)
    manip = np.array([s.kind == "manipulation" for s in steps], dtype=bool) & ok
    percep = np.array([s.kind == "perception" for s in steps], dtype=bool) & ok
    # precondition facts of each successful step, grounded once
    pre_facts: list[set[str]] = []
    if preconditions:
        for s in steps:
            lits = preconditions.get(s.operator) if not s.failed else None
            pre_facts.append(
                {fact_key(ground_literal(lit, s.args)) for lit in lits} if lits else set())
    for j in cols:
        p = arr.parsed[j][0]
        if p in static or len(steps) == 0:
            seg = np.zeros(T1, dtype=np.int64)
        else:
            cut = manip & arr.covers[:, j]
            seg = np.concatenate(([0], np.cumsum(cut)))
        active = np.zeros(T1, dtype=bool)
        if len(steps):
            active[1:] = percep & arr.touches[:, j] & (R[1:, j] >= 0)
        n_active = np.bincount(seg, weights=active, minlength=seg[-1] + 1)
        ver = (n_active[seg] - active) > 0
        if pre_facts:
            f = arr.facts[j]
            pre = np.zeros(T1, dtype=bool)
            for t, facts in enumerate(pre_facts):
                if f in facts:
                    pre[t] = True  # the pre-state of step t+1
            if pre.any():
                ver |= np.bincount(seg, weights=pre, minlength=seg[-1] + 1)[seg] > 0
        out[:, j] = ver
    return out
