"""Compiled DESPOT search over a tabular model (the only numba module of popddl).

Every function here is plain Python over numpy arrays and scalars. With numba installed
(the ``fast`` extra) they are compiled with ``numba.njit``; without it the very same
functions run as the pure-Python twin, which the tests compare against the compiled ones
(same tree, same bounds, same action). Nothing else in popddl imports numba.

The model is a :class:`popddl.solvers.tabular.TabularModel`: integer state ids, successor
tables ``nxt/cum/rew (S, A, k)`` (``cum`` cumulative probabilities), observation tables
``oid/ocum (S, A+1, m)`` (column ``A`` is the initial observation) and ``term (S,)``;
state-major so one state's rows for every action share cache lines.
A scenario stream is one uint64 seed per (scenario, depth); draw j of a seed is
SplitMix64(seed + (j+1)·golden), the same counter scheme as :mod:`popddl.model.random`.
The search follows :mod:`popddl.solvers.despot` step by step (see its docstring).
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np

try:  # numba is optional: the twin below is the same code, interpreted
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised by a test that hides numba
    numba = None
    HAVE_NUMBA = False


# ``twin()`` loads this file a second time with _FORCE_TWIN set, so that its functions call
# each other uncompiled (a compiled module's functions would call the compiled helpers).
_FORCE_TWIN = globals().get("_FORCE_TWIN", False)
COMPILED = HAVE_NUMBA and not _FORCE_TWIN


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if COMPILED else fn


def _jit_inline(fn):
    """Small helpers on the per-scenario path, inlined into their callers by numba."""
    return numba.njit(cache=True, nogil=True, inline="always")(fn) if COMPILED else fn


_twin_module = None


def twin():
    """The pure-Python twin of this module (the same source, nothing compiled)."""
    global _twin_module
    if not COMPILED:
        return sys.modules[__name__]
    if _twin_module is None:
        spec = importlib.util.spec_from_file_location(__name__ + "_twin", __file__)
        module = importlib.util.module_from_spec(spec)
        module.__dict__["_FORCE_TWIN"] = True
        spec.loader.exec_module(module)
        _twin_module = module
    return _twin_module


# per-node field indices in the float and int tables (one 2-D array each, so growing the
# tree is one copy and the kernel signature stays short)
V_DEPTH, V_FIRST_Q, V_NQ, V_START, V_COUNT = 0, 1, 2, 3, 4
V_LOWER, V_UPPER, V_DEFAULT = 0, 1, 2
Q_ACTION, Q_FIRST_V, Q_NV = 0, 1, 2
Q_REWARD, Q_LOWER, Q_UPPER = 0, 1, 2
# counters
C_NV, C_NQ, C_NPOOL, C_EXPANSIONS, C_TRIALS, C_VIOLATIONS = 0, 1, 2, 3, 4, 5

POLICY_DRAW = 64  # same draw index as popddl.solvers.policies


@_jit_inline
def uniform(seed, j):
    z = np.uint64(seed) + np.uint64(j + 1) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@_jit_inline
def _pick(cum_row, u):
    k = cum_row.shape[0]
    for j in range(k):
        if u < cum_row[j]:
            return j
    return k - 1


@_jit_inline
def step_one(nxt, cum, rew, oid, ocum, s, a, seed):
    """Successor id, reward and observation id of state ``s`` under action ``a``."""
    # deterministic rows (cum reaches 1 at once) need no draw: most RockSample steps
    j = 0 if cum[s, a, 0] >= 1.0 else _pick(cum[s, a], uniform(seed, 0))
    s2 = nxt[s, a, j]
    i = 0 if ocum[s2, a, 0] >= 1.0 else _pick(ocum[s2, a], uniform(seed, 1))
    return s2, rew[s, a, j], oid[s2, a, i]


@_jit_inline
def policy_action(app, policy, s, seed):
    """policy >= 0: that action (blind); -1: uniform over the actions applicable in s."""
    if policy >= 0:
        return policy
    A = app.shape[1]
    n = 0
    for a in range(A):
        if app[s, a]:
            n += 1
    if n == 0:
        return int(uniform(seed, POLICY_DRAW) * A)
    pick = int(uniform(seed, POLICY_DRAW) * n)
    for a in range(A):
        if app[s, a]:
            if pick == 0:
                return a
            pick -= 1
    return A - 1


@_jit
def rollout_one(nxt, cum, rew, oid, ocum, term, app, policy, s, seeds_row, start, steps, gamma):
    value = 0.0
    disc = 1.0
    for t in range(steps):
        if term[s]:
            break
        seed = seeds_row[start + t]
        a = policy_action(app, policy, s, seed)
        s2, r, _ = step_one(nxt, cum, rew, oid, ocum, s, a, seed)
        value += disc * r
        disc *= gamma
        s = s2
    return value


@_jit_inline
def default_value(nxt, cum, rew, oid, ocum, term, app, policy, lbt, s, seeds_row, start, steps,
                  gamma):
    """ℓ0 of one scenario: the policy's expected value from the table ``lbt[steps, s]`` when
    one is given (``lbt.shape[0] > 0``), else a rollout on the scenario's streams."""
    if lbt.shape[0] > 0:
        return lbt[steps, s]
    return rollout_one(nxt, cum, rew, oid, ocum, term, app, policy, s, seeds_row, start, steps,
                       gamma)


@_jit
def _expand(node, vi, vf, qi, qf, pool_id, pool_s, cnt, seeds, nxt, cum, rew, oid, ocum,
            term, app, ub, policy, lbt, K, D, R, gamma, lam, discounts):
    """Expand belief node ``node``; False when the arrays are too small (caller grows them)."""
    A = nxt.shape[1]
    depth = vi[node, V_DEPTH]
    start = vi[node, V_START]
    n = vi[node, V_COUNT]
    nv, nq, npool = cnt[C_NV], cnt[C_NQ], cnt[C_NPOOL]
    if nq + A > qi.shape[0] or nv + A * n > vi.shape[0] or npool + A * n > pool_id.shape[0]:
        return False
    allowed = np.zeros(A, dtype=np.bool_)
    for i in range(n):
        s = pool_s[start + i]
        for a in range(A):
            if app[s, a]:
                allowed[a] = True
    if not allowed.any():
        allowed[:] = True
    vi[node, V_FIRST_Q] = nq
    scale = discounts[depth] / K
    # step every scenario under every allowed action, scenario by scenario, so that the
    # table rows of one state (all actions side by side) are read while in cache
    all_s2 = np.empty((A, n), dtype=np.int64)
    all_o = np.empty((A, n), dtype=np.int64)
    all_r = np.zeros(A)
    for i in range(n):
        s = pool_s[start + i]
        seed = seeds[pool_id[start + i], depth]
        for a in range(A):
            if allowed[a]:
                s2, r, o = step_one(nxt, cum, rew, oid, ocum, s, a, seed)
                all_s2[a, i] = s2
                all_o[a, i] = o
                all_r[a] += r
    s2s = np.empty(n, dtype=np.int64)
    obs = np.empty(n, dtype=np.int64)
    live = np.empty(n, dtype=np.int64)
    nqa = 0
    for a in range(A):
        if not allowed[a]:
            continue
        q = nq + nqa
        nqa += 1
        qi[q, Q_ACTION] = a
        nlive = 0
        for i in range(n):
            s2 = all_s2[a, i]
            if not term[s2]:
                s2s[nlive] = s2
                obs[nlive] = all_o[a, i]
                live[nlive] = pool_id[start + i]
                nlive += 1
        qf[q, Q_REWARD] = scale * all_r[a]
        qi[q, Q_FIRST_V] = nv
        qi[q, Q_NV] = 0
        if nlive == 0:
            qf[q, Q_LOWER] = qf[q, Q_REWARD] - lam
            qf[q, Q_UPPER] = qf[q, Q_REWARD] - lam
            continue
        same = True  # moves and other uninformative actions: one child, no sort needed
        for i in range(1, nlive):
            if obs[i] != obs[0]:
                same = False
                break
        if same:
            order = np.arange(nlive)
        else:
            order = np.argsort(obs[:nlive], kind="mergesort")
        child_scale = discounts[depth + 1] / K
        steps = min(R, D - depth - 1)
        lower_sum = 0.0
        upper_sum = 0.0
        j = 0
        while j < nlive:
            o = obs[order[j]]
            c = nv
            nv += 1
            qi[q, Q_NV] += 1
            vi[c, V_DEPTH] = depth + 1
            vi[c, V_FIRST_Q] = -1
            vi[c, V_NQ] = 0
            vi[c, V_START] = npool
            lo = 0.0
            up = 0.0
            cnt_c = 0
            while j < nlive and obs[order[j]] == o:
                i = order[j]
                pool_id[npool] = live[i]
                pool_s[npool] = s2s[i]
                npool += 1
                cnt_c += 1
                lo += default_value(nxt, cum, rew, oid, ocum, term, app, policy, lbt, s2s[i],
                                    seeds[live[i]], depth + 1, steps, gamma)
                up += ub[s2s[i]]
                j += 1
            vi[c, V_COUNT] = cnt_c
            lo *= child_scale
            up *= child_scale
            vf[c, V_DEFAULT] = lo
            vf[c, V_LOWER] = lo
            if depth + 1 >= D:
                vf[c, V_UPPER] = lo
            else:
                vf[c, V_UPPER] = max(lo, up - lam)
            lower_sum += vf[c, V_LOWER]
            upper_sum += vf[c, V_UPPER]
        qf[q, Q_LOWER] = qf[q, Q_REWARD] - lam + lower_sum
        qf[q, Q_UPPER] = qf[q, Q_REWARD] - lam + upper_sum
    vi[node, V_NQ] = nqa
    cnt[C_NV], cnt[C_NQ], cnt[C_NPOOL] = nv, nq + nqa, npool
    cnt[C_EXPANSIONS] += 1
    return True


@_jit
def _backup(node, vi, vf, qi, qf, cnt, lam, debug):
    first = vi[node, V_FIRST_Q]
    nqa = vi[node, V_NQ]
    if first >= 0 and nqa > 0:
        best_lo = -np.inf
        best_up = -np.inf
        for q in range(first, first + nqa):
            fv = qi[q, Q_FIRST_V]
            nvq = qi[q, Q_NV]
            if nvq > 0:
                lo = 0.0
                up = 0.0
                for c in range(fv, fv + nvq):
                    lo += vf[c, V_LOWER]
                    up += vf[c, V_UPPER]
                qf[q, Q_LOWER] = qf[q, Q_REWARD] - lam + lo
                qf[q, Q_UPPER] = qf[q, Q_REWARD] - lam + up
            best_lo = max(best_lo, qf[q, Q_LOWER])
            best_up = max(best_up, qf[q, Q_UPPER])
        default = vf[node, V_DEFAULT]
        vf[node, V_LOWER] = max(vf[node, V_LOWER], max(default, best_lo))
        vf[node, V_UPPER] = min(vf[node, V_UPPER], max(default, best_up))
    if vf[node, V_LOWER] > vf[node, V_UPPER]:
        if vf[node, V_LOWER] > vf[node, V_UPPER] + 1e-9:
            cnt[C_VIOLATIONS] += 1
        vf[node, V_UPPER] = vf[node, V_LOWER]


@_jit
def run_trials(max_trials, vi, vf, qi, qf, pool_id, pool_s, cnt, seeds, nxt, cum, rew, oid,
               ocum, term, app, ub, policy, lbt, K, D, R, gamma, lam, xi, epsilon, discounts,
               debug):
    """Run up to ``max_trials`` trials from the root (node 0).

    Returns 0 when the budget is used, 1 when the root gap closed, 2 when the arrays are
    full (grow them and call again), 3 on a bound violation with ``debug``.
    """
    path = np.empty(D + 2, dtype=np.int64)
    for _ in range(max_trials):
        # a closed gap ends the search only once the root is expanded: the action is then
        # chosen among the actions applicable at the root (an unexpanded root has none)
        if vi[0, V_FIRST_Q] >= 0 and vf[0, V_UPPER] - vf[0, V_LOWER] <= epsilon:
            return 1
        cur = 0
        plen = 1
        path[0] = 0
        full = False
        while True:
            if vi[cur, V_FIRST_Q] < 0:
                if vi[cur, V_DEPTH] >= D:
                    break
                if not _expand(cur, vi, vf, qi, qf, pool_id, pool_s, cnt, seeds, nxt, cum, rew,
                               oid, ocum, term, app, ub, policy, lbt, K, D, R, gamma, lam,
                               discounts):
                    full = True
                    break
            first = vi[cur, V_FIRST_Q]
            nqa = vi[cur, V_NQ]
            if nqa == 0:
                break
            qstar = first
            for q in range(first + 1, first + nqa):
                if qf[q, Q_UPPER] > qf[qstar, Q_UPPER]:
                    qstar = q
            nvq = qi[qstar, Q_NV]
            if nvq == 0:
                break
            gap_root = vf[0, V_UPPER] - vf[0, V_LOWER]
            fv = qi[qstar, Q_FIRST_V]
            best = fv
            best_weu = -np.inf
            for c in range(fv, fv + nvq):
                weu = (vf[c, V_UPPER] - vf[c, V_LOWER]
                       - xi * (vi[c, V_COUNT] / K) * gap_root)
                if weu > best_weu:
                    best_weu = weu
                    best = c
            cur = best
            path[plen] = cur
            plen += 1
            if vi[cur, V_DEPTH] >= D or best_weu <= 0:
                break
        for i in range(plen - 1, -1, -1):
            _backup(path[i], vi, vf, qi, qf, cnt, lam, debug)
        if debug and cnt[C_VIOLATIONS] > 0:
            cnt[C_TRIALS] += 1
            return 3
        if full:
            return 2
        cnt[C_TRIALS] += 1
    return 0


@_jit
def init_root(vi, vf, pool_id, pool_s, cnt, seeds, root_ids, root_states, nxt, cum, rew, oid,
              ocum, term, app, ub, policy, lbt, K, D, R, gamma, lam):
    n = root_ids.shape[0]
    lo = 0.0
    up = 0.0
    for i in range(n):
        pool_id[i] = root_ids[i]
        pool_s[i] = root_states[i]
        lo += default_value(nxt, cum, rew, oid, ocum, term, app, policy, lbt, root_states[i],
                            seeds[root_ids[i]], 0, min(R, D), gamma)
        up += ub[root_states[i]]
    vi[0, V_DEPTH] = 0
    vi[0, V_FIRST_Q] = -1
    vi[0, V_NQ] = 0
    vi[0, V_START] = 0
    vi[0, V_COUNT] = n
    vf[0, V_DEFAULT] = lo / K
    vf[0, V_LOWER] = lo / K
    vf[0, V_UPPER] = max(lo / K, up / K - lam)
    cnt[C_NV] = 1
    cnt[C_NQ] = 0
    cnt[C_NPOOL] = n


# ---------------------------------------------------------------------------------------
# POMCP (Silver and Veness 2010) on the same tables; see popddl.solvers.pomcp for the
# algorithm. The stream of simulation i at depth d is seed SplitMix64(base + i·(depth+1) + d),
# base drawn from the planner's Generator; children are found through an open-addressing
# hash table keyed by (action node, observation).

P_NV, P_NQ, P_SIMS, P_HASH_USED = 0, 1, 2, 3


@_jit
def stream_seed(base, i):
    z = np.uint64(base) + np.uint64(i) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@_jit
def _slot(hq, ho, q, o):
    umask = np.uint64(hq.shape[0] - 1)
    h = (np.uint64(q) * np.uint64(0x9E3779B97F4A7C15)) ^ (np.uint64(o) * np.uint64(0xBF58476D1CE4E5B9))
    h = (h ^ (h >> np.uint64(29))) & umask
    while hq[np.int64(h)] >= 0 and not (hq[np.int64(h)] == q and ho[np.int64(h)] == o):
        h = (h + np.uint64(1)) & umask
    return np.int64(h)


@_jit
def pomcp_rehash(hq, ho, hv, nq2, no2, nv2):
    for i in range(hq.shape[0]):
        if hq[i] >= 0:
            j = _slot(nq2, no2, hq[i], ho[i])
            nq2[j] = hq[i]
            no2[j] = ho[i]
            nv2[j] = hv[i]


@_jit
def pomcp_simulations(n_sims, base, particles, vN, vfirst, qN, qV, hq, ho, hv, cnt, nxt, cum,
                      rew, oid, ocum, term, app, policy, depth_max, gamma, c, n_init, v_init):
    """Run ``n_sims`` simulations; the caller guarantees room for ``n_sims`` new nodes.

    ``n_init`` prior visits at value ``v_init`` seed every new action node (and ``n_init``
    every new history node); with ``n_init == 0`` untried actions go first instead."""
    A = nxt.shape[1]
    path_q = np.empty(depth_max + 1, dtype=np.int64)
    path_v = np.empty(depth_max + 1, dtype=np.int64)
    rewards = np.empty(depth_max + 1)
    for _ in range(n_sims):
        sim = cnt[P_SIMS]
        row0 = sim * (depth_max + 1)
        s = particles[int(uniform(stream_seed(base, row0 + depth_max), 7) * particles.shape[0])]
        v = 0
        depth = 0
        plen = 0
        leaf = 0.0
        while depth < depth_max:
            first = vfirst[v]
            if first < 0:
                vfirst[v] = cnt[P_NQ]
                for a in range(A):
                    qN[cnt[P_NQ] + a] = n_init
                    qV[cnt[P_NQ] + a] = v_init
                cnt[P_NQ] += A
                # rollout from the new leaf on this simulation's streams
                disc = 1.0
                ss = s
                for d in range(depth, depth_max):
                    if term[ss]:
                        break
                    seed = stream_seed(base, row0 + d)
                    a = policy_action(app, policy, ss, seed)
                    s2, r, _ = step_one(nxt, cum, rew, oid, ocum, ss, a, seed)
                    leaf += disc * r
                    disc *= gamma
                    ss = s2
                break
            best = -1
            if n_init == 0:
                for a in range(A):
                    if app[s, a] and qN[first + a] == 0:
                        best = a
                        break
            if best < 0:
                logn = np.log(max(vN[v], 1))
                best_u = -np.inf
                for a in range(A):
                    if not app[s, a]:
                        continue
                    n = qN[first + a]
                    u = qV[first + a] + c * np.sqrt(logn / max(n, 1))
                    if u > best_u:
                        best_u = u
                        best = a
                if best < 0:
                    best = 0
            seed = stream_seed(base, row0 + depth)
            s2, r, o = step_one(nxt, cum, rew, oid, ocum, s, best, seed)
            q = first + best
            path_v[plen] = v
            path_q[plen] = q
            rewards[plen] = r
            plen += 1
            depth += 1
            if term[s2]:
                break
            i = _slot(hq, ho, q, o)
            if hq[i] < 0:
                hq[i] = q
                ho[i] = o
                hv[i] = cnt[P_NV]
                vfirst[cnt[P_NV]] = -1
                vN[cnt[P_NV]] = n_init
                cnt[P_NV] += 1
                cnt[P_HASH_USED] += 1
            v = hv[i]
            s = s2
        ret = leaf
        for i in range(plen - 1, -1, -1):
            ret = rewards[i] + gamma * ret
            q = path_q[i]
            vN[path_v[i]] += 1
            qN[q] += 1
            qV[q] += (ret - qV[q]) / qN[q]
        cnt[P_SIMS] += 1
