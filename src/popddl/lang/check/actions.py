"""Actions and observation rules: each schema's parameters, precondition or condition,
effect or distribution, walked with the formulas room.

Codes: C010 (duplicate action or rule), C014 (an observation model in a PPDDL domain),
C018 (``:last-action`` names no action); the outcome and rule contradictions (C040, C050)
are decided in :mod:`popddl.lang.check.conflicts`.
"""

from __future__ import annotations

from popddl.lang.check.base import CheckerBase
from popddl.lang.check.conflicts import _ObservationConflicts


class ActionChecks(CheckerBase):
    """Action schemas and observation rules (C010, C014, C018)."""

    # -- actions and observation rules

    def actions_(self) -> None:
        for a in self.domain.actions:
            crumbs = (self.dcrumb, f"action '{a.name}'")
            if a.name in self.actions:
                self.err("C010", f"action '{a.name}' is declared twice", a.span, crumbs)
            self.actions[a.name] = a
            scope = self.params(a.parameters, a.span, (*crumbs, "parameters"))
            used: set[str] = set()
            if a.precondition is not None:
                self.cond(a.precondition, scope, used, a.span, (*crumbs, "precondition"))
            if a.effect is not None:
                self.effect(a.effect, scope, used, a.span, (*crumbs, "effect"), "effect")
                self.outcome_conflicts(a.effect, a.span, (*crumbs, "effect"), f"action '{a.name}'")
            self.unused(a.parameters, used, a.span, (*crumbs, "parameters"))

    def observations_(self) -> None:
        seen = set()
        for r in self.domain.observations:
            crumbs = (self.dcrumb, f"observation '{r.name}'")
            if r.name in seen:
                self.err("C010", f"observation rule '{r.name}' is declared twice", r.span, crumbs)
            seen.add(r.name)
            if r.last_action not in (None, "init") and r.last_action not in self.actions:
                self.err(
                    "C018",
                    f":last-action names '{r.last_action}', which is not an action",
                    r.span,
                    (*crumbs, "last-action"),
                    expected="an action name or init",
                    found=f"'{r.last_action}'",
                )
            scope = self.params(r.parameters, r.span, (*crumbs, "parameters"))
            used: set[str] = set()
            if r.condition is not None:
                self.cond(r.condition, scope, used, r.span, (*crumbs, "condition"))
            if r.distribution is not None:
                self.effect(
                    r.distribution, scope, used, r.span, (*crumbs, "distribution"), "distribution"
                )
                self.outcome_conflicts(
                    r.distribution,
                    r.span,
                    (*crumbs, "distribution"),
                    f"observation rule '{r.name}'",
                )
            self.unused(r.parameters, used, r.span, (*crumbs, "parameters"))
        if self.dialect == "ppddl" and (self.domain.observables or self.domain.observations):
            self.warn(
                "C014",
                "a PPDDL domain has no observation model; :observables and "
                ":observation are PO-PDDL",
                self.domain.span,
                (self.dcrumb,),
            )
        _ObservationConflicts(self).run()

