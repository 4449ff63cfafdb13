"""Tabular form of an enumerable model, and DESPOT on it through the compiled kernel.

``TabularModel.build(model)`` enumerates the states reachable from b0 and tabulates
successors, rewards and observation distributions by integer state id. ``TabularDespot``
has the interface of :class:`popddl.solvers.despot.Despot` (``plan(belief, rng)``,
``stats``) and runs the search in :mod:`popddl.solvers.kernels` (numba if installed, else
the same code interpreted). Its scenario streams come from the same
``draw_seeds(rng, (K, D + 1))`` call; the sampling inside a step is the kernel's own
(inverse CDF on the tables), so its trees equal the kernel twin's, not the numpy planner's.
"""

from __future__ import annotations

import time

import numpy as np

from popddl.diagnostics import error
from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds
from popddl.solvers import kernels as K_
from popddl.solvers.bounds import StateIndex
from popddl.solvers.budget import clock as budget_clock
from popddl.solvers.despot import DespotConfig, SearchStats
from popddl.solvers.policies import BlindPolicy, RandomPolicy


class TabularModel:
    def __init__(self, index, nxt, cum, rew, term, app, oid, ocum, prob):
        self.index = index
        self.nxt, self.cum, self.rew, self.prob = nxt, cum, rew, prob
        self.term, self.app = term, app
        self.oid, self.ocum = oid, ocum

    @property
    def num_states(self) -> int:
        return len(self.term)

    @classmethod
    def build(cls, model, limit: int = 2_000_000) -> TabularModel:
        index = StateIndex.reachable(model, limit)
        states = index.states
        S, A = len(states), model.num_actions
        term = model.is_terminal(states)
        app = model.applicable(states)
        nxt, cum, rew, prob = transition_tables(model, index, term)
        oid_rows, ocum_rows = [], []
        for a in [*range(A), INIT]:
            ids, probs = _observation_table(model, states, a)
            oid_rows.append(ids)
            ocum_rows.append(probs)
        m = max(x.shape[1] for x in oid_rows)
        oid = np.zeros((S, A + 1, m), dtype=np.int64)
        ocum = np.ones((S, A + 1, m))
        for r, (ids, probs) in enumerate(zip(oid_rows, ocum_rows, strict=True)):
            mm = ids.shape[1]
            oid[:, r, :mm] = ids
            oid[:, r, mm:] = ids[:, -1:]
            ocum[:, r, :mm] = _closed_cdf(probs)
        return cls(index, nxt, cum, rew, term, app, oid, ocum, prob)

    def policy_values(self, policy_code: int, gamma: float, steps: int) -> np.ndarray:
        """``(steps + 1, S)``: expected discounted value of the default policy for h steps
        (h = 0..steps) from each state; terminal states are worth 0."""
        S, A, _ = self.nxt.shape
        if policy_code >= 0:
            pi = np.zeros((S, A))
            pi[:, policy_code] = 1.0
        else:
            ok = self.app.astype(float)
            ok[ok.sum(axis=1) == 0] = 1.0
            pi = ok / ok.sum(axis=1, keepdims=True)
        out = np.zeros((steps + 1, S))
        expected_r = np.einsum("sak,sak->sa", self.prob, self.rew)
        live = ~self.term
        for h in range(1, steps + 1):
            prev = np.where(live, out[h - 1], 0.0)
            cont = np.einsum("sak,sak->sa", self.prob, prev[self.nxt])
            out[h] = np.where(live, np.sum(pi * (expected_r + gamma * cont), axis=1), 0.0)
        return out

    def ids(self, states: np.ndarray) -> np.ndarray:
        ids = self.index.lookup(np.ascontiguousarray(states, dtype=np.uint64))
        if np.any(ids < 0):
            raise error("R015", "belief state outside the states reachable from b0")
        return ids


def transition_tables(model, index, term: np.ndarray):
    """``nxt, cum, rew, prob``, each ``(S, A, k)``: successor ids, closed cumulative
    probabilities, rewards and probabilities of every outcome of every action, for the
    states of ``index`` (``term`` their terminal flags). Rows shorter than ``k`` are padded
    with probability 0, which sampling on ``cum`` never selects."""
    states = index.states
    S, A = len(states), model.num_actions
    succ = [model.successors(states, a) for a in range(A)]
    k = max(p.shape[1] for _, p, _ in succ)
    nxt = np.zeros((S, A, k), dtype=np.int64)
    cum = np.ones((S, A, k))
    rew = np.zeros((S, A, k))
    prob = np.zeros((S, A, k))
    for a, (ns, p, r) in enumerate(succ):
        ids = index.lookup(ns.reshape(-1, ns.shape[-1])).reshape(p.shape)
        bad = (ids < 0) & (p > 0) & ~term[:, None]
        if bad.any():
            raise error("R014", "successor outside the reachable set")
        ids = np.where(ids < 0, np.arange(S)[:, None], ids)  # only terminal rows
        kk = p.shape[1]
        nxt[:, a, :kk] = ids
        nxt[:, a, kk:] = ids[:, -1:]
        rew[:, a, :kk] = r
        prob[:, a, :kk] = p
        cum[:, a, :kk] = _closed_cdf(p)
    return nxt, cum, rew, prob


def _closed_cdf(p: np.ndarray) -> np.ndarray:
    """Cumulative rows that reach exactly 1 at their last positive entry, so rounding can
    never select a zero-probability (padding) column."""
    c = np.cumsum(p, axis=1)
    last = p.shape[1] - 1 - np.argmax((p > 0)[:, ::-1], axis=1)
    c[np.arange(p.shape[1])[None, :] >= last[:, None]] = 1.0
    return c


def _observation_table(model, states, action):
    """Per-state observation ids and probabilities (padded with probability 0)."""
    S = len(states)
    sample = np.linspace(0, S - 1, num=min(S, 64)).astype(np.int64)
    cand: set[int] = set()
    for i in sample:
        ids, _ = model.observation_distribution(states[i], action)
        cand.update(int(o) for o in ids)
    cand_a = np.array(sorted(cand), dtype=np.int64)
    z = np.stack([model.observation_likelihood(states, action, int(o)) for o in cand_a], axis=1)
    rows_ok = np.abs(z.sum(axis=1) - 1.0) < 1e-9
    if rows_ok.all():
        return np.repeat(cand_a[None, :], S, axis=0), z
    # rows whose observations the sample missed: enumerate them one by one
    per_row = []
    for i in range(S):
        if rows_ok[i]:
            per_row.append((cand_a, z[i]))
        else:
            per_row.append(model.observation_distribution(states[i], action))
    m = max(len(ids) for ids, _ in per_row)
    ids_out = np.zeros((S, m), dtype=np.int64)
    p_out = np.zeros((S, m))
    for i, (ids, p) in enumerate(per_row):
        ids_out[i, :len(ids)] = ids
        ids_out[i, len(ids):] = ids[-1] if len(ids) else 0
        p_out[i, :len(p)] = p
    return ids_out, p_out


def _policy_code(policy, who: str) -> int:
    """The kernels' rollout code: a blind policy's action, or -1 for uniform random."""
    policy = policy if policy is not None else RandomPolicy()
    if isinstance(policy, BlindPolicy):
        return policy.action
    if isinstance(policy, RandomPolicy):
        return -1
    raise TypeError(f"{who} supports BlindPolicy and RandomPolicy rollouts")


def _resolve_compiled(compiled: bool | None) -> bool:
    compiled = K_.COMPILED if compiled is None else compiled
    if compiled and not K_.COMPILED:
        raise RuntimeError("compiled=True needs numba (the 'fast' extra)")
    return compiled


class _KernelUser:
    """Picks a kernel from the numba module or from its interpreted twin."""

    compiled: bool

    def _fn(self, name):
        fn = getattr(K_ if self.compiled else K_.twin(), name)
        if self.compiled:
            return fn

        def quiet(*args):  # uint64 scalars wrap on purpose in the interpreted twin
            with np.errstate(over="ignore"):
                return fn(*args)

        return quiet


class TabularDespot(_KernelUser):
    """DESPOT on a :class:`TabularModel` through :mod:`popddl.solvers.kernels`.

    ``upper``: per-state-id values (e.g. ``MDPUpperBound(model, ...).values`` looked up
    for every tabular state) or None for the trivial ``r_max`` bound; ``policy`` a
    :class:`BlindPolicy` or :class:`RandomPolicy`. ``lower="rollout"`` estimates ℓ0 by
    rolling the policy out on each scenario's streams (the paper's default policy bound);
    ``lower="expected"`` uses the policy's exact expected value per state instead (from
    :meth:`TabularModel.policy_values`, like the closed-form bounds of the authors'
    RockSample code), which removes the rollout cost. ``compiled=False`` forces the twin.
    """

    def __init__(self, model, config: DespotConfig, tab: TabularModel | None = None,
                 upper: np.ndarray | None = None, policy=None, compiled: bool | None = None,
                 r_max: float | None = None, lower: str = "rollout"):
        self.model = model
        self.config = config
        self.tab = tab if tab is not None else TabularModel.build(model)
        if upper is None:
            from popddl.solvers.bounds import TrivialUpperBound, reward_bound

            rm = reward_bound(model) if r_max is None else r_max
            upper = TrivialUpperBound(rm, config.gamma).values(self.tab.index.states, config.D)
        self.ub = np.asarray(upper, dtype=np.float64)
        self.policy_code = _policy_code(policy, "TabularDespot")
        if lower not in ("rollout", "expected"):
            raise ValueError("lower must be 'rollout' or 'expected'")
        self.lower = lower
        self.lbt = (self.tab.policy_values(self.policy_code, config.gamma, config.rollout_depth)
                    if lower == "expected" else np.zeros((0, 0)))
        self.compiled = _resolve_compiled(compiled)
        self.stats = SearchStats()

    def plan(self, belief, rng: np.random.Generator) -> int:
        cfg, tab = self.config, self.tab
        t0 = time.perf_counter()
        states = np.ascontiguousarray(belief.sample(cfg.K, rng), dtype=np.uint64)
        seeds = draw_seeds(rng, (cfg.K, cfg.D + 1))
        sids = tab.ids(states)
        live = ~tab.term[sids]
        root_ids = np.flatnonzero(live).astype(np.int64)
        root_states = sids[live].astype(np.int64)
        A = tab.nxt.shape[1]
        # generous first capacities: np.zeros is lazily committed memory, growing copies
        cap_v = max(1 << 16, 64 * A)
        cap_pool = max(1 << 20, 64 * cfg.K)
        vi = np.zeros((cap_v, 5), dtype=np.int64)
        vf = np.zeros((cap_v, 3))
        qi = np.zeros((cap_v, 3), dtype=np.int64)
        qf = np.zeros((cap_v, 3))
        # int32 halves the memory traffic of the scenario pool, the bulk of the tree
        pool_id = np.zeros(cap_pool, dtype=np.int32)
        pool_s = np.zeros(cap_pool, dtype=np.int32)
        cnt = np.zeros(6, dtype=np.int64)
        discounts = cfg.gamma ** np.arange(cfg.D + 2, dtype=np.float64)
        args_tab = (tab.nxt, tab.cum, tab.rew, tab.oid, tab.ocum, tab.term, tab.app, self.ub,
                    self.policy_code, self.lbt)
        self._fn("init_root")(vi, vf, pool_id, pool_s, cnt, seeds, root_ids, root_states,
                              *args_tab, cfg.K, cfg.D, cfg.rollout_depth, cfg.gamma, cfg.lambda_)
        run = self._fn("run_trials")
        clk = budget_clock(cfg.clock)
        deadline = None if cfg.time_per_move is None else clk() + cfg.time_per_move
        chunk = 1
        while True:
            todo = chunk
            if cfg.trials is not None:
                todo = min(todo, cfg.trials - int(cnt[K_.C_TRIALS]))
            c0, n0 = clk(), int(cnt[K_.C_TRIALS])
            status = run(todo, vi, vf, qi, qf, pool_id, pool_s, cnt, seeds, *args_tab, cfg.K,
                         cfg.D, cfg.rollout_depth, cfg.gamma, cfg.lambda_, cfg.xi, cfg.epsilon,
                         discounts, cfg.debug)
            if status == 3:
                raise AssertionError("DESPOT bound violation (is the upper bound sound per "
                                     "scenario?)")
            if status == 2:
                if deadline is not None and clk() >= deadline:
                    break  # out of time: do not pay for a copy of the tree
                # grow only the tables that are at least half full (the one that overflowed)
                if cnt[K_.C_NV] * 2 >= len(vi):
                    vi, vf = _grow(vi), _grow(vf)
                if cnt[K_.C_NQ] * 2 >= len(qi):
                    qi, qf = _grow(qi), _grow(qf)
                if cnt[K_.C_NPOOL] * 2 >= len(pool_id):
                    pool_id, pool_s = _grow(pool_id), _grow(pool_s)
                continue
            if status == 1:
                break
            if cfg.trials is not None and cnt[K_.C_TRIALS] >= cfg.trials:
                break
            if deadline is None and cfg.trials is None:
                break
            if deadline is not None:
                now = clk()
                if now >= deadline:
                    break
                # size the next chunk to half the remaining time at the last chunk's rate
                # (trials slow down as the tree deepens), at most doubling each time
                rate = max(int(cnt[K_.C_TRIALS]) - n0, 1) / max(now - c0, 1e-6)
                chunk = int(min(max(1, 0.5 * (deadline - now) * rate), 2 * chunk, 1 << 16))
        self.vi, self.vf, self.qi, self.qf, self.cnt = vi, vf, qi, qf, cnt
        self.pool_s = pool_s
        self.stats = SearchStats(
            trials=int(cnt[K_.C_TRIALS]),
            expansions=int(cnt[K_.C_EXPANSIONS]), vnodes=int(cnt[K_.C_NV]),
            qnodes=int(cnt[K_.C_NQ]), seconds=time.perf_counter() - t0,
            root_lower=float(vf[0, K_.V_LOWER]), root_upper=float(vf[0, K_.V_UPPER]))
        return self.best_action()

    def warmup(self, belief=None) -> None:
        """Compile the kernel now (a one-trial search), so no move pays for it."""
        _warmup(self, belief)

    def best_action(self) -> int:
        first, nq = int(self.vi[0, K_.V_FIRST_Q]), int(self.vi[0, K_.V_NQ])
        if first < 0 or nq == 0:
            return 0
        q = first + int(np.argmax(self.qf[first:first + nq, K_.Q_LOWER]))
        return int(self.qi[q, K_.Q_ACTION])


def _grow(arr: np.ndarray) -> np.ndarray:
    out = np.zeros((2 * arr.shape[0], *arr.shape[1:]), dtype=arr.dtype)
    out[:arr.shape[0]] = arr
    return out


class TabularPomcp(_KernelUser):
    """POMCP on a :class:`TabularModel` through :mod:`popddl.solvers.kernels`; the interface
    of :class:`popddl.solvers.pomcp.Pomcp` (``plan(belief, rng)``, ``stats``)."""

    def __init__(self, model, config, tab: TabularModel | None = None, policy=None,
                 compiled: bool | None = None):
        from popddl.solvers.pomcp import PomcpStats

        self.model = model
        self.config = config
        self.tab = tab if tab is not None else TabularModel.build(model)
        self.policy_code = _policy_code(policy, "TabularPomcp")
        self.compiled = _resolve_compiled(compiled)
        self.stats = PomcpStats()

    def plan(self, belief, rng: np.random.Generator) -> int:
        from popddl.solvers.pomcp import PomcpStats

        cfg, tab = self.config, self.tab
        t0 = time.perf_counter()
        A = tab.nxt.shape[1]
        particles = tab.ids(belief.sample(cfg.particles, rng)).astype(np.int64)
        self._root_allowed = tab.app[particles].any(axis=0)
        base = draw_seeds(rng, 1)[0]  # a uint64 scalar, so numba types it as one
        cap = 1 << 12
        vN = np.zeros(cap, dtype=np.int64)
        vfirst = np.full(cap, -1, dtype=np.int64)
        qN = np.zeros(cap * A, dtype=np.int64)
        qV = np.zeros(cap * A)
        hq = np.full(2 * cap, -1, dtype=np.int64)
        ho = np.zeros(2 * cap, dtype=np.int64)
        hv = np.zeros(2 * cap, dtype=np.int64)
        cnt = np.zeros(4, dtype=np.int64)
        cnt[K_.P_NV] = 1
        # the root is expanded up front, so every simulation passes through it
        vN[0] = cfg.n_init
        vfirst[0] = 0
        qN[:A] = cfg.n_init
        qV[:A] = cfg.v_init
        cnt[K_.P_NQ] = A
        sims = self._fn("pomcp_simulations")
        rehash = self._fn("pomcp_rehash")
        clk = budget_clock(cfg.clock)
        c_start = clk()
        deadline = None if cfg.time_per_move is None else c_start + cfg.time_per_move
        chunk = 64
        while True:
            todo = chunk
            if cfg.trials is not None:
                todo = min(todo, cfg.trials - int(cnt[K_.P_SIMS]))
            if todo <= 0:
                break
            need = int(cnt[K_.P_NV]) + todo + 1
            if need > len(vN) or 2 * need > len(hq):  # keep the hash table at most half full
                new = 1 << int(np.ceil(np.log2(2 * need)))
                vN = _resize(vN, new, 0)
                vfirst = _resize(vfirst, new, -1)
                qN = _resize(qN, new * A, 0)
                qV = _resize(qV, new * A, 0.0)
                hq2 = np.full(2 * new, -1, dtype=np.int64)
                ho2 = np.zeros(2 * new, dtype=np.int64)
                hv2 = np.zeros(2 * new, dtype=np.int64)
                rehash(hq, ho, hv, hq2, ho2, hv2)
                hq, ho, hv = hq2, ho2, hv2
            sims(todo, base, particles, vN, vfirst, qN, qV, hq, ho, hv, cnt, tab.nxt, tab.cum,
                 tab.rew, tab.oid, tab.ocum, tab.term, tab.app, self.policy_code, cfg.depth,
                 cfg.gamma, cfg.c, cfg.n_init, cfg.v_init)
            if cfg.trials is not None and cnt[K_.P_SIMS] >= cfg.trials:
                break
            if deadline is None:
                if cfg.trials is None:
                    break
                continue
            now = clk()
            if now >= deadline:
                break
            done = max(int(cnt[K_.P_SIMS]), 1)
            rate = done / max(now - c_start, 1e-9)
            chunk = int(min(max(16, 0.5 * (deadline - now) * rate), 2 * chunk, 1 << 20))
        self.vN, self.vfirst, self.qN, self.qV = vN, vfirst, qN, qV
        self.stats = PomcpStats(int(cnt[K_.P_SIMS]), int(cnt[K_.P_NV]), time.perf_counter() - t0)
        return self.best_action()

    def warmup(self, belief=None) -> None:
        """Compile the kernel now (a one-simulation search), so no move pays for it."""
        _warmup(self, belief)

    def best_action(self) -> int:
        A = self.tab.nxt.shape[1]
        first = int(self.vfirst[0])
        if first < 0:
            return 0
        n = self.qN[first:first + A]
        allowed = getattr(self, "_root_allowed", None)
        if allowed is None or not allowed.any():
            allowed = np.ones(A, dtype=bool)
        tried = (n > self.config.n_init) & allowed
        if not tried.any():  # nothing simulated: an action applicable at the root, never 0
            return int(np.flatnonzero(allowed)[0])
        return int(np.argmax(np.where(tried, self.qV[first:first + A], -np.inf)))


def _resize(arr: np.ndarray, n: int, fill) -> np.ndarray:
    out = np.full(n, fill, dtype=arr.dtype)
    out[:len(arr)] = arr
    return out


def _warmup(planner, belief) -> None:
    from dataclasses import replace

    from popddl.belief.exact import ExactBelief

    if belief is None:
        states, probs = planner.model.initial_belief().enumerate()
        belief = ExactBelief(states, probs)
    saved, saved_stats = planner.config, planner.stats
    planner.config = replace(saved, trials=1, time_per_move=None)
    try:
        planner.plan(belief, np.random.default_rng(0))
    finally:
        planner.config, planner.stats = saved, saved_stats
