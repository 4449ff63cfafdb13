"""DESPOT: anytime online search on a Determinized Sparse Partially Observable Tree.

Ye, Somani, Hsu and Lee, "DESPOT: Online POMDP Planning with Regularization", JAIR 2017.
K scenarios are sampled from the belief; scenario φ at depth d uses the fixed random stream
``seeds[φ, d]`` (drawn once per decision from the planner's Generator), so the tree is a
deterministic function of the seed. Per belief node b (Φ_b its scenarios, Δ(b) its depth):

* ℓ0(b) = Σ_{φ∈Φ_b} γ^Δ(b) V_π0(φ) / K, the default policy's value (lower bound);
* μ0(b) = max(ℓ0(b), Σ_φ γ^Δ(b) U(φ) / K - λ), an upper bound on the regularized
  weighted discounted utility (RWDU); U0 is the same without λ;
* a trial descends along a* = argmax_a μ(b, a) and the child with the largest weighted
  excess uncertainty E(b') = μ(b') - ℓ(b') - ξ |Φ_b'|/K (μ(b0) - ℓ(b0)), expanding leaves,
  until depth D or E <= 0, then backs up
  ℓ(b,a) = R(b,a) - λ + Σ ℓ(b'), μ(b,a) = R(b,a) - λ + Σ μ(b'),
  ℓ(b) = max(ℓ0(b), max_a ℓ(b,a)), μ(b) = max(ℓ0(b), max_a μ(b,a)) (μ only decreases,
  ℓ only increases, as in the authors' code);
* the chosen action maximizes ℓ(b0, a).

The tree lives in preallocated, growing numpy arrays indexed by node id; expanding a node
steps all its scenarios with one ``model.step`` call per action and evaluates the default
policy for all new children in one batched rollout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from popddl.model.random import draw_seeds
from popddl.solvers.budget import clock as budget_clock
from popddl.solvers.policies import RandomPolicy, rollout


@dataclass(frozen=True)
class DespotConfig:
    """Config names are the paper's symbols."""

    K: int = 500  # number of scenarios
    D: int = 50  # search depth
    rollout_depth: int = 20  # default-policy rollout length (cut at D)
    lambda_: float = 0.0  # regularization per policy-tree node
    xi: float = 0.95  # target gap fraction in the excess uncertainty
    gamma: float = 0.95  # discount
    time_per_move: float | None = 1.0  # seconds of search per decision (None: no limit)
    trials: int | None = None  # trial budget per decision (None: no limit)
    clock: str = "wall"  # what time_per_move counts: "wall" or "cpu" seconds (solvers/budget)
    epsilon: float = 1e-6  # stop when the root gap is below this
    debug: bool = False  # raise if ℓ > μ at a backup (else μ is clamped up to ℓ)


@dataclass
class SearchStats:
    trials: int = 0
    expansions: int = 0  # belief nodes expanded (each creates all its action children)
    vnodes: int = 0  # belief nodes in the tree
    qnodes: int = 0  # action nodes in the tree
    seconds: float = 0.0
    root_lower: float = 0.0
    root_upper: float = 0.0


class _Tree:
    """Parallel arrays for belief nodes (v*) and action nodes (q*), grown by doubling."""

    V_FIELDS: ClassVar[dict] = {"depth": np.int32, "parent": np.int32, "obs": np.int64, "first_q": np.int32,
                "nq": np.int32, "start": np.int64, "count": np.int32, "lower": np.float64,
                "upper": np.float64, "uupper": np.float64, "default": np.float64}
    Q_FIELDS: ClassVar[dict] = {"parent": np.int32, "action": np.int32, "first_v": np.int32, "nv": np.int32,
                "reward": np.float64, "lower": np.float64, "upper": np.float64,
                "uupper": np.float64}

    def __init__(self, words: int, scen_cap: int):
        self.v = {k: np.zeros(1024, dtype=t) for k, t in self.V_FIELDS.items()}
        self.q = {k: np.zeros(1024, dtype=t) for k, t in self.Q_FIELDS.items()}
        self.nv = 0
        self.nq = 0
        # Scenario pool: each belief node owns pool rows [start, start + count).
        self.ids = np.zeros(scen_cap, dtype=np.int64)
        self.states = np.zeros((scen_cap, words), dtype=np.uint64)
        self.npool = 0

    def _grow(self, table: dict, need: int) -> None:
        cap = len(next(iter(table.values())))
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for k, arr in table.items():
            out = np.zeros(new, dtype=arr.dtype)
            out[:cap] = arr
            table[k] = out

    def add_v(self, m: int) -> int:
        self._grow(self.v, self.nv + m)
        first = self.nv
        self.nv += m
        self.v["first_q"][first:self.nv] = -1
        return first

    def add_q(self, m: int) -> int:
        self._grow(self.q, self.nq + m)
        first = self.nq
        self.nq += m
        return first

    def add_scenarios(self, ids: np.ndarray, states: np.ndarray) -> int:
        need = self.npool + len(ids)
        if need > len(self.ids):
            new = max(need, 2 * len(self.ids))
            ids_new = np.zeros(new, dtype=np.int64)
            ids_new[:self.npool] = self.ids[:self.npool]
            st_new = np.zeros((new, self.states.shape[1]), dtype=np.uint64)
            st_new[:self.npool] = self.states[:self.npool]
            self.ids, self.states = ids_new, st_new
        start = self.npool
        self.ids[start:need] = ids
        self.states[start:need] = states
        self.npool = need
        return start


class Despot:
    """An online DESPOT planner: ``plan(belief, rng) -> action``.

    ``belief`` is anything with ``sample(n, rng)`` (exact or particle belief). ``upper`` is
    an :class:`popddl.solvers.bounds.UpperBound`; ``policy`` a rollout policy (default:
    uniform over applicable actions). After each call, ``stats`` holds the tree size,
    trial and expansion counts.
    """

    def __init__(self, model, config: DespotConfig, upper, policy=None):
        self.model = model
        self.config = config
        self.upper = upper
        self.policy = policy if policy is not None else RandomPolicy()
        self.stats = SearchStats()
        self.tree: _Tree | None = None

    # ---------------------------------------------------------------------------------
    def plan(self, belief, rng: np.random.Generator) -> int:
        cfg = self.config
        start_time = time.perf_counter()
        now = budget_clock(cfg.clock)
        began = now()
        states = np.ascontiguousarray(belief.sample(cfg.K, rng), dtype=np.uint64)
        # one stream per (scenario, depth), drawn once for this decision
        self.seeds = draw_seeds(rng, (cfg.K, cfg.D + 1))
        self.tree = tree = _Tree(self.model.state_words, 16 * cfg.K)
        self.stats = stats = SearchStats()
        self._discount = cfg.gamma ** np.arange(cfg.D + 2)
        live = ~self.model.is_terminal(states)
        ids = np.flatnonzero(live)
        root = tree.add_v(1)
        tree.v["depth"][root] = 0
        tree.v["parent"][root] = -1
        tree.v["obs"][root] = -1
        tree.v["start"][root] = tree.add_scenarios(ids, states[ids])
        tree.v["count"][root] = len(ids)
        self._init_bounds(np.array([root]))
        deadline = None if cfg.time_per_move is None else began + cfg.time_per_move
        while True:
            self._trial(root)
            stats.trials += 1
            if tree.v["upper"][root] - tree.v["lower"][root] <= cfg.epsilon:
                break
            if cfg.trials is not None and stats.trials >= cfg.trials:
                break
            if deadline is not None and now() >= deadline:
                break
            if cfg.trials is None and deadline is None:
                break
        stats.vnodes, stats.qnodes = tree.nv, tree.nq
        stats.root_lower = float(tree.v["lower"][root])
        stats.root_upper = float(tree.v["upper"][root])
        stats.seconds = time.perf_counter() - start_time
        return self.best_action(root)

    def best_action(self, node: int = 0) -> int:
        t = self.tree
        first, nq = t.v["first_q"][node], t.v["nq"][node]
        if first < 0 or nq == 0:
            return 0
        lows = t.q["lower"][first:first + nq]
        return int(t.q["action"][first + int(np.argmax(lows))])

    def root_action_values(self) -> dict[int, tuple[float, float]]:
        """Action -> (ℓ(b0,a), μ(b0,a)) after the last search, in weighted units."""
        t = self.tree
        first, nq = t.v["first_q"][0], t.v["nq"][0]
        return {int(t.q["action"][i]): (float(t.q["lower"][i]), float(t.q["upper"][i]))
                for i in range(first, first + nq)} if first >= 0 else {}

    # ---------------------------------------------------------------------------------
    def _trial(self, root: int) -> None:
        t, cfg = self.tree, self.config
        v = t.v
        cur = root
        path = [root]
        while True:
            if v["first_q"][cur] < 0:
                if v["depth"][cur] >= cfg.D:
                    break
                self._expand(cur)
            qstar = self._best_upper_q(cur)
            if qstar < 0:
                break
            nxt = self._best_weu_child(qstar, root)
            if nxt < 0:
                break
            cur = nxt
            path.append(cur)
            if v["depth"][cur] >= cfg.D or self._weu(cur, root) <= 0:
                break
        for node in reversed(path):
            self._backup(node)

    def _best_upper_q(self, node: int) -> int:
        t = self.tree
        first, nq = t.v["first_q"][node], t.v["nq"][node]
        if nq == 0:
            return -1
        return int(first + np.argmax(t.q["upper"][first:first + nq]))

    def _weu(self, node: int, root: int) -> float:
        v = self.tree.v
        gap_root = v["upper"][root] - v["lower"][root]
        weight = v["count"][node] / self.config.K
        return float(v["upper"][node] - v["lower"][node] - self.config.xi * weight * gap_root)

    def _best_weu_child(self, q: int, root: int) -> int:
        t = self.tree
        first, nv = t.q["first_v"][q], t.q["nv"][q]
        if nv == 0:
            return -1
        v = t.v
        sl = slice(first, first + nv)
        gap_root = v["upper"][root] - v["lower"][root]
        weu = (v["upper"][sl] - v["lower"][sl]
               - self.config.xi * (v["count"][sl] / self.config.K) * gap_root)
        return int(first + np.argmax(weu))

    def _expand(self, node: int) -> None:
        """Create every action child of ``node`` and their observation children."""
        t, cfg, model = self.tree, self.config, self.model
        depth = int(t.v["depth"][node])
        s0, n = int(t.v["start"][node]), int(t.v["count"][node])
        ids = t.ids[s0:s0 + n].copy()
        states = t.states[s0:s0 + n].copy()
        seeds = self.seeds[ids, depth]
        allowed = model.applicable(states).any(axis=0)
        actions = np.flatnonzero(allowed)
        if len(actions) == 0:  # nothing applicable anywhere: keep every action defined
            actions = np.arange(model.num_actions)
        q0 = t.add_q(len(actions))
        t.v["first_q"][node] = q0
        t.v["nq"][node] = len(actions)
        scale = self._discount[depth] / cfg.K
        children = []
        for j, a in enumerate(actions):
            q = q0 + j
            batch = model.step(states, int(a), seeds)
            t.q["parent"][q] = node
            t.q["action"][q] = a
            t.q["reward"][q] = scale * float(batch.rewards.sum())
            live = np.flatnonzero(~batch.terminal)
            if len(live) == 0:
                t.q["first_v"][q] = -1
                t.q["nv"][q] = 0
                continue
            obs = batch.observations[live]
            uniq, inverse = np.unique(obs, return_inverse=True)
            order = np.argsort(inverse, kind="stable")
            counts = np.bincount(inverse, minlength=len(uniq))
            first_v = t.add_v(len(uniq))
            start = t.add_scenarios(ids[live][order], batch.next_states[live][order])
            offsets = start + np.concatenate([[0], np.cumsum(counts)[:-1]])
            sl = slice(first_v, first_v + len(uniq))
            t.v["depth"][sl] = depth + 1
            t.v["parent"][sl] = q
            t.v["obs"][sl] = uniq
            t.v["start"][sl] = offsets
            t.v["count"][sl] = counts
            t.q["first_v"][q] = first_v
            t.q["nv"][q] = len(uniq)
            children.append(np.arange(first_v, first_v + len(uniq)))
        if children:
            self._init_bounds(np.concatenate(children))
        for j in range(len(actions)):
            self._backup_q(q0 + j)
        self.stats.expansions += 1

    def _init_bounds(self, nodes: np.ndarray) -> None:
        """ℓ0, μ0 and U0 of new belief nodes; all their scenarios in one batched rollout."""
        t, cfg = self.tree, self.config
        v = t.v
        depth = int(v["depth"][nodes[0]])  # nodes created together share a depth
        starts, counts = v["start"][nodes], v["count"][nodes]
        rows = np.concatenate([np.arange(s, s + c) for s, c in zip(starts, counts, strict=True)])
        states, ids = t.states[rows], t.ids[rows]
        steps = min(cfg.rollout_depth, cfg.D - depth)
        owner = np.repeat(np.arange(len(nodes)), counts)
        grouped = getattr(self.policy, "rollout", None)
        if grouped is not None:
            # a policy that acts on a node's shared history needs to know which node each
            # scenario belongs to (owner), so it does its own rollout
            lower_each = grouped(self.model, states, self.seeds[ids], owner, depth, steps,
                                 cfg.gamma)
        else:
            lower_each = rollout(self.model, self.policy, states, self.seeds[ids], depth, steps,
                                 cfg.gamma)
        upper_each = self.upper.values(states, cfg.D - depth)
        scale = self._discount[depth] / cfg.K
        lower = scale * np.bincount(owner, weights=lower_each, minlength=len(nodes))
        upper = scale * np.bincount(owner, weights=upper_each, minlength=len(nodes))
        v["default"][nodes] = lower
        v["lower"][nodes] = lower
        v["uupper"][nodes] = np.maximum(upper, lower)
        if depth >= cfg.D:  # truncated: nothing more to learn below the search depth
            v["upper"][nodes] = lower
            v["uupper"][nodes] = lower
        else:
            v["upper"][nodes] = np.maximum(lower, upper - cfg.lambda_)

    def _backup_q(self, q: int) -> None:
        t, lam = self.tree, self.config.lambda_
        first, nv = t.q["first_v"][q], t.q["nv"][q]
        r = t.q["reward"][q]
        if nv > 0:
            sl = slice(first, first + nv)
            t.q["lower"][q] = r - lam + t.v["lower"][sl].sum()
            t.q["upper"][q] = r - lam + t.v["upper"][sl].sum()
            t.q["uupper"][q] = r + t.v["uupper"][sl].sum()
        else:
            t.q["lower"][q] = t.q["upper"][q] = r - lam
            t.q["uupper"][q] = r

    def _backup(self, node: int) -> None:
        t = self.tree
        v = t.v
        first, nq = v["first_q"][node], v["nq"][node]
        if first >= 0 and nq > 0:
            for q in range(first, first + nq):
                if t.q["nv"][q] > 0:
                    self._backup_q(q)
            sl = slice(first, first + nq)
            default = v["default"][node]
            v["lower"][node] = max(v["lower"][node], default, t.q["lower"][sl].max())
            v["upper"][node] = min(v["upper"][node], max(default, t.q["upper"][sl].max()))
            v["uupper"][node] = min(v["uupper"][node], t.q["uupper"][sl].max())
        if v["lower"][node] > v["upper"][node]:
            if self.config.debug and v["lower"][node] > v["upper"][node] + 1e-9:
                raise AssertionError(
                    f"DESPOT bound violation at node {node}: lower {v['lower'][node]} > "
                    f"upper {v['upper'][node]} (is the upper bound sound per scenario?)")
            # An expected-value bound (the MDP one on stochastic models) can fall below a
            # lucky scenario's return; clamp so the gap stays >= 0, as the authors' code does.
            v["upper"][node] = v["lower"][node]
