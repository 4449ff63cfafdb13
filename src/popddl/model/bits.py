"""Packed words and seeded draws: the low-level layout every compiled-model kernel uses.

A state (or an observation mask) is a row of ``uint64`` words; bit ``i`` of the row is atom
(observable) ``i``, in word ``i >> 6``. The helpers here convert between id lists, rows and
Python integers. ``pair_uniforms`` is the counter-based SplitMix64 draw of
:mod:`popddl.model.random` for scattered (seed, draw) pairs: ``step`` and ``observe`` pick
outcomes and observation branches with it, reproducibly per scenario seed.
"""

from __future__ import annotations

import numpy as np

_U1 = np.uint64(1)
# SplitMix64 constants, as in popddl.model.random (a test checks the draws agree)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_SCALE = 1.0 / float(1 << 53)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer on a uint64 array (array arithmetic wraps without warnings)."""
    z = z ^ (z >> np.uint64(30))
    z = z * _M1
    z = z ^ (z >> np.uint64(27))
    z = z * _M2
    return z ^ (z >> np.uint64(31))


def pair_uniforms(seeds: np.ndarray, draws: np.ndarray) -> np.ndarray:
    """Draw ``draws[i]`` of seed ``seeds[i]``: the value ``uniforms(seeds, ...)`` puts in
    that column, computed for scattered (seed, draw) pairs only (tests check they agree)."""
    # array arithmetic on uint64 wraps silently (only numpy scalars warn)
    counters = (np.asarray(draws, dtype=np.uint64) + _U1) * _GOLDEN
    bits = _mix(np.asarray(seeds, dtype=np.uint64) + counters)
    return (bits >> np.uint64(11)).astype(np.float64) * _SCALE


def ids_to_words(ids, words: int) -> np.ndarray:
    out = np.zeros(words, dtype=np.uint64)
    for i in ids:
        out[i >> 6] |= _U1 << np.uint64(i & 63)
    return out


def words_to_int(row: np.ndarray) -> int:
    return int.from_bytes(np.ascontiguousarray(row, dtype="<u8").tobytes(), "little")


def int_to_words(x: int, words: int) -> np.ndarray:
    return np.frombuffer(x.to_bytes(8 * words, "little"), dtype="<u8").astype(np.uint64)
