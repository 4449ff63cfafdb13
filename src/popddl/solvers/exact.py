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


# ---------------------------------------------------------------------------------------
# Infinite horizon: heuristic search value iteration with proven bounds


@dataclass
class DenseModel:
    """Dense tables of an enumerable model over the states reachable from b0.

    ``T (A, S, S)``, ``Z (A, S, O)`` (in the successor), ``R (A, S)`` expected rewards and
    the initial belief split by the initial observation: ``init = [(P(o), b0^o), ...]``.
    Terminal states are absorbing with reward 0 (nothing is earned after the goal).
    """

    T: np.ndarray
    Z: np.ndarray
    R: np.ndarray
    init: list[tuple[float, np.ndarray]]
    states: np.ndarray
    observations: np.ndarray


def dense_model(model, limit: int = 5_000) -> DenseModel:
    from popddl.solvers.bounds import StateIndex

    index = StateIndex.reachable(model, limit)
    states = index.states
    S, A = len(states), model.num_actions
    terminal = model.is_terminal(states)
    T = np.zeros((A, S, S))
    R = np.zeros((A, S))
    obs_ids: dict[int, int] = {}
    zrows: list[dict] = []
    for a in range(A):
        nxt, probs, rewards = model.successors(states, a)
        idx = index.lookup(nxt.reshape(-1, nxt.shape[-1])).reshape(probs.shape)
        rows = np.repeat(np.arange(S), probs.shape[1])
        live = probs.reshape(-1) > 0
        np.add.at(T[a], (rows[live], idx.reshape(-1)[live]), probs.reshape(-1)[live])
        R[a] = np.sum(probs * rewards, axis=1)
        T[a, terminal] = 0.0
        T[a, terminal, np.flatnonzero(terminal)] = 1.0
        R[a, terminal] = 0.0
        row = {}
        for s in range(S):
            ids, p = model.observation_distribution(states[s], a)
            row[s] = (ids, p)
            for o in ids:
                obs_ids.setdefault(int(o), len(obs_ids))
        zrows.append(row)
    nO = max(1, len(obs_ids))
    Z = np.zeros((A, S, nO))
    for a in range(A):
        for s, (ids, p) in zrows[a].items():
            Z[a, s, [obs_ids[int(o)] for o in ids]] = p
    b0_states, b0_probs = model.initial_belief().enumerate(limit)
    b0 = np.zeros(S)
    np.add.at(b0, index.lookup(b0_states), b0_probs)
    split: dict[int, np.ndarray] = {}
    for s in np.flatnonzero(b0 > 0):
        ids, p = model.observation_distribution(states[s], INIT)
        for o, q in zip(ids, p, strict=True):
            split.setdefault(int(o), np.zeros(S))[s] += b0[s] * q
    init = [(float(v.sum()), v / v.sum()) for v in split.values() if v.sum() > 0]
    inv = np.empty(len(obs_ids), dtype=np.int64)
    for o, i in obs_ids.items():
        inv[i] = o
    return DenseModel(T, Z, R, init, states, inv)


@dataclass
class InfiniteSolution:
    lower: float
    upper: float
    gamma: float
    tolerance: float
    converged: bool
    iterations: int
    alpha_vectors: int
    upper_points: int
    states: int
    seconds: float

    @property
    def value(self) -> float:
        return 0.5 * (self.lower + self.upper)

    @property
    def gap(self) -> float:
        return self.upper - self.lower


class HSVISolver:
    """Infinite-horizon discounted value of b0 by HSVI (Smith & Simmons 2004, 2005).

    Two bounds are kept and both are proven at every moment: the lower bound is a set of
    alpha vectors, each the value of a conditional plan (initialized with the value of
    always doing one action, so every vector is achievable); the upper bound is a point
    set with sawtooth interpolation whose corners start at the MDP (fully observable)
    value, which no POMDP policy can beat; Bellman backups keep both sound. Trials from b0
    follow the action with the best upper bound and the observation with the largest
    weighted excess gap, and back up on the way back. The solve stops once
    upper(b0) - lower(b0) <= tolerance, so the value is known to that tolerance.
    """

    def __init__(self, model, gamma: float, tolerance: float = 1e-3, max_seconds: float = 60.0,
                 max_depth: int = 500, limit: int = 5_000, warm_beliefs: int = 200,
                 warm_sweeps: int = 5_000):
        if not 0.0 < gamma < 1.0:
            raise error("R017", "the infinite-horizon solver needs a discount below 1",
                        expected="0 < discount < 1", found=f"{gamma:g}")
        if not hasattr(model, "successors") or not hasattr(model, "observation_distribution"):
            raise error("R010", "the exact solver needs an enumerable model",
                        expected="a model with successors() and observation_distribution()",
                        found=type(model).__name__)
        self.dense = dense_model(model, limit)
        self.gamma = gamma
        self.tolerance = tolerance
        self.max_seconds = max_seconds
        self.max_depth = max_depth
        self.warm_beliefs, self.warm_sweeps = warm_beliefs, warm_sweeps
        d = self.dense
        A, S, _ = d.T.shape
        # TZ[a, o] = T_a diag(Z_a[:, o]) : (S, S')
        self.TZ = d.T[:, None, :, :] * np.transpose(d.Z, (0, 2, 1))[:, :, None, :]
        # lower bound: blind policies (always action a)
        vecs = []
        for a in range(A):
            v = np.linalg.solve(np.eye(S) - gamma * d.T[a], d.R[a])
            vecs.append(v)
        self.alpha = np.array(vecs)
        # upper bound: MDP value iteration to a certified error
        V = np.max(d.R, axis=0) / (1 - gamma) if S else np.zeros(0)
        V = np.full(S, np.max(d.R) / (1 - gamma))  # an upper bound to start from
        for _ in range(100_000):
            nv = np.max(d.R + gamma * (d.T @ V), axis=0)
            done = np.max(np.abs(nv - V)) < 1e-12
            V = np.minimum(V, nv)  # monotone from above: stays an upper bound
            if done:
                break
        self.corner = V
        self.points = np.zeros((0, S))
        self.point_values = np.zeros(0)

    # bounds ------------------------------------------------------------------------------
    def lower(self, b: np.ndarray) -> float:
        return float(np.max(self.alpha @ b))

    def upper(self, b: np.ndarray) -> float:
        return float(self.upper_many(b[None, :])[0])

    def upper_many(self, B: np.ndarray) -> np.ndarray:
        """Sawtooth interpolation at each row of ``B (n, S)``."""
        base = B @ self.corner
        if len(self.points) == 0:
            return base
        P = self.points
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(P[None, :, :] > 0, B[:, None, :] / P[None, :, :], np.inf)
        c = np.min(ratio, axis=2)  # (n, m)
        vals = base[:, None] + c * (self.point_values - P @ self.corner)[None, :]
        return np.minimum(base, np.min(vals, axis=1))

    def _successors(self, b: np.ndarray, a: int):
        """P(o | b, a) and the unnormalized updated beliefs ``(O, S')``."""
        unnorm = b @ self.TZ[a]  # (O, S')
        return unnorm.sum(axis=1), unnorm

    def _q_upper(self, b: np.ndarray) -> np.ndarray:
        un = np.einsum("s,aosx->aox", b, self.TZ)  # (A, O, S')
        po = un.sum(axis=2)
        live = po > 1e-300
        vals = np.zeros_like(po)
        if live.any():
            vals[live] = self.upper_many(un[live] / po[live][:, None])
        return self.dense.R @ b + self.gamma * np.sum(po * vals, axis=1)

    def _backup_lower(self, b: np.ndarray) -> None:
        G = np.einsum("aosx,nx->aosn", self.TZ, self.alpha)  # (A, O, S, n)
        scores = np.einsum("s,aosn->aon", b, G)
        j = np.argmax(scores, axis=2)  # (A, O)
        A, nO = j.shape
        chosen = G[np.arange(A)[:, None], np.arange(nO)[None, :], :, j]  # (A, nO, S)
        vecs = self.dense.R + self.gamma * chosen.sum(axis=1)  # (A, S)
        k = int(np.argmax(vecs @ b))
        best_v, best = vecs[k], float(vecs[k] @ b)
        if best > self.lower(b) + 1e-12:
            keep = ~np.all(self.alpha <= best_v[None, :] + 1e-12, axis=1)
            self.alpha = np.vstack([self.alpha[keep], best_v])

    def _backup_upper(self, b: np.ndarray) -> float:
        v = float(np.max(self._q_upper(b)))
        if v < self.upper(b) - 1e-12:
            self._set_upper(b, v)
        return v

    def _set_upper(self, b: np.ndarray, v: float) -> None:
        corner = np.flatnonzero(b > 1 - 1e-12)
        if len(corner) == 1:
            self.corner[corner[0]] = min(self.corner[corner[0]], v)
            return
        same = np.flatnonzero(np.all(np.abs(self.points - b[None, :]) <= 1e-12, axis=1))
        if len(same):
            self.point_values[same] = np.minimum(self.point_values[same], v)
        else:
            self.points = np.vstack([self.points, b])
            self.point_values = np.append(self.point_values, v)

    # batched sweeps over a fixed belief set (a warm start for the trials) ---------------
    def _belief_set(self, limit: int) -> np.ndarray:
        """Beliefs reachable from b0, breadth first, de-duplicated, at most ``limit``."""
        seen: dict[bytes, np.ndarray] = {}
        frontier = [b for _, b in self.dense.init]
        while frontier and len(seen) < limit:
            nxt = []
            for b in frontier:
                key = np.round(b, 9).tobytes()
                if key in seen:
                    continue
                seen[key] = b
                if len(seen) >= limit:
                    break
                un = np.einsum("s,aosx->aox", b, self.TZ)
                po = un.sum(axis=2)
                for a, o in zip(*np.nonzero(po > 1e-12), strict=True):
                    nxt.append(un[a, o] / po[a, o])
            frontier = nxt
        return np.array(list(seen.values()))

    def _sweep(self, B: np.ndarray) -> None:
        G = np.einsum("aosx,nx->aosn", self.TZ, self.alpha)  # (A, O, S, n)
        scores = np.einsum("ms,aosn->maon", B, G)
        j = np.argmax(scores, axis=3)  # (m, A, O)
        m, A, nO = j.shape
        chosen = G[np.arange(A)[None, :, None], np.arange(nO)[None, None, :], :, j]  # (m,A,nO,S)
        vecs = self.dense.R[None] + self.gamma * chosen.sum(axis=2)  # (m, A, S)
        vals = np.einsum("mas,ms->ma", vecs, B)
        best = vecs[np.arange(m), np.argmax(vals, axis=1)]  # (m, S)
        gain = np.einsum("ms,ms->m", best, B) > np.max(B @ self.alpha.T, axis=1) + 1e-12
        if gain.any():
            cand = np.vstack([self.alpha, best[gain]])
            cand = np.unique(np.round(cand, 12), axis=0)
            dominated = np.array([
                np.any(np.all(cand >= v[None, :], axis=1) & np.any(cand > v[None, :], axis=1))
                for v in cand])
            self.alpha = cand[~dominated]
        un = np.einsum("ms,aosx->maox", B, self.TZ)
        po = un.sum(axis=3)
        live = po > 1e-300
        uv = np.zeros_like(po)
        uv[live] = self.upper_many(un[live] / po[live][:, None])
        q = B @ self.dense.R.T + self.gamma * np.sum(po * uv, axis=2)  # (m, A)
        for b, v in zip(B, q.max(axis=1), strict=True):
            if v < self.upper(b) - 1e-12:
                self._set_upper(b, float(v))

    def _gap(self) -> float:
        return max(self.upper(b) - self.lower(b) for _, b in self.dense.init)

    def _explore(self, b: np.ndarray, depth: int) -> None:
        eps_t = self.tolerance * self.gamma ** (-depth)
        if depth >= self.max_depth or self.upper(b) - self.lower(b) <= eps_t:
            return
        q = self._q_upper(b)
        a = int(np.argmax(q))
        po, un = self._successors(b, a)
        best, best_o = -np.inf, -1
        eps_next = self.tolerance * self.gamma ** (-(depth + 1))
        live = np.flatnonzero(po > 1e-300)
        if len(live):
            B = un[live] / po[live, None]
            gaps = self.upper_many(B) - np.max(B @ self.alpha.T, axis=1)
            score = po[live] * (gaps - eps_next)
            j = int(np.argmax(score))
            best, best_o = float(score[j]), int(live[j])
        if best_o >= 0 and best > 0:
            self._explore(un[best_o] / po[best_o], depth + 1)
        self._backup_lower(b)
        self._backup_upper(b)

    def solve(self) -> InfiniteSolution:
        import sys
        import time

        t0 = time.perf_counter()
        old = sys.getrecursionlimit()
        sys.setrecursionlimit(max(old, 4 * self.max_depth + 100))
        it = 0
        try:
            S = self.dense.T.shape[1]
            B = np.vstack([self._belief_set(self.warm_beliefs), np.eye(S)])
            prev = None
            for _ in range(self.warm_sweeps):
                self._sweep(B)
                gap = self._gap()
                if gap <= self.tolerance or (prev is not None and prev - gap < 1e-9) or (
                        time.perf_counter() - t0 > self.max_seconds / 2):
                    break
                prev = gap
            while True:
                gaps = [self.upper(b) - self.lower(b) for _, b in self.dense.init]
                if max(gaps) <= self.tolerance or time.perf_counter() - t0 > self.max_seconds:
                    break
                for _, b in self.dense.init:
                    self._explore(b, 0)
                it += 1
        finally:
            sys.setrecursionlimit(old)
        lo = sum(p * self.lower(b) for p, b in self.dense.init)
        up = sum(p * self.upper(b) for p, b in self.dense.init)
        return InfiniteSolution(lo, up, self.gamma, self.tolerance, up - lo <= self.tolerance,
                                it, len(self.alpha), len(self.points) + len(self.corner),
                                self.dense.T.shape[1], time.perf_counter() - t0)
