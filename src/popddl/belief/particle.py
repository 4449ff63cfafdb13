"""Particle belief: packed states and weights, stepped with seeded streams."""

from __future__ import annotations

import numpy as np

from popddl.belief.common import (
    Recovery,
    ZeroLikelihoodError,
    check_on_zero,
    evidence_text,
    fact_filter,
    merge_duplicates,
)
from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds


class ParticleBelief:
    """``states uint64 (n, words)`` and normalized ``weights float64 (n,)``.

    Updates step every particle with one fresh seed each (from the caller's Generator),
    weight by ``Z(o|s',a)`` and resample systematically when the effective sample size
    falls below ``resample_threshold * n``.
    """

    __slots__ = ("recovery", "states", "weights")

    def __init__(self, states: np.ndarray, weights: np.ndarray | None = None,
                 recovery: Recovery | None = None):
        self.states = np.ascontiguousarray(states, dtype=np.uint64)
        n = len(self.states)
        self.weights = (np.full(n, 1.0 / n) if weights is None
                        else np.asarray(weights, dtype=np.float64))
        self.recovery = recovery

    @classmethod
    def initial(cls, model, n: int, rng: np.random.Generator) -> ParticleBelief:
        return cls(model.initial_belief().sample(n, rng))

    def __len__(self) -> int:
        return len(self.weights)

    def ess(self) -> float:
        return float(1.0 / np.sum(self.weights ** 2))

    def _propagate(self, model, states, action, rng, outcome):
        if action == INIT:
            return states.copy(), np.ones(len(states), dtype=bool)
        batch = model.step(states, action, draw_seeds(rng, len(states)))
        ok = np.ones(len(states), dtype=bool) if outcome is None else batch.outcomes == outcome
        return batch.next_states, ok

    def update(self, model, action: int, observation: int | None, rng: np.random.Generator, *,
               outcome: int | None = None, must_set=None, must_clear=None,
               on_zero: str = "recover", resample_threshold: float = 0.5,
               step: str | None = None) -> ParticleBelief:
        """Same evidence and recovery rules as :meth:`ExactBelief.update`; recovery draws
        ``n`` fresh particles from the initial belief and pushes them through ``action``."""
        check_on_zero(on_zero)
        nxt, ok = self._propagate(model, self.states, action, rng, outcome)
        w = self.weights * ok * _evidence(model, nxt, action, observation, must_set, must_clear)
        recovery = None
        if not w.sum() > 0:
            what = evidence_text(model, action, observation, outcome, must_set, must_clear)
            if on_zero == "raise":
                raise ZeroLikelihoodError(what, step)
            fresh = model.initial_belief().sample(len(self), rng)
            nxt2, ok2 = self._propagate(model, fresh, action, rng, outcome)
            w2 = ok2 * _evidence(model, nxt2, action, observation, must_set, must_clear)
            if w2.sum() > 0:
                nxt, w = nxt2, w2
                recovery = Recovery("prior", f"{what} has zero likelihood under the belief; "
                                    "reinvigorated from the initial belief restricted to it")
            else:
                w = self.weights.copy()
                recovery = Recovery("predicted", f"{what} has zero likelihood even under the "
                                    "initial belief; ignored it (predicted belief)")
        b = ParticleBelief(nxt, w / w.sum(), recovery)
        if b.ess() < resample_threshold * len(b):
            b = b.resample(rng)
        return b

    def condition_facts(self, must_set=None, must_clear=None, *, on_zero: str = "recover",
                        step: str | None = None) -> ParticleBelief:
        check_on_zero(on_zero)
        w = self.weights * fact_filter(self.states, must_set, must_clear)
        if w.sum() > 0:
            return ParticleBelief(self.states, w / w.sum())
        if on_zero == "raise":
            raise ZeroLikelihoodError("facts seen for certain", step)
        return ParticleBelief(self.states, self.weights,
                              Recovery("predicted", "facts seen for certain contradict every "
                                       "particle; kept the belief unchanged"))

    def resample(self, rng: np.random.Generator, n: int | None = None) -> ParticleBelief:
        """Systematic resampling (one uniform from ``rng``), equal weights after."""
        n = len(self) if n is None else n
        positions = (rng.random() + np.arange(n)) / n
        cdf = np.cumsum(self.weights)
        cdf[-1] = 1.0
        idx = np.searchsorted(cdf, positions, side="right")
        return ParticleBelief(self.states[np.minimum(idx, len(cdf) - 1)], None, self.recovery)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.states[rng.choice(len(self.weights), size=n, p=self.weights)]

    def distribution(self) -> tuple[np.ndarray, np.ndarray]:
        """Distinct states and their total weights."""
        return merge_duplicates(self.states, self.weights)

    def summary(self, model=None, top: int = 3) -> str:
        from popddl.belief.exact import ExactBelief

        states, w = self.distribution()
        return ExactBelief(states, w).summary(model, top) + f" [{len(self)} particles]"


def _evidence(model, states, action, observation, must_set, must_clear) -> np.ndarray:
    w = np.ones(len(states))
    if observation is not None:
        w *= model.observation_likelihood(states, action, observation)
    if must_set is not None or must_clear is not None:
        w *= fact_filter(states, must_set, must_clear)
    return w
