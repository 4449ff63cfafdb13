"""An enumerable model (a compiled PO-PDDL problem) in the formats' terms.

The states reachable from b0 are enumerated (``popddl.solvers.bounds.StateIndex``), and so
are the observations. :func:`flat_model` gives a :class:`FlatModel` whose one state
variable ranges over those states (``.pomdp``); :func:`factored_spec` gives a
:class:`FactoredPOMDP` with one state variable per group of mutually exclusive atoms
(the grounder's mutex groups, completed by grouping the atoms of one predicate that are
never true together in a reachable state) and one binary variable per remaining atom,
with one conditional table per variable, as POMDPX requires. When the successor
distribution does not factor over those variables it falls back to one flat variable.

What does not carry over, with a warning each (codes F070..F079): a goal (terminal states
become absorbing with reward 0, which keeps every value), an informative initial
observation (the formats have none; it is dropped), rewards that differ between outcomes
with the same successor (their probability-weighted mean is kept, same value), rewards
that depend on the successor in a factored file (their expectation, same value).
"""

from __future__ import annotations

import re

import numpy as np

from popddl.diagnostics import Diagnostic, error
from popddl.interop.factored import FactoredPOMDP, FlatModel, Table, Variable
from popddl.model.protocol import INIT


class _Enum:
    """Reachable states and sparse tables of a model: ``nxt/prob/rew (A, S, k)``,
    ``Z (A, S, O)`` over the observations that occur, ``b0 (S,)``."""

    def __init__(self, model, limit: int, source: str | None):
        from popddl.solvers.bounds import StateIndex

        self.model = model
        self.source = source
        self.warnings: list[Diagnostic] = []
        if model.num_actions == 0:
            raise error("F073", "a model without actions cannot be written", file=source)
        index = StateIndex.reachable(model, limit)
        states = index.states
        S, A = len(states), model.num_actions
        term = model.is_terminal(states)
        cols = []
        obs: dict[int, int] = {}
        zrows = []
        mixed = False
        for a in range(A):
            nxt, probs, rewards = model.successors(states, a)
            idx = index.lookup(nxt.reshape(-1, nxt.shape[-1])).reshape(probs.shape)
            idx = np.where(probs > 0, idx, np.arange(S)[:, None])
            # merge columns that reach the same successor (the mean reward survives)
            order = np.argsort(idx, axis=1, kind="stable")
            idx = np.take_along_axis(idx, order, axis=1)
            probs = np.take_along_axis(probs, order, axis=1)
            rewards = np.take_along_axis(rewards, order, axis=1)
            same = np.zeros_like(idx, dtype=bool)
            same[:, 1:] = idx[:, 1:] == idx[:, :-1]
            if same.any():
                for s, j in zip(*np.nonzero(same), strict=True):
                    k = j - 1
                    while same[s, k]:
                        k -= 1
                    if probs[s, j] > 0 and probs[s, k] > 0 and abs(
                            rewards[s, j] - rewards[s, k]) > 1e-12:
                        mixed = True
                    tot = probs[s, k] + probs[s, j]
                    if tot > 0:
                        rewards[s, k] = (probs[s, k] * rewards[s, k]
                                         + probs[s, j] * rewards[s, j]) / tot
                    probs[s, k] = tot
                    probs[s, j] = 0.0
            idx[term] = np.arange(S)[term][:, None]
            probs[term] = 0.0
            probs[term, 0] = 1.0
            rewards[term] = 0.0
            cols.append((idx, probs, rewards))
            zr = []
            for s in range(S):
                ids, p = model.observation_distribution(states[s], a)
                zr.append((ids, p))
                for o in ids:
                    obs.setdefault(int(o), len(obs))
            zrows.append(zr)
        if mixed:
            self.warnings.append(Diagnostic(
                "warning", "F072", "outcomes with the same successor pay different rewards; "
                "their probability-weighted mean is kept (same values)", file=source))
        if term.any():
            self.warnings.append(Diagnostic(
                "warning", "F070", f"{int(term.sum())} goal state(s) become absorbing with "
                "reward 0 (the formats have no terminal states; values are unchanged)",
                file=source))
        k = max(c[0].shape[1] for c in cols)
        self.nxt = np.zeros((A, S, k), dtype=np.int64)
        self.prob = np.zeros((A, S, k))
        self.rew = np.zeros((A, S, k))
        for a, (i, p, r) in enumerate(cols):
            kk = i.shape[1]
            self.nxt[a, :, :kk], self.prob[a, :, :kk], self.rew[a, :, :kk] = i, p, r
            self.nxt[a, :, kk:] = i[:, :1]
        order = np.argsort(-self.prob, axis=2, kind="stable")  # likeliest outcome first
        self.nxt = np.take_along_axis(self.nxt, order, axis=2)
        self.prob = np.take_along_axis(self.prob, order, axis=2)
        self.rew = np.take_along_axis(self.rew, order, axis=2)
        Z = np.zeros((A, S, max(1, len(obs))))
        for a in range(A):
            for s, (ids, p) in enumerate(zrows[a]):
                Z[a, s, [obs[int(o)] for o in ids]] = p
            Z[a, term] = 0.0  # absorbing goal states: one fixed observation
            Z[a, term, 0] = 1.0
        b0_states, b0_probs = model.initial_belief().enumerate(limit)
        b0 = np.zeros(S)
        np.add.at(b0, index.lookup(b0_states), b0_probs)
        first, informative = None, False
        for s in np.flatnonzero(b0 > 0):
            ids, _ = model.observation_distribution(states[s], INIT)
            key = tuple(int(x) for x in ids)
            informative |= len(ids) > 1 or (first is not None and key != first)
            first = key if first is None else first
        if informative:
            self.warnings.append(Diagnostic(
                "warning", "F071", "the initial observation is informative; the formats have "
                "none, so it is dropped (the value may change)", file=source))
        self.states, self.Z, self.b0 = states, Z, b0
        self.obs_ids = np.empty(len(obs), dtype=np.int64)
        for o, i in obs.items():
            self.obs_ids[i] = o

    def state_names(self) -> list[str]:
        m = self.model
        if hasattr(m, "atoms_of"):
            atoms = [m.atoms_of(s) for s in self.states]
            names = ["_".join(_atom_words(a) for a in row) or "none" for row in atoms]
            single = _single_argument(atoms)
            if single is not None:
                names = single
        else:
            names = [m.describe_state(s) if hasattr(m, "describe_state") else f"s{i}"
                     for i, s in enumerate(self.states)]
        return _unique(names, "s")

    def observation_names(self) -> list[str]:
        names, rows = [], []
        for o in self.obs_ids:
            text = self.model.observation_name(int(o))
            atoms = re.findall(r"\(not \(([^()]*)\)\)|\(([^()]*)\)", text)
            words = ["not-" + "-".join(n.split()) if n else "-".join(p.split())
                     for n, p in atoms]
            names.append("_".join(w for w in words if w != "nothing") or "nothing")
            rows.append(["(" + p + ")" for n, p in atoms if not n and p != "nothing"]
                        if not any(n for n, _ in atoms) else ["x", "y"])
        single = _single_argument(rows)
        return _unique(single if single is not None else names, "o")


def _single_argument(rows: list[list[str]]) -> list[str] | None:
    """When every row is exactly one atom of one unary predicate, its arguments."""
    if not rows or any(len(r) != 1 for r in rows):
        return None
    parts = [r[0].strip("()").split() for r in rows]
    if any(len(p) != 2 for p in parts) or len({p[0] for p in parts}) != 1:
        return None
    return [p[1] for p in parts]


def _atom_words(atom: str) -> str:
    return "-".join(atom.strip("()").split())


def _unique(names: list[str], prefix: str) -> list[str]:
    out, seen = [], set()
    for i, n in enumerate(names):
        n = re.sub(r"[^A-Za-z0-9_\-]", "_", n) or f"{prefix}{i}"
        if not n[0].isalpha():
            n = f"{prefix}{n}"
        base, k = n, 2
        while n in seen:
            n = f"{base}_{k}"
            k += 1
        seen.add(n)
        out.append(n)
    return out


def _action_names(model) -> list[str]:
    return _unique([model.action_name(a).strip("()").replace(" ", "_")
                    for a in range(model.num_actions)], "a")


def flat_model(model, gamma: float, limit: int = 20_000, source: str | None = None,
               name: str = "model") -> FlatModel:
    """The reachable part of ``model`` as a :class:`FlatModel` (one state variable)."""
    e = _Enum(model, limit, source)
    spec = FactoredPOMDP(
        name=name, discount=gamma, states=[Variable("state", e.state_names())],
        actions=_action_names(model), observations=[Variable("obs", e.observation_names())],
        transitions=[], observation_tables=[], rewards=[], initial=[([0], e.b0)],
        source=source, fmt="po-pddl", diagnostics=e.warnings)
    digits = np.arange(len(e.states), dtype=np.int64)[:, None]
    return FlatModel(spec, e.nxt, e.prob, e.rew, e.Z, e.b0 / e.b0.sum(), digits)


def _groups(model, bits: np.ndarray) -> list[list[int]]:
    """Groups of atoms of which at most one is true in every reachable state."""
    n = bits.shape[1]
    task = getattr(model, "task", None)
    cand = [list(g.atoms) for g in getattr(task, "mutex_groups", ())] or [
        list(g) for g in getattr(model, "mutex_groups", ())]
    groups, covered = [], set()
    for g in sorted(cand, key=len, reverse=True):
        g = [i for i in g if i not in covered]
        if len(g) >= 2 and not np.any(bits[:, g].sum(axis=1) > 1):
            groups.append(g)
            covered.update(g)
    # the remaining atoms of one predicate, greedily, when never true together
    by_pred: dict[str, list[int]] = {}
    for i in range(n):
        if i not in covered:
            by_pred.setdefault(model.atom_names[i].strip("()").split()[0], []).append(i)
    for atoms in by_pred.values():
        while atoms:
            g = [atoms[0]]
            mask = bits[:, atoms[0]].copy()
            for j in atoms[1:]:
                if not np.any(mask & bits[:, j]):
                    g.append(j)
                    mask |= bits[:, j]
            groups.append(g)
            atoms = [j for j in atoms if j not in g]
    return groups


def factored_spec(model, gamma: float, limit: int = 20_000, source: str | None = None,
                  name: str = "model", max_grid: int = 2_000_000) -> FactoredPOMDP:
    """State variables from groups of mutually exclusive atoms (for POMDPX)."""
    e = _Enum(model, limit, source)
    if not hasattr(model, "atom_names"):
        return _flat_as_spec(e, model, gamma, source, name)
    S = len(e.states)
    n_atoms = len(model.atom_names)
    bits = np.zeros((S, n_atoms), dtype=bool)
    for i in range(n_atoms):
        bits[:, i] = ((e.states[:, i >> 6] >> np.uint64(i & 63)) & np.uint64(1)) != 0
    groups = _groups(model, bits)
    variables, digits = [], np.zeros((S, len(groups)), dtype=np.int64)
    used: set[str] = set()
    for k, g in enumerate(groups):
        names = [model.atom_names[i] for i in g]
        preds = {x.strip("()").split()[0] for x in names}
        base = preds.pop() if len(preds) == 1 and len(g) > 1 else (
            _atom_words(names[0]) if len(g) == 1 else f"group{k}")
        vname = _unique([base], "v")[0]
        while vname in used:
            vname += "_"
        used.add(vname)
        if len(g) == 1:
            values = ["false", "true"]
            digits[:, k] = bits[:, g[0]].astype(np.int64)
        else:
            values = _unique([_atom_words(x) for x in names], "v")
            true_any = bits[:, g].any(axis=1)
            if not true_any.all():
                values.append("none")
            digits[:, k] = np.where(true_any, np.argmax(bits[:, g], axis=1), len(g))
        variables.append(Variable(vname, values, curr_name=vname + "_next"))
    sizes = [v.size for v in variables]
    grid = int(np.prod(sizes, dtype=np.int64))
    A, k = e.nxt.shape[0], e.nxt.shape[2]
    if grid > max_grid:
        e.warnings.append(Diagnostic(
            "warning", "F074", f"the product of the state variables has {grid} values; "
            "written with one flat state variable instead", file=source))
        return _flat_as_spec(e, model, gamma, source, name)
    # marginal of every variable per (action, reachable state); is the joint their product?
    cells = tuple(digits.T)  # the grid cell of each reachable state
    succ = digits[e.nxt]  # (A, S, k, n_vars)
    margs = []
    for v in range(len(sizes)):
        mg = np.zeros((A, S, sizes[v]))
        np.add.at(mg, (np.arange(A)[:, None, None], np.arange(S)[None, :, None], succ[..., v]),
                  e.prob)
        margs.append(mg)
    prod = np.ones((A, S, k))
    for v in range(len(sizes)):
        prod *= np.take_along_axis(margs[v], succ[..., v], axis=2)
    # distinct successors per row, so the product puts all its mass on them iff it agrees
    live = e.prob > 0
    if not (np.allclose(np.where(live, prod, 0.0), e.prob, atol=1e-9)
            and np.allclose(np.where(live, prod, 0.0).sum(axis=2), 1.0, atol=1e-9)):
        e.warnings.append(Diagnostic(
            "warning", "F075", "the successor distribution does not factor over the state "
            "variables of the mutex groups; written with one flat state variable", file=source))
        return _flat_as_spec(e, model, gamma, source, name)
    reach = np.zeros(sizes, dtype=bool)
    reach[cells] = True
    unreach = np.argwhere(~reach)
    transitions = []
    for v in range(len(sizes)):
        t = np.zeros((A, *sizes, sizes[v]))
        t[(slice(None), *cells)] = margs[v]
        # unreachable pre-states keep their value (any distribution would be valid)
        if len(unreach):
            t[(slice(None), *unreach.T, unreach[:, v])] = 1.0
        transitions.append(Table([("a", 0), *(("s", i) for i in range(len(sizes)))], t,
                                 ("s'", v)))
    Zg = np.zeros((A, *sizes, e.Z.shape[2]))
    Zg[..., 0] = 1.0
    Zg[(slice(None), *cells)] = e.Z
    obs_table = Table([("a", 0), *(("s'", i) for i in range(len(sizes)))], Zg, ("o", 0))
    spread = (np.where(live, e.rew, -np.inf).max(axis=2)
              - np.where(live, e.rew, np.inf).min(axis=2))
    if np.any(spread > 1e-12):
        e.warnings.append(Diagnostic(
            "warning", "F076", "rewards that depend on the successor are written as their "
            "expectation given the state and action (same values)", file=source))
    R2 = np.zeros((A, *sizes))
    R2[(slice(None), *cells)] = np.sum(e.prob * e.rew, axis=2)
    b0 = np.zeros(sizes)
    b0[cells] = e.b0
    initial = _belief_factors(b0, e, source)
    return FactoredPOMDP(
        name=name, discount=gamma, states=variables, actions=_action_names(model),
        observations=[Variable("obs", e.observation_names())],
        transitions=transitions, observation_tables=[obs_table],
        rewards=[Table([("a", 0), *(("s", i) for i in range(len(sizes)))], R2)],
        initial=initial, source=source, fmt="po-pddl", diagnostics=e.warnings)


def _belief_factors(b0: np.ndarray, e: _Enum, source) -> list:
    """One factor per variable when b0 is the product of its marginals (what DESPOT's
    reader accepts), else one joint factor."""
    n = b0.ndim
    margs = [b0.sum(axis=tuple(j for j in range(n) if j != k)) for k in range(n)]
    prod = margs[0]
    for mg in margs[1:]:
        prod = np.multiply.outer(prod, mg)
    if np.allclose(prod, b0, atol=1e-12):
        return [([k], mg) for k, mg in enumerate(margs)]
    e.warnings.append(Diagnostic(
        "warning", "F078", "the initial belief does not factor over the state variables; "
        "written as one joint table (DESPOT's reader accepts only one variable per table)",
        file=source))
    return [(list(range(n)), b0)]


def _flat_as_spec(e: _Enum, model, gamma, source, name) -> FactoredPOMDP:
    S = len(e.states)
    if S > 5_000:
        raise error("F077", "too many states for a flat POMDPX table", file=source,
                    expected="at most 5000 reachable states, or state variables that factor",
                    found=str(S))
    A = e.nxt.shape[0]
    T = np.zeros((A, S, S))
    RW = np.zeros((A, S))
    for a in range(A):
        np.add.at(T[a], (np.repeat(np.arange(S), e.nxt.shape[2]), e.nxt[a].reshape(-1)),
                  e.prob[a].reshape(-1))
        RW[a] = np.sum(e.prob[a] * e.rew[a], axis=1)
    return FactoredPOMDP(
        name=name, discount=gamma, states=[Variable("state", e.state_names(), "state_next")],
        actions=_action_names(model), observations=[Variable("obs", e.observation_names())],
        transitions=[Table([("a", 0), ("s", 0)], T, ("s'", 0))],
        observation_tables=[Table([("a", 0), ("s'", 0)], e.Z, ("o", 0))],
        rewards=[Table([("a", 0), ("s", 0)], RW)], initial=[([0], e.b0)], source=source,
        fmt="po-pddl", diagnostics=e.warnings)
