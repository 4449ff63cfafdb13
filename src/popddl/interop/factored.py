"""A format-neutral description of a discrete POMDP, and its flat tabular model.

Both readers (``.pomdp``, POMDPX) produce a :class:`FactoredPOMDP`: state variables
(a ``.pomdp`` file has exactly one), one action variable, observation variables, one
conditional table per next-state variable and per observation variable, additive reward
tables and initial-belief factors. Tables are dense numpy arrays whose axes are named by
:class:`Ref` s (``("a", 0)`` the action, ``("s", i)`` state variable i before the step,
``("s'", i)`` after it, ``("o", j)`` observation variable j), the child last.

:func:`flatten` turns it into a :class:`FlatModel`, which satisfies ``POMDPModel`` and
``EnumerableModel`` of :mod:`popddl.model.protocol` with sparse successor tables, so the
planners, the exact belief and the exact solvers take it like a compiled PO-PDDL model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from popddl.diagnostics import Diagnostic, error
from popddl.model.protocol import INIT, StepBatch
from popddl.model.random import uniforms

Ref = tuple[str, int]  # ("a", 0) | ("s", i) | ("s'", i) | ("o", j)

MAX_FLAT_STATES = 2_000_000
MAX_FLAT_OBSERVATIONS = 1_000_000


@dataclass
class Variable:
    name: str  # POMDPX vnamePrev (or the only variable "state" of a .pomdp file)
    values: list[str]
    curr_name: str | None = None  # POMDPX vnameCurr
    observed: bool = False  # POMDPX fullyObs="true": its value is part of every observation

    @property
    def size(self) -> int:
        return len(self.values)


@dataclass
class Table:
    """A dense table over ``parents`` (+ ``child`` last, when it is a distribution)."""

    parents: list[Ref]
    values: np.ndarray
    child: Ref | None = None
    where: tuple[str | None, int | None, int | None] = (None, None, None)  # file, line, col


@dataclass
class FactoredPOMDP:
    name: str
    discount: float
    states: list[Variable]
    actions: list[str]
    observations: list[Variable]
    transitions: list[Table]  # one per state variable, child ("s'", i)
    observation_tables: list[Table]  # one per observation variable, child ("o", j)
    rewards: list[Table]  # additive, no child
    initial: list[tuple[list[int], np.ndarray]]  # (state variable indices, joint table)
    values: str = "reward"  # what the source file said ("cost" files are negated on read)
    source: str | None = None
    fmt: str = ""
    diagnostics: list[Diagnostic] = field(default_factory=list)

    def size(self, ref: Ref) -> int:
        kind, i = ref
        if kind == "a":
            return len(self.actions)
        if kind in ("s", "s'"):
            return self.states[i].size
        return self.observations[i].size

    @property
    def num_states(self) -> int:
        return int(np.prod([v.size for v in self.states], dtype=np.int64))

    @property
    def num_observations(self) -> int:
        n = int(np.prod([v.size for v in self.observations], dtype=np.int64))
        for v in self.states:
            if v.observed:
                n *= v.size
        return n


# ---------------------------------------------------------------------------------------
# Small factor algebra (for expected rewards over successors and observations)


def reduce_table(t: Table) -> Table:
    """Drop parent axes along which the table does not vary (the child axis stays)."""
    vals, parents = t.values, list(t.parents)
    keep = []
    for ax in range(len(parents)):
        first = np.take(vals, [0], axis=ax)
        if vals.shape[ax] > 1 and not np.allclose(vals, first, rtol=0, atol=1e-12):
            keep.append(ax)
    drop = [ax for ax in range(len(parents)) if ax not in keep]
    out = vals
    for ax in sorted(drop, reverse=True):
        out = np.take(out, 0, axis=ax)
    return Table([parents[ax] for ax in keep], np.ascontiguousarray(out), t.child, t.where)


def _einsum_letters(refs: list[Ref], letters: dict) -> str:
    for r in refs:
        if r not in letters:
            letters[r] = chr(ord("a") + len(letters)) if len(letters) < 26 else chr(
                ord("A") + len(letters) - 26)
    return "".join(letters[r] for r in refs)


def expected_reward(m: FactoredPOMDP, t: Table) -> Table:
    """The reward table with successor and observation parents summed out (its expectation
    given the pre-state and the action); the parents of those variables join it."""
    cur = t
    # observation parents first: E over o_j ~ Z_j(. | a, s')
    for kind in ("o", "s'"):
        while any(p[0] == kind for p in cur.parents):
            ref = next(p for p in cur.parents if p[0] == kind)
            cpt = (m.observation_tables if kind == "o" else m.transitions)[ref[1]]
            letters: dict = {}
            a_in = _einsum_letters(cur.parents, letters)
            b_in = _einsum_letters([*cpt.parents, ref], letters)
            out_refs = [p for p in dict.fromkeys([*cur.parents, *cpt.parents]) if p != ref]
            out = _einsum_letters(out_refs, letters)
            vals = np.einsum(f"{a_in},{b_in}->{out}", cur.values, cpt.values)
            cur = Table(out_refs, vals, None, t.where)
    return cur


# ---------------------------------------------------------------------------------------
# Flattening


def _digits(m: FactoredPOMDP) -> np.ndarray:
    """``(S, n_vars)`` value index of every state variable in every flat state
    (mixed radix, the first variable most significant)."""
    sizes = [v.size for v in m.states]
    S = int(np.prod(sizes, dtype=np.int64))
    idx = np.arange(S, dtype=np.int64)
    out = np.empty((S, len(sizes)), dtype=np.int64)
    for i in range(len(sizes) - 1, -1, -1):
        out[:, i] = idx % sizes[i]
        idx //= sizes[i]
    return out


def _gather(t: Table, a: int, pre: np.ndarray | None, post: np.ndarray | None,
            obs: np.ndarray | None = None) -> np.ndarray:
    """Rows of ``t`` for action ``a`` and the given digit arrays (n rows)."""
    n = len(pre) if pre is not None else len(post)
    index = []
    for kind, i in t.parents:
        if kind == "a":
            index.append(np.full(n, a))
        elif kind == "s":
            index.append(pre[:, i])
        elif kind == "s'":
            index.append(post[:, i])
        else:
            index.append(obs[:, i])
    return t.values[tuple(index)] if index else np.broadcast_to(t.values, (n, *t.values.shape))


def flatten(m: FactoredPOMDP, max_states: int = MAX_FLAT_STATES) -> FlatModel:
    S = m.num_states
    if max_states < S:
        raise error("F090", "too many states to tabulate", file=m.source,
                    expected=f"at most {max_states} joint states", found=str(S))
    nO = m.num_observations
    if nO > MAX_FLAT_OBSERVATIONS:
        raise error("F090", "too many joint observations to tabulate", file=m.source,
                    expected=f"at most {MAX_FLAT_OBSERVATIONS}", found=str(nO))
    A = len(m.actions)
    digits = _digits(m)
    sizes = np.array([v.size for v in m.states], dtype=np.int64)
    radix = np.ones(len(sizes), dtype=np.int64)
    for i in range(len(sizes) - 2, -1, -1):
        radix[i] = radix[i + 1] * sizes[i + 1]
    nxt_a, prob_a = [], []
    for a in range(A):
        idx = np.zeros((S, 1), dtype=np.int64)
        p = np.ones((S, 1))
        for i, cpt in enumerate(m.transitions):
            rows = _gather(cpt, a, digits, None)  # (S, |V_i|)
            k = int(max(1, (rows > 0).sum(axis=1).max()))
            order = np.argsort(-rows, axis=1, kind="stable")[:, :k]
            pv = np.take_along_axis(rows, order, axis=1)
            idx = (idx[:, :, None] + radix[i] * order[:, None, :]).reshape(S, -1)
            p = (p[:, :, None] * pv[:, None, :]).reshape(S, -1)
        # order columns by probability, drop columns that are zero everywhere
        order = np.argsort(-p, axis=1, kind="stable")
        idx = np.take_along_axis(idx, order, axis=1)
        p = np.take_along_axis(p, order, axis=1)
        k = int(max(1, (p > 0).sum(axis=1).max()))
        idx, p = idx[:, :k], p[:, :k]
        idx = np.where(p > 0, idx, idx[:, :1])
        nxt_a.append(idx)
        prob_a.append(p)
    k = max(x.shape[1] for x in nxt_a)
    nxt = np.zeros((A, S, k), dtype=np.int64)
    prob = np.zeros((A, S, k))
    for a in range(A):
        kk = nxt_a[a].shape[1]
        nxt[a, :, :kk] = nxt_a[a]
        nxt[a, :, kk:] = nxt_a[a][:, :1]
        prob[a, :, :kk] = prob_a[a]
    # observations: joint id over observation variables then observed state variables
    Z = np.ones((A, S, 1))
    for cpt in m.observation_tables:
        zj = np.stack([_gather(cpt, a, None, digits) for a in range(A)])  # (A, S, |O_j|)
        Z = (Z[:, :, :, None] * zj[:, :, None, :]).reshape(A, S, -1)
    for i, v in enumerate(m.states):
        if v.observed:
            onehot = np.zeros((S, v.size))
            onehot[np.arange(S), digits[:, i]] = 1.0
            Z = (Z[:, :, :, None] * onehot[None, :, None, :]).reshape(A, S, -1)
    # rewards: expected over observations, kept per successor when that is exact
    rew = np.zeros((A, S, k))
    for t in m.rewards:
        t = reduce_table(t)
        has_obs = any(p[0] == "o" for p in t.parents)
        if has_obs:
            t = _expect_obs(m, t)
        for a in range(A):
            post = digits[nxt[a].reshape(-1)]
            pre = np.repeat(digits, k, axis=0)
            rew[a] += _gather(t, a, pre, post).reshape(S, k)
    b0 = np.ones(S)
    for vars_, table in m.initial:
        b0 *= table[tuple(digits[:, i] for i in vars_)]
    total = b0.sum()
    if not total > 0:
        raise error("F030", "the initial belief has no support", file=m.source)
    return FlatModel(m, nxt, prob, rew, Z, b0 / total, digits)


def _expect_obs(m: FactoredPOMDP, t: Table) -> Table:
    cur = t
    while any(p[0] == "o" for p in cur.parents):
        ref = next(p for p in cur.parents if p[0] == "o")
        cpt = m.observation_tables[ref[1]]
        letters: dict = {}
        a_in = _einsum_letters(cur.parents, letters)
        b_in = _einsum_letters([*cpt.parents, ref], letters)
        out_refs = [p for p in dict.fromkeys([*cur.parents, *cpt.parents]) if p != ref]
        out = _einsum_letters(out_refs, letters)
        cur = Table(out_refs, np.einsum(f"{a_in},{b_in}->{out}", cur.values, cpt.values))
    return cur


# ---------------------------------------------------------------------------------------
# The flat model on the protocol


class _Belief:
    def __init__(self, probs: np.ndarray):
        support = np.flatnonzero(probs > 0)
        self.states = support.astype(np.uint64).reshape(-1, 1)
        self.probs = probs[support] / probs[support].sum()

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.states[rng.choice(len(self.probs), size=n, p=self.probs)]

    def enumerate(self, limit: int = 1_000_000):
        if len(self.probs) > limit:
            raise error("R001", "initial belief support too large to enumerate",
                        expected=f"at most {limit} states", found=str(len(self.probs)))
        return self.states.copy(), self.probs.copy()


class FlatModel:
    """A tabular POMDP on the model protocol: a state is its flat index in one word.

    ``nxt (A, S, k)`` / ``prob`` / ``rew``: column ``j`` is outcome ``j`` of ``step``;
    ``Z (A, S, O)``: observation probabilities in the successor. The initial observation
    (``INIT``) is the extra id ``O`` ("none") with probability 1: neither file format has
    one. Rewards are expectations over the observation given the successor (equal in
    value to an observation-dependent reward). Every action applies. A state that every
    action keeps with reward 0 is terminal (absorbing and worthless anyway: the values are
    those of the file; the formats have no other notion of termination).
    """

    def __init__(self, spec: FactoredPOMDP, nxt, prob, rew, Z, b0, digits):
        self.spec = spec
        self.nxt, self.prob, self.rew, self.Z, self.b0 = nxt, prob, rew, Z, b0
        self.digits = digits
        self.num_actions = len(spec.actions)
        self.num_states = nxt.shape[1]
        self.num_observations = Z.shape[2]
        self.state_words = 1
        self.inapplicable_reward = 0.0
        self.discount = float(spec.discount)
        self.r_max = float(np.max(rew)) if rew.size else 0.0
        self.cum = np.cumsum(prob, axis=2)
        self.cum[:, :, -1] = 1.0
        self.zcum = np.cumsum(Z, axis=2)
        self.zcum[:, :, -1] = 1.0
        self.none_observation = self.num_observations
        self._obs_names: list[str] | None = None
        # absorbing states that pay nothing whatever the action: terminal (same values; the
        # planners and the episode runner stop there, as DESPOT's POMDPX reader does)
        S = self.num_states
        stay = np.all((nxt == np.arange(S)[None, :, None]) | (prob == 0), axis=(0, 2))
        self.terminal = stay & np.all(np.where(prob > 0, rew, 0.0) == 0, axis=(0, 2))

    # names -----------------------------------------------------------------------------
    @property
    def state_names(self) -> list[str]:
        return [self.describe_state(np.array([s], dtype=np.uint64))
                for s in range(self.num_states)]

    def action_name(self, action: int) -> str:
        return "INIT" if action == INIT else self.spec.actions[action]

    def action_index(self, name: str) -> int:
        return self.spec.actions.index(name)

    def observation_values(self, observation: int) -> list[tuple[str, str]]:
        """(variable, value) pairs of a joint observation id."""
        vars_ = [*self.spec.observations, *(v for v in self.spec.states if v.observed)]
        out = []
        o = int(observation)
        for v in reversed(vars_):
            out.append((v.name, v.values[o % v.size]))
            o //= v.size
        return out[::-1]

    def observation_name(self, observation: int) -> str:
        if observation == self.none_observation:
            return "none"
        if not 0 <= observation < self.num_observations:
            raise ValueError(f"unknown observation id {observation}")
        pairs = self.observation_values(observation)
        if len(pairs) == 1:
            return pairs[0][1]
        return " ".join(f"{k}={v}" for k, v in pairs)

    def observation_index(self, name: str) -> int:
        if self._obs_names is None:
            self._obs_names = [self.observation_name(o) for o in range(self.num_observations)]
        return self._obs_names.index(name)

    def describe_state(self, state) -> str:
        s = int(np.asarray(state).reshape(-1)[0])
        vals = [v.values[d] for v, d in zip(self.spec.states, self.digits[s], strict=True)]
        if len(vals) == 1:
            return vals[0]
        return " ".join(f"{v.name}={x}" for v, x in zip(self.spec.states, vals, strict=True))

    # protocol ----------------------------------------------------------------------------
    def _ids(self, states) -> np.ndarray:
        return np.asarray(states, dtype=np.uint64)[:, 0].astype(np.int64)

    def initial_belief(self) -> _Belief:
        return _Belief(self.b0)

    def true_initial_state(self, rng: np.random.Generator) -> np.ndarray:
        return self.initial_belief().sample(1, rng)[0]

    def applicable(self, states) -> np.ndarray:
        return np.ones((len(states), self.num_actions), dtype=bool)

    def is_terminal(self, states) -> np.ndarray:
        return self.terminal[self._ids(states)]

    def successors(self, states, action: int):
        ids = self._ids(states)
        nxt = self.nxt[action, ids].astype(np.uint64)[:, :, None]
        return nxt, self.prob[action, ids].copy(), self.rew[action, ids].copy()

    def _sample_obs(self, ids, action, u):
        if action == INIT:
            return np.full(len(ids), self.none_observation, dtype=np.int64)
        cum = self.zcum[action, ids]
        return np.minimum((u[:, None] >= cum).sum(axis=1), self.num_observations - 1).astype(
            np.int64)

    def step(self, states, action: int, seeds) -> StepBatch:
        ids = self._ids(states)
        u = uniforms(seeds, 2)
        cum = self.cum[action, ids]
        col = np.minimum((u[:, :1] >= cum).sum(axis=1), cum.shape[1] - 1)
        rows = np.arange(len(ids))
        nid = self.nxt[action, ids][rows, col]
        obs = self._sample_obs(nid, action, u[:, 1])
        nxt = nid.astype(np.uint64).reshape(-1, 1)
        return StepBatch(nxt, self.rew[action, ids][rows, col], obs, self.terminal[nid],
                         col.astype(np.int32))

    def observe(self, states, action: int, seeds) -> np.ndarray:
        return self._sample_obs(self._ids(states), action, uniforms(seeds, 2)[:, 1])

    def observation_likelihood(self, states, action: int, observation: int) -> np.ndarray:
        ids = self._ids(states)
        if action == INIT:
            return np.full(len(ids), float(observation == self.none_observation))
        if not 0 <= observation < self.num_observations:
            return np.zeros(len(ids))
        return self.Z[action, ids, observation].copy()

    def observation_distribution(self, state, action: int):
        s = int(np.asarray(state).reshape(-1)[0])
        if action == INIT:
            return np.array([self.none_observation], dtype=np.int64), np.array([1.0])
        z = self.Z[action, s]
        ids = np.flatnonzero(z > 0)
        return ids.astype(np.int64), z[ids].copy()

    # dense views (small models) ------------------------------------------------------------
    def dense_transitions(self) -> np.ndarray:
        """``T (A, S, S)``."""
        A, S, k = self.nxt.shape
        T = np.zeros((A, S, S))
        for a in range(A):
            np.add.at(T[a], (np.repeat(np.arange(S), k), self.nxt[a].reshape(-1)),
                      self.prob[a].reshape(-1))
        return T

    def expected_rewards(self) -> np.ndarray:
        """``R (A, S)``: the expected immediate reward of each action in each state."""
        return np.sum(self.prob * self.rew, axis=2)
