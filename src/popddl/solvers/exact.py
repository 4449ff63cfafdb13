"""Exact finite-horizon value iteration over the beliefs reachable from b0 (small models).

V_0(b) = 0 and V_h(b) = max_a [ Σ_s b(s) R(s,a) + γ Σ_o P(o|b,a) V_{h-1}(b^{a,o}) ], where
terminal successors earn nothing afterwards. Beliefs are memoized by their support and
rounded probabilities, so Tiger-sized problems solve to horizon 100 in well under a second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from popddl.belief.common import merge_duplicates
from popddl.belief.exact import ExactBelief
from popddl.diagnostics import error
from popddl.model.protocol import INIT

_KEY_DIGITS = 12


@dataclass
class ExactSolution:
    value: float
    horizon: int
    gamma: float
    beliefs: int  # distinct (belief, horizon) pairs evaluated


class ExactSolver:
    """Finite-horizon optimal values and actions of an ``EnumerableModel``.

    Only actions applicable in at least one state of the belief are considered (an action
    inapplicable everywhere is a no-op the planner never needs).
    """

    def __init__(self, model, horizon: int = 90, gamma: float = 0.95, max_beliefs: int = 2_000_000):
        if not hasattr(model, "successors") or not hasattr(model, "observation_distribution"):
            raise error("R010", "the exact solver needs an enumerable model",
                        expected="a model with successors() and observation_distribution()",
                        found=type(model).__name__)
        self.model = model
        self.horizon = horizon
        self.gamma = gamma
        self.max_beliefs = max_beliefs
        self._memo: dict[tuple, tuple[float, int]] = {}

    # ---------------------------------------------------------------------------------
    def solve(self, belief: ExactBelief | None = None) -> ExactSolution:
        """Optimal value of b0 (before the initial observation) or of ``belief``."""
        if belief is None:
            b0 = ExactBelief.initial(self.model)
            value = 0.0
            for prob, b in self._split_by_observation(b0.states, b0.probs, INIT):
                value += prob * self.value(b, self.horizon)
        else:
            value = self.value(belief, self.horizon)
        return ExactSolution(value, self.horizon, self.gamma, len(self._memo))

    def value(self, belief: ExactBelief, horizon: int) -> float:
        return self._solve(belief.states, belief.probs, horizon)[0]

    def action(self, belief: ExactBelief, horizon: int | None = None) -> int:
        h = self.horizon if horizon is None else horizon
        return self._solve(belief.states, belief.probs, max(h, 1))[1]

    def q_values(self, belief: ExactBelief, horizon: int | None = None) -> np.ndarray:
        h = self.horizon if horizon is None else horizon
        q = np.full(self.model.num_actions, -np.inf)
        for a in self._actions(belief.states):
            q[a] = self._q(belief.states, belief.probs, a, h)
        return q

    # ---------------------------------------------------------------------------------
    def _actions(self, states: np.ndarray) -> np.ndarray:
        return np.flatnonzero(self.model.applicable(states).any(axis=0))

    def _solve(self, states, probs, h) -> tuple[float, int]:
        if h <= 0 or len(probs) == 0:
            return 0.0, -1
        key = (h, states.tobytes(), np.round(probs, _KEY_DIGITS).tobytes())
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        if len(self._memo) >= self.max_beliefs:
            raise error("R011", "exact solver: too many reachable beliefs",
                        expected=f"at most {self.max_beliefs}", found="more; lower --horizon")
        best, best_a = -np.inf, -1
        for a in self._actions(states):
            q = self._q(states, probs, int(a), h)
            if q > best + 1e-12:
                best, best_a = q, int(a)
        self._memo[key] = (best, best_a)
        return best, best_a

    def _q(self, states, probs, a, h) -> float:
        nxt, tprobs, rewards = self.model.successors(states, a)
        w = tprobs * probs[:, None]
        immediate = float(np.sum(w * rewards))
        if h == 1:
            return immediate
        flat = nxt.reshape(-1, nxt.shape[-1])
        fw = w.reshape(-1)
        live = (fw > 0) & ~self.model.is_terminal(flat)
        if not live.any():
            return immediate
        succ, sw = merge_duplicates(flat[live], fw[live])
        future = 0.0
        for prob, b in self._split_by_observation(succ, sw, a):
            future += prob * self._solve(b.states, b.probs, h - 1)[0]
        return immediate + self.gamma * future

    def _split_by_observation(self, states, weights, action):
        """(P(o), b^{a,o}) for every observation, weights possibly unnormalized."""
        rows, obs, ow = [], [], []
        for i in range(len(states)):
            ids, p = self.model.observation_distribution(states[i], action)
            rows.append(np.full(len(ids), i))
            obs.append(ids)
            ow.append(p * weights[i])
        rows_a, obs_a, w_a = np.concatenate(rows), np.concatenate(obs), np.concatenate(ow)
        for o in np.unique(obs_a):
            sel = (obs_a == o) & (w_a > 0)
            total = w_a[sel].sum()
            if total <= 0:
                continue
            yield total, ExactBelief(states[rows_a[sel]], w_a[sel] / total)
