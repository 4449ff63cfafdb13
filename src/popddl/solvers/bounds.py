"""Upper bounds on the value of a scenario's state, for DESPOT (one protocol, pluggable).

``values(states, steps_left)`` returns, for each state, an upper bound on the discounted
return obtainable in ``steps_left`` more steps (counted from that state, undiscounted by
its depth). Lower bounds come from rollouts of a default policy (:mod:`.policies`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from popddl.diagnostics import error
from popddl.model.random import mix64


class UpperBound(Protocol):
    name: str

    def values(self, states: np.ndarray, steps_left: int) -> np.ndarray: ...


def discounted_steps(gamma: float, steps: int) -> float:
    """Σ_{t<steps} γ^t."""
    if steps <= 0:
        return 0.0
    return float(steps) if gamma == 1.0 else (1.0 - gamma ** steps) / (1.0 - gamma)


class TrivialUpperBound:
    """r_max every remaining step: sound whenever ``r_max`` bounds every reward."""

    name = "trivial"

    def __init__(self, r_max: float, gamma: float):
        self.r_max = float(r_max)
        self.gamma = gamma

    def values(self, states: np.ndarray, steps_left: int) -> np.ndarray:
        return np.full(len(states), max(self.r_max, 0.0) * discounted_steps(self.gamma, steps_left)
                       if self.r_max >= 0 else self.r_max * discounted_steps(self.gamma, steps_left))


def reward_bound(model, limit: int = 2_000_000) -> float:
    """The largest one-step reward over the states reachable from b0 (enumerable models)."""
    index = StateIndex.reachable(model, limit)
    r_max = -np.inf
    for a in range(model.num_actions):
        _, probs, rewards = model.successors(index.states, a)
        r_max = max(r_max, float(np.max(np.where(probs > 0, rewards, -np.inf))))
    return r_max


class StateIndex:
    """The states reachable from b0, with vectorized row -> index lookup (64-bit hashes)."""

    def __init__(self, states: np.ndarray):
        self.states = np.ascontiguousarray(states, dtype=np.uint64)
        self.keys = _hash_rows(self.states)
        order = np.argsort(self.keys, kind="stable")
        self.states, self.keys = self.states[order], self.keys[order]
        if len(self.keys) > 1 and np.any(self.keys[1:] == self.keys[:-1]):
            raise error("R012", "state hash collision while indexing reachable states")

    def __len__(self) -> int:
        return len(self.keys)

    def lookup(self, states: np.ndarray) -> np.ndarray:
        """Index of each row, -1 if unknown."""
        k = _hash_rows(states)
        pos = np.minimum(np.searchsorted(self.keys, k), len(self.keys) - 1)
        return np.where(self.keys[pos] == k, pos, -1)

    @classmethod
    def reachable(cls, model, limit: int = 2_000_000) -> StateIndex:
        frontier, _ = model.initial_belief().enumerate(limit)
        seen = _unique_rows(frontier)
        frontier = seen
        while len(frontier):
            succ = []
            live = frontier[~model.is_terminal(frontier)]
            for a in range(model.num_actions):
                if len(live) == 0:
                    break
                nxt, probs, _ = model.successors(live, a)
                succ.append(nxt.reshape(-1, nxt.shape[-1])[probs.reshape(-1) > 0])
            if not succ:
                break
            cand = _unique_rows(np.concatenate(succ))
            known = cls(seen)
            new = cand[known.lookup(cand) < 0]
            if len(seen) + len(new) > limit:
                raise error("R013", "too many reachable states for the MDP bound",
                            expected=f"at most {limit}", found="more")
            seen = np.concatenate([seen, new])
            frontier = new
        return cls(seen)


class MDPUpperBound:
    """The fully observable (MDP) value: sound because knowing the state never hurts.

    Value iteration over the reachable states for ``horizon`` sweeps; the bound kept is
    max_{h <= horizon} V_h(s), so it is sound for every number of steps left up to the
    horizon (V_h need not grow with h when rewards can be negative).
    """

    name = "mdp"

    def __init__(self, model, gamma: float, horizon: int, limit: int = 2_000_000,
                 tol: float = 1e-9):
        self.gamma = gamma
        self.index = StateIndex.reachable(model, limit)
        n = len(self.index)
        terminal = model.is_terminal(self.index.states)
        tables = []
        for a in range(model.num_actions):
            nxt, probs, rewards = model.successors(self.index.states, a)
            idx = self.index.lookup(nxt.reshape(-1, nxt.shape[-1])).reshape(probs.shape)
            # terminal states are absorbing and never stepped, so only live rows must close
            if np.any((idx < 0) & (probs > 0) & ~terminal[:, None]):
                raise error("R014", "successor outside the reachable set")
            nxt_term = np.where(idx >= 0, terminal[np.maximum(idx, 0)], True)
            tables.append((np.maximum(idx, 0), probs, np.sum(probs * rewards, axis=1),
                           probs * ~nxt_term))
        v = np.zeros(n)
        best = np.full(n, -np.inf)
        for _ in range(max(horizon, 1)):
            q = np.stack([r + gamma * np.sum(live * v[idx], axis=1) for idx, _, r, live in tables])
            new = np.where(terminal, 0.0, q.max(axis=0))
            best = np.maximum(best, new)
            done = np.max(np.abs(new - v)) < tol
            v = new
            if done:
                break
        self.v = best
        self.policy = np.argmax(q, axis=0)

    def values(self, states: np.ndarray, steps_left: int) -> np.ndarray:
        if steps_left <= 0:
            return np.zeros(len(states))
        idx = self.index.lookup(states)
        if np.any(idx < 0):
            raise error("R014", "state outside the reachable set in the MDP bound")
        return self.v[idx]


def _hash_rows(states: np.ndarray) -> np.ndarray:
    states = np.asarray(states, dtype=np.uint64)
    if states.shape[1] == 1:
        return states[:, 0].copy()
    h = np.zeros(len(states), dtype=np.uint64)
    with np.errstate(over="ignore"):
        for j in range(states.shape[1]):
            h = mix64(h ^ (states[:, j] + np.uint64(j + 1) * np.uint64(0x9E3779B97F4A7C15)))
    return h


def _unique_rows(states: np.ndarray) -> np.ndarray:
    if states.shape[1] == 1:
        return np.unique(states[:, 0]).reshape(-1, 1)
    return np.unique(states, axis=0)
