"""Exact belief over an enumerated support: b'(s') ∝ Z(o|s',a) Σ_s T(s'|s,a) b(s)."""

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

PRUNE = 1e-15  # probabilities below this (relative) are dropped after an update


class ExactBelief:
    """States ``uint64 (n, words)`` (distinct rows) and probabilities ``float64 (n,)``.

    Updates return a new belief; ``recovery`` is set when the evidence had zero likelihood
    and the update fell back (see :class:`popddl.belief.common.Recovery`).
    """

    __slots__ = ("probs", "recovery", "states")

    def __init__(self, states: np.ndarray, probs: np.ndarray, recovery: Recovery | None = None):
        self.states = np.ascontiguousarray(states, dtype=np.uint64)
        self.probs = np.asarray(probs, dtype=np.float64)
        self.recovery = recovery

    @classmethod
    def initial(cls, model, limit: int = 1_000_000) -> ExactBelief:
        states, probs = model.initial_belief().enumerate(limit)
        merged, weights = merge_duplicates(states, probs)
        return cls(merged, weights / weights.sum())

    def __len__(self) -> int:
        return len(self.probs)

    # ---------------------------------------------------------------------------------
    def predict(self, model, action: int, outcome: int | None = None) -> ExactBelief:
        """Σ_s T(s'|s,a) b(s), optionally only through outcome column ``outcome`` of
        ``successors`` (unnormalized if an outcome is given; see :meth:`update`)."""
        if action == INIT:
            return ExactBelief(self.states, self.probs)
        nxt, probs, _ = model.successors(self.states, action)
        weights = probs * self.probs[:, None]
        if outcome is not None:
            keep = np.zeros_like(weights, dtype=bool)
            if 0 <= outcome < weights.shape[1]:
                keep[:, outcome] = True
            weights = np.where(keep, weights, 0.0)
        flat_states = nxt.reshape(-1, nxt.shape[-1])
        flat_w = weights.reshape(-1)
        pos = flat_w > 0
        states, w = merge_duplicates(flat_states[pos], flat_w[pos])
        return ExactBelief(states, w)

    def _weighted(self, model, action: int, observation: int | None, must_set, must_clear):
        w = self.probs.copy()
        if observation is not None:
            w *= model.observation_likelihood(self.states, action, observation)
        if must_set is not None or must_clear is not None:
            w *= fact_filter(self.states, must_set, must_clear)
        return w

    def update(self, model, action: int, observation: int | None,
               rng: np.random.Generator | None = None, *, outcome: int | None = None,
               must_set=None, must_clear=None, on_zero: str = "recover",
               step: str | None = None) -> ExactBelief:
        """Bayes filter for ``action`` then ``observation`` (``None``: no observation).
        ``rng`` is accepted and unused, so exact and particle beliefs share one signature.

        ``outcome`` conditions on the realized outcome id of the action (column of
        ``successors``); ``must_set`` / ``must_clear`` are bit masks of facts seen for
        certain in the successor. With zero total likelihood: ``on_zero="raise"`` raises
        :class:`ZeroLikelihoodError`; ``"recover"`` uses the initial belief pushed through
        ``action`` and restricted to the evidence, else the predicted belief.
        """
        check_on_zero(on_zero)
        predicted = self.predict(model, action, outcome)
        w = predicted._weighted(model, action, observation, must_set, must_clear)
        total = w.sum()
        if total > 0:
            return _normalized(predicted.states, w)
        what = evidence_text(model, action, observation, outcome, must_set, must_clear)
        if on_zero == "raise":
            raise ZeroLikelihoodError(what, step)
        prior = ExactBelief.initial(model).predict(model, action)
        w = prior._weighted(model, action, observation, must_set, must_clear)
        if w.sum() > 0:
            b = _normalized(prior.states, w)
            b.recovery = Recovery("prior", f"{what} has zero likelihood under the belief; "
                                  "restarted from the initial belief restricted to it")
            return b
        fallback = self.predict(model, action)
        b = _normalized(fallback.states, fallback.probs)
        b.recovery = Recovery("predicted", f"{what} has zero likelihood even under the "
                              "initial belief; ignored it (predicted belief)")
        return b

    def condition_facts(self, must_set=None, must_clear=None, *, on_zero: str = "recover",
                        step: str | None = None) -> ExactBelief:
        """Keep the states consistent with facts seen for certain (no action)."""
        check_on_zero(on_zero)
        w = self.probs * fact_filter(self.states, must_set, must_clear)
        if w.sum() > 0:
            return _normalized(self.states, w)
        if on_zero == "raise":
            raise ZeroLikelihoodError("facts seen for certain", step)
        return ExactBelief(self.states, self.probs,
                           Recovery("predicted", "facts seen for certain contradict the "
                                    "belief; kept the belief unchanged"))

    # ---------------------------------------------------------------------------------
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.states[rng.choice(len(self.probs), size=n, p=self.probs)]

    def probability(self, states: np.ndarray) -> np.ndarray:
        """b(s) for each row of ``states`` (0 outside the support)."""
        out = np.zeros(len(states))
        index = {row.tobytes(): i for i, row in enumerate(self.states)}
        for j, row in enumerate(np.asarray(states, dtype=np.uint64)):
            i = index.get(row.tobytes())
            if i is not None:
                out[j] = self.probs[i]
        return out

    def summary(self, model=None, top: int = 3) -> str:
        order = np.argsort(-self.probs, kind="stable")[:top]
        describe = getattr(model, "describe_state", None)
        parts = []
        for i in order:
            name = describe(self.states[i]) if describe else str(self.states[i].tolist())
            parts.append(f"{self.probs[i]:.3f} {name}")
        more = f" (+{len(self) - top} more)" if len(self) > top else ""
        return "; ".join(parts) + more


def _normalized(states: np.ndarray, w: np.ndarray) -> ExactBelief:
    total = w.sum()
    keep = w > PRUNE * total
    return ExactBelief(states[keep], w[keep] / w[keep].sum())
