"""The checker's common ground: state, reporting, types, and small helpers.

:class:`CheckerBase` holds the domain and problem being checked, the tables of declared
types, predicates, observables, constants and actions, and the diagnostics found so far;
it reports (``err``/``warn``/``hint``) and answers type questions (``subtype``,
``compatible``, ``need_type``, ``params``). The helpers below key and print atoms the same
way in every room's messages.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from popddl.diagnostics import Diagnostic
from popddl.lang import ast

TOLERANCE = 1e-3  # |sum of weights - 1| accepted silently (authors round to 6 decimals)
WELL_BELOW = 0.95  # a PO-PDDL sum below this hints at a PPDDL residual branch
REWARD_FLUENTS = {"po-pddl": "total-reward", "ppddl": "reward"}


@dataclass
class CheckerBase:
    """What every room of the checker shares: the trees, the symbol tables the
    declarations fill, the diagnostics found so far, and the type hierarchy. The rooms
    are mixins of this class; :class:`popddl.lang.check._Checker` combines them."""

    domain: ast.Domain
    problem: ast.Problem | None = None
    out: list[Diagnostic] = field(default_factory=list)

    def __post_init__(self):
        self.dialect = self.domain.dialect
        self.parents: dict[str, str] = {"object": "object"}
        self.preds: dict[str, ast.PredicateDecl] = {}
        self.observables: dict[str, ast.PredicateDecl] = {}
        self.consts: dict[str, str] = {}
        self.actions: dict[str, ast.Action] = {}
        self.dcrumb = f"domain '{self.domain.name}'"

    # -- reporting

    def report(self, severity, code, message, span=None, crumbs=(), expected=None, found=None):
        self.out.append(
            Diagnostic(
                severity,
                code,
                message,
                file=span.file if span else None,
                line=span.line if span else None,
                column=span.column if span else None,
                breadcrumb=tuple(crumbs),
                expected=expected,
                found=found,
            )
        )

    def err(self, *a, **k):
        self.report("error", *a, **k)

    def warn(self, *a, **k):
        self.report("warning", *a, **k)

    def hint(self, *a, **k):
        self.report("hint", *a, **k)

    # -- types

    def subtype(self, a: str, b: str) -> bool:
        """Is ``a`` ``b`` or below it? Unknown types are treated as ``object``."""
        if b == "object" or a == b:
            return True
        seen = set()
        while a in self.parents and a not in seen and a != "object":
            seen.add(a)
            a = self.parents[a]
            if a == b:
                return True
        return False

    def compatible(self, a: str, b: str) -> bool:
        return self.subtype(a, b) or self.subtype(b, a)

    def need_type(self, t: str, span, crumbs) -> None:
        if t not in self.parents:
            self.err(
                "C001",
                f"type '{t}' is not declared",
                span,
                crumbs,
                expected="a type from :types (or object)",
                found=f"'{t}'",
            )

    def params(self, params, span, crumbs, what="parameter") -> dict[str, str]:
        scope: dict[str, str] = {}
        for p in params:
            if p.name in scope:
                self.err("C010", f"{what} '?{p.name}' is declared twice", p.span or span, crumbs)
            self.need_type(p.type, p.span or span, crumbs)
            scope[p.name] = p.type
        return scope


def _what(x) -> str:
    return {
        ast.When: "a conditional effect 'when'",
        ast.ForallEffect: "a 'forall' effect",
        ast.RewardEffect: "a reward effect",
    }.get(type(x), type(x).__name__)


def _guard_literals(c) -> frozenset:
    """(sign, atom key) of the top-level literals of a `when` guard."""
    out = set()
    stack = [c]
    while stack:
        x = stack.pop()
        if isinstance(x, ast.And):
            stack.extend(x.args)
        elif isinstance(x, ast.Atom):
            out.add((True, _key(x)))
        elif isinstance(x, ast.Not) and isinstance(x.arg, ast.Atom):
            out.add((False, _key(x.arg)))
    return frozenset(out)


def _key(a: ast.Atom) -> tuple:
    return (a.predicate, tuple(("?" if isinstance(t, ast.Var) else "") + t.name for t in a.args))


def _lit_key(lit) -> tuple:
    if isinstance(lit, ast.Not):
        return (False, _key(lit.arg)) if isinstance(lit.arg, ast.Atom) else (False, repr(lit))
    return (True, _key(lit))


def _show_key(key) -> str:
    pred, args = key
    return "(" + " ".join([pred, *args]) + ")"


def _show_scope(scope) -> str:
    items = sorted(scope)
    text = ", ".join(_show_key(k) for k in items[:3])
    return "{" + text + (", ..." if len(items) > 3 else "") + "}"

