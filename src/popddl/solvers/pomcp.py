"""POMCP: Monte-Carlo tree search over histories (Silver and Veness, NeurIPS 2010).

Each simulation samples a start state from the root belief, descends the history tree
choosing actions by UCB1 (Q(h,a) + c sqrt(log N(h) / N(h,a)); untried actions first, or
N_init pseudo-visits at V_init on every new node),
adds one node per simulation and estimates its value by a rollout of the default policy.
The tree is parallel numpy arrays (visit counts and values per action node); the map from
(action node, observation) to child is a dict, since observations arrive one at a time.
Randomness: one seed per (simulation, depth) drawn per decision from the planner's
Generator, so the same seed gives the same tree.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from popddl.model.random import draw_seeds, uniforms
from popddl.solvers.budget import clock as budget_clock
from popddl.solvers.policies import POLICY_DRAW, RandomPolicy


@dataclass(frozen=True)
class PomcpConfig:
    c: float = 10.0  # UCB exploration constant (scale it to the reward range)
    depth: int = 50  # maximum simulation depth (tree plus rollout)
    gamma: float = 0.95
    time_per_move: float | None = 1.0
    trials: int | None = None  # simulations per decision
    clock: str = "wall"  # what time_per_move counts: "wall" or "cpu" seconds (solvers/budget)
    particles: int = 1000  # root particles sampled from the belief
    # Silver and Veness's N_init(h, a) and V_init(h, a): a new action node starts with
    # n_init pseudo-visits at value v_init (pomdp_py's POUCT defaults are 1 and 0). With
    # n_init = 0, untried actions are taken first instead. A prior above the returns the
    # rollouts see keeps UCB exploring when c is small against their spread.
    n_init: int = 0
    v_init: float = 0.0

    def __post_init__(self):
        if self.n_init < 0:
            raise ValueError(f"PomcpConfig.n_init must be >= 0, not {self.n_init}")


@dataclass
class PomcpStats:
    simulations: int = 0
    nodes: int = 0
    seconds: float = 0.0


class Pomcp:
    def __init__(self, model, config: PomcpConfig, policy=None):
        self.model = model
        self.config = config
        self.policy = policy if policy is not None else RandomPolicy()
        self.stats = PomcpStats()

    def plan(self, belief, rng: np.random.Generator) -> int:
        cfg, model = self.config, self.model
        t0 = time.perf_counter()
        now = budget_clock(cfg.clock)
        began = now()
        A = model.num_actions
        particles = np.ascontiguousarray(belief.sample(cfg.particles, rng), dtype=np.uint64)
        cap = 4096
        self.vN = np.zeros(cap, dtype=np.int64)
        self.vfirst = np.full(cap, -1, dtype=np.int64)  # first of A action nodes, -1 if new
        self.qN = np.zeros(cap * A, dtype=np.int64)
        self.qV = np.zeros(cap * A, dtype=np.float64)
        self.children: dict[tuple[int, int], int] = {}
        self.nv = 1
        self.nq = 0
        self.vN[0] = cfg.n_init
        self._expand(0)
        budget_sims = cfg.trials
        deadline = None if cfg.time_per_move is None else began + cfg.time_per_move
        sims = 0
        batch = 256
        while True:
            # seeds and start states are drawn in blocks to keep Generator calls off the
            # per-simulation path; the block size is fixed, so the stream stays reproducible
            starts = particles[rng.integers(0, len(particles), size=batch)]
            seeds = draw_seeds(rng, (batch, cfg.depth))
            stop = False
            for i in range(batch):
                self._simulate(starts[i:i + 1], seeds[i])
                sims += 1
                if budget_sims is not None and sims >= budget_sims:
                    stop = True
                    break
                if deadline is not None and (sims & 15) == 0 and now() >= deadline:
                    stop = True
                    break
            if stop or (budget_sims is None and deadline is None):
                break
        self.stats = PomcpStats(sims, self.nv, time.perf_counter() - t0)
        return self.best_action()

    def best_action(self) -> int:
        A = self.model.num_actions
        first = self.vfirst[0]
        n = self.qN[first:first + A]
        v = np.where(n > self.config.n_init, self.qV[first:first + A], -np.inf)
        return int(np.argmax(v))

    # ---------------------------------------------------------------------------------
    def _expand(self, v: int) -> None:
        A = self.model.num_actions
        if self.nq + A > len(self.qN):
            self.qN = np.concatenate([self.qN, np.zeros_like(self.qN)])
            self.qV = np.concatenate([self.qV, np.zeros_like(self.qV)])
        self.vfirst[v] = self.nq
        self.qN[self.nq:self.nq + A] = self.config.n_init
        self.qV[self.nq:self.nq + A] = self.config.v_init
        self.nq += A

    def _new_vnode(self) -> int:
        if self.nv >= len(self.vN):
            self.vN = np.concatenate([self.vN, np.zeros_like(self.vN)])
            self.vfirst = np.concatenate([self.vfirst, np.full_like(self.vfirst, -1)])
        v = self.nv
        self.vN[v] = self.config.n_init
        self.nv += 1
        return v

    def _simulate(self, state: np.ndarray, seeds: np.ndarray) -> None:
        cfg, model = self.config, self.model
        c, gamma = cfg.c, cfg.gamma
        A = model.num_actions
        path_q: list[int] = []
        path_v: list[int] = []
        rewards: list[float] = []
        v = 0
        s = state
        depth = 0
        leaf_value = 0.0
        while depth < cfg.depth:
            first = int(self.vfirst[v])
            if first < 0:
                self._expand(v)
                leaf_value = self._rollout(s, seeds, depth)
                break
            ok = model.applicable(s)[0]
            n = self.qN[first:first + A]
            untried = np.flatnonzero(ok & (n == 0)) if cfg.n_init == 0 else ()
            if len(untried):
                a = int(untried[0])
            else:
                logn = math.log(max(int(self.vN[v]), 1))
                ucb = self.qV[first:first + A] + c * np.sqrt(logn / np.maximum(n, 1))
                a = int(np.argmax(np.where(ok, ucb, -np.inf)))
            b = model.step(s, a, seeds[depth:depth + 1])
            q = first + a
            path_v.append(v)
            path_q.append(q)
            rewards.append(float(b.rewards[0]))
            depth += 1
            if b.terminal[0]:
                break
            key = (q, int(b.observations[0]))
            child = self.children.get(key)
            if child is None:
                child = self._new_vnode()
                self.children[key] = child
            v = child
            s = b.next_states
        # back up discounted returns along the path
        ret = leaf_value
        for i in range(len(path_q) - 1, -1, -1):
            ret = rewards[i] + gamma * ret
            q = path_q[i]
            self.vN[path_v[i]] += 1
            self.qN[q] += 1
            self.qV[q] += (ret - self.qV[q]) / self.qN[q]

    def _rollout(self, s: np.ndarray, seeds: np.ndarray, depth: int) -> float:
        cfg, model = self.config, self.model
        value, discount = 0.0, 1.0
        for d in range(depth, cfg.depth):
            u = uniforms(seeds[d:d + 1], 1, offset=POLICY_DRAW)[:, 0]
            a = int(self.policy.actions(model, s, u)[0])
            b = model.step(s, a, seeds[d:d + 1])
            value += discount * float(b.rewards[0])
            discount *= cfg.gamma
            if b.terminal[0]:
                break
            s = b.next_states
        return value
