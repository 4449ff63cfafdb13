"""What exact and particle beliefs share: zero-likelihood reporting, the evidence in words,
fact masks, merging."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.model.protocol import INIT

ON_ZERO = ("recover", "raise")


class ZeroLikelihoodError(PopddlError):
    """The evidence (an observation, an outcome or facts seen for certain) has probability
    zero under the whole belief. Raised only with ``on_zero="raise"``."""

    def __init__(self, what: str, step: str | None = None):
        super().__init__(Diagnostic(
            "error", "R101", f"{what} has zero likelihood under the current belief",
            breadcrumb=(step,) if step else (),
            expected="evidence with positive probability under the belief",
            found=what))
        self.what = what


@dataclass(frozen=True)
class Recovery:
    """How an update recovered from zero-likelihood evidence (``None`` on a normal update).

    ``method`` is ``"prior"`` (the initial belief pushed through the last action and
    restricted to the evidence) or ``"predicted"`` (the evidence was ignored: the predicted
    belief after the action). ``message`` is the warning the runner prints.
    """

    method: str
    message: str


def fact_filter(states: np.ndarray, must_set: np.ndarray | None,
                must_clear: np.ndarray | None) -> np.ndarray:
    """``bool (n,)``: rows with every bit of ``must_set`` set and every bit of ``must_clear`` clear."""
    keep = np.ones(len(states), dtype=bool)
    if must_set is not None:
        m = np.asarray(must_set, dtype=np.uint64).reshape(1, -1)
        keep &= np.all((states & m) == m, axis=1)
    if must_clear is not None:
        m = np.asarray(must_clear, dtype=np.uint64).reshape(1, -1)
        keep &= np.all((states & m) == 0, axis=1)
    return keep


def merge_duplicates(states: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum the weights of equal state rows (rows come back sorted)."""
    if len(states) == 0:
        return states, weights
    if states.shape[1] == 1:
        keys, inverse = np.unique(states[:, 0], return_inverse=True)
        merged = keys.reshape(-1, 1)
    else:
        merged, inverse = np.unique(states, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return merged, np.bincount(inverse, weights=weights, minlength=len(merged))


def check_on_zero(on_zero: str) -> None:
    if on_zero not in ON_ZERO:
        raise ValueError(f"on_zero must be one of {ON_ZERO}, not {on_zero!r}")


def evidence_text(model, action, observation, outcome, must_set, must_clear) -> str:
    """The evidence of one update in words (for the zero-likelihood message and the
    recovery record): the observation and the action it followed, the outcome, facts."""
    parts = []
    if observation is not None:
        name = model.observation_name(observation) if hasattr(model, "observation_name") else ""
        after = "init" if action == INIT else model.action_name(action)
        parts.append(f"observation {observation} ({name}) after {after}")
    if outcome is not None:
        parts.append(f"outcome {outcome}")
    if must_set is not None or must_clear is not None:
        parts.append("facts seen for certain")
    return " with ".join(parts) or "evidence"
