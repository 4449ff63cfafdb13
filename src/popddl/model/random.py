"""Counter-based random numbers: a uint64 seed gives a reproducible stream of uniforms.

DESPOT fixes one random stream per (scenario, depth). Creating a ``numpy.random.Generator``
for each would cost more than the search itself, so a solver draws the seeds once per
decision from its seeded Generator and models expand each seed with SplitMix64, which is
vectorized over the batch. Every draw therefore still traces back to an explicit Generator.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_SCALE = 1.0 / float(1 << 53)


def mix64(x: np.ndarray) -> np.ndarray:
    """The SplitMix64 finalizer, elementwise on a uint64 array."""
    with np.errstate(over="ignore"):
        z = x.astype(np.uint64, copy=True)
        z ^= z >> _S30
        z *= _M1
        z ^= z >> _S27
        z *= _M2
        z ^= z >> _S31
    return z


def uniforms(seeds: np.ndarray, count: int, offset: int = 0) -> np.ndarray:
    """``float64 (n, count)`` uniforms in [0, 1): column ``j`` is draw ``offset + j`` of each seed."""
    seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1, 1)
    with np.errstate(over="ignore"):
        counters = (np.arange(offset + 1, offset + count + 1, dtype=np.uint64) * _GOLDEN)[None, :]
        bits = mix64(seeds + counters)
    return (bits >> _S11).astype(np.float64) * _SCALE


def draw_seeds(rng: np.random.Generator, shape) -> np.ndarray:
    """Fresh uint64 seeds from an explicit Generator."""
    return rng.integers(0, np.iinfo(np.uint64).max, size=shape, dtype=np.uint64, endpoint=True)
