"""Sparse rows of ``uint64`` bit masks: what the compiler builds, densified only on demand.

A ground action's precondition clause, add mask or delete mask mentions a handful of
atoms, yet its dense row is ``state_words`` words wide. On a model with 100,000 ground
actions and 50,000 fluent atoms (787 words) every dense mask table is 600-800 MB, so the
compiler keeps each table as :class:`MaskRows` (CSR over words: per row, its nonzero words
and their bits) and the model's numpy kernels read that form. The dense
``(rows, words)`` array, with the layout and dtype it always had, is built the first time
someone asks for it (``dense()``; the model's public attributes ``out_add``, ``pos``, ...
call it) and then kept.
"""

from __future__ import annotations

import itertools

import numpy as np

_U1 = np.uint64(1)


class MaskRows:
    """``rows`` bit masks of ``words`` words each, stored as their nonzero words.

    ``indptr[r]:indptr[r+1]`` index the entries of row ``r`` in ``word`` (word index, sorted
    within the row) and ``bits`` (that word's value, never 0)."""

    __slots__ = ("_dense", "bits", "indptr", "word", "words")

    def __init__(self, indptr: np.ndarray, word: np.ndarray, bits: np.ndarray, words: int):
        self.indptr = np.asarray(indptr, dtype=np.int64)
        self.word = np.asarray(word, dtype=np.int64)
        self.bits = np.asarray(bits, dtype=np.uint64)
        self.words = int(words)
        self._dense = None

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_id_lists(cls, id_lists, words: int) -> MaskRows:
        """One row per list of set bit ids (duplicates allowed)."""
        n = len(id_lists)
        lens = np.fromiter((len(x) for x in id_lists), dtype=np.int64, count=n)
        total = int(lens.sum())
        if total == 0:
            return cls(np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros(0, np.uint64),
                       words)
        ids = np.fromiter(itertools.chain.from_iterable(id_lists), dtype=np.int64, count=total)
        rows = np.repeat(np.arange(n, dtype=np.int64), lens)
        return cls.from_pairs(rows, ids, n, words)

    @classmethod
    def from_pairs(cls, rows: np.ndarray, ids: np.ndarray, n: int, words: int) -> MaskRows:
        """Row ``rows[i]`` has bit ``ids[i]`` set (any order, duplicates allowed)."""
        rows = np.asarray(rows, dtype=np.int64)
        ids = np.asarray(ids, dtype=np.int64)
        if len(ids) and (ids.min() < 0 or ids.max() >= 64 * words):
            raise ValueError(f"bit id out of range for {words} words")
        cell = rows * words + (ids >> 6)
        bits = np.left_shift(_U1, (ids & 63).astype(np.uint64))
        # OR the bits of each (row, word) cell: sort by cell (the compiler's id lists are
        # sorted already, and then the sort is skipped), reduce each run
        if len(cell) > 1 and not (cell[1:] >= cell[:-1]).all():
            order = np.argsort(cell, kind="stable")
            cell, bits = cell[order], bits[order]
        if len(cell):
            first = np.flatnonzero(np.concatenate(([True], cell[1:] != cell[:-1])))
            val = np.bitwise_or.reduceat(bits, first)
            cell = cell[first]
        else:
            val = bits
        r = cell // words
        indptr = np.searchsorted(r, np.arange(n + 1, dtype=np.int64)).astype(np.int64)
        return cls(indptr, cell - r * words, val, words)

    @classmethod
    def from_dense(cls, dense: np.ndarray) -> MaskRows:
        d = np.asarray(dense, dtype=np.uint64)
        if d.ndim != 2:
            raise ValueError("expected a (rows, words) array")
        r, w = np.nonzero(d)
        out = cls(np.searchsorted(r, np.arange(d.shape[0] + 1)), w, d[r, w], d.shape[1])
        out._dense = d
        return out

    # ------------------------------------------------------------------ reading

    @property
    def rows(self) -> int:
        return len(self.indptr) - 1

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.words)

    def __len__(self) -> int:
        return self.rows

    def entry_rows(self) -> np.ndarray:
        """The row of every stored entry."""
        return np.repeat(np.arange(self.rows, dtype=np.int64), np.diff(self.indptr))

    def dense(self) -> np.ndarray:
        """The ``uint64 (rows, words)`` array (built once, then kept)."""
        if self._dense is None:
            out = np.zeros((self.rows, self.words), dtype=np.uint64)
            out[self.entry_rows(), self.word] = self.bits
            self._dense = out
        return self._dense

    def take_dense(self, idx) -> np.ndarray:
        """``dense()[idx]`` without building the whole table."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        if self._dense is not None:
            return self._dense[idx]
        out = np.zeros((len(idx), self.words), dtype=np.uint64)
        start, stop = self.indptr[idx], self.indptr[idx + 1]
        cnt = stop - start
        total = int(cnt.sum())
        if total:
            which = np.repeat(np.arange(len(idx), dtype=np.int64), cnt)
            e = np.repeat(start - np.cumsum(cnt) + cnt, cnt) + np.arange(total, dtype=np.int64)
            out[which, self.word[e]] = self.bits[e]
        return out

    def take(self, idx) -> MaskRows:
        """The rows ``idx`` (in that order) as a new table."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        start, stop = self.indptr[idx], self.indptr[idx + 1]
        cnt = stop - start
        total = int(cnt.sum())
        e = np.repeat(start - np.cumsum(cnt) + cnt, cnt) + np.arange(total, dtype=np.int64)
        indptr = np.concatenate(([0], np.cumsum(cnt))).astype(np.int64)
        return MaskRows(indptr, self.word[e], self.bits[e], self.words)

    def slice(self, a: int, b: int) -> MaskRows:
        """Rows ``a:b``."""
        lo, hi = int(self.indptr[a]), int(self.indptr[b])
        return MaskRows(self.indptr[a:b + 1] - lo, self.word[lo:hi], self.bits[lo:hi], self.words)

    def literals(self) -> tuple[np.ndarray, np.ndarray]:
        """(row, bit id) of every set bit, sorted by row then bit."""
        if len(self.bits) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        unpacked = np.unpackbits(np.ascontiguousarray(self.bits).view(np.uint8).reshape(-1, 8),
                                 axis=1, bitorder="little")
        entry, bit = np.nonzero(unpacked)
        return self.entry_rows()[entry], (self.word[entry] * 64 + bit).astype(np.int64)

    def overlaps(self, other: MaskRows) -> np.ndarray:
        """``bool (rows,)``: row ``r`` of ``self`` and of ``other`` share a set bit."""
        out = np.zeros(self.rows, dtype=bool)
        if len(self.bits) == 0 or len(other.bits) == 0:
            return out
        key_a = self.entry_rows() * self.words + self.word
        key_b = other.entry_rows() * other.words + other.word
        common, ia, ib = np.intersect1d(key_a, key_b, assume_unique=True, return_indices=True)
        hit = (self.bits[ia] & other.bits[ib]) != 0
        out[common[hit] // self.words] = True
        return out

    def or_reduce(self, starts: np.ndarray) -> np.ndarray:
        """Dense OR of the rows of each group ``starts[g]:starts[g+1]`` (the last group
        runs to the end): ``uint64 (groups, words)``."""
        starts = np.asarray(starts, dtype=np.int64)
        out = np.zeros((len(starts), self.words), dtype=np.uint64)
        if len(self.bits) == 0 or len(starts) == 0:
            return out
        group = np.searchsorted(starts, self.entry_rows(), side="right") - 1
        np.bitwise_or.at(out, (group, self.word), self.bits)
        return out


def as_mask_rows(x) -> MaskRows:
    return x if isinstance(x, MaskRows) else MaskRows.from_dense(x)
