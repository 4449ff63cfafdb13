"""Probabilities: the weights of a ``probabilistic`` and single probabilities of beliefs.

PO-PDDL normalizes the weights of a ``probabilistic`` (a sum far from 1 is a warning, and a
sum well below 1 hints at a PPDDL file); PPDDL does not (a sum above 1 is an error, the rest
is the "no change" branch). Codes: C020 (negative), C021 (above 1), C022 (sum far from 1),
C023 (no positive weight), C024 (hint: the file may be PPDDL).
"""

from __future__ import annotations

from popddl.lang import ast
from popddl.lang.check.base import TOLERANCE, WELL_BELOW, CheckerBase


class ProbabilityChecks(CheckerBase):
    """Weights and probabilities (C020-C024)."""

    def weights(self, p: ast.Probabilistic, span, crumbs, *, ppddl_hint=True) -> None:
        ppddl = self.dialect == "ppddl"
        total = 0.0
        for b in p.branches:
            bs = b.span or span
            if b.weight < 0:
                self.err(
                    "C020",
                    f"negative probability {b.weight!r}",
                    bs,
                    crumbs,
                    expected="a weight >= 0",
                    found=repr(b.weight),
                )
            elif b.weight > 1 + TOLERANCE:
                (self.err if ppddl else self.warn)(
                    "C021",
                    f"probability {b.weight!r} above 1",
                    bs,
                    crumbs,
                    expected="a weight in [0, 1]",
                    found=repr(b.weight),
                )
            total += b.weight
        if ppddl:
            if total > 1 + TOLERANCE:
                self.err(
                    "C022",
                    f"probabilities sum to {total:.6g} > 1 (PPDDL does not normalize)",
                    span,
                    crumbs,
                    expected="a sum <= 1",
                    found=f"{total:.6g}",
                )
            return
        if not p.branches or all(b.weight <= 0 for b in p.branches):
            self.err("C023", "a probabilistic needs at least one positive weight", span, crumbs)
            return
        if abs(total - 1) > TOLERANCE:
            self.warn(
                "C022",
                f"weights sum to {total:.6g}, not 1; PO-PDDL normalizes them",
                span,
                crumbs,
                expected="a sum of 1",
                found=f"{total:.6g}",
            )
            if total < WELL_BELOW and ppddl_hint:
                self.hint(
                    "C024",
                    "a sum well below 1 is PPDDL's residual 'no change' branch; "
                    "if this file is PPDDL, use --dialect ppddl (or the :rewards requirement)",
                    span,
                    crumbs,
                )

    def probability(self, p: float, span, crumbs) -> None:
        if p < 0:
            self.err(
                "C020",
                f"negative probability {p!r}",
                span,
                crumbs,
                expected="a probability in [0, 1]",
                found=repr(p),
            )
        elif p > 1 + TOLERANCE:
            self.err(
                "C021",
                f"probability {p!r} above 1",
                span,
                crumbs,
                expected="a probability in [0, 1]",
                found=repr(p),
            )

