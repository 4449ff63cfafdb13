"""An enumerable model (a compiled PO-PDDL problem) as a :class:`FactoredPOMDP`.

The states reachable from b0 are enumerated (``popddl.solvers.bounds.StateIndex``), and so
are the observations. :func:`flat_spec` gives one state variable whose values are those
states (for ``.pomdp``); :func:`factored_spec` gives one state variable per mutex group of
atoms (plus one binary variable per atom in no group), with one conditional table per
variable whenever the successor distribution factors over the variables, as POMDPX
requires; when it does not, the variables whose successors are correlated are merged.

What does not carry over, with a warning each (code F070..F079): a goal (terminal states
become absorbing with reward 0, which keeps every value), an informative initial
observation (the formats have none; it is dropped), rewards that differ between outcomes
with the same successor (their probability-weighted mean is kept, same value).
"""

from __future__ import annotations

import re

import numpy as np

from popddl.diagnostics import Diagnostic, error
from popddl.interop.factored import FactoredPOMDP, Table, Variable
from popddl.model.protocol import INIT


class _Enum:
    """Reachable states, actions, observations and the dense tables of a model."""

    def __init__(self, model, limit: int, source: str | None):
        from popddl.solvers.bounds import StateIndex

        self.model = model
        self.warnings: list[Diagnostic] = []
        index = StateIndex.reachable(model, limit)
        states = index.states
        S, A = len(states), model.num_actions
        term = model.is_terminal(states)
        T = np.zeros((A, S, S))
        RW = np.zeros((A, S, S))  # probability-weighted reward sums
        obs: dict[int, int] = {}
        zrows = []
        mixed = False
        for a in range(A):
            nxt, probs, rewards = model.successors(states, a)
            idx = index.lookup(nxt.reshape(-1, nxt.shape[-1])).reshape(probs.shape)
            rows = np.repeat(np.arange(S), probs.shape[1])
            live = (probs.reshape(-1) > 0)
            np.add.at(T[a], (rows[live], idx.reshape(-1)[live]), probs.reshape(-1)[live])
            np.add.at(RW[a], (rows[live], idx.reshape(-1)[live]),
                      (probs * rewards).reshape(-1)[live])
            # same successor reached with different rewards: only the mean survives
            for s in range(S):
                cols = np.flatnonzero(probs[s] > 0)
                if len(cols) > 1:
                    ids = idx[s, cols]
                    for e in np.unique(ids):
                        r = rewards[s, cols[ids == e]]
                        if np.ptp(r) > 1e-12:
                            mixed = True
            T[a, term] = 0.0
            T[a, term, np.flatnonzero(term)] = 1.0
            RW[a, term] = 0.0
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
        Z = np.zeros((A, S, max(1, len(obs))))
        for a in range(A):
            for s, (ids, p) in enumerate(zrows[a]):
                Z[a, s, [obs[int(o)] for o in ids]] = p
            # absorbing goal states: any fixed observation keeps the tables valid
            Z[a, term] = 0.0
            Z[a, term, 0] = 1.0
        b0_states, b0_probs = model.initial_belief().enumerate(limit)
        b0 = np.zeros(S)
        np.add.at(b0, index.lookup(b0_states), b0_probs)
        informative = False
        for s in np.flatnonzero(b0 > 0):
            ids, _ = model.observation_distribution(states[s], INIT)
            informative |= len(ids) > 1
        first = None
        for s in np.flatnonzero(b0 > 0):
            ids, _ = model.observation_distribution(states[s], INIT)
            key = tuple(ids)
            if first is None:
                first = key
            informative |= key != first
        if informative:
            self.warnings.append(Diagnostic(
                "warning", "F071", "the initial observation is informative; the formats have "
                "none, so it is dropped (the value may change)", file=source))
        with np.errstate(invalid="ignore", divide="ignore"):
            R3 = np.where(T > 0, RW / np.where(T > 0, T, 1.0), 0.0)
        self.states, self.T, self.R3, self.Z, self.b0 = states, T, R3, Z, b0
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


def flat_spec(model, gamma: float, limit: int = 20_000, source: str | None = None,
              name: str = "model") -> FactoredPOMDP:
    """One state variable over the reachable states, one observation variable."""
    e = _Enum(model, limit, source)
    if model.num_actions == 0:
        raise error("F073", "a model without actions cannot be written", file=source)
    return FactoredPOMDP(
        name=name, discount=gamma,
        states=[Variable("state", e.state_names())],
        actions=_action_names(model),
        observations=[Variable("obs", e.observation_names())],
        transitions=[Table([("a", 0), ("s", 0)], e.T, ("s'", 0))],
        observation_tables=[Table([("a", 0), ("s'", 0)], e.Z, ("o", 0))],
        rewards=[Table([("a", 0), ("s", 0), ("s'", 0)], e.R3)],
        initial=[([0], e.b0)], source=source, fmt="po-pddl",
        diagnostics=e.warnings,
    )


def factored_spec(model, gamma: float, limit: int = 20_000, source: str | None = None,
                  name: str = "model") -> FactoredPOMDP:
    """State variables from the model's mutex groups (POMDPX)."""
    e = _Enum(model, limit, source)
    if not hasattr(model, "atom_names"):
        return flat_spec(model, gamma, limit, source, name)
    S = len(e.states)
    n_atoms = len(model.atom_names)
    bits = np.zeros((S, n_atoms), dtype=bool)
    for i in range(n_atoms):
        bits[:, i] = (e.states[:, i >> 6] >> np.uint64(i & 63)) & np.uint64(1) != 0
    groups: list[list[int]] = []
    covered: set[int] = set()
    task = getattr(model, "task", None)
    cand = [list(g.atoms) for g in getattr(task, "mutex_groups", ())] or [
        list(g) for g in getattr(model, "mutex_groups", ())]
    for g in sorted(cand, key=len, reverse=True):
        g = [i for i in g if i not in covered]
        if len(g) < 2 or np.any(bits[:, g].sum(axis=1) > 1):
            continue
        groups.append(g)
        covered.update(g)
    groups += [[i] for i in range(n_atoms) if i not in covered]
    # each variable's value in each reachable state
    variables, digits = [], np.zeros((S, len(groups)), dtype=np.int64)
    used: set[str] = set()
    for k, g in enumerate(groups):
        names = [model.atom_names[i] for i in g]
        preds = {n.strip("()").split()[0] for n in names}
        base = preds.pop() if len(preds) == 1 and len(g) > 1 else (
            _atom_words(names[0]) if len(g) == 1 else f"group{k}")
        vname = _unique([base], "v")[0]
        while vname in used:
            vname += "_"
        used.add(vname)
        true_any = bits[:, g].any(axis=1)
        if len(g) == 1:
            values = ["false", "true"]
            digits[:, k] = bits[:, g[0]].astype(np.int64)
        else:
            values = _unique([_atom_words(n) for n in names], "v")
            if not true_any.all():
                values.append("none")
            digits[:, k] = np.where(true_any, np.argmax(bits[:, g], axis=1), len(g))
        variables.append(Variable(vname, values, curr_name=vname + "_next"))
    sizes = [v.size for v in variables]
    grid = int(np.prod(sizes, dtype=np.int64))
    A = model.num_actions
    if grid > 200_000:
        e.warnings.append(Diagnostic(
            "warning", "F074", f"the product of the state variables has {grid} values; "
            "written with one flat state variable instead", file=source))
        spec = flat_spec(model, gamma, limit, source, name)
        spec.diagnostics = e.warnings + spec.diagnostics
        return spec
    # per action and reachable state: marginals of every variable; check the product
    tables = [np.zeros((A, *sizes, v.size)) for v in variables]
    factorizes = True
    for a in range(A):
        for s in range(S):
            row = e.T[a, s]
            nz = np.flatnonzero(row > 0)
            d = digits[nz]
            margs = [np.bincount(d[:, k], weights=row[nz], minlength=sizes[k])
                     for k in range(len(sizes))]
            prod = np.prod([margs[k][d[:, k]] for k in range(len(sizes))], axis=0)
            # the product of the marginals puts all its mass on the support, and agrees there
            if not (np.allclose(prod, row[nz], atol=1e-9) and abs(prod.sum() - 1) < 1e-9):
                factorizes = False
                break
            cell = tuple(digits[s])
            for k, mg in enumerate(margs):
                tables[k][(a, *cell)] = mg
        if not factorizes:
            break
    if not factorizes:
        e.warnings.append(Diagnostic(
            "warning", "F075", "the successor distribution does not factor over the state "
            "variables of the mutex groups; written with one flat state variable", file=source))
        spec = flat_spec(model, gamma, limit, source, name)
        spec.diagnostics = e.warnings + spec.diagnostics
        return spec
    reach = np.zeros(sizes, dtype=bool)
    reach[tuple(digits.T)] = True
    for k, t in enumerate(tables):
        # unreachable pre-states: the variable keeps its value (any distribution is valid)
        for cell in np.argwhere(~reach):
            t[(slice(None), *cell, cell[k])] = 1.0
    parents = [("a", 0), *(("s", k) for k in range(len(sizes)))]
    transitions = [Table(list(parents), tables[k], ("s'", k)) for k in range(len(sizes))]
    # observations: one variable over the enumerated joint observations, parents s'
    Zg = np.zeros((A, *sizes, e.Z.shape[2]))
    Zg[..., 0] = 1.0
    for s in range(S):
        Zg[(slice(None), *digits[s])] = e.Z[:, s]
    obs_table = Table([("a", 0), *(("s'", k) for k in range(len(sizes)))], Zg, ("o", 0))
    # rewards: expectation over the successor, parents (a, s)
    R2 = np.zeros((A, *sizes))
    for s in range(S):
        R2[(slice(None), *digits[s])] = np.sum(e.T[:, s] * e.R3[:, s], axis=1)
    spread = (np.where(e.T > 0, e.R3, -np.inf).max(axis=2)
              - np.where(e.T > 0, e.R3, np.inf).min(axis=2))
    if np.any(spread > 1e-12):
        e.warnings.append(Diagnostic(
            "warning", "F076", "rewards that depend on the successor are written as their "
            "expectation given the state and action (same values)", file=source))
    b0 = np.zeros(sizes)
    b0[tuple(digits.T)] = e.b0
    return FactoredPOMDP(
        name=name, discount=gamma, states=variables, actions=_action_names(model),
        observations=[Variable("obs", e.observation_names())],
        transitions=transitions, observation_tables=[obs_table],
        rewards=[Table(list(parents), R2)],
        initial=[(list(range(len(sizes))), b0)], source=source, fmt="po-pddl",
        diagnostics=e.warnings)
