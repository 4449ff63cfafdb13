"""Observations: the rules of each context, observation ids, and sampling.

Each enabled observation rule samples one branch, a partial assignment of ground
observables written as two masks (``rep``: reported, ``val``: reported true); the merge of
several rules is the bitwise OR of both masks, so a value reported true by any rule wins
over a false one. ``obs-nothing`` is then dropped when another observable is reported true.
With at most 31 ground observables an id is ``rep | val << K``; otherwise it is a 63-bit
content hash of the two masks (0 is always the empty observation), so ids agree between
models compiled from the same files. Rule ``j`` of the action's context picks its branch
with draw ``1 + j`` of the state's seed (``step`` and ``observe`` use the same draws).

:class:`ObservationKernels` is a mixin of :class:`popddl.model.compiled.CompiledModel`; the
likelihoods of these observations are in :mod:`popddl.model.likelihood`.
"""

from __future__ import annotations

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.model.bits import _U1, _mix, int_to_words, pair_uniforms, words_to_int
from popddl.model.clauses import DNFBlock
from popddl.model.masks import MaskRows
from popddl.model.protocol import INIT


class _ObsContext:
    """The rules that may fire after one action schema (or INIT), ready for the kernels."""

    __slots__ = ("_branches", "cond", "cum", "nstate", "pairs", "prob", "raw", "rep", "rules",
                 "scope", "sparse", "val")

    def __init__(self, rules, cond, cum, rep, val, branches, prob=None, scope=None, nstate=None,
                 pairs=None, sparse=None):
        self.rules = rules  # ground rule ids
        self.cond: DNFBlock = cond
        self.cum = cum  # (m, B) cumulative branch probabilities, padded with 2.0
        self.rep = rep  # (m, B, Wo)
        self.val = val  # (m, B, Wo)
        self._branches = branches  # per rule: [(p, rep int, val int)], built on first use
        self.prob = prob  # (m, B) branch probabilities, 0 for padding
        self.scope = scope  # (m, Wo) observables a rule may report, obs-nothing aside
        self.nstate = nstate  # (m, B) obs-nothing in the branch: 0 no, 1 false, 2 true
        self.pairs = pairs  # rule pairs whose scopes overlap; None: too many, use patterns
        self.sparse = sparse  # nonzero words of each branch, built on first use
        self.raw = None  # what ``branches`` is built from

    @property
    def branches(self) -> list:
        """Per rule: ``[(p, rep int, val int)]``, the branches as Python integers."""
        if self._branches is None:
            lists, rep_rows, val_rows, B = self.raw
            out = []
            for j, lst in enumerate(lists):
                out.append([(p, _row_int(rep_rows, j * B + b), _row_int(val_rows, j * B + b))
                            for b, (p, _, _) in enumerate(lst)])
            self._branches = out
        return self._branches


def _row_int(rows: MaskRows, r: int) -> int:
    """Row ``r`` of sparse masks as a Python integer."""
    x = 0
    for k in range(int(rows.indptr[r]), int(rows.indptr[r + 1])):
        x |= int(rows.bits[k]) << (64 * int(rows.word[k]))
    return x


class _LazyContexts:
    """The observation contexts of a model, each built the first time it is used (a
    context of 50,000 ground rules takes seconds and hundreds of MB)."""

    __slots__ = ("_build", "_items")

    def __init__(self, count: int, build):
        self._items = [None] * count
        self._build = build

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self._items)))]
        if i < 0:
            i += len(self._items)
        if not 0 <= i < len(self._items):
            raise IndexError(i)
        if self._items[i] is None:
            self._items[i] = self._build(i)
        return self._items[i]

    def __iter__(self):
        return (self[i] for i in range(len(self._items)))


class ObservationKernels:
    """Observation contexts, names, ids and sampling (mixin of ``CompiledModel``)."""

    # ------------------------------------------------------------------ construction

    def _build_context(self, c: int) -> _ObsContext:
        init_ctx = c == len(self.schema_names)
        ids = [r for r, ctx in enumerate(self._rule_context)
               if ctx is None or (ctx == "init" and init_ctx) or (ctx == c and not init_ctx)]
        ids = np.asarray(ids, dtype=np.int64)
        rc = self._rule_cond
        ends = np.append(rc.starts[1:], rc.n_clauses).astype(np.int64)
        first, lens = rc.starts[ids], ends[ids] - rc.starts[ids]
        total = int(lens.sum())
        starts = (np.cumsum(lens) - lens).astype(np.int64)
        cl_idx = np.repeat(first - starts, lens) + np.arange(total, dtype=np.int64)
        block = rc.take(cl_idx, starts, bool(np.all(lens == 1)))
        m = len(ids)
        branch_lists = [self._rule_branches[r] for r in ids]
        nb = np.fromiter((len(br) for br in branch_lists), dtype=np.int64, count=m)
        B = max(1, int(nb.max(initial=1)))
        # every (rule, branch) as one flat row j * B + b, with its probability and the
        # observables it reports (true ones also in val)
        flat = np.concatenate([j * B + np.arange(k, dtype=np.int64) for j, k in enumerate(nb.tolist())]
                              ) if m else np.zeros(0, np.int64)
        probs = np.fromiter((br[0] for lst in branch_lists for br in lst), dtype=np.float64,
                            count=len(flat))
        n_true = np.fromiter((len(br[1]) for lst in branch_lists for br in lst), dtype=np.int64,
                             count=len(flat))
        n_false = np.fromiter((len(br[2]) for lst in branch_lists for br in lst), dtype=np.int64,
                              count=len(flat))
        true_ids = np.fromiter((i for lst in branch_lists for br in lst for i in br[1]),
                               dtype=np.int64, count=int(n_true.sum()))
        false_ids = np.fromiter((i for lst in branch_lists for br in lst for i in br[2]),
                                dtype=np.int64, count=int(n_false.sum()))
        t_rows, f_rows = np.repeat(flat, n_true), np.repeat(flat, n_false)
        Wo = self.obs_words
        val_rows = MaskRows.from_pairs(t_rows, true_ids, m * B, Wo)
        rep_rows = MaskRows.from_pairs(np.concatenate([t_rows, f_rows]),
                                       np.concatenate([true_ids, false_ids]), m * B, Wo)
        rep = rep_rows.dense().reshape(m, B, Wo)
        val = val_rows.dense().reshape(m, B, Wo)
        # cumulative branch probabilities: the same sequential sums as before, padded
        # with 2.0, the last live branch set to 1
        cum = np.full((m, B), 2.0)
        prob = np.zeros((m, B))
        prob.reshape(-1)[flat] = probs
        acc = np.zeros(m)
        for b in range(B):
            live = nb > b
            acc = np.where(live, acc + prob[:, b], acc)
            cum[live, b] = acc[live]
        has = nb > 0
        cum[np.flatnonzero(has), nb[has] - 1] = 1.0
        ctx = _ObsContext(ids, block, cum, rep, val, None)
        ctx.prob = prob
        ctx.raw = (branch_lists, rep_rows, val_rows, B)
        self._prepare_likelihood(ctx)
        return ctx

    def _prepare_likelihood(self, ctx: _ObsContext) -> None:
        """Arrays for the vectorized likelihood: per-rule scopes, the obs-nothing state of
        each branch, and which rules can overlap."""
        m = ctx.cum.shape[0]
        nb = np.zeros(self.obs_words, dtype=np.uint64)
        if self._nothing >= 0:
            nb[self._nothing >> 6] = _U1 << np.uint64(self._nothing & 63)
        ctx.scope = np.bitwise_or.reduce(ctx.rep, axis=1) & ~nb if m else np.zeros((0, self.obs_words), np.uint64)
        has_n = (ctx.rep & nb).any(axis=2)
        true_n = (ctx.val & nb).any(axis=2)
        ctx.nstate = np.where(has_n, np.where(true_n, 2, 1), 0)
        # rules reporting a common observable (their conditions may still exclude each
        # other): the rules of every observable, observables in the order a scan of the
        # rules (then of their observables) first meets them; give up on pairs once more
        # than ``limit`` distinct ones would be needed
        if m:
            rule, obs = MaskRows.from_dense(ctx.scope).literals()  # sorted by rule, then obs
        else:
            rule = obs = np.zeros(0, np.int64)
        order = np.lexsort((rule, obs))
        rule, obs = rule[order], obs[order]
        bounds = np.flatnonzero(np.concatenate(([True], obs[1:] != obs[:-1], [True]))) if len(obs) else np.zeros(1, np.int64)
        first_rule = rule[bounds[:-1]]
        first_obs = obs[bounds[:-1]]
        limit = 8 * m + 10_000
        keys: set = set()
        for g in np.lexsort((first_obs, first_rule)).tolist():
            rs = rule[bounds[g]:bounds[g + 1]]
            n = len(rs)
            if n * (n - 1) // 2 + len(keys) > limit:
                ctx.pairs = None
                return
            if n > 1:
                i, k = np.triu_indices(n, 1)
                keys.update((rs[i] * m + rs[k]).tolist())
        srt = np.array(sorted(keys), dtype=np.int64)
        ctx.pairs = (srt // max(m, 1), srt % max(m, 1))

    def _context(self, action: int) -> _ObsContext:
        if action == INIT:
            return self._contexts[-1]
        if not 0 <= action < self.num_actions:
            raise IndexError(f"action {action} out of range 0..{self.num_actions - 1}")
        return self._contexts[int(self.action_schema[action])]

    def _ctx_id(self, action: int) -> int:
        return len(self._contexts) - 1 if action == INIT else int(self.action_schema[action])

    # ------------------------------------------------------------------ protocol: names

    def observation_name(self, observation: int) -> str:
        rep, val = self._decode(observation)
        parts = []
        for i, n in enumerate(self.observable_names):
            if (rep >> i) & 1:
                parts.append(n if (val >> i) & 1 else f"(not {n})")
        return " ".join(parts) if parts else "(nothing)"

    def observation_assignment(self, observation: int) -> dict[str, bool]:
        rep, val = self._decode(observation)
        return {n: bool((val >> i) & 1) for i, n in enumerate(self.observable_names) if (rep >> i) & 1}

    def observation_id(self, assignment: dict[str, bool]) -> int:
        """The id of a partial assignment ``{"(obs-hear d_left)": True, ...}``."""
        index = {n: i for i, n in enumerate(self.observable_names)}
        rep = val = 0
        for name, v in assignment.items():
            key = name.strip()
            if key.startswith("(") and key.endswith(")"):
                key = key[1:-1]
            key = "(" + " ".join(key.lower().split()) + ")"
            if key not in index:
                raise KeyError(f"no ground observable {name!r} in this model")
            i = index[key]
            rep |= 1 << i
            if v:
                val |= 1 << i
        return self._encode_int(rep, val)

    # ------------------------------------------------------------------ observation ids

    def _hash_rows(self, both: np.ndarray) -> np.ndarray:
        """Content ids for (rep | val) word rows: the SplitMix64 finalizer of the sum of
        the mixed nonzero words (each salted by its position), top bit cleared; 0 is kept
        for the empty observation. Zero words contribute nothing, so only the columns set
        somewhere in the batch are visited, and the same observation gets the same id in
        every batch and in every model compiled from the same files."""
        n, width = both.shape
        if self._salts is None or len(self._salts) != width:
            self._salts = np.array([((k + 1) * 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
                                    for k in range(width)], dtype=np.uint64)
        acc = np.zeros(n, dtype=np.uint64)
        zero = np.uint64(0)
        for k in np.flatnonzero(both.any(axis=0)):
            w = both[:, k]
            acc += np.where(w != zero, _mix(w ^ self._salts[k]), zero)
        ids = (_mix(acc) >> _U1).astype(np.int64)
        empty = ~both.any(axis=1)
        ids[empty] = 0
        ids[(ids == 0) & ~empty] = 1
        return ids

    def _register(self, oid: int, rep: int, val: int) -> None:
        old = self._intern.get(oid)
        if old is None:
            self._intern[oid] = (rep, val)
        elif old != (rep, val):  # a 63-bit collision: never silently merge two observations
            raise PopddlError(Diagnostic(
                "error", "G032", "observation id collision between two distinct observations",
                expected="distinct ids", found=f"id {oid}"))

    def _encode_int(self, rep: int, val: int) -> int:
        if self._packed:
            return rep | (val << self.num_observables)
        row = np.concatenate([int_to_words(rep, self.obs_words), int_to_words(val, self.obs_words)])
        oid = int(self._hash_rows(row[None, :])[0])
        self._register(oid, rep, val)
        return oid

    def _decode(self, observation: int) -> tuple[int, int]:
        o = int(observation)
        if o < 0:
            raise ValueError(f"invalid observation id {o}")
        if self._packed:
            k = self.num_observables
            rep, val = o & ((1 << k) - 1), o >> k
            if val & ~rep:
                raise ValueError(f"invalid observation id {o}")
            return rep, val
        key = self._intern.get(o)
        if key is None:
            raise ValueError(
                f"observation id {o} was never produced by this model object; translate it "
                "with observation_assignment/observation_id")
        return key

    def _encode_rows(self, rep: np.ndarray, val: np.ndarray) -> np.ndarray:
        if self._packed:
            k = np.uint64(self.num_observables)
            return (rep[:, 0] | (val[:, 0] << k)).astype(np.int64)
        both = np.ascontiguousarray(np.concatenate([rep, val], axis=1))
        ids = self._hash_rows(both)
        uniq, first = np.unique(ids, return_index=True)
        w = self.obs_words
        for oid, i in zip(uniq.tolist(), first.tolist(), strict=True):
            if oid not in self._intern:
                self._register(oid, words_to_int(both[i, :w]), words_to_int(both[i, w:]))
        return ids

    # ------------------------------------------------------------------ sampling

    def observe(self, states: np.ndarray, action: int, seeds: np.ndarray) -> np.ndarray:
        s = self._states(states)
        ctx = self._context(action)
        # draw 0 of each seed picks the outcome in step; observations use draws 1.., so
        # step(...).observations == observe(step(...).next_states, action, same seeds)
        return self._sample_obs(s, ctx, seeds, 1)

    SPARSE_OBS_WORDS = 4  # wider observation masks: scatter the few set words instead

    def _scatter_branches(self, ctx: _ObsContext, rows, cols, choice, rep, val) -> None:
        """OR the chosen branches into ``rep``/``val`` through their nonzero words only: a
        branch reports a handful of observables, so with wide masks this touches a few
        words per (state, rule) pair instead of all of them."""
        if ctx.sparse is None:
            m, B, W = ctx.rep.shape
            flat = ctx.rep.reshape(m * B, W)
            r, w = np.nonzero(flat)  # sorted by branch
            count = np.bincount(r, minlength=m * B)
            start = np.concatenate([[0], np.cumsum(count)[:-1]])
            ctx.sparse = (start, count, w, flat[r, w], ctx.val.reshape(m * B, W)[r, w])
        start, count, word, rbits, vbits = ctx.sparse
        B = ctx.rep.shape[1]
        branch = cols * B + choice
        c = count[branch]
        total = int(c.sum())
        if total == 0:
            return
        begin = np.repeat(start[branch], c)
        offs = np.arange(total) - np.repeat(np.cumsum(c) - c, c)
        e = begin + offs
        target = np.repeat(rows, c)
        np.bitwise_or.at(rep, (target, word[e]), rbits[e])
        np.bitwise_or.at(val, (target, word[e]), vbits[e])

    def _sample_obs(self, s: np.ndarray, ctx: _ObsContext, seeds: np.ndarray, offset: int) -> np.ndarray:
        """Each enabled rule ``j`` picks its branch with draw ``offset + j`` of the state's
        seed; only enabled (state, rule) pairs are touched, so a context with thousands of
        ground rules costs what its enabled rules cost."""
        n = s.shape[0]
        if len(ctx.rules) == 0:
            return np.zeros(n, dtype=np.int64)  # the empty observation is id 0 either way
        rows, cols = np.nonzero(ctx.cond.eval(s))
        if len(rows) == 0:
            return np.zeros(n, dtype=np.int64)
        u = pair_uniforms(np.asarray(seeds, dtype=np.uint64)[rows], cols + offset)
        choice = (u[:, None] >= ctx.cum[cols]).sum(axis=1)
        first = np.empty(len(rows), dtype=bool)
        first[0] = True
        np.not_equal(rows[1:], rows[:-1], out=first[1:])
        starts = np.flatnonzero(first)
        hit = rows[starts]
        rep = np.zeros((n, self.obs_words), dtype=np.uint64)
        val = np.zeros((n, self.obs_words), dtype=np.uint64)
        if self.obs_words > self.SPARSE_OBS_WORDS:
            self._scatter_branches(ctx, rows, cols, choice, rep, val)
        else:
            rep[hit] = np.bitwise_or.reduceat(ctx.rep[cols, choice], starts, axis=0)
            val[hit] = np.bitwise_or.reduceat(ctx.val[cols, choice], starts, axis=0)
        if self._nothing >= 0:
            w, b = self._nothing >> 6, np.uint64(self._nothing & 63)
            nbit = _U1 << b
            others = val.copy()
            others[:, w] &= ~nbit
            drop = ((val[:, w] & nbit) != 0) & (others != 0).any(axis=1)
            rep[drop, w] &= ~nbit
            val[drop, w] &= ~nbit
        return self._encode_rows(rep, val)

    def rules_for(self, action: int) -> list[str]:
        return [self.rule_names[r] for r in self._context(action).rules]
