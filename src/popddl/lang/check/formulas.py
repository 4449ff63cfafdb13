"""Formulas and effects: terms, atoms, conditions, effects, distributions, reward fluents.

The recursive walk every action, observation rule, goal and ``:init`` goes through: names
resolved against the declarations, arities and argument types checked, variables bound
and used. Codes: C002/C003 (undeclared predicate/observable), C004 (undeclared constant or
object), C005 (arity), C006 (argument type), C007 (unbound variable), C008 (unused
variable), C012/C013 (observable used as state, predicate in a distribution), C014
(construct not allowed here), C015 (unknown fluent), C016 (broader argument type,
warning), C017 (the other dialect's reward fluent). The weights of a ``probabilistic`` are
checked in :mod:`popddl.lang.check.probabilities`.
"""

from __future__ import annotations

from popddl.lang import ast
from popddl.lang.check.base import REWARD_FLUENTS, CheckerBase, _what


class FormulaChecks(CheckerBase):
    """Terms, conditions, effects and distributions (C002-C008, C012-C017)."""

    # -- terms, conditions

    def term_type(self, t: ast.Term, scope, used, span, crumbs) -> str | None:
        if isinstance(t, ast.Var):
            if t.name not in scope:
                self.err(
                    "C007",
                    f"variable '?{t.name}' is not bound here",
                    t.span or span,
                    crumbs,
                    expected="a parameter or a quantified variable",
                    found=f"'?{t.name}'",
                )
                return None
            used.add(t.name)
            return scope[t.name]
        if t.name in self.consts:
            return self.consts[t.name]
        where = "constant or object" if self.problem is not None else "constant"
        self.err(
            "C004",
            f"{where} '{t.name}' is not declared",
            t.span or span,
            crumbs,
            expected=f"a declared {where}",
            found=f"'{t.name}'",
        )
        return None

    def atom(self, a: ast.Atom, scope, used, span, crumbs, kind: str) -> None:
        """``kind``: 'state' (predicates) or 'observation' (observables)."""
        span = a.span or span
        table, other = (
            (self.preds, self.observables) if kind == "state" else (self.observables, self.preds)
        )
        decl = table.get(a.predicate)
        if decl is None:
            if a.predicate in other:
                if kind == "state":
                    self.err(
                        "C012",
                        f"'{a.predicate}' is an observable; conditions, effects and "
                        "states use predicates",
                        span,
                        crumbs,
                    )
                else:
                    self.err(
                        "C013",
                        f"'{a.predicate}' is a predicate; a distribution reports observables",
                        span,
                        crumbs,
                    )
            else:
                code, what = ("C002", "predicate") if kind == "state" else ("C003", "observable")
                self.err(
                    code,
                    f"{what} '{a.predicate}' is not declared",
                    span,
                    crumbs,
                    expected=f"a {what} declared in the domain",
                    found=f"'{a.predicate}'",
                )
            for t in a.args:  # still bind-check the terms
                self.term_type(t, scope, used, span, crumbs)
            return
        if len(a.args) != len(decl.params):
            self.err(
                "C005",
                f"'{a.predicate}' takes {len(decl.params)} argument(s), given {len(a.args)}",
                span,
                crumbs,
                expected=f"{len(decl.params)} argument(s)",
                found=f"{len(a.args)}",
            )
        for t, p in zip(a.args, decl.params, strict=False):
            tt = self.term_type(t, scope, used, span, crumbs)
            if tt is None or self.subtype(tt, p.type):
                continue
            shown = ("?" if isinstance(t, ast.Var) else "") + t.name
            if isinstance(t, ast.Var) and self.subtype(p.type, tt):
                self.warn(
                    "C016",
                    f"'{shown}' has type '{tt}', broader than '{p.type}' expected by "
                    f"'{a.predicate}'; groundings with other objects never hold",
                    t.span or span,
                    crumbs,
                    expected=f"type '{p.type}'",
                    found=f"type '{tt}'",
                )
            else:
                self.err(
                    "C006",
                    f"'{shown}' of type '{tt}' cannot be an argument of "
                    f"'{a.predicate}' (expects '{p.type}')",
                    t.span or span,
                    crumbs,
                    expected=f"type '{p.type}'",
                    found=f"type '{tt}'",
                )

    def cond(self, c, scope, used, span, crumbs) -> None:
        if isinstance(c, ast.Atom):
            self.atom(c, scope, used, span, crumbs, "state")
        elif isinstance(c, ast.Equals):
            for t in (c.left, c.right):
                self.term_type(t, scope, used, c.span or span, crumbs)
        elif isinstance(c, ast.Not):
            self.cond(c.arg, scope, used, c.span or span, crumbs)
        elif isinstance(c, (ast.And, ast.Or)):
            for x in c.args:
                self.cond(x, scope, used, c.span or span, crumbs)
        elif isinstance(c, ast.Imply):
            self.cond(c.antecedent, scope, used, c.span or span, crumbs)
            self.cond(c.consequent, scope, used, c.span or span, crumbs)
        elif isinstance(c, (ast.Forall, ast.Exists)):
            inner = dict(scope)
            inner.update(self.params(c.params, c.span or span, crumbs, "quantified variable"))
            inner_used: set[str] = set()
            self.cond(c.body, inner, inner_used, c.span or span, crumbs)
            self.unused(c.params, inner_used, c.span or span, crumbs, "quantified variable")
            used.update(v for v in inner_used if v not in {p.name for p in c.params})
        else:
            self.err("C014", f"{type(c).__name__} is not a condition", span, crumbs)

    def unused(self, params, used, span, crumbs, what="parameter") -> None:
        for p in params:
            if p.name not in used:
                self.warn("C008", f"{what} '?{p.name}' is never used", p.span or span, crumbs)

    # -- effects and distributions

    def effect(self, e, scope, used, span, crumbs, kind: str) -> None:
        """``kind``: 'effect' (actions) or 'distribution' (observation rules)."""
        span = getattr(e, "span", None) or span
        atom_kind = "state" if kind == "effect" else "observation"
        if isinstance(e, ast.Atom):
            self.atom(e, scope, used, span, crumbs, atom_kind)
        elif isinstance(e, ast.Not):
            if isinstance(e.arg, ast.Atom):
                self.atom(e.arg, scope, used, span, crumbs, atom_kind)
            else:
                self.err(
                    "C014",
                    f"only an atom can be negated in an {kind}",
                    span,
                    crumbs,
                    expected="(not (atom ...))",
                    found=f"(not {type(e.arg).__name__})",
                )
        elif isinstance(e, ast.AndEffect):
            for x in e.effects:
                self.effect(x, scope, used, span, crumbs, kind)
        elif isinstance(e, ast.Probabilistic):
            # PPDDL has no observation model, so a low sum there is no hint of PPDDL
            self.weights(e, span, crumbs, ppddl_hint=kind == "effect")
            for b in e.branches:
                self.effect(b.effect, scope, used, b.span or span, crumbs, kind)
        elif kind == "distribution":
            self.err(
                "C014",
                f"{_what(e)} cannot appear in a distribution",
                span,
                crumbs,
                expected="observable literals, and, probabilistic",
                found=_what(e),
            )
        elif isinstance(e, ast.When):
            self.cond(e.condition, scope, used, span, crumbs)
            self.effect(e.effect, scope, used, span, crumbs, kind)
        elif isinstance(e, ast.ForallEffect):
            inner = dict(scope)
            inner.update(self.params(e.params, span, crumbs, "quantified variable"))
            inner_used: set[str] = set()
            self.effect(e.effect, inner, inner_used, span, crumbs, kind)
            self.unused(e.params, inner_used, span, crumbs, "quantified variable")
            used.update(v for v in inner_used if v not in {p.name for p in e.params})
        elif isinstance(e, ast.RewardEffect):
            self.fluent(e.fluent, span, crumbs)
        else:
            self.err("C014", f"{type(e).__name__} is not an effect", span, crumbs)

    def fluent(self, name: str, span, crumbs) -> None:
        if name not in REWARD_FLUENTS.values():
            self.err(
                "C015",
                f"unknown numeric fluent '{name}'",
                span,
                crumbs,
                expected="(total-reward) or PPDDL's (reward)",
                found=f"({name})",
            )
        elif name != REWARD_FLUENTS[self.dialect]:
            self.warn(
                "C017",
                f"({name}) is the reward fluent of the other dialect; read as the "
                f"reward of a {self.dialect} model",
                span,
                crumbs,
                expected=f"({REWARD_FLUENTS[self.dialect]})",
                found=f"({name})",
            )

