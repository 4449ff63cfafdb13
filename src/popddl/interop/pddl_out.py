"""A :class:`FactoredPOMDP` as a PO-PDDL domain and problem (built as an AST, written by
:mod:`popddl.lang.writer`).

Mapping: a state variable ``X`` with values ``v1 .. vn`` becomes a type ``X-value``, one
constant per value and a predicate ``(X ?v - X-value)`` of which exactly one atom is true
(a mutex group). Each action is a parameterless action; for every state variable and every
assignment of its parents (its own previous value always among them) that does not keep
it unchanged, a ``when`` guard selects a ``probabilistic`` choice of its next value.
Independent ``probabilistic`` effects of one action multiply, which is the POMDPX
semantics (next-state variables independent given the pre-state and the action).
Observation variable ``O`` becomes an observable ``(obs-O ?v - O-value)``; one
observation rule per action and per assignment of its (next-state) parents reports one
value. A fully observable state variable gets rules without ``:last-action`` that report
its value after every action and initially. Rewards become ``increase``/``decrease`` of
``(total-reward)`` under ``when`` guards on the pre-state; a reward that depends on the
successor or the observation is replaced by its expectation given the pre-state (equal
in value; a warning says so). The discount has no place in PO-PDDL (a warning).
"""

from __future__ import annotations

import itertools
import re

import numpy as np

from popddl.diagnostics import Diagnostic
from popddl.interop.factored import FactoredPOMDP, Table, expected_reward, reduce_table
from popddl.lang import ast
from popddl.lang.writer import RESERVED

_OK = re.compile(r"[a-z][a-z0-9_\-]*\Z")


class _Namer:
    """PDDL names for everything, unique across the whole domain."""

    def __init__(self):
        self.used: set[str] = set(RESERVED) | {"object", "total-reward", "either", "init"}

    def make(self, raw: str, prefix: str = "n") -> str:
        s = re.sub(r"[^a-z0-9_\-]", "_", str(raw).lower())
        if not s or not s[0].isalpha():
            s = f"{prefix}{s}" if s and s[0] in "0123456789_-" else f"{prefix}_{s}"
        s = s[0] + s[1:]
        base, k = s, 2
        while s in self.used:
            s = f"{base}_{k}"
            k += 1
        self.used.add(s)
        return s


def _literal(pred: str, value: str) -> ast.Atom:
    return ast.Atom(pred, (ast.Name(value),))


def _conj(lits: list) -> ast.Condition:
    if len(lits) == 1:
        return lits[0]
    return ast.And(tuple(lits))


def _reward_effect(r: float) -> ast.RewardEffect:
    if r < 0:
        return ast.RewardEffect("decrease", "total-reward", float(-r))
    return ast.RewardEffect("increase", "total-reward", float(r))


def _move(state_lit, i: int, cur: int, k: int) -> ast.Effect:
    if k == cur:
        return ast.AndEffect(())
    return ast.AndEffect((ast.Not(state_lit(i, cur)), state_lit(i, k)))


def _interval_choice(rows, state_lit, i: int) -> ast.Probabilistic:
    """One ``probabilistic`` shared by every row of a variable (inverse-CDF coupling).

    Rows with different guards are exclusive, so instead of one independent choice per row
    (whose joint outcome table would be the product of the rows' supports), one uniform
    draw is cut at every row's cumulative breakpoints; branch ``j`` moves each row to the
    successor whose interval holds the ``j``-th piece. Each row keeps its distribution
    exactly and the action has at most the sum of the supports as outcomes.
    """
    cuts = {1.0}
    cums = []
    for _, _, row in rows:
        c = np.cumsum(row)
        c[-1] = 1.0
        cums.append(c)
        cuts.update(float(x) for x in c if 0.0 < x < 1.0)
    edges = np.array(sorted(cuts))
    lows = np.concatenate([[0.0], edges[:-1]])
    branches = []
    for lo, hi in zip(lows, edges, strict=True):
        if hi - lo <= 0:
            continue
        mid = 0.5 * (lo + hi)
        effects = []
        for (cond, cur, row), c in zip(rows, cums, strict=True):
            k = int(np.searchsorted(c, mid))
            k = min(k, len(row) - 1)
            eff = _move(state_lit, i, cur, k)
            if k != cur:
                effects.append(ast.When(cond, eff))
        branches.append(ast.Branch(float(hi - lo), ast.AndEffect(tuple(effects))))
    return ast.Probabilistic(tuple(branches))


def to_pddl(m: FactoredPOMDP, name: str | None = None):
    """``(domain, problem, warnings)`` for ``m``."""
    warn: list[Diagnostic] = []
    nm = _Namer()  # types, predicates, observables
    obj = _Namer()  # constants (one namespace over all types)
    act = _Namer()
    rule = _Namer()
    dname = nm.make(name or m.name or "model", "m")
    types, consts, preds, observables = [], [], [], []
    svals: list[list[str]] = []
    spred: list[str] = []
    stype: list[str] = []
    for v in m.states:
        pred = nm.make(v.name, "v")
        typ = nm.make(f"{pred}-value", "t")
        vals = [obj.make(x, pred[0]) for x in v.values]
        types.append(ast.TypeDecl(typ))
        consts += [ast.ObjectDecl(x, typ) for x in vals]
        preds.append(ast.PredicateDecl(pred, (ast.TypedVar("v", typ),)))
        svals.append(vals)
        spred.append(pred)
        stype.append(typ)
    ovals: list[list[str]] = []
    opred: list[str] = []
    for v in m.observations:
        pred = nm.make(f"obs-{v.name}", "o")
        typ = nm.make(f"{pred}-value", "t")
        vals = [obj.make(x, "o") for x in v.values]
        types.append(ast.TypeDecl(typ))
        consts += [ast.ObjectDecl(x, typ) for x in vals]
        observables.append(ast.PredicateDecl(pred, (ast.TypedVar("v", typ),)))
        ovals.append(vals)
        opred.append(pred)
    seen_pred: dict[int, str] = {}
    for i, v in enumerate(m.states):
        if v.observed:
            pred = nm.make(f"see-{v.name}", "o")
            observables.append(ast.PredicateDecl(pred, (ast.TypedVar("v", stype[i]),)))
            seen_pred[i] = pred
    anames = [act.make(a, "a") for a in m.actions]

    def state_lit(i: int, k: int) -> ast.Atom:
        return _literal(spred[i], svals[i][k])

    def guard(refs, combo) -> list:
        return [state_lit(r[1], k) for r, k in zip(refs, combo, strict=True)]

    # rewards, as functions of (action, pre-state variables)
    rewards: list[Table] = []
    for t in m.rewards:
        t = reduce_table(t)
        if any(p[0] in ("s'", "o") for p in t.parents):
            warn.append(Diagnostic(
                "warning", "F060", "a reward that depends on the successor or the observation "
                "is written as its expectation given the state and action (same values)",
                file=t.where[0] or m.source, line=t.where[1], column=t.where[2]))
            t = reduce_table(expected_reward(m, t))
        rewards.append(t)

    actions = []
    for a, aname in enumerate(anames):
        parts: list = []
        for i, cpt in enumerate(m.transitions):
            t = reduce_table(cpt)
            refs = [p for p in t.parents if p[0] == "s"]
            if ("s", i) not in refs:
                refs = [("s", i), *refs]
            stochastic = []  # (guard, current value, row) of rows with several successors
            for combo in itertools.product(*(range(m.states[r[1]].size) for r in refs)):
                at = dict(zip(refs, combo, strict=True))
                idx = tuple(a if p[0] == "a" else at[p] for p in t.parents)
                row = t.values[idx]
                cur = at[("s", i)]
                if row[cur] >= 1.0 - 1e-15 and np.all(np.delete(row, cur) <= 0):
                    continue
                # the values this part may add are false in its guard: the guards of two
                # parts that add and delete one atom then visibly exclude each other
                excl = [ast.Not(state_lit(i, int(k))) for k in np.flatnonzero(row > 0)
                        if k != cur]
                cond = _conj(guard(refs, combo) + excl)
                if np.count_nonzero(row > 0) == 1:
                    parts.append(ast.When(cond, _move(state_lit, i, cur, int(np.argmax(row)))))
                else:
                    stochastic.append((cond, cur, row))
            if len(stochastic) == 1:
                cond, cur, row = stochastic[0]
                branches = tuple(ast.Branch(float(row[k]), _move(state_lit, i, cur, int(k)))
                                 for k in np.flatnonzero(row > 0))
                parts.append(ast.When(cond, ast.Probabilistic(branches)))
            elif stochastic:
                parts.append(_interval_choice(stochastic, state_lit, i))
        for t in rewards:
            refs = [p for p in t.parents if p[0] == "s"]
            for combo in itertools.product(*(range(m.states[r[1]].size) for r in refs)):
                at = dict(zip(refs, combo, strict=True))
                idx = tuple(a if p[0] == "a" else at[p] for p in t.parents)
                r = float(t.values[idx])
                if r == 0:
                    continue
                if refs:
                    parts.append(ast.When(_conj(guard(refs, combo)), _reward_effect(r)))
                else:
                    parts.append(_reward_effect(r))
        effect = parts[0] if len(parts) == 1 else ast.AndEffect(tuple(parts))
        actions.append(ast.Action(aname, (), None, effect))

    rules = []
    for j, cpt in enumerate(m.observation_tables):
        t = reduce_table(cpt)
        refs = [p for p in t.parents if p[0] == "s'"]
        for a, aname in enumerate(anames):
            for combo in itertools.product(*(range(m.states[r[1]].size) for r in refs)):
                at = dict(zip(refs, combo, strict=True))
                idx = tuple(a if p[0] == "a" else at[p] for p in t.parents)
                row = t.values[idx]
                branches = [ast.Branch(float(row[k]), _literal(opred[j], ovals[j][k]))
                            for k in np.flatnonzero(row > 0)]
                dist = branches[0].effect if len(branches) == 1 else ast.Probabilistic(
                    tuple(branches))
                cond = _conj([state_lit(r[1], k) for r, k in zip(refs, combo, strict=True)]) \
                    if refs else None
                rname = rule.make(f"see-{m.observations[j].name}-after-{aname}"
                                + "".join(f"-{k}" for k in combo), "r")
                rules.append(ast.ObservationRule(rname, aname, (), cond, dist))
    for i, pred in seen_pred.items():
        for k, val in enumerate(svals[i]):
            rname = rule.make(f"see-{m.states[i].name}-{val}", "r")
            rules.append(ast.ObservationRule(rname, None, (), state_lit(i, k),
                                             _literal(pred, val)))

    reqs = (":strips", ":typing", ":conditional-effects", ":probabilistic-effects",
            ":fluents", ":pomdp")
    domain = ast.Domain(dname, reqs, tuple(types), tuple(consts), tuple(preds),
                        tuple(observables), (ast.PredicateDecl("total-reward"),),
                        tuple(actions), tuple(rules))
    belief = []
    for vars_, table in m.initial:
        table = np.asarray(table, dtype=float)
        support = np.argwhere(table > 0)
        if len(support) == 1:
            belief += [ast.BeliefFact(state_lit(vars_[n], int(k)))
                       for n, k in enumerate(support[0])]
            continue
        total = table.sum()
        for combo in support:
            lits = []
            for n, k in enumerate(combo):
                i = vars_[n]
                lits += [state_lit(i, kk) if kk == k else ast.Not(state_lit(i, kk))
                         for kk in range(m.states[i].size)]
            belief.append(ast.BeliefJoint(float(table[tuple(combo)] / total), tuple(lits)))
    problem = ast.Problem(nm.make(f"{dname}-problem", "p"), dname, (), (), None, tuple(belief),
                          None, None, ast.Metric("maximize"))
    warn.append(Diagnostic(
        "warning", "F061", f"the discount {m.discount:g} has no place in PO-PDDL; pass "
        f"--discount {m.discount:g} to solve and run", file=m.source))
    return domain, problem, warn

