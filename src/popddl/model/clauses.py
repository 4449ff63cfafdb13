"""Conjunctive clauses and DNFs over packed states, evaluated in batches.

A DNF is a block of clauses ``(pos, neg)``; a clause holds when every ``pos`` bit is set
and no ``neg`` bit is. :class:`ClauseSet` prepares one set of clauses for fast batched
tests; :class:`DNFBlock` packs several DNFs (the preconditions of every action, the guards
of conditional effects, the conditions of observation rules, the goal) into one array.
"""

from __future__ import annotations

import numpy as np

from popddl.model.masks import MaskRows, as_mask_rows


class ClauseSet:
    """Conjunctive clauses ``(pos, neg)`` prepared for batched evaluation.

    A clause holds when ``s & (pos | neg) == pos`` on every word. With few state words the
    test runs word by word and, per word, only over the clauses that mention it. With many
    words (large problems) clauses are instead evaluated by gathering their literal bits
    from the unpacked states, in buckets of similar length, so a clause of three literals
    costs three lookups whatever the state width.
    """

    __slots__ = ("buckets", "dense_mask", "dense_pos", "few", "never", "plan", "q", "words")

    WORDWISE_MAX_WORDS = 4
    _GATHER_BUDGET = 1 << 23  # elements of one (states, clauses, literals) temporary
    _DENSE_MAX = 1 << 12  # (states x clauses x words) up to which one dense test is cheaper
    # wide states, few clauses (one action's precondition, a goal): the dense test costs
    # clauses x words per state, less than unpacking 64 x words bits, at any batch size
    _FEW_WORDS = 1 << 10  # clauses x words up to which a wide set is tested densely

    def __init__(self, pos, neg):
        """``pos``/``neg``: ``uint64 (clauses, words)`` arrays or
        :class:`~popddl.model.masks.MaskRows` (wide clause tables stay sparse)."""
        self.q, self.words = pos.shape
        self.buckets = None
        self.plan = []
        self.dense_mask = self.dense_pos = self.few = None
        if self.words <= self.WORDWISE_MAX_WORDS or self.q == 0:
            pos = pos.dense() if isinstance(pos, MaskRows) else pos
            neg = neg.dense() if isinstance(neg, MaskRows) else neg
            # a clause requiring a bit both set and clear (the packed form of "false")
            never = (pos & neg).any(axis=1) if self.q else np.zeros(0, dtype=bool)
            self.never = never if never.any() else None
            self.plan = self._word_plan(pos, neg)
            # small batches (one state in POMCP) are cheaper as a single dense test
            self.dense_mask, self.dense_pos = pos | neg, pos.copy()
            return
        sp, sn = as_mask_rows(pos), as_mask_rows(neg)
        never = sp.overlaps(sn)
        self.never = never if never.any() else None
        if self.q * self.words <= self._FEW_WORDS:
            dp, dn = sp.dense(), sn.dense()
            self.few = (dp | dn, dp.copy())
        lit_p, lit_n = sp.literals(), sn.literals()

        def cap(count):
            return np.maximum(2, 1 << np.ceil(np.log2(np.maximum(count, 1))).astype(np.int64))

        cnt_p = np.bincount(lit_p[0], minlength=self.q)
        cnt_n = np.bincount(lit_n[0], minlength=self.q)
        cap_p, cap_n = cap(cnt_p), cap(cnt_n)
        width = self.words * 64
        self.buckets = []
        key = cap_p * (1 << 32) + cap_n
        for k in np.unique(key):
            rows = np.flatnonzero(key == k)
            # padding points at two extra columns: always true (pos) and always false (neg)
            pids = self._padded(lit_p, rows, int(cap_p[rows[0]]), width)
            nids = self._padded(lit_n, rows, int(cap_n[rows[0]]), width + 1)
            self.buckets.append((rows, pids, nids))

    @staticmethod
    def _padded(lits, rows: np.ndarray, width: int, pad: int) -> np.ndarray:
        """Row ``i``: the literal atoms of clause ``rows[i]``, padded with ``pad``."""
        out = np.full((len(rows), width), pad, dtype=np.int64)
        clause, atom = lits
        where = np.full(int(rows.max()) + 1 if len(rows) else 0, -1, dtype=np.int64)
        where[rows] = np.arange(len(rows))
        keep = clause <= (len(where) - 1)
        clause, atom = clause[keep], atom[keep]
        slot = where[clause]
        keep = slot >= 0
        clause, atom, slot = clause[keep], atom[keep], slot[keep]
        if len(clause):
            first = np.searchsorted(clause, clause)  # sorted by clause: each clause's first entry
            out[slot, np.arange(len(clause)) - first] = atom
        return out

    @staticmethod
    def _word_plan(pos, neg):
        q = pos.shape[0]
        mask = pos | neg
        plan = []
        for k in range(pos.shape[1]):
            col = mask[:, k]
            nz = np.flatnonzero(col)
            if len(nz) == 0:
                continue
            if len(nz) == q:
                plan.append((k, None, col.copy(), pos[:, k].copy()))
            else:
                plan.append((k, nz, col[nz], pos[nz, k]))
        return plan

    def sat(self, states: np.ndarray) -> np.ndarray:
        """``bool (n, q)``: clause ``j`` holds in state ``i``."""
        n = states.shape[0]
        if self.dense_mask is not None and n * self.q * self.words <= self._DENSE_MAX:
            if self.words == 1:
                ok = (states[:, :1] & self.dense_mask[:, 0]) == self.dense_pos[:, 0]
            else:
                ok = ((states[:, None, :] & self.dense_mask) == self.dense_pos).all(axis=2)
        elif self.few is not None:
            mask, want = self.few
            ok = np.empty((n, self.q), dtype=bool)
            step = max(1, self._GATHER_BUDGET // (self.q * self.words))
            for i in range(0, n, step):
                ok[i:i + step] = ((states[i:i + step, None, :] & mask) == want).all(axis=2)
        elif self.buckets is None:
            bad = np.zeros((n, self.q), dtype=np.uint64)
            for k, idx, m, p in self.plan:
                sw = states[:, k:k + 1]
                if idx is None:
                    bad |= (sw & m) ^ p
                else:
                    bad[:, idx] |= (sw & m) ^ p
            ok = bad == 0
        else:
            bits = np.unpackbits(np.ascontiguousarray(states).view(np.uint8), axis=1, bitorder="little")
            bits = np.concatenate([bits, np.ones((n, 1), np.uint8), np.zeros((n, 1), np.uint8)], axis=1)
            bits = bits.view(bool)
            ok = np.empty((n, self.q), dtype=bool)
            for rows, pids, nids in self.buckets:
                step = max(1, self._GATHER_BUDGET // max(1, pids.size))
                for i in range(0, n, step):
                    b = bits[i:i + step]
                    ok[i:i + step, rows] = b[:, pids].all(axis=2) & ~b[:, nids].any(axis=2)
        if self.never is not None:
            ok &= ~self.never
        return ok


def clause_sat(states: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> np.ndarray:
    """``bool (n, q)``: clause ``j`` holds in state ``i`` (unprepared, for one-off use)."""
    return ClauseSet(pos, neg).sat(states)


class DNFBlock:
    """Several DNFs packed together: clause arrays and the first clause of each DNF
    (every DNF has at least one clause).

    ``pos``/``neg`` are ``uint64 (clauses, words)``; ``starts`` holds the index of each
    DNF's first clause; ``single`` is true when every DNF has exactly one clause (no
    reduction needed); ``clauses`` is the prepared :class:`ClauseSet`, built on first
    use. The grounder builds blocks (:mod:`popddl.ground.compile`) from sparse rows
    (:class:`popddl.model.masks.MaskRows`): ``pos``/``neg`` are then densified on first
    access, and the kernels (:meth:`eval`, :meth:`sub`) never need them dense when the
    state is wide. Dense arrays are accepted too."""

    __slots__ = ("_neg", "_pos", "clauses", "single", "sp_neg", "sp_pos", "starts")

    def __init__(self, pos, neg, starts, single: bool, clauses: ClauseSet | None = None):
        self.sp_pos = as_mask_rows(pos)
        self.sp_neg = as_mask_rows(neg)
        self._pos = pos if isinstance(pos, np.ndarray) else None
        self._neg = neg if isinstance(neg, np.ndarray) else None
        self.starts = np.asarray(starts, dtype=np.int64)
        self.single = bool(single)
        self.clauses = clauses

    @property
    def pos(self) -> np.ndarray:
        if self._pos is None:
            self._pos = self.sp_pos.dense()
        return self._pos

    @property
    def neg(self) -> np.ndarray:
        if self._neg is None:
            self._neg = self.sp_neg.dense()
        return self._neg

    @property
    def n_clauses(self) -> int:
        return self.sp_pos.rows

    @property
    def words(self) -> int:
        return self.sp_pos.words

    def clause_range(self, a: int, b: int) -> ClauseSet:
        """The prepared clauses ``a:b`` (without densifying the block)."""
        if self._pos is not None and self._neg is not None:
            return ClauseSet(self._pos[a:b], self._neg[a:b])
        return ClauseSet(self.sp_pos.slice(a, b), self.sp_neg.slice(a, b))

    def take(self, clause_ids, starts, single: bool) -> DNFBlock:
        """A block of the clauses ``clause_ids`` grouped by ``starts``."""
        if self._pos is not None and self._neg is not None:
            return DNFBlock(self._pos[clause_ids], self._neg[clause_ids], starts, single)
        return DNFBlock(self.sp_pos.take(clause_ids), self.sp_neg.take(clause_ids), starts, single)

    def eval(self, states: np.ndarray) -> np.ndarray:
        """``bool (n, groups)``: some clause of each DNF holds."""
        if self.clauses is None:
            self.clauses = ClauseSet(self._pos if self._pos is not None else self.sp_pos,
                                     self._neg if self._neg is not None else self.sp_neg)
        sat = self.clauses.sat(states)
        if self.single:
            return sat
        return np.logical_or.reduceat(sat, self.starts, axis=1)
