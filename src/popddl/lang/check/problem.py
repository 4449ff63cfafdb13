"""The problem: its domain, objects, ``:init``, goal, goal reward and metric.

Codes: C009 (problem names another domain), C010 (object declared twice or shadowing a
constant), C019 (duplicate requirement), C025 (duplicate ``:init`` atom), C026
(probabilistic ``:init`` in PO-PDDL), C027 (``:init-belief`` in PPDDL), C028 (goal reward
without a goal), C029 (PO-PDDL problem without ``:init`` or ``:init-belief``). The
``:init-belief`` itself is checked in :mod:`popddl.lang.check.belief`.
"""

from __future__ import annotations

from popddl.lang import ast
from popddl.lang.check.base import CheckerBase, _key, _show_key, _what


class ProblemChecks(CheckerBase):
    """The problem definition (C009, C010, C019, C025-C029)."""

    # -- problem

    def ground_atom(self, a: ast.Atom, span, crumbs) -> None:
        self.atom(a, {}, set(), span, crumbs, "state")

    def init_item(self, item, crumbs, seen: dict, certain: bool) -> None:
        span = getattr(item, "span", None)
        if isinstance(item, ast.Atom):
            self.ground_atom(item, span, crumbs)
            if certain:
                key = _key(item)
                if key in seen:
                    self.warn("C025", f"{_show_key(key)} is listed twice in :init", span, crumbs)
                seen[key] = span
        elif isinstance(item, ast.Not) and isinstance(item.arg, ast.Atom):
            self.ground_atom(item.arg, span, crumbs)
        elif isinstance(item, ast.AndEffect):
            for x in item.effects:
                self.init_item(x, crumbs, seen, certain)
        elif isinstance(item, ast.Probabilistic):
            self.weights(item, span, crumbs)
            if self.dialect == "po-pddl" and certain:
                self.warn(
                    "C026",
                    "a probabilistic :init is PPDDL; in PO-PDDL :init is the "
                    "true state and uncertainty belongs in :init-belief",
                    span,
                    crumbs,
                )
            for b in item.branches:
                self.init_item(b.effect, crumbs, seen, False)
        elif isinstance(item, ast.FunctionInit):
            self.fluent(item.fluent, span, crumbs)
        else:
            self.err("C014", f"{_what(item)} cannot appear in :init", span, crumbs)

    def problem_(self) -> None:
        p = self.problem
        assert p is not None
        pc = f"problem '{p.name}'"
        if p.domain_name != self.domain.name:
            self.err(
                "C009",
                f"problem '{p.name}' is for domain '{p.domain_name}', not '{self.domain.name}'",
                p.span,
                (pc, "domain"),
                expected=f"(:domain {self.domain.name})",
                found=f"(:domain {p.domain_name})",
            )
        seen_req = set()
        for r in p.requirements:
            if r in seen_req:
                self.hint("C019", f"requirement {r} is listed twice", p.span, (pc, "requirements"))
            seen_req.add(r)
        for o in p.objects:
            c = (pc, "objects")
            if o.name in self.consts:
                what = "a domain constant" if o.name not in self._objects else "declared twice"
                self.err("C010", f"object '{o.name}' is {what}", o.span, c)
            self.need_type(o.type, o.span, c)
            self.consts[o.name] = o.type
            self._objects.add(o.name)
        if p.init is not None:
            seen: dict = {}
            for item in p.init:
                self.init_item(item, (pc, "init"), seen, True)
        if p.init_belief is not None:
            if self.dialect == "ppddl":
                self.warn(
                    "C027",
                    ":init-belief is PO-PDDL; a PPDDL problem starts from :init",
                    p.span,
                    (pc, "init-belief"),
                )
            self.belief(p.init_belief, (pc, "init-belief"), p.span)
            if p.init is not None and self.dialect == "po-pddl":
                self.init_in_belief(p, pc)
        if p.init is None and p.init_belief is None and self.dialect == "po-pddl":
            self.warn(
                "C029", "no :init and no :init-belief: every atom starts false", p.span, (pc,)
            )
        if p.goal is not None:
            self.cond(p.goal, {}, set(), p.span, (pc, "goal"))
        elif p.goal_reward:
            self.warn(
                "C028", ":goal-reward without a :goal is never paid", p.span, (pc, "goal-reward")
            )
        if p.metric is not None:
            self.fluent(p.metric.fluent, p.metric.span or p.span, (pc, "metric"))

