"""DESPOT on the factored (compiled) model: packed states, nothing enumerated.

The functions here step states written as rows of ``uint64`` words straight from the arrays
of :class:`popddl.model.compiled.CompiledModel` (gathered by
:class:`popddl.solvers.factored.FactoredArrays`): precondition clauses, outcome CDFs,
add/delete masks, conditional parts with their guards, rewards, the goal (terminal) test
and the observation rules with their branch CDFs. Memory grows with scenarios and tree
nodes only: a belief node keeps its scenarios' rows in a pool, never a state table.

With numba (the ``fast`` extra) every function is compiled with ``numba.njit``; without it
the same source runs interpreted, and ``twin()`` gives that interpreted copy even when numba
is present (the tests compare the two: same tree, same bounds, same action).

Sampling is the compiled model's own (``CompiledModel.step``): draw 0 of a scenario's seed
picks the outcome, draw ``1 + j`` the branch of observation rule ``j`` of the action's
context, so :func:`step_state` returns exactly ``model.step``'s successor, reward and
terminal flag (a test checks it), and an observation *key* that is equal for equal
observations (a 64-bit hash of the reported/true masks; 0 for the empty observation).
The search is the one of :mod:`popddl.solvers.kernels` (see :mod:`popddl.solvers.despot`)
with rows in place of state ids.
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np

try:  # numba is optional: the twin is the same code, interpreted
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised by the test that hides numba
    numba = None
    HAVE_NUMBA = False

_FORCE_TWIN = globals().get("_FORCE_TWIN", False)
COMPILED = HAVE_NUMBA and not _FORCE_TWIN


def _jit(fn):
    """The kernels: compiled without numba's reference counting (``_nrt=False``). They
    allocate nothing (every buffer comes from the caller), and without the counting a
    step no longer pays an atomic increment and decrement for each array it reads out of
    the argument tuples: that was 95% of a RockSample step (about 500 of 520 ns)."""
    return numba.njit(cache=True, nogil=True, _nrt=False)(fn) if COMPILED else fn


def _jit_inline(fn):
    """Small helpers on the per-step path, inlined into their callers by numba."""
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


# The tree's node fields, counters and the rollout policy's draw index are the tabular
# kernel's: one layout for both (numba reads these module ints as constants).
from popddl.solvers.kernels import (  # noqa: E402
    C_EXPANSIONS,
    C_NPOOL,
    C_NQ,
    C_NV,
    C_TRIALS,
    C_VIOLATIONS,
    POLICY_DRAW,
    Q_ACTION,
    Q_FIRST_V,
    Q_LOWER,
    Q_NV,
    Q_REWARD,
    Q_UPPER,
    V_COUNT,
    V_DEFAULT,
    V_DEPTH,
    V_FIRST_Q,
    V_LOWER,
    V_NQ,
    V_START,
    V_UPPER,
)


@_jit_inline
def uniform(seed, j):
    z = np.uint64(seed) + np.uint64(j + 1) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@_jit_inline
def clause_holds(s, pos, neg, q):
    for w in range(s.shape[0]):
        if (s[w] & pos[q, w]) != pos[q, w] or (s[w] & neg[q, w]) != np.uint64(0):
            return False
    return True


@_jit_inline
def dnf_holds(s, pos, neg, c0, c1):
    for q in range(c0, c1):  # noqa: SIM110 - a plain loop, for numba
        if clause_holds(s, pos, neg, q):
            return True
    return False


@_jit_inline
def applicable(s, a, pre_pos, pre_neg, pre_start):
    return dnf_holds(s, pre_pos, pre_neg, pre_start[a], pre_start[a + 1])


@_jit_inline
def is_terminal(s, goal_pos, goal_neg):
    return goal_pos.shape[0] > 0 and dnf_holds(s, goal_pos, goal_neg, 0, goal_pos.shape[0])


# trailing-zero count of a one-bit uint64 by a de Bruijn multiply
_DEBRUIJN = np.uint64(0x03F79D71B4CB0A89)
_DEBRUIJN_INDEX = np.zeros(64, dtype=np.int64)
for _i in range(64):
    _DEBRUIJN_INDEX[int(((1 << _i) * 0x03F79D71B4CB0A89 >> 58) & 63)] = _i
del _i


@_jit_inline
def low_bit_index(b):
    return _DEBRUIJN_INDEX[np.int64((b * _DEBRUIJN) >> np.uint64(58))]


@_jit_inline
def first_at(atoms, lo, hi, x):
    """The first index in ``atoms[lo:hi]`` (sorted) holding ``x``, or ``hi``."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if atoms[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@_jit_inline
def fire_part(p, k, s, out, addb, part_outcome, part_cstart, part_reward, part_add, part_del,
              part_pos, part_neg):
    """Part ``p`` of outcome ``k``: when its guard holds in ``s``, OR its masks in and
    return its reward (0.0 otherwise)."""
    if part_outcome[p] != k:
        return 0.0
    if not dnf_holds(s, part_pos, part_neg, part_cstart[p], part_cstart[p + 1]):
        return 0.0
    for w in range(s.shape[0]):
        out[w] |= part_del[p, w]
        addb[w] |= part_add[p, w]
    return part_reward[p]


@_jit_inline
def step_state(s, a, seed, out, addb, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos,
               pre_neg, goal_pos, goal_neg, want_obs=True):
    """Step row ``s`` under action ``a`` with ``seed``; the successor goes to ``out``
    (``addb``: one row of scratch; ``out`` must not be ``s``).

    Returns (reward, observation key, terminal); the key is 0 without ``want_obs``
    (rollouts never look at observations). ``tr_i``: int64 tables (pre_start,
    out_start, part_start, part_outcome, part_cstart, part_key, then the parts' key index
    of ``FactoredArrays``: keyed_start, keyed_atom, keyed_part, free_start, free_part);
    ``tr_f``: (out_cum, out_reward, part_reward, [goal_reward, inapplicable_reward]);
    ``tr_u``: (out_add, out_del, part_add, part_del, part_pos, part_neg, key_mask), packed
    in tuples so the signatures stay short. Only the conditional parts whose key atom is
    set in ``s`` (and those without a key) are visited."""
    pre_start, out_start = tr_i[0], tr_i[1]
    part_outcome, part_cstart = tr_i[3], tr_i[4]
    k_start, k_atom, k_part, f_start, f_part = tr_i[6], tr_i[7], tr_i[8], tr_i[9], tr_i[10]
    out_cum, out_reward, part_reward, scal = tr_f
    out_add, out_del, part_add, part_del, part_pos, part_neg, key_mask = tr_u
    W = s.shape[0]
    ok = dnf_holds(s, pre_pos, pre_neg, pre_start[a], pre_start[a + 1])
    if not ok:
        for w in range(W):
            out[w] = s[w]
        reward = scal[1]
    else:
        o0 = out_start[a]
        n_out = out_start[a + 1] - o0
        k = 0
        if n_out > 1:
            u = uniform(seed, 0)
            k = n_out - 1
            for j in range(n_out):
                if u < out_cum[o0 + j]:
                    k = j
                    break
        o = o0 + k
        reward = out_reward[o]
        for w in range(W):
            out[w] = out_del[o, w]  # the delete mask first, then the successor
            addb[w] = out_add[o, w]
        for i in range(f_start[a], f_start[a + 1]):
            reward += fire_part(f_part[i], k, s, out, addb, part_outcome, part_cstart,
                                part_reward, part_add, part_del, part_pos, part_neg)
        k0, k1 = k_start[a], k_start[a + 1]
        if k1 > k0:
            for w in range(W):
                x = s[w] & key_mask[a, w]
                while x != np.uint64(0):
                    low = x & (~x + np.uint64(1))
                    x ^= low
                    atom = 64 * w + low_bit_index(low)
                    i = first_at(k_atom, k0, k1, atom)
                    while i < k1 and k_atom[i] == atom:
                        reward += fire_part(k_part[i], k, s, out, addb, part_outcome,
                                            part_cstart, part_reward, part_add, part_del,
                                            part_pos, part_neg)
                        i += 1
        for w in range(W):  # every delete before every add
            out[w] = (s[w] & ~out[w]) | addb[w]
    term = is_terminal(out, goal_pos, goal_neg)
    if ok and term:
        reward += scal[0]
    if not want_obs:
        return reward, np.int64(0), term
    key = observe_key(out, a, seed, rep, val, ob_i, ob_f, ob_u)
    return reward, key, term


@_jit_inline
def observe_rule(r, r0, s, seed, rep, val, rule_pos, rule_neg, rule_cstart, rule_cum,
                 rule_rep, rule_val):
    """Observation rule ``r`` (``r - r0`` within its context): when its condition holds in
    ``s``, draw its branch and OR the branch's masks in; True when it held."""
    if not dnf_holds(s, rule_pos, rule_neg, rule_cstart[r], rule_cstart[r + 1]):
        return False
    B = rule_cum.shape[1]
    u = uniform(seed, 1 + r - r0)
    b = 0
    for j in range(B):
        if u >= rule_cum[r, j]:
            b = j + 1
    if b >= B:
        b = B - 1
    for w in range(rep.shape[0]):
        rep[w] |= rule_rep[r, b, w]
        val[w] |= rule_val[r, b, w]
    return True


@_jit_inline
def observe_key(s, a, seed, rep, val, ob_i, ob_f, ob_u):
    """The observation of successor ``s`` after ``a`` as a 64-bit key (0: empty)."""
    ctx_of, ctx_start, rule_cstart, nothing = ob_i[0], ob_i[1], ob_i[2], ob_i[3]
    k_start, k_atom, k_rule, f_start, f_rule = ob_i[5], ob_i[6], ob_i[7], ob_i[8], ob_i[9]
    rule_cum = ob_f
    rule_pos, rule_neg, rule_rep, rule_val = ob_u[0], ob_u[1], ob_u[2], ob_u[3]
    key_mask = ob_u[4]
    Wo = rep.shape[0]
    for w in range(Wo):
        rep[w] = np.uint64(0)
        val[w] = np.uint64(0)
    c = ctx_of[a]
    r0 = ctx_start[c]
    any_set = False
    for i in range(f_start[c], f_start[c + 1]):
        if observe_rule(f_rule[i], r0, s, seed, rep, val, rule_pos, rule_neg, rule_cstart,
                        rule_cum, rule_rep, rule_val):
            any_set = True
    k0, k1 = k_start[c], k_start[c + 1]
    if k1 > k0:
        for w in range(s.shape[0]):
            x = s[w] & key_mask[c, w]
            while x != np.uint64(0):
                low = x & (~x + np.uint64(1))
                x ^= low
                atom = 64 * w + low_bit_index(low)
                i = first_at(k_atom, k0, k1, atom)
                while i < k1 and k_atom[i] == atom:
                    if observe_rule(k_rule[i], r0, s, seed, rep, val, rule_pos, rule_neg,
                                    rule_cstart, rule_cum, rule_rep, rule_val):
                        any_set = True
                    i += 1
    if not any_set:
        return np.int64(0)
    if nothing[0] >= 0:
        nw = nothing[0] >> 6
        nbit = np.uint64(1) << np.uint64(nothing[0] & 63)
        if val[nw] & nbit:
            other = False
            for w in range(Wo):
                x = val[w]
                if w == nw:
                    x = x & ~nbit
                if x != np.uint64(0):
                    other = True
                    break
            if other:
                rep[nw] &= ~nbit
                val[nw] &= ~nbit
    return obs_hash(rep, val)


@_jit_inline
def obs_hash(rep, val):
    """The 64-bit key of an observation's masks (0: the empty observation)."""
    Wo = rep.shape[0]
    h = np.uint64(0x243F6A8885A308D3)
    empty = True
    for w in range(Wo):
        for x in (rep[w], val[w]):
            if x != np.uint64(0):
                empty = False
            z = h ^ (x + np.uint64(0x9E3779B97F4A7C15))
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = z ^ (z >> np.uint64(31))
    if empty:
        return np.int64(0)
    key = np.int64(h >> np.uint64(1))
    return key if key != 0 else np.int64(1)


@_jit_inline
def _cover_rule(r, s, sig, rule_pos, rule_neg, rule_cstart, cover):
    """Rule ``r``, when its condition holds in ``s``, is the source of each observable atom
    it can report (``cover[r]``): ``sig[x]`` becomes r, or -2 once two rules report x."""
    if not dnf_holds(s, rule_pos, rule_neg, rule_cstart[r], rule_cstart[r + 1]):
        return
    for w in range(cover.shape[1]):
        x = cover[r, w]
        while x != np.uint64(0):
            low = x & (~x + np.uint64(1))
            x ^= low
            b = 64 * w + low_bit_index(low)
            if sig[b] == -1:
                sig[b] = r
            elif sig[b] != r:
                sig[b] = -2


@_jit_inline
def obs_sources(s, a, sig, ob_i, ob_u):
    """Per observable atom, the one ground rule whose branch gives its reading after
    ``a`` into successor ``s`` (-1: none reports it; -2: several)."""
    ctx_of, rule_cstart = ob_i[0], ob_i[2]
    k_start, k_atom, k_rule, f_start, f_rule = ob_i[5], ob_i[6], ob_i[7], ob_i[8], ob_i[9]
    rule_pos, rule_neg, key_mask, cover = ob_u[0], ob_u[1], ob_u[4], ob_u[5]
    for b in range(sig.shape[0]):
        sig[b] = -1
    c = ctx_of[a]
    for i in range(f_start[c], f_start[c + 1]):
        _cover_rule(f_rule[i], s, sig, rule_pos, rule_neg, rule_cstart, cover)
    k0, k1 = k_start[c], k_start[c + 1]
    if k1 > k0:
        for w in range(s.shape[0]):
            x = s[w] & key_mask[c, w]
            while x != np.uint64(0):
                low = x & (~x + np.uint64(1))
                x ^= low
                atom = 64 * w + low_bit_index(low)
                i = first_at(k_atom, k0, k1, atom)
                while i < k1 and k_atom[i] == atom:
                    _cover_rule(k_rule[i], s, sig, rule_pos, rule_neg, rule_cstart, cover)
                    i += 1
    nothing = ob_i[3][0]
    if nothing >= 0:  # its reading depends on the others': never merged
        sig[nothing] = -2


@_jit_inline
def policy_action(s, policy, seed, A, pre_pos, pre_neg, pre_start):
    """policy >= 0: that action (blind); -1: uniform over the actions applicable in s."""
    if policy >= 0:
        return policy
    n = 0
    for a in range(A):
        if applicable(s, a, pre_pos, pre_neg, pre_start):
            n += 1
    u = uniform(seed, POLICY_DRAW)
    if n == 0:
        return min(int(u * A), A - 1)
    pick = min(int(u * n), n - 1)
    for a in range(A):
        if applicable(s, a, pre_pos, pre_neg, pre_start):
            if pick == 0:
                return a
            pick -= 1
    return A - 1


@_jit_inline
def _memo_slot(s, steps, mk, ms):
    """The slot of (row ``s``, ``steps``) in the rollout memo, or -1 - (slot to fill)."""
    h = np.uint64(steps) * np.uint64(0x9E3779B97F4A7C15)
    for w in range(s.shape[0]):
        z = h ^ (s[w] + np.uint64(0x9E3779B97F4A7C15))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h = z ^ (z >> np.uint64(31))
    cap = ms.shape[0]
    home = np.int64(h & np.uint64(cap - 1))
    for probe in range(8):
        i = (home + probe) & (cap - 1)
        if ms[i] < 0:
            return -1 - i
        if ms[i] == steps:
            same = True
            for w in range(s.shape[0]):
                if mk[i, w] != s[w]:
                    same = False
                    break
            if same:
                return i
    return -1 - home  # full around home: overwrite it


@_jit_inline
def rollout(s0, seeds_row, start, steps, gamma, policy, buf, rep, val, tr_i, tr_f, tr_u,
            ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg, memo):
    """Discounted return of the default policy from row ``s0`` on the scenario's streams.

    ``memo`` = (keys, steps, values), a hash table of the rollouts that drew nothing from
    the streams (a blind policy whose every action taken had one outcome): such a
    rollout's value is a function of (row, steps) alone, so it is looked up, not
    replayed, with exactly the value a replay gives. Empty keys: no memo."""
    mk, ms, mv = memo[0], memo[1], memo[2]
    W = s0.shape[0]
    A = tr_i[0].shape[0] - 1
    out_start = tr_i[1]
    cur = buf[0]
    nxt = buf[1]
    for w in range(W):
        cur[w] = s0[w]
    value = 0.0
    disc = 1.0
    if steps <= 0 or is_terminal(cur, goal_pos, goal_neg):
        return value
    slot = 0
    use_memo = policy >= 0 and ms.shape[0] > 0
    if use_memo:
        slot = _memo_slot(s0, steps, mk, ms)
        if slot >= 0:
            return mv[slot]
    det = policy >= 0
    for t in range(steps):
        seed = seeds_row[start + t]
        a = policy_action(cur, policy, seed, A, pre_pos, pre_neg, tr_i[0])
        if out_start[a + 1] - out_start[a] > 1:
            det = False
        r, _, term = step_state(cur, a, seed, nxt, buf[2], rep, val, tr_i, tr_f, tr_u, ob_i,
                                ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg, False)
        value += disc * r
        disc *= gamma
        for w in range(W):
            cur[w] = nxt[w]
        if term:
            break
    if use_memo and det:
        i = -1 - slot
        for w in range(W):
            mk[i, w] = s0[w]
        ms[i] = steps
        mv[i] = value
    return value


@_jit_inline
def stable_argsort(keys, n, idx, tmp):
    """``idx[:n]``: the stable ascending order of ``keys[:n]`` (as ``np.argsort(kind=
    "mergesort")``), by bottom-up merging through ``tmp``; nothing allocated."""
    for i in range(n):
        idx[i] = i
    width = 1
    in_idx = True  # the current run order is in idx (else in tmp)
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while k < hi:
                if in_idx:
                    a_i = idx[i] if i < mid else -1
                    a_j = idx[j] if j < hi else -1
                else:
                    a_i = tmp[i] if i < mid else -1
                    a_j = tmp[j] if j < hi else -1
                take_j = a_i < 0 or (a_j >= 0 and keys[a_j] < keys[a_i])
                x = a_j if take_j else a_i
                if take_j:
                    j += 1
                else:
                    i += 1
                if in_idx:
                    tmp[k] = x
                else:
                    idx[k] = x
                k += 1
        in_idx = not in_idx
        width *= 2
    if not in_idx:
        for i in range(n):
            idx[i] = tmp[i]


@_jit_inline
def merge_noise(nlive, o_rep, o_val, o_sig, o_drop, scr_o, rep, val):
    """The children's observation keys without the readings that cannot tell the node's
    scenarios apart: an observable atom reported in every scenario by the same ground rule
    (or by none) has one distribution in all of them, so its reading is noise; the keys
    hash the rest (an executable policy that ignores those readings, which tell it
    nothing)."""
    Wo = rep.shape[0]
    for w in range(Wo):
        o_drop[w] = np.uint64(0)
    for b in range(o_sig.shape[1]):
        r0 = o_sig[0, b]
        if r0 == -2:
            continue
        same = True
        for i in range(1, nlive):
            if o_sig[i, b] != r0:
                same = False
                break
        if same:
            o_drop[b >> 6] |= np.uint64(1) << np.uint64(b & 63)
    for i in range(nlive):
        for w in range(Wo):
            rep[w] = o_rep[i, w] & ~o_drop[w]
            val[w] = o_val[i, w] & ~o_drop[w]
        scr_o[i] = obs_hash(rep, val)


@_jit
def expand(node, vi, vf, qi, qf, pool_id, pool_x, cnt, seeds, scr_x, scr_r, scr_o, scr_t,
           order_buf, sort_buf, allow_buf, buf, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg,
           goal_pos, goal_neg, ub, bound_kind, hx_i, hx_f, hw_i, hw_f, hbuf, ucache, memo, policy, K,
           D, R, gamma, lam, discounts):
    """Expand belief node ``node``; False when the arrays are too small (caller grows them).

    Only actions applicable in at least one of the node's scenarios get an action node
    (every action when none is)."""
    A = tr_i[0].shape[0] - 1
    pre_start = tr_i[0]
    depth = vi[node, V_DEPTH]
    start = vi[node, V_START]
    n = vi[node, V_COUNT]
    nv, nq, npool = cnt[C_NV], cnt[C_NQ], cnt[C_NPOOL]
    allowed = allow_buf
    n_allowed = 0
    for a in range(A):
        allowed[a] = 0
        for i in range(n):
            if applicable(pool_x[start + i], a, pre_pos, pre_neg, pre_start):
                allowed[a] = 1
                n_allowed += 1
                break
    if n_allowed == 0:
        for a in range(A):
            allowed[a] = 1
        n_allowed = A
    if nq + n_allowed > qi.shape[0] or nv + n_allowed * n > vi.shape[0] \
            or npool + n_allowed * n > pool_id.shape[0]:
        return False
    vi[node, V_FIRST_Q] = nq
    o_rep, o_val, o_sig, o_drop, o_flag = memo[9], memo[10], memo[11], memo[12], memo[13]
    merge = o_flag[0] != 0
    Wo = rep.shape[0]
    scale = discounts[depth] / K
    child_scale = discounts[depth + 1] / K
    steps = min(R, D - depth - 1)
    base = policy if policy > -2 else -2 - policy  # relaxed: -2 - (its blind action)
    nqa = 0
    for a in range(A):
        if allowed[a] == 0:
            continue
        q = nq + nqa
        nqa += 1
        qi[q, Q_ACTION] = a
        qi[q, Q_FIRST_V] = nv
        qi[q, Q_NV] = 0
        total_r = 0.0
        nlive = 0
        for i in range(n):
            pid = pool_id[start + i]
            r, o, term = step_state(pool_x[start + i], a, seeds[pid, depth], scr_x[nlive],
                                    buf[2], rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos,
                                    pre_neg, goal_pos, goal_neg)
            total_r += r
            if not term:  # terminal successors leave the tree (they earn nothing more)
                scr_o[nlive] = o
                scr_t[nlive] = pid
                if merge:
                    for w in range(Wo):
                        o_rep[nlive, w] = rep[w]
                        o_val[nlive, w] = val[w]
                    obs_sources(scr_x[nlive], a, o_sig[nlive], ob_i, ob_u)
                nlive += 1
        if merge and nlive > 1:
            merge_noise(nlive, o_rep, o_val, o_sig, o_drop, scr_o, rep, val)
        qf[q, Q_REWARD] = scale * total_r
        if nlive == 0:
            qf[q, Q_LOWER] = qf[q, Q_REWARD] - lam
            qf[q, Q_UPPER] = qf[q, Q_REWARD] - lam
            continue
        same = True
        for i in range(1, nlive):
            if scr_o[i] != scr_o[0]:
                same = False
                break
        if same:
            for i in range(nlive):
                order_buf[i] = i
        else:
            stable_argsort(scr_o, nlive, order_buf, sort_buf)
        lower_sum = 0.0
        upper_sum = 0.0
        j = 0
        while j < nlive:
            o = scr_o[order_buf[j]]
            c = nv
            nv += 1
            qi[q, Q_NV] += 1
            vi[c, V_DEPTH] = depth + 1
            vi[c, V_FIRST_Q] = -1
            vi[c, V_NQ] = 0
            vi[c, V_START] = npool
            lo = 0.0
            cnt_c = 0
            while j < nlive and scr_o[order_buf[j]] == o:
                i = order_buf[j]
                pid = scr_t[i]
                pool_id[npool] = pid
                for w in range(pool_x.shape[1]):
                    pool_x[npool, w] = scr_x[i, w]
                lo += rollout(scr_x[i], seeds[pid], depth + 1, steps, gamma, base, buf, rep,
                              val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg,
                              goal_pos, goal_neg, memo)
                npool += 1
                cnt_c += 1
                j += 1
            vi[c, V_COUNT] = cnt_c
            if policy <= -2 or (bound_kind == 1 and depth + 1 < D):
                node_union(pool_x, vi[c, V_START], cnt_c, hbuf)
            if policy <= -2:
                lo = relaxed_lower(pool_x, pool_id, vi[c, V_START], cnt_c, seeds, depth + 1,
                                   steps, gamma, base, lo, buf, rep, val, tr_i, tr_f, tr_u,
                                   ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg,
                                   hx_i, hx_f, hw_i, hw_f, hbuf, memo)
            lo *= child_scale
            if bound_kind == 1 and depth + 1 < D:
                up = node_upper(pool_x, vi[c, V_START], cnt_c, D - depth - 1, gamma,
                                ub[depth + 1], hx_i, hx_f, hw_i, hw_f, hbuf, ucache) * child_scale
            else:
                up = ub[depth + 1] * cnt_c * child_scale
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


# ---------------------------------------------------------------------------------------
# The relaxed upper bound of a belief node (``FactoredArrays.relaxed_tables``): a delete
# relaxation (literals "atom true" 2x and "atom false" 2x + 1 only ever become reachable)
# from the union of the node's scenarios, layer by layer, counting per clause the literals
# it still needs. It gives the first layer at which each reward source can fire; rewards
# are then bounded per class (see ``docs/planning.md``, "Upper bounds"):
# repeatable (at most the best enabled outcome's sum per step), one-shot (a part that
# consumes an atom nothing adds fires once: counted once, per scenario only when the
# scenario has the atom) and terminal (the step that makes the goal true: once).

INF_T = 1 << 40


@_jit_inline
def _reach(lit, t1, lit_t, nxt, nn, lit_by, src):
    """Literal ``lit`` reachable from layer ``t1``; ``src`` (an action ``a >= 0``, or
    ``-1 - p`` for conditional part ``p``) is kept as its first achiever."""
    if lit_t[lit] > t1:
        lit_t[lit] = t1
        lit_by[lit] = src
        nxt[nn] = lit
        return nn + 1
    return nn


@_jit_inline
def _term_source(kind, x, v, t, gamma, hw_i, hw_f):
    """A terminal reward source (``kind`` 1: part ``x``, 2: action ``x``) of value ``v``
    enabled at layer ``t``: kept as the goal-directed plan's target when its discounted
    value is the best so far (``hw_i[16]``: kind, id, layer; ``hw_f[2][0]``: the value)."""
    tsrc, tbest = hw_i[16], hw_f[2]
    dv = v * gamma ** t
    if dv > tbest[0]:
        tbest[0] = dv
        tsrc[0] = kind
        tsrc[1] = x
        tsrc[2] = t


@_jit_inline
def _enable_part(p, t, gamma, hx_i, hx_f, hw_i, hw_f, nn, best):
    """Part ``p`` fires from layer ``t``: its effects at ``t + 1``, its reward by class.
    Returns (next-frontier length, its terminal value or -inf, best repeatable step)."""
    eff_p_start, eff_p_lit = hx_i[7], hx_i[8]
    part_kind, part_group, part_outcome_g = hx_i[9], hx_i[10], hx_i[14]
    part_val = hx_f[2]
    lit_t, grp_t, nxt, lit_by, grp_part = hw_i[0], hw_i[4], hw_i[6], hw_i[7], hw_i[10]
    acc = hw_f[0]
    for e in range(eff_p_start[p], eff_p_start[p + 1]):
        nn = _reach(eff_p_lit[e], t + 1, lit_t, nxt, nn, lit_by, -1 - p)
    kind = part_kind[p]
    term = -np.inf
    if kind == 1:
        o = part_outcome_g[p]
        acc[o] += part_val[p]
        best = max(best, acc[o])
    elif kind == 2:
        g = part_group[p]
        if grp_t[g] > t:
            grp_t[g] = t
            grp_part[g] = p
    elif kind == 3:
        term = part_val[p]
        _term_source(np.int64(1), p, term, t, gamma, hw_i, hw_f)
    return nn, term, best


@_jit_inline
def _satisfy(cc, t, gamma, hx_i, hx_f, hw_i, hw_f, nn, best, term_best, goal_t):
    """Clause ``cc`` holds from layer ``t``: enable its action, its part or the goal.
    ``term_best``: the best (undiscounted) terminal value enabled so far."""
    cl_kind, cl_owner = hx_i[1], hx_i[2]
    eff_o_start, eff_o_lit = hx_i[5], hx_i[6]
    out_start, part_start, part_owner = hx_i[13], hx_i[15], hx_i[16]
    rep_out, term_out = hx_f[0], hx_f[1]
    lit_t, act_t, guard_t, nxt, lit_by = hw_i[0], hw_i[2], hw_i[3], hw_i[6], hw_i[7]
    act_cl, guard_cl = hw_i[8], hw_i[9]
    acc = hw_f[0]
    kind = cl_kind[cc]
    own = cl_owner[cc]
    if kind == 0:
        if act_t[own] > t:
            act_t[own] = t
            act_cl[own] = cc
            for o in range(out_start[own], out_start[own + 1]):
                for x in range(eff_o_start[o], eff_o_start[o + 1]):
                    nn = _reach(eff_o_lit[x], t + 1, lit_t, nxt, nn, lit_by, own)
                acc[o] += rep_out[o]
                best = max(best, acc[o])
                if term_out[o] > -np.inf:
                    term_best = max(term_best, term_out[o])
                    _term_source(np.int64(2), own, term_out[o], t, gamma, hw_i, hw_f)
            for p in range(part_start[own], part_start[own + 1]):
                if guard_t[p] <= t:
                    nn, tv, best = _enable_part(p, t, gamma, hx_i, hx_f, hw_i, hw_f, nn, best)
                    term_best = max(term_best, tv)
    elif kind == 1:
        if guard_t[own] > t:
            guard_t[own] = t
            guard_cl[own] = cc
            if act_t[part_owner[own]] <= t:
                nn, tv, best = _enable_part(own, t, gamma, hx_i, hx_f, hw_i, hw_f, nn, best)
                term_best = max(term_best, tv)
    elif goal_t > t:
        goal_t = t
    return nn, best, term_best, goal_t


@_jit
def relaxed_node(P, N, L, gamma, hx_i, hx_f, hw_i, hw_f):
    """From the literal sets ``P`` (atoms that can be true) and ``N`` (can be false), over
    ``L`` steps: returns the bound's part shared by every scenario and leaves in
    ``hw_f[1][g]`` the discounted value of one-shot group ``g`` (and in ``hw_i[16]`` the
    best terminal source, the goal-directed plan's target).

    Step costs count: step ``t`` earns at most ``c_t``, the best reward of an outcome
    enabled by layer ``t`` (negative ones too; the inapplicable reward is always
    possible), and an episode that ends at step ``T`` earns at most ``S_T + γ^T X_T``
    (``S_T``: the discounted sum of ``c_0 .. c_{T-1}``; ``X_T``: the best terminal value
    enabled by layer ``T``) or, ending by an ordinary step, ``S_{T+1}`` once the goal is
    reachable by layer ``T + 1``; an episode that does not end earns at most ``S_L``.
    The shared part is the largest of these, plus the goal reward at the first layer
    the goal can hold."""
    cl_need, occ_start, occ_clause = hx_i[0], hx_i[3], hx_i[4]
    empty_cl = hx_i[12]
    grp_r, scal = hx_f[3], hx_f[4]
    lit_t, need, act_t, guard_t, grp_t, front, nxt = hw_i[:7]
    acc, grp_val = hw_f[0], hw_f[1]
    tsrc, tbest = hw_i[16], hw_f[2]
    tsrc[0] = 0
    tbest[0] = -np.inf
    W = P.shape[0]
    nat2 = lit_t.shape[0]
    for i in range(nat2):
        lit_t[i] = INF_T
    for i in range(need.shape[0]):
        need[i] = cl_need[i]
    for i in range(act_t.shape[0]):
        act_t[i] = INF_T
    for i in range(guard_t.shape[0]):
        guard_t[i] = INF_T
    for i in range(grp_t.shape[0]):
        grp_t[i] = INF_T
    for i in range(acc.shape[0]):
        acc[i] = 0.0
    nf = 0
    for w in range(W):
        x = P[w]
        while x != np.uint64(0):
            low = x & (~x + np.uint64(1))
            x ^= low
            lit = 2 * (64 * w + low_bit_index(low))
            if lit < nat2:
                lit_t[lit] = 0
                front[nf] = lit
                nf += 1
        x = N[w]
        while x != np.uint64(0):
            low = x & (~x + np.uint64(1))
            x ^= low
            lit = 2 * (64 * w + low_bit_index(low)) + 1
            if lit < nat2:
                lit_t[lit] = 0
                front[nf] = lit
                nf += 1
    best = scal[1]  # c_t: the best step reward so far (an inapplicable action always pays it)
    term_best = -np.inf  # X_t
    goal_t = INF_T
    S = 0.0
    stop = -np.inf  # the best episode that ends before L
    disc = 1.0
    t = 0
    while t < L:
        nn = 0
        if t == 0:
            for e in range(empty_cl.shape[0]):
                nn, best, term_best, goal_t = _satisfy(empty_cl[e], 0, gamma, hx_i, hx_f, hw_i,
                                                       hw_f, nn, best, term_best, goal_t)
        for f in range(nf):
            lit = front[f]
            for k in range(occ_start[lit], occ_start[lit + 1]):
                cc = occ_clause[k]
                need[cc] -= 1
                if need[cc] == 0:
                    nn, best, term_best, goal_t = _satisfy(cc, t, gamma, hx_i, hx_f, hw_i,
                                                           hw_f, nn, best, term_best, goal_t)
        if goal_t <= t:  # an ordinary step t - 1 may have ended the episode
            stop = max(stop, S)
        if term_best > -np.inf:  # a terminal step at t
            stop = max(stop, S + disc * term_best)
        S += disc * best
        disc *= gamma
        t += 1
        for i in range(nn):  # at the fixpoint nn is 0: every later layer repeats this one
            front[i] = nxt[i]
        nf = nn
    # literals of layer L (made true by the last step) still count for the goal
    for f in range(nf):
        lit = front[f]
        for k in range(occ_start[lit], occ_start[lit + 1]):
            cc = occ_clause[k]
            need[cc] -= 1
            if need[cc] == 0 and hx_i[1][cc] == 2 and goal_t > t:
                goal_t = t
    goal_v = 0.0
    if goal_t >= 1 and goal_t <= L:  # the step that makes the goal true is step goal_t - 1
        goal_v = max(scal[0], 0.0) * gamma ** (goal_t - 1)
    for g in range(grp_t.shape[0]):
        grp_val[g] = grp_r[g] * gamma ** grp_t[g] if grp_t[g] < L else 0.0
    return max(S, stop) + goal_v


@_jit_inline
def _pn_slot(P, N, L, keys, Ls):
    """The slot of (P, N, L) in a cache of node relaxations (keys: rows P | N, Ls: steps,
    -1 empty; open addressing, 8 probes, then the home slot is overwritten): (slot, hit);
    slot -1 when the cache has no room at all."""
    W = P.shape[0]
    cap = Ls.shape[0]
    if cap == 0:
        return -1, False
    h = np.uint64(L) * np.uint64(0x9E3779B97F4A7C15)
    for w in range(W):
        for x in (P[w], N[w]):
            z = h ^ (x + np.uint64(0x9E3779B97F4A7C15))
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = z ^ (z >> np.uint64(31))
    home = np.int64(h & np.uint64(cap - 1))
    for probe in range(8):
        i = (home + probe) & (cap - 1)
        if Ls[i] < 0:
            return i, False
        if Ls[i] == L:
            same = True
            for w in range(W):
                if keys[i, w] != P[w] or keys[i, W + w] != N[w]:
                    same = False
                    break
            if same:
                return i, True
    return home, False


@_jit
def node_union(pool_x, start, n, hbuf):
    """The literal sets of a node's ``n`` scenarios (``pool_x[start:start + n]``): in
    ``hbuf[0]`` the atoms true in some scenario (P), in ``hbuf[1]`` those false in some
    (N; ``hbuf[2]`` masks the atom bits). Made once per new node, read by
    :func:`node_upper` and :func:`relaxed_lower`."""
    W = pool_x.shape[1]
    P = hbuf[0]
    N = hbuf[1]
    amask = hbuf[2]
    for w in range(W):
        P[w] = np.uint64(0)
        N[w] = np.uint64(0)
    for i in range(n):
        for w in range(W):
            x = pool_x[start + i, w]
            P[w] |= x
            N[w] |= ~x & amask[w]


@_jit
def node_upper(pool_x, start, n, L, gamma, cap, hx_i, hx_f, hw_i, hw_f, hbuf, ucache):
    """Σ over the node's ``n`` scenarios (``pool_x[start:start + n]``) of the relaxed
    bound, each at most ``cap`` (the trivial bound of the depth); the caller has put the
    scenarios' union in ``hbuf`` (:func:`node_union`). ``ucache`` = (keys,
    steps, shared, groups): the relaxation's results by (P, N, L), which is all they
    depend on (the caller empties it when the tables change)."""
    W = pool_x.shape[1]
    P = hbuf[0]
    N = hbuf[1]
    uk, uL, us, ug = ucache
    grp_atom = hx_i[11]
    G = grp_atom.shape[0]
    grp_val = hw_f[1]
    slot, hit = _pn_slot(P, N, L, uk, uL)
    if hit:
        shared = us[slot]
        for g in range(G):
            grp_val[g] = ug[slot, g]
    else:
        shared = relaxed_node(P, N, L, gamma, hx_i, hx_f, hw_i, hw_f)
        if slot >= 0:
            for w in range(W):
                uk[slot, w] = P[w]
                uk[slot, W + w] = N[w]
            uL[slot] = L
            us[slot] = shared
            for g in range(G):
                ug[slot, g] = grp_val[g]
    total = 0.0
    for i in range(n):
        u = shared
        for g in range(grp_atom.shape[0]):
            x = grp_atom[g]
            if grp_val[g] > 0.0 and (pool_x[start + i, x >> 6] >> np.uint64(x & 63)) \
                    & np.uint64(1):
                u += grp_val[g]
        total += min(u, cap)
    return total


# ---------------------------------------------------------------------------------------
# The relaxed default policy (``--rollout relaxed``): at a new belief node, the delete
# relaxation of ``relaxed_node`` from the union of the node's scenarios gives, for the
# one-shot reward group with the best relaxed value weighted by the share of the node's
# scenarios that hold its consumed atom, a relaxed plan (each needed literal's first
# achiever, back from the group's part to layer 0), ordered by layer. Every scenario of
# the node runs that one action sequence (a step inapplicable in its state is skipped)
# and then the blind action; the node's default value is the better of that and the
# blind rollouts. The sequence is a function of the node's scenario set alone.


@_jit_inline
def _push_clause(cc, cl_lit_start, cl_lit, lit_t, mark, stamp, stack, ns):
    for k in range(cl_lit_start[cc], cl_lit_start[cc + 1]):
        lit = cl_lit[k]
        if lit_t[lit] > 0 and mark[lit] != stamp:
            mark[lit] = stamp
            stack[ns] = lit
            ns += 1
    return ns


@_jit_inline
def _add_step(a, t, plan_a, plan_t, n):
    for i in range(n):
        if plan_a[i] == a and plan_t[i] == t:
            return n
    if n < plan_a.shape[0]:
        plan_a[n] = a
        plan_t[n] = t
        n += 1
    return n


@_jit_inline
def _backchain(a, p, t, hx_i, hw_i):
    """The relaxed plan of action ``a`` at layer ``t`` (and its part ``p`` when ``p >= 0``)
    after :func:`relaxed_node`: the actions (``hw_i[13][:n]``) with their layers
    (``hw_i[14][:n]``), in layer order (stable), each needed literal's first achiever back
    to layer 0; returns n. Plans longer than the buffer are cut (still a valid open-loop
    policy)."""
    part_owner, cl_lit_start, cl_lit = hx_i[16], hx_i[17], hx_i[18]
    lit_t = hw_i[0]
    lit_by, act_cl, guard_cl = hw_i[7], hw_i[8], hw_i[9]
    mark, stack, plan_a, plan_t = hw_i[11], hw_i[12], hw_i[13], hw_i[14]
    nl = mark.shape[0] - 1
    mark[nl] += 1  # a fresh stamp: no clearing
    stamp = mark[nl]
    n = _add_step(a, t, plan_a, plan_t, 0)
    ns = _push_clause(act_cl[a], cl_lit_start, cl_lit, lit_t, mark, stamp, stack, 0)
    if p >= 0:
        ns = _push_clause(guard_cl[p], cl_lit_start, cl_lit, lit_t, mark, stamp, stack, ns)
    while ns > 0:
        ns -= 1
        lit = stack[ns]
        code = lit_by[lit]
        q = -1
        b = code
        if code < 0:
            q = -1 - code
            b = part_owner[q]
        n = _add_step(b, lit_t[lit] - 1, plan_a, plan_t, n)
        ns = _push_clause(act_cl[b], cl_lit_start, cl_lit, lit_t, mark, stamp, stack, ns)
        if q >= 0:
            ns = _push_clause(guard_cl[q], cl_lit_start, cl_lit, lit_t, mark, stamp, stack,
                              ns)
    for i in range(1, n):  # insertion sort by layer, stable
        a_i, t_i = plan_a[i], plan_t[i]
        j = i - 1
        while j >= 0 and plan_t[j] > t_i:
            plan_a[j + 1] = plan_a[j]
            plan_t[j + 1] = plan_t[j]
            j -= 1
        plan_a[j + 1] = a_i
        plan_t[j + 1] = t_i
    return n


@_jit
def relaxed_plan(g, hx_i, hw_i):
    """The relaxed plan of one-shot group ``g`` after :func:`relaxed_node`
    (:func:`_backchain` of the group's first part)."""
    p = hw_i[10][g]
    return _backchain(hx_i[16][p], p, hw_i[4][g], hx_i, hw_i)


@_jit
def relaxed_term_plan(hx_i, hw_i):
    """The relaxed plan of the best terminal source of the last :func:`relaxed_node`
    (``hw_i[16]``: kind 1 a part, 2 an action; 0: none, returns 0)."""
    tsrc = hw_i[16]
    if tsrc[0] == 0:
        return np.int64(0)
    x = tsrc[1]
    if tsrc[0] == 1:
        return _backchain(hx_i[16][x], x, tsrc[2], hx_i, hw_i)
    return _backchain(x, np.int64(-1), tsrc[2], hx_i, hw_i)


@_jit
def plan_rollout(s0, seeds_row, start, steps, gamma, plan_a, m, blind, buf, rep, val, tr_i,
                 tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg, memo):
    """The discounted return of ``plan_a[:m]`` (inapplicable steps skipped) then the blind
    action ``blind`` from row ``s0`` on the scenario's streams (rows 3 and 4 of ``buf``)."""
    W = s0.shape[0]
    cur = buf[3]
    nxt = buf[4]
    for w in range(W):
        cur[w] = s0[w]
    if steps <= 0 or is_terminal(cur, goal_pos, goal_neg):
        return 0.0
    # memo: a plan whose every action, and the blind one, has one outcome draws nothing
    # from the streams, so its value is a function of (row, steps, plan): kept in the
    # rollout memo under a key that mixes the plan's hash into the steps
    mk, ms, mv = memo[0], memo[1], memo[2]
    out_start = tr_i[1]
    det = out_start[blind + 1] - out_start[blind] <= 1 and ms.shape[0] > 0
    hp = np.uint64(m + 1) * np.uint64(0x9E3779B97F4A7C15)
    for k in range(m):
        a = plan_a[k]
        if out_start[a + 1] - out_start[a] > 1:
            det = False
        z = hp ^ (np.uint64(a) + np.uint64(0x9E3779B97F4A7C15))
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        hp = z ^ (z >> np.uint64(31))
    # bit 62 set: never a blind rollout's key (its steps alone); steps in the low 20 bits
    mkey = np.int64(np.uint64(1 << 62) | ((hp >> np.uint64(26)) << np.uint64(20))
                    | np.uint64(steps))
    if steps >= 1 << 20:
        det = False
    slot = 0
    if det:
        slot = _memo_slot(s0, mkey, mk, ms)
        if slot >= 0:
            return mv[slot]
    value = _plan_steps(s0, cur, nxt, seeds_row, start, steps, gamma, plan_a, m, blind, buf,
                        rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg,
                        goal_pos, goal_neg, memo)
    if det:
        i = -1 - slot
        for w in range(W):
            mk[i, w] = s0[w]
        ms[i] = mkey
        mv[i] = value
    return value


@_jit_inline
def _plan_steps(s0, cur, nxt, seeds_row, start, steps, gamma, plan_a, m, blind, buf, rep, val,
                tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg, memo):
    W = s0.shape[0]
    value = 0.0
    disc = 1.0
    t = 0
    for k in range(m):
        if t >= steps:
            break
        a = plan_a[k]
        if not applicable(cur, a, pre_pos, pre_neg, tr_i[0]):
            continue
        r, _, term = step_state(cur, a, seeds_row[start + t], nxt, buf[2], rep, val, tr_i,
                                tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos,
                                goal_neg, False)
        value += disc * r
        disc *= gamma
        t += 1
        for w in range(W):
            cur[w] = nxt[w]
        if term:
            return value
    if t < steps:
        value += disc * rollout(cur, seeds_row, start + t, steps - t, gamma, blind, buf, rep,
                                val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg,
                                goal_pos, goal_neg, memo)
    return value


SCREEN = 16  # scenarios on which a relaxed plan is tried before the node's others


@_jit
def relaxed_lower(pool_x, pool_id, start, n, seeds, t0, steps, gamma, blind, blind_sum, buf,
                  rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos,
                  goal_neg, hx_i, hx_f, hw_i, hw_f, hbuf, memo):
    """Σ over the node's ``n`` scenarios of the relaxed default policy's return: the best
    of the blind rollouts (``blind_sum``), the one-shot group plan
    (:func:`_group_lower`) and the goal-directed plan (:func:`_terminal_lower`). The
    caller has put the node's union in ``hbuf`` (:func:`node_union`)."""
    if n == 0 or steps <= 1:
        return blind_sum
    lo = _group_lower(pool_x, pool_id, start, n, seeds, t0, steps, gamma, blind, blind_sum,
                      buf, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg,
                      goal_pos, goal_neg, hx_i, hx_f, hw_i, hw_f, hbuf, memo)
    if hx_i[19][0] > 0:
        lo = max(lo, _terminal_lower(pool_x, pool_id, start, n, seeds, t0, steps, gamma,
                                     blind, buf, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u,
                                     pre_pos, pre_neg, goal_pos, goal_neg, hx_i, hx_f, hw_i,
                                     hw_f, hbuf, memo))
    return lo


TERM_ROUNDS = 8  # relaxed plans (each from the state the last one reached) per goal plan


@_jit
def _terminal_lower(pool_x, pool_id, start, n, seeds, t0, steps, gamma, blind, buf, rep, val,
                    tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg,
                    hx_i, hx_f, hw_i, hw_f, hbuf, memo):
    """Σ over the node's scenarios of the goal-directed plan's return, or -inf when there
    is none. The plan is made on the node's first scenario (its row and its streams, so a
    function of the node's scenario set): a relaxed plan from its state to the best
    terminal source (:func:`relaxed_term_plan`) is run without its terminal step, then
    made again from the state reached (the delete relaxation forgets what a step undoes,
    and outcomes may fail), up to ``TERM_ROUNDS`` times; the terminal step is appended
    only once a relaxation from the reached state has the source enabled at layer 0 (its
    guard holds there: reporting pays in that scenario). Every scenario of the node then
    runs the sequence open loop (inapplicable steps skipped), then ``blind``."""
    W = pool_x.shape[1]
    amask = hbuf[2]
    cur = hbuf[3]
    nxt = hbuf[4]
    N = hbuf[5]
    tsrc = hw_i[16]
    plan_a = hw_i[13]
    tplan = hw_i[15]
    cap = tplan.shape[0]
    for w in range(W):
        cur[w] = pool_x[start, w]
    srow = seeds[pool_id[start]]
    mt = 0
    t = 0
    for _ in range(TERM_ROUNDS):
        if t >= steps:
            break
        for w in range(W):
            N[w] = ~cur[w] & amask[w]
        relaxed_node(cur, N, steps - t, gamma, hx_i, hx_f, hw_i, hw_f)
        m = relaxed_term_plan(hx_i, hw_i)
        if m == 0:
            break
        if m == 1 and tsrc[2] == 0:  # the source's guard holds now: the terminal step
            if mt < cap:
                tplan[mt] = plan_a[0]
                mt += 1
            break
        moved = False
        done = False
        for k in range(m - 1):
            if t >= steps or mt >= cap:
                break
            a = plan_a[k]
            if not applicable(cur, a, pre_pos, pre_neg, tr_i[0]):
                continue
            _, _, term = step_state(cur, a, srow[t0 + t], nxt, buf[2], rep, val, tr_i, tr_f,
                                    tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos,
                                    goal_neg, False)
            tplan[mt] = a
            mt += 1
            t += 1
            moved = True
            for w in range(W):
                cur[w] = nxt[w]
            if term:
                done = True
                break
        if done or not moved:
            break
    if mt == 0:
        return -np.inf
    total = 0.0
    for i in range(n):
        total += plan_rollout(pool_x[start + i], seeds[pool_id[start + i]], t0, steps, gamma,
                              tplan, mt, blind, buf, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f,
                              ob_u, pre_pos, pre_neg, goal_pos, goal_neg, memo)
    return total


@_jit
def _group_lower(pool_x, pool_id, start, n, seeds, t0, steps, gamma, blind, blind_sum, buf,
                 rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos,
                 goal_neg, hx_i, hx_f, hw_i, hw_f, hbuf, memo):
    """Σ over the node's ``n`` scenarios of the one-shot plan's return: the relaxed plan of
    the best weighted one-shot group, then ``blind``; ``blind_sum`` (the blind rollouts'
    sum) when that is not better or there is no group to aim at."""
    grp_atom = hx_i[11]
    G = grp_atom.shape[0]
    if G == 0 or n == 0 or steps <= 1:
        return blind_sum
    W = pool_x.shape[1]
    P = hbuf[0]
    N = hbuf[1]
    # the plan cache (memo[3:]): by (P, N, steps), the groups' relaxed values and the last
    # plan made there with its group; a plan depends on (P, N, steps, group) alone
    pk, pL, pg, pplan, plen, pval = memo[3], memo[4], memo[5], memo[6], memo[7], memo[8]
    slot, hit = _pn_slot(P, N, steps, pk, pL)
    grp_val = hw_f[1]
    if hit:
        for g in range(G):
            grp_val[g] = pval[slot, g]
    else:
        relaxed_node(P, N, steps, gamma, hx_i, hx_f, hw_i, hw_f)
    best_g = np.int64(-1)
    best_s = 0.0
    for g in range(G):
        if grp_val[g] <= 0.0:
            continue
        x = grp_atom[g]
        c = 0
        for i in range(n):
            if (pool_x[start + i, x >> 6] >> np.uint64(x & 63)) & np.uint64(1):
                c += 1
        sc = c * grp_val[g]
        if sc > best_s:
            best_s = sc
            best_g = g
    if best_g < 0:
        return blind_sum
    if hit and pg[slot] == best_g:
        m = plen[slot]
        plan_a = pplan[slot]
    else:
        if hit:  # the tables of this key were made for another group: make them again
            relaxed_node(P, N, steps, gamma, hx_i, hx_f, hw_i, hw_f)
        m = relaxed_plan(best_g, hx_i, hw_i)
        plan_a = hw_i[13]
        if slot >= 0 and m <= pplan.shape[1]:
            for w in range(W):
                pk[slot, w] = P[w]
                pk[slot, W + w] = N[w]
            pL[slot] = steps
            pg[slot] = best_g
            plen[slot] = m
            for k in range(m):
                pplan[slot, k] = plan_a[k]
            for g in range(G):
                pval[slot, g] = grp_val[g]
    # a screen: on the node's first SCREEN scenarios the plan must beat the blind action,
    # or the node keeps the blind rollouts (a choice made from the node's scenarios alone)
    total = 0.0
    ns = 0
    if n > SCREEN:
        ns = SCREEN
        blind_s = 0.0
        for i in range(ns):
            total += plan_rollout(pool_x[start + i], seeds[pool_id[start + i]], t0, steps,
                                  gamma, plan_a, m, blind, buf, rep, val, tr_i, tr_f, tr_u,
                                  ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg, memo)
            blind_s += rollout(pool_x[start + i], seeds[pool_id[start + i]], t0, steps, gamma,
                               blind, buf, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u,
                               pre_pos, pre_neg, goal_pos, goal_neg, memo)
        if total <= blind_s:
            return blind_sum
    for i in range(ns, n):
        total += plan_rollout(pool_x[start + i], seeds[pool_id[start + i]], t0, steps, gamma,
                              plan_a, m, blind, buf, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f,
                              ob_u, pre_pos, pre_neg, goal_pos, goal_neg, memo)
    return max(total, blind_sum)


@_jit
def backup(node, vi, vf, qi, qf, cnt, lam):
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
def run_trials(max_trials, vi, vf, qi, qf, pool_id, pool_x, cnt, seeds, scr_x, scr_r, scr_o,
               scr_t, order_buf, sort_buf, allow_buf, path, buf, rep, val, tr_i, tr_f, tr_u,
               ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg, ub, bound_kind, hx_i,
               hx_f, hw_i, hw_f, hbuf, ucache, memo, policy, K, D, R, gamma, lam, xi, epsilon,
               discounts, debug, exp_cap):
    """Up to ``max_trials`` trials from node 0. Returns 0 (budget used), 1 (root gap
    closed, root expanded), 2 (arrays full: grow and call again), 3 (bound violation with
    ``debug``), 4 (``exp_cap`` > 0 expansions made in this call: the trial under way stopped
    where it was, was backed up and counted; the caller looks at its clock and calls
    again). Time budgets pass a cap so that one call cannot overrun a move's deadline by
    more than a few expansions; trial budgets pass 0, so a search does not depend on how
    fast the machine is."""
    e0 = cnt[C_EXPANSIONS]
    for _ in range(max_trials):
        if vi[0, V_FIRST_Q] >= 0 and vf[0, V_UPPER] - vf[0, V_LOWER] <= epsilon:
            return 1
        cur = np.int64(0)
        plen = 1
        path[0] = 0
        full = False
        capped = False
        while True:
            if vi[cur, V_FIRST_Q] < 0:
                if vi[cur, V_DEPTH] >= D:
                    break
                if not expand(cur, vi, vf, qi, qf, pool_id, pool_x, cnt, seeds, scr_x, scr_r,
                              scr_o, scr_t, order_buf, sort_buf, allow_buf, buf, rep, val, tr_i,
                              tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos,
                              goal_neg, ub, bound_kind, hx_i, hx_f, hw_i, hw_f, hbuf, ucache, memo,
                              policy, K, D, R, gamma, lam, discounts):
                    full = True
                    break
                if exp_cap > 0 and cnt[C_EXPANSIONS] - e0 >= exp_cap:
                    capped = True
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
                weu = vf[c, V_UPPER] - vf[c, V_LOWER] - xi * (vi[c, V_COUNT] / K) * gap_root
                if weu > best_weu:
                    best_weu = weu
                    best = c
            cur = best
            path[plen] = cur
            plen += 1
            if vi[cur, V_DEPTH] >= D or best_weu <= 0:
                break
        for i in range(plen - 1, -1, -1):
            backup(path[i], vi, vf, qi, qf, cnt, lam)
        if debug and cnt[C_VIOLATIONS] > 0:
            cnt[C_TRIALS] += 1
            return 3
        if full:
            return 2
        cnt[C_TRIALS] += 1
        if capped:
            return 4
    return 0


@_jit
def init_root(vi, vf, pool_id, pool_x, cnt, seeds, root_ids, root_x, buf, rep, val, tr_i,
              tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg, ub,
              bound_kind, hx_i, hx_f, hw_i, hw_f, hbuf, ucache, memo, policy, K, D, R, gamma, lam):
    n = root_ids.shape[0]
    lo = 0.0
    base = policy if policy > -2 else -2 - policy
    for i in range(n):
        pool_id[i] = root_ids[i]
        for w in range(pool_x.shape[1]):
            pool_x[i, w] = root_x[i, w]
        lo += rollout(root_x[i], seeds[root_ids[i]], 0, min(R, D), gamma, base, buf, rep,
                      val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos,
                      goal_neg, memo)
    if policy <= -2 or (bound_kind == 1 and D > 0 and n > 0):
        node_union(pool_x, np.int64(0), n, hbuf)
    if policy <= -2:
        # (np.int64 zeros, not literal ones: a literal argument makes numba compile a
        # second specialisation of the callee, minutes on a cold cache)
        lo = relaxed_lower(pool_x, pool_id, np.int64(0), n, seeds, np.int64(0), min(R, D),
                           gamma, base, lo, buf,
                           rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg,
                           goal_pos, goal_neg, hx_i, hx_f, hw_i, hw_f, hbuf, memo)
    if bound_kind == 1 and D > 0 and n > 0:
        up = node_upper(pool_x, np.int64(0), n, D, gamma, ub[0], hx_i, hx_f, hw_i, hw_f, hbuf,
                        ucache)
    else:
        up = ub[0] * n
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


@_jit
def step_batch(states, actions, seeds, out, rewards, keys, terms, addb, rep, val, tr_i, tr_f,
               tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg):
    """:func:`step_state` over a batch (one action and seed per row); for tests and the
    interpreted comparisons."""
    for i in range(states.shape[0]):
        r, o, t = step_state(states[i], actions[i], seeds[i], out[i], addb, rep, val, tr_i,
                             tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg)
        rewards[i] = r
        keys[i] = o
        terms[i] = t


# ---------------------------------------------------------------------------------------
# POMCP (Silver and Veness 2010) on packed states; the algorithm and the stream scheme of
# popddl.solvers.kernels.pomcp_simulations, with a row buffer for the simulated state.

P_NV, P_NQ, P_SIMS, P_HASH_USED = 0, 1, 2, 3


@_jit_inline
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
def pomcp_simulations(n_sims, base, particles, vN, vfirst, qN, qV, hq, ho, hv, cnt, path_q,
                      path_v, rewards, buf, rep, val, tr_i, tr_f, tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos,
                      goal_neg, policy, depth_max, gamma, c, n_init, v_init):
    """Run ``n_sims`` simulations; the caller guarantees room for ``n_sims`` new nodes.
    ``buf``: (4, W) scratch rows."""
    A = tr_i[0].shape[0] - 1
    pre_start = tr_i[0]
    W = particles.shape[1]
    cur = buf[3]
    nxt = buf[2]
    for _ in range(n_sims):
        sim = cnt[P_SIMS]
        row0 = sim * (depth_max + 1)
        pick = int(uniform(stream_seed(base, row0 + depth_max), 7) * particles.shape[0])
        for w in range(W):
            cur[w] = particles[pick, w]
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
                disc = 1.0
                for d in range(depth, depth_max):
                    if is_terminal(cur, goal_pos, goal_neg):
                        break
                    seed = stream_seed(base, row0 + d)
                    a = policy_action(cur, policy, seed, A, pre_pos, pre_neg, pre_start)
                    r, _, term = step_state(cur, a, seed, nxt, buf[1], rep, val, tr_i, tr_f,
                                            tr_u, ob_i, ob_f, ob_u, pre_pos, pre_neg,
                                            goal_pos, goal_neg, False)
                    leaf += disc * r
                    disc *= gamma
                    for w in range(W):
                        cur[w] = nxt[w]
                break
            best = -1
            if n_init == 0:
                for a in range(A):
                    if qN[first + a] == 0 and applicable(cur, a, pre_pos, pre_neg, pre_start):
                        best = a
                        break
            if best < 0:
                logn = np.log(max(vN[v], 1))
                best_u = -np.inf
                for a in range(A):
                    if not applicable(cur, a, pre_pos, pre_neg, pre_start):
                        continue
                    n = qN[first + a]
                    u = qV[first + a] + c * np.sqrt(logn / max(n, 1))
                    if u > best_u:
                        best_u = u
                        best = a
                if best < 0:
                    best = 0
            seed = stream_seed(base, row0 + depth)
            r, o, term = step_state(cur, best, seed, nxt, buf[1], rep, val, tr_i, tr_f, tr_u,
                                    ob_i, ob_f, ob_u, pre_pos, pre_neg, goal_pos, goal_neg,
                                    True)
            q = first + best
            path_v[plen] = v
            path_q[plen] = q
            rewards[plen] = r
            plen += 1
            depth += 1
            if term:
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
            for w in range(W):
                cur[w] = nxt[w]
        ret = leaf
        for i in range(plen - 1, -1, -1):
            ret = rewards[i] + gamma * ret
            q = path_q[i]
            vN[path_v[i]] += 1
            qN[q] += 1
            qV[q] += (ret - qV[q]) / qN[q]
        cnt[P_SIMS] += 1
