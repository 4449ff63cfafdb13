"""Learning options, including the ablation hooks used by the bench."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from popddl.learn.lifting import DEFAULT_CATEGORY_NOUNS

Encoding = Literal["last-action", "marker"]


@dataclass(frozen=True)
class LearnOptions:
    backend: str = "offline"
    observation_encoding: Encoding = "last-action"
    # Stage 6: a predicate gets an observable when at least ``min_contradictions`` of its
    # known visual readings contradict the reconstructed state and they are at least
    # ``observability_threshold`` of its readings (so a rare glitch does not count).
    observability_threshold: float = 0.01
    min_contradictions: int = 2
    # Stage 4: mode probabilities are posterior means under an empirical-Bayes Beta prior on
    # failure ("posterior"), or the paper's empirical frequencies ("frequency"). Whether a
    # rare effect is a mode of its own is a likelihood-ratio test (docs/learning.md).
    estimate: Literal["posterior", "frequency"] = "posterior"
    # Stage 7: a rule is learned for a (operator, predicate, pattern) only when the
    # pattern's facts have a known visual reading in at least this fraction of the steps.
    known_fraction: float = 0.9
    # Stage 7 (and the stage-4 mode test): observation likelihoods are estimated from the
    # readings whose truth other evidence establishes (a look, a precondition of a later
    # success); False gives the old estimate from every reading (for comparison).
    verified_readings: bool = True
    # Ablations (paper, section 6.4) and the UniDomain*-style baseline.
    open_pass: bool = False
    no_active_obs: bool = False
    deterministic: bool = False
    domain_name: str | None = None
    category_nouns: tuple[str, ...] = field(default=DEFAULT_CATEGORY_NOUNS)

    def __post_init__(self) -> None:
        # a NaN or out-of-range setting would silently change which predicates are hidden
        # or which rules are learned (NaN compares false everywhere), so refuse it here
        from popddl.learn.data import learn_error

        for name in ("observability_threshold", "known_fraction"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
                raise learn_error(
                    "L002",
                    f"learning option {name} out of range",
                    expected="a number from 0 to 1",
                    found=repr(value),
                )
        if (
            isinstance(self.min_contradictions, bool)
            or not isinstance(self.min_contradictions, int)
            or self.min_contradictions < 0
        ):
            raise learn_error(
                "L002",
                "learning option min_contradictions out of range",
                expected="a whole number >= 0",
                found=repr(self.min_contradictions),
            )
        if self.estimate not in ("posterior", "frequency"):
            raise learn_error(
                "L002",
                "unknown probability estimate",
                expected="posterior or frequency",
                found=repr(self.estimate),
            )
        if self.observation_encoding not in ("last-action", "marker"):
            raise learn_error(
                "L002",
                "unknown observation encoding",
                expected="last-action or marker",
                found=repr(self.observation_encoding),
            )

    def to_json(self) -> dict:
        return {
            "backend": self.backend,
            "observation_encoding": self.observation_encoding,
            "observability_threshold": self.observability_threshold,
            "min_contradictions": self.min_contradictions,
            "estimate": self.estimate,
            "known_fraction": self.known_fraction,
            "open_pass": self.open_pass,
            "no_active_obs": self.no_active_obs,
            "deterministic": self.deterministic,
            "domain_name": self.domain_name,
        }
