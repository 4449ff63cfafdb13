"""The compiled initial belief: an exact factored distribution over packed states.

Certain bits, then independent factors, each a table of rows (partial states over the
factor's atoms) with their probabilities. The grounder builds one from ``:init-belief``
(the planner's b0) and one from ``:init`` (the simulator's true state). Sampling,
enumeration, and the probability of given states.
"""

from __future__ import annotations

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError


class CompiledBelief:
    """An exact factored distribution: certain bits, then independent factors of rows."""

    def __init__(self, state_words: int, certain: np.ndarray, factors: list, spans: list | None = None):
        self.state_words = state_words
        self.certain = certain  # (W,)
        # each factor: (rows (r, W) uint64, probs (r,), kind)
        self.factors = factors
        self.spans = spans or [None] * len(factors)

    def support_size(self) -> int:
        size = 1
        for rows, _, _ in self.factors:
            size *= rows.shape[0]
        return size

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        out = np.tile(self.certain, (n, 1))
        for rows, probs, _ in self.factors:
            cum = np.cumsum(probs)
            cum[-1] = 1.0
            idx = np.minimum(np.searchsorted(cum, rng.random(n), side="right"), len(probs) - 1)
            out |= rows[idx]
        return out

    def enumerate(self, limit: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
        size = self.support_size()
        if size > limit:
            raise PopddlError(Diagnostic(
                "error", "G030", "initial belief support too large to enumerate",
                expected=f"at most {limit} states", found=f"{size} states"))
        states = self.certain[None, :].copy()
        probs = np.ones(1)
        for rows, p, _ in self.factors:
            states = (states[:, None, :] | rows[None, :, :]).reshape(-1, self.state_words)
            probs = (probs[:, None] * p[None, :]).reshape(-1)
        return states, probs

    def probability(self, states: np.ndarray) -> np.ndarray:
        """b0(s) for each state (0 outside the support)."""
        states = np.asarray(states, dtype=np.uint64).reshape(-1, self.state_words)
        scope_all = np.zeros(self.state_words, dtype=np.uint64)
        p = np.ones(states.shape[0])
        for rows, probs, _ in self.factors:
            scope = np.bitwise_or.reduce(rows, axis=0) if rows.shape[0] else np.zeros_like(scope_all)
            scope_all |= scope
            part = states & scope
            match = (part[:, None, :] == rows[None, :, :]).all(axis=2)
            p *= match @ probs
        rest = states & ~scope_all
        p *= (rest == self.certain & ~scope_all).all(axis=1)
        return p
