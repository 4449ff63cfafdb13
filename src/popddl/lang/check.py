"""The checker: a separate pass over the AST that returns every diagnostic it finds.

Parsing succeeds on anything grammatical (a learner may build partial models); this pass
says what is wrong with a domain and problem, each diagnostic with a ``C`` code, a span and a
breadcrumb. Codes (stable; docs/language.md lists them with examples):

C001 undeclared type            C002 undeclared predicate       C003 undeclared observable
C004 undeclared constant/object C005 wrong number of arguments  C006 argument of wrong type
C007 unbound variable           C008 unused variable            C009 problem names another domain
C010 duplicate declaration      C011 cyclic type hierarchy      C012 observable used as state
C013 predicate in a distribution C014 construct not allowed here C015 unknown numeric fluent
C016 argument type broader than the parameter's (warning)       C017 fluent of the other dialect
C018 :last-action names no action C019 duplicate requirement   C020 negative probability
C021 probability above 1        C022 weights sum far from 1     C023 no positive weight
C024 hint: weights sum well below 1, the file may be PPDDL      C025 duplicate :init atom
C026 probabilistic :init in PO-PDDL C027 :init-belief in PPDDL C028 goal-reward without goal
C029 PO-PDDL problem without :init or :init-belief              C030 belief factor not summing to 1
C031 belief factors overlap     C032 belief factor overlaps a certain fact
C033 contradictory certain facts C035 belief row sets an atom true and false
C036 repeated belief row        C037 empty oneof
C038 :init outside the support of :init-belief (warning)       C039 hint: :init-belief omits
facts that :init makes true                                     C040 outcome sets an atom true and false
C050 observation rules can emit contradictory values            C060 hint: marker predicates
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

from popddl.diagnostics import Diagnostic, PopddlError, has_errors
from popddl.lang import ast
from popddl.lang.parser import detect_dialect, parse_file

TOLERANCE = 1e-3  # |sum of weights - 1| accepted silently (authors round to 6 decimals)
WELL_BELOW = 0.95  # a PO-PDDL sum below this hints at a PPDDL residual branch
REWARD_FLUENTS = {"po-pddl": "total-reward", "ppddl": "reward"}

# ---------------------------------------------------------------------------------------


@dataclass
class _Checker:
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

    # -- domain declarations

    def declarations(self) -> None:
        d, crumbs = self.domain, (self.dcrumb,)
        seen_req = set()
        for r in d.requirements:
            if r in seen_req:
                self.hint(
                    "C019", f"requirement {r} is listed twice", d.span, (*crumbs, "requirements")
                )
            seen_req.add(r)
        for t in d.types:
            c = (*crumbs, "types")
            if t.name == "object":
                if t.parent != "object":
                    self.err("C011", "type 'object' is the root and has no parent", t.span, c)
                continue
            if t.name in self.parents and self.parents[t.name] != t.parent:
                self.err(
                    "C010",
                    f"type '{t.name}' is declared twice with different parents",
                    t.span,
                    c,
                    expected=f"parent '{self.parents[t.name]}'",
                    found=f"parent '{t.parent}'",
                )
                continue
            self.parents[t.name] = t.parent
        declared = set(self.parents)
        for t in d.types:
            if t.parent not in declared and t.name != "object":
                self.need_type(t.parent, t.span, (*crumbs, "types"))
        for t in d.types:  # cycles: follow parents until object or a repeat
            seen, a = [], t.name
            while a in self.parents and a != "object" and a not in seen:
                seen.append(a)
                a = self.parents[a]
            if a in seen and a == t.name:
                self.err(
                    "C011",
                    f"type '{t.name}' is its own ancestor ({' -> '.join([*seen, a])})",
                    t.span,
                    (*crumbs, "types"),
                )
                self.parents[t.name] = "object"  # avoid looping in later checks
        for c in d.constants:
            if c.name in self.consts:
                self.err(
                    "C010", f"constant '{c.name}' is declared twice", c.span, (*crumbs, "constants")
                )
            self.need_type(c.type, c.span, (*crumbs, "constants"))
            self.consts[c.name] = c.type
        for section, table in (("predicates", self.preds), ("observables", self.observables)):
            for p in getattr(d, section):
                c = (*crumbs, section, f"'{p.name}'")
                if p.name in self.preds or p.name in self.observables:
                    self.err(
                        "C010",
                        f"'{p.name}' is declared twice (predicates and observables "
                        "share one name space)",
                        p.span,
                        c,
                    )
                self.params(p.params, p.span, c)
                table[p.name] = p
        for f in d.functions:
            if f.name not in ("total-reward", "reward"):
                self.hint(
                    "C015",
                    f"function '{f.name}' has no meaning here; only "
                    "(total-reward) (PPDDL: (reward)) is used",
                    f.span,
                    (*crumbs, "functions"),
                )
        markers = [p for p in d.predicates if p.name.replace("_", "-").startswith("last-action")]
        if markers and not any(r.last_action for r in d.observations) and d.observations:
            self.hint(
                "C060",
                f"predicate '{markers[0].name}' encodes the last action; the current "
                "syntax can say ':last-action NAME' in an observation rule",
                markers[0].span,
                (*crumbs, "predicates"),
            )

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

    # -- outcomes that set an atom both ways

    def outcome_conflicts(self, e, span, crumbs, what: str) -> None:
        """Opposite literals on the same (syntactically identical) atom in one outcome.

        Two literals meet in an outcome unless they sit in different branches of one
        probabilistic (or a zero-weight branch), or under `when` guards with complementary
        top-level literals (PPDDL's `(when p ..) (when (not p) ..)` idiom).
        """
        lits: dict[tuple, list] = defaultdict(list)
        counter = [0]

        def walk(x, path, guards):
            if isinstance(x, ast.Atom):
                lits[_key(x)].append((True, path, guards, x.span))
            elif isinstance(x, ast.Not) and isinstance(x.arg, ast.Atom):
                lits[_key(x.arg)].append((False, path, guards, x.span or x.arg.span))
            elif isinstance(x, ast.AndEffect):
                for y in x.effects:
                    walk(y, path, guards)
            elif isinstance(x, ast.When):
                walk(x.effect, path, guards | _guard_literals(x.condition))
            elif isinstance(x, ast.ForallEffect):
                walk(x.effect, path, guards)
            elif isinstance(x, ast.Probabilistic):
                counter[0] += 1
                pid = counter[0]
                for i, b in enumerate(x.branches):
                    if b.weight > 0:  # a zero-weight branch never happens
                        walk(b.effect, {**path, pid: i}, guards)

        walk(e, {}, frozenset())
        for key, entries in lits.items():
            pos = [x for x in entries if x[0]]
            neg = [x for x in entries if not x[0]]
            done = False
            for _, p1, g1, s1 in pos:
                for _, p2, g2, s2 in neg:
                    if done or any(p1[k] != p2[k] for k in p1.keys() & p2.keys()):
                        continue
                    if any((not sign, k) in g2 for sign, k in g1):
                        continue  # complementary guards never hold together
                    shown = _show_key(key)
                    cond = " when its conditions hold" if (g1 or g2) else ""
                    self.warn(
                        "C040",
                        f"one outcome of {what} sets {shown} both true and false"
                        f"{cond}; the result depends on the planner (non-portable)",
                        s2 or s1 or span,
                        crumbs,
                    )
                    done = True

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

    def belief(self, entries, crumbs, pspan) -> None:
        certain: dict[tuple, tuple[bool, object]] = {}
        factors: list[tuple[set, object, str]] = []  # (scope, span, description)
        i = 0
        n = len(entries)
        while i < n:
            e = entries[i]
            span = e.span or pspan
            if isinstance(e, ast.BeliefFact):
                lit = e.literal
                atom = lit.arg if isinstance(lit, ast.Not) else lit
                if not isinstance(atom, ast.Atom):
                    self.err("C014", "a certain fact must be an atom or (not atom)", span, crumbs)
                    i += 1
                    continue
                self.ground_atom(atom, span, crumbs)
                key, value = _key(atom), not isinstance(lit, ast.Not)
                if key in certain:
                    if certain[key][0] != value:
                        self.err(
                            "C033", f"{_show_key(key)} is stated both true and false", span, crumbs
                        )
                    else:
                        self.warn("C025", f"{_show_key(key)} is stated twice", span, crumbs)
                certain[key] = (value, span)
                i += 1
            elif isinstance(e, ast.BeliefProb):
                self.ground_atom(e.atom, span, crumbs)
                self.probability(e.probability, span, crumbs)
                factors.append(({_key(e.atom)}, span, f"(prob {_show_key(_key(e.atom))} ...)"))
                i += 1
            elif isinstance(e, ast.BeliefJoint):
                # Consecutive rows over the same atom set form one factor.
                scope = self.row(e.literals, span, crumbs)
                j, total, rows = i, 0.0, set()
                while j < n and isinstance(entries[j], ast.BeliefJoint):
                    r = entries[j]
                    rs = r.span or pspan
                    if j > i and self.row_scope(r.literals) != scope:
                        break
                    if j > i:
                        self.row(r.literals, rs, crumbs)
                    self.probability(r.probability, rs, crumbs)
                    assignment = frozenset(_lit_key(x) for x in r.literals)
                    if assignment in rows:
                        self.warn(
                            "C036",
                            "this joint row repeats an earlier row of its factor",
                            rs,
                            crumbs,
                        )
                    rows.add(assignment)
                    total += r.probability
                    j += 1
                if abs(total - 1) > TOLERANCE:
                    self.err(
                        "C030",
                        f"the joint factor over {_show_scope(scope)} sums to {total:.6g}",
                        span,
                        crumbs,
                        expected="a sum of 1 (within 1e-3)",
                        found=f"{total:.6g} over {j - i} row(s)",
                    )
                factors.append((scope, span, f"the joint factor over {_show_scope(scope)}"))
                i = j
            elif isinstance(e, ast.BeliefOneOf):
                if not e.alternatives:
                    self.err("C037", "(oneof) needs at least one alternative", span, crumbs)
                scope: set = set()
                alts = set()
                for alt in e.alternatives:
                    scope |= self.row(alt, span, crumbs)
                    assignment = frozenset(_lit_key(x) for x in alt)
                    if assignment in alts:
                        self.warn(
                            "C036", "an alternative of this oneof repeats another", span, crumbs
                        )
                    alts.add(assignment)
                factors.append((scope, span, f"the oneof over {_show_scope(scope)}"))
                i += 1
            else:
                self.err("C014", f"{_what(e)} is not an :init-belief entry", span, crumbs)
                i += 1
        owner: dict[tuple, str] = {}
        for scope, span, desc in factors:
            for key in sorted(scope):
                if key in certain:
                    self.err(
                        "C032",
                        f"{_show_key(key)} is a certain fact and also in {desc}",
                        span,
                        crumbs,
                    )
                elif key in owner:
                    self.err(
                        "C031",
                        f"{_show_key(key)} is in {owner[key]} and in {desc}; "
                        "factors must have disjoint scopes",
                        span,
                        crumbs,
                    )
                else:
                    owner[key] = desc

    def init_in_belief(self, p: ast.Problem, pc: str) -> None:
        """C038: the true state of ``:init`` has probability 0 under ``:init-belief`` (the
        planner's belief never contains the world it acts in); C039: the reason is often
        that the belief leaves out facts ``:init`` makes true (unmentioned atoms are false)."""
        init_true: dict[tuple, object] = {}

        def collect(item) -> bool:
            if isinstance(item, ast.Atom):
                init_true.setdefault(_key(item), getattr(item, "span", None))
            elif isinstance(item, ast.AndEffect):
                return all(collect(x) for x in item.effects)
            elif isinstance(item, ast.Probabilistic):
                return False  # not one true state: nothing to compare
            return True

        if not all(collect(item) for item in p.init):
            return
        crumbs = (pc, "init-belief")
        reasons: list[tuple[str, object]] = []
        mentioned: set[tuple] = set()

        def assignment_ok(literals, scope) -> bool:
            signs = {_key(x.arg if isinstance(x, ast.Not) else x): not isinstance(x, ast.Not)
                     for x in literals
                     if isinstance(x.arg if isinstance(x, ast.Not) else x, ast.Atom)}
            return all(signs.get(k, False) == (k in init_true) for k in scope)

        entries = p.init_belief or ()
        i = 0
        while i < len(entries):
            e = entries[i]
            span = e.span or p.span
            if isinstance(e, ast.BeliefFact):
                lit = e.literal
                atom = lit.arg if isinstance(lit, ast.Not) else lit
                if isinstance(atom, ast.Atom):
                    key, value = _key(atom), not isinstance(lit, ast.Not)
                    mentioned.add(key)
                    if value != (key in init_true):
                        reasons.append((f"it states {'' if value else 'not '}{_show_key(key)} "
                                        f"for certain, :init makes it {str(not value).lower()}",
                                        span))
                i += 1
            elif isinstance(e, ast.BeliefProb):
                key = _key(e.atom)
                mentioned.add(key)
                p_init = e.probability if key in init_true else 1 - e.probability
                if p_init <= 0:
                    reasons.append((f"(prob {_show_key(key)} {e.probability:g}) gives the "
                                    f":init value probability 0", span))
                i += 1
            elif isinstance(e, ast.BeliefJoint):
                scope = self.row_scope(e.literals)
                j, hit = i, False
                while j < len(entries) and isinstance(entries[j], ast.BeliefJoint) and (
                        j == i or self.row_scope(entries[j].literals) == scope):
                    r = entries[j]
                    hit |= r.probability > 0 and assignment_ok(r.literals, scope)
                    j += 1
                mentioned |= scope
                if not hit:
                    none = "" if scope & set(init_true) else " (:init makes all of them false)"
                    reasons.append((f"no row of the joint factor over {_show_scope(scope)} "
                                    f"with positive probability matches :init{none}", span))
                i = j
            elif isinstance(e, ast.BeliefOneOf):
                scope = set()
                for alt in e.alternatives:
                    scope |= self.row_scope(alt)
                mentioned |= scope
                if not any(assignment_ok(alt, scope) for alt in e.alternatives):
                    reasons.append((f"no alternative of the oneof over {_show_scope(scope)} "
                                    "matches :init", span))
                i += 1
            else:
                i += 1
        omitted = [k for k in init_true if k not in mentioned]
        if omitted:
            shown = ", ".join(_show_key(k) for k in omitted[:4])
            more = f" and {len(omitted) - 4} more" if len(omitted) > 4 else ""
            reasons.append((f"it leaves out {shown}{more}, which :init makes true "
                            "(an atom the belief does not mention is false)", None))
        if not reasons:
            return
        text, span = reasons[0]
        others = f" (and {len(reasons) - 1} more reason(s))" if len(reasons) > 1 else ""
        self.warn(
            "C038",
            f"the true state in :init is outside the support of :init-belief: {text}{others}; "
            "the planner will never believe the world it acts in",
            span or p.span,
            crumbs,
            expected=":init to be one of the states :init-belief allows",
            found=text,
        )
        if omitted:
            self.hint(
                "C039",
                f":init-belief omits {len(omitted)} fact(s) that :init makes true, e.g. "
                f"{_show_key(omitted[0])}: list the facts you are sure of as certain facts "
                "of :init-belief",
                init_true[omitted[0]] or p.span,
                (pc, "init"),
            )

    def row_scope(self, literals) -> set:
        return {_key(x.arg if isinstance(x, ast.Not) else x) for x in literals}

    def row(self, literals, span, crumbs) -> set:
        signs: dict[tuple, bool] = {}
        for lit in literals:
            atom = lit.arg if isinstance(lit, ast.Not) else lit
            if not isinstance(atom, ast.Atom):
                self.err("C014", "a belief row holds atoms and (not atom)", span, crumbs)
                continue
            self.ground_atom(atom, span, crumbs)
            key, value = _key(atom), not isinstance(lit, ast.Not)
            if key in signs and signs[key] != value:
                self.err(
                    "C035",
                    f"a belief row sets {_show_key(key)} both true and false",
                    lit.span or span,
                    crumbs,
                )
            signs[key] = value
        return set(signs)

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

    def run(self) -> list[Diagnostic]:
        self._objects: set[str] = set()
        self.declarations()
        self.actions_()
        self.observations_()
        if self.problem is not None:
            self.problem_()
        return self.out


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


# ---------------------------------------------------------------------------------------
# Contradictory observation rules
#
# Two enabled groundings (of two rules, or two groundings of one rule) contradict when one
# can report a ground observable true and the other false in the same step. At schema level
# we decide it soundly, erring towards a warning: rename the second rule's variables apart,
# unify the two observable atoms (respecting types and constants), and call the pair safe
# only if (a) the unifier is impossible, (b) it makes the two groundings one and the same
# (branches of one grounding are exclusive), (c) the :last-action contexts differ, (d) a
# zero weight means the literal is never emitted, or (e) the two conditions are provably
# disjoint: complementary literals under the unifier (top-level conjuncts), a
# `(forall (..) (not L))` in one against an instance of L in the other, or an (in)equality
# that the unifier violates. Anything subtler (invariants such as "an item is in one place")
# is not proven, so it is reported as a warning and the model author decides.


class _Union:
    def __init__(self, types: dict[str, str], checker: _Checker):
        self.parent: dict[str, str] = {}
        self.types = dict(types)  # var -> most specific type of its class
        self.const: dict[str, str] = {}  # class root -> bound constant
        self.c = checker

    def find(self, v: str) -> str:
        while self.parent.get(v, v) != v:
            v = self.parent[v]
        return v

    def bind(self, a: ast.Term, b: ast.Term) -> bool:
        if isinstance(a, ast.Name) and isinstance(b, ast.Name):
            return a.name == b.name
        if isinstance(a, ast.Name):
            a, b = b, a
        ra = self.find(a.name)
        if isinstance(b, ast.Name):
            return self._bind_const(ra, b.name)
        rb = self.find(b.name)
        if ra == rb:
            return True
        ta, tb = self.types.get(ra, "object"), self.types.get(rb, "object")
        if not self.c.compatible(ta, tb):
            return False
        self.parent[rb] = ra
        self.types[ra] = ta if self.c.subtype(ta, tb) else tb
        if rb in self.const:
            return self._bind_const(ra, self.const.pop(rb))
        return True

    def _bind_const(self, root: str, name: str) -> bool:
        if root in self.const:
            return self.const[root] == name
        ctype = self.c.consts.get(name, "object")
        if not self.c.subtype(ctype, self.types.get(root, "object")):
            return False
        self.const[root] = name
        return True

    def value(self, t: ast.Term):
        if isinstance(t, ast.Name):
            return ("c", t.name)
        r = self.find(t.name)
        return ("c", self.const[r]) if r in self.const else ("v", r)


def _rename(t: ast.Term, suffix: str) -> ast.Term:
    return ast.Var(t.name + suffix) if isinstance(t, ast.Var) else t


def _conjuncts(c, suffix: str, out: list, bound: frozenset = frozenset()) -> None:
    """Top-level literals of a condition: ('lit', sign, pred, args) / ('all', ...) / ('eq', ...)."""
    if c is None:
        return
    if isinstance(c, ast.And):
        for x in c.args:
            _conjuncts(x, suffix, out, bound)
    elif isinstance(c, ast.Atom):
        out.append(("lit", True, c.predicate, tuple(_rename(t, suffix) for t in c.args)))
    elif isinstance(c, ast.Not) and isinstance(c.arg, ast.Atom):
        out.append(("lit", False, c.arg.predicate, tuple(_rename(t, suffix) for t in c.arg.args)))
    elif isinstance(c, ast.Equals):
        out.append(("eq", True, _rename(c.left, suffix), _rename(c.right, suffix)))
    elif isinstance(c, ast.Not) and isinstance(c.arg, ast.Equals):
        out.append(("eq", False, _rename(c.arg.left, suffix), _rename(c.arg.right, suffix)))
    elif isinstance(c, ast.Forall):
        body = c.body.args if isinstance(c.body, ast.And) else (c.body,)
        qvars = {p.name + suffix: p.type for p in c.params}
        for lit in body:
            sign = not isinstance(lit, ast.Not)
            atom = lit if sign else lit.arg
            if isinstance(atom, ast.Atom):
                out.append(
                    (
                        "all",
                        sign,
                        atom.predicate,
                        tuple(_rename(t, suffix) for t in atom.args),
                        qvars,
                    )
                )


class _ObservationConflicts:
    def __init__(self, checker: _Checker):
        self.c = checker

    def emits(self, rule: ast.ObservationRule):
        """(sign, atom, path) of every literal the rule can emit; ``path`` maps each
        enclosing probabilistic to the branch taken (zero-weight branches never happen)."""
        out = []
        counter = [0]

        def walk(x, path):
            if isinstance(x, ast.Atom):
                out.append((True, x, path))
            elif isinstance(x, ast.Not) and isinstance(x.arg, ast.Atom):
                out.append((False, x.arg, path))
            elif isinstance(x, ast.AndEffect):
                for y in x.effects:
                    walk(y, path)
            elif isinstance(x, ast.Probabilistic):
                counter[0] += 1
                pid = counter[0]
                for k, b in enumerate(x.branches):
                    if b.weight > 0:
                        walk(b.effect, {**path, pid: k})

        if rule.distribution is not None:
            walk(rule.distribution, {})
        return out

    def run(self) -> None:
        rules = list(self.c.domain.observations)
        self.markers = _exclusive_markers(self.c.domain)
        emitted = [self.emits(r) for r in rules]
        conds = []
        for r in rules:
            a: list = []
            b: list = []
            _conjuncts(r.condition, "", a)
            _conjuncts(r.condition, "'", b)
            conds.append((a, b))
        # Only rules that emit a common predicate under contexts that meet can contradict:
        # index them by (predicate, :last-action) so a large model (RockSample(15,15): 6,750
        # rules over 15 actions) never visits its n^2 pairs.
        bucket: dict[tuple, list[int]] = {}
        for j, em in enumerate(emitted):
            for predicate in {a.predicate for _, a, _ in em}:
                bucket.setdefault((predicate, rules[j].last_action), []).append(j)
        contexts: dict[str, set] = {}
        for predicate, context in bucket:
            contexts.setdefault(predicate, set()).add(context)
        reported = set()
        for i, r1 in enumerate(rules):
            partners: set[int] = set()
            for predicate in {a.predicate for _, a, _ in emitted[i]}:
                meet = contexts[predicate] if r1.last_action is None else \
                    contexts[predicate] & {r1.last_action, None}
                for context in meet:
                    partners.update(bucket[(predicate, context)])
            for j in sorted(k for k in partners if k >= i):
                r2 = rules[j]
                if not _contexts_meet(r1.last_action, r2.last_action):
                    continue
                for s1, a1, p1 in emitted[i]:
                    for s2, a2, p2 in emitted[j]:
                        if s1 == s2 or a1.predicate != a2.predicate:
                            continue
                        key = (i, j, a1.predicate)
                        if key in reported:
                            continue
                        exclusive = any(p1[k] != p2[k] for k in p1.keys() & p2.keys())
                        c1, c2 = conds[i][0], conds[j][1]
                        if self.conflict(r1, r2, a1, a2, c1, c2, i == j, exclusive):
                            reported.add(key)
                            self.report(r1, r2, a1, s1, a2)

    def conflict(self, r1, r2, a1, a2, c1, c2, same, exclusive) -> bool:
        if len(a1.args) != len(a2.args):
            return False
        types = {p.name: p.type for p in r1.parameters}
        types.update({p.name + "'": p.type for p in r2.parameters})
        u = _Union(types, self.c)
        for t1, t2 in zip(a1.args, a2.args, strict=False):
            if not u.bind(t1, _rename(t2, "'")):
                return False  # (a) the two atoms never coincide
        if same and all(u.find(p.name) == u.find(p.name + "'") for p in r1.parameters):
            # (b) one grounding: different branches of one probabilistic are exclusive,
            # but two literals of one outcome (`(and (o ?x) (not (o ?y)))`, x = y) meet
            return not exclusive
        if self.markers and self.marker_exclusive(u, r1, r2):
            return False
        return not self.disjoint(u, c1, c2)

    def marker_alternatives(self, condition, suffix: str) -> list[list[tuple]]:
        """Per top-level conjunct that needs a marker atom (or one of several, ``or``), the
        (predicate, args) it accepts."""
        parts = condition.args if isinstance(condition, ast.And) else (condition,)
        out = []
        for c in parts:
            options = c.args if isinstance(c, ast.Or) else (c,)
            if options and all(isinstance(x, ast.Atom) and x.predicate in self.markers
                               for x in options):
                out.append([(x.predicate, tuple(_rename(t, suffix) for t in x.args))
                            for x in options])
        return out

    def marker_exclusive(self, u: _Union, r1, r2) -> bool:
        """The marker encoding keeps exactly one last-action tuple true, so two rules
        whose conditions need different marker atoms never hold in the same step."""
        if r1.condition is None or r2.condition is None:
            return False

        def differ(x, y) -> bool:
            if x[0] != y[0]:
                return True
            return any(va[0] == vb[0] == "c" and va != vb
                       for va, vb in ((u.value(a), u.value(b)) for a, b in zip(x[1], y[1], strict=False)))

        for xs in self.marker_alternatives(r1.condition, ""):
            for ys in self.marker_alternatives(r2.condition, "'"):
                if all(differ(x, y) for x in xs for y in ys):
                    return True
        return False

    def disjoint(self, u: _Union, c1, c2) -> bool:
        for lits in (c1, c2):
            for item in lits:
                if item[0] == "eq":
                    _, sign, x, y = item
                    vx, vy = u.value(x), u.value(y)
                    if sign and vx[0] == vy[0] == "c" and vx != vy:
                        return True
                    if not sign and vx == vy:
                        return True
        for la, lb in ((c1, c2), (c2, c1)):
            for x in la:
                if x[0] != "lit":
                    continue
                for y in lb:
                    if y[1] == x[1] or y[2] != x[2]:
                        continue
                    if y[0] == "lit" and all(
                        u.value(s) == u.value(t) for s, t in zip(x[3], y[3], strict=False)
                    ):
                        return True
                    if y[0] == "all" and self.instance(u, y[3], y[4], x[3]):
                        return True
        return False

    def instance(self, u: _Union, pattern, qvars: dict, args) -> bool:
        """Is ``args`` an instance of ``pattern`` whose variables in ``qvars`` are free?"""
        if len(pattern) != len(args):
            return False
        binding: dict[str, tuple] = {}
        for p, a in zip(pattern, args, strict=False):
            va = u.value(a)
            if isinstance(p, ast.Var) and p.name in qvars:
                # The quantified variable covers a only if a's type fits under it.
                atype = (
                    self.c.consts.get(va[1], "object")
                    if va[0] == "c"
                    else u.types.get(va[1], "object")
                )
                if not self.c.subtype(atype, qvars[p.name]):
                    return False
                if binding.setdefault(p.name, va) != va:
                    return False
            elif u.value(p) != va:
                return False
        return True

    def report(self, r1, r2, a1, s1, a2) -> None:
        def lit(a, sign):
            text = _show_key(_key(a))
            return text if sign else f"(not {text})"

        first, second = lit(a1, s1), lit(a2, not s1)
        if r1 is r2:
            msg = (
                f"observation rule '{r1.name}' can report {first} and {second} for the "
                "same ground observable in one step (from one grounding or two)"
            )
        else:
            msg = (
                f"observation rules '{r1.name}' (reports {first}) and '{r2.name}' (reports "
                f"{second}) can contradict each other in the same step"
            )
        self.c.warn(
            "C050",
            msg + "; their conditions are not provably exclusive",
            a2.span or r2.span or r1.span,
            (self.c.dcrumb, f"observation '{r2.name}'", "distribution"),
        )


def _exclusive_markers(domain: ast.Domain) -> frozenset[str]:
    """The paper's last-action marker predicates, when every outcome of every action
    clears each of them (a ``forall`` deleting every tuple, or every tuple but the one it
    sets) and sets exactly one marker atom; then one marker tuple holds after any action.
    Empty when the domain does not keep that invariant (or has no markers)."""
    markers = frozenset(
        p.name for p in domain.predicates if p.name.replace("_", "-").startswith("last-action")
    )
    if not markers or not domain.actions:
        return frozenset()
    ppddl = domain.dialect == "ppddl"

    def except_guard(c) -> bool:  # (not (= ..)) or (not (and (= ..) ...)): all but one tuple
        if not isinstance(c, ast.Not):
            return False
        inner = c.arg.args if isinstance(c.arg, ast.And) else (c.arg,)
        return all(isinstance(x, ast.Equals) for x in inner)

    def outcomes(e):
        """Each outcome as (marker atoms set, marker predicates cleared); None: unknown."""
        if e is None or isinstance(e, ast.RewardEffect):
            return [(0, frozenset())]
        if isinstance(e, ast.Atom):
            return [(int(e.predicate in markers), frozenset())]
        if isinstance(e, ast.Not):
            return [(0, frozenset())]
        if isinstance(e, ast.AndEffect):
            acc = [(0, frozenset())]
            for x in e.effects:
                sub = outcomes(x)
                if sub is None or len(acc) * len(sub) > 256:
                    return None
                acc = [(n + m, c | d) for n, c in acc for m, d in sub]
            return acc
        if isinstance(e, ast.Probabilistic):
            out = [(0, frozenset())] if ppddl and sum(b.weight for b in e.branches) < 1 - 1e-9 else []
            for b in e.branches:
                if b.weight > 0:
                    sub = outcomes(b.effect)
                    if sub is None:
                        return None
                    out += sub
            return out
        if isinstance(e, ast.ForallEffect):
            body = e.effect
            if isinstance(body, ast.When) and except_guard(body.condition):
                body = body.effect
            names = tuple(ast.Var(p.name) for p in e.params)
            if (isinstance(body, ast.Not) and isinstance(body.arg, ast.Atom)
                    and body.arg.predicate in markers and tuple(body.arg.args) == names):
                return [(0, frozenset({body.arg.predicate}))]
        if isinstance(e, ast.When | ast.ForallEffect):
            sub = outcomes(e.effect)
            return None if sub is None or any(n for n, _ in sub) else [(0, frozenset())]
        return None

    for a in domain.actions:
        outs = outcomes(a.effect)
        if not outs or any(n != 1 or cleared != markers for n, cleared in outs):
            return frozenset()
    return markers


def _contexts_meet(x: str | None, y: str | None) -> bool:
    return x is None or y is None or x == y


# ---------------------------------------------------------------------------------------
# Public API


def _order(d: Diagnostic):
    return (d.file or "", d.line or 0, d.column or 0)


def check(domain: ast.Domain, problem: ast.Problem | None = None) -> list[Diagnostic]:
    """Every diagnostic of ``domain`` (and ``problem``), errors and warnings, in file order."""
    out = _Checker(domain, problem).run()
    return sorted(out, key=_order)


def _pick(defs, kind, name, path, word):
    found = [d for d in defs if isinstance(d, kind)]
    if name is not None:
        named = [d for d in found if d.name == name]
        if named:
            return named[0], []
    if not found:
        return None, []
    notes = []
    if len(found) > 1:
        notes.append(
            Diagnostic(
                "warning",
                "C010",
                f"{path} holds {len(found)} {word} definitions; using '{found[0].name}'",
                file=str(path),
                line=found[0].span.line if found[0].span else None,
                column=found[0].span.column if found[0].span else None,
            )
        )
    return found[0], notes


def analyze(
    domain_path: str | Path, problem_path: str | Path | None = None, dialect: str = "auto"
) -> tuple[ast.Domain | None, ast.Problem | None, list[Diagnostic]]:
    """Like :func:`load` but never raises for bad input: what could be read, and every
    diagnostic (parse errors included)."""
    diags: list[Diagnostic] = []
    try:
        dfile = parse_file(domain_path, dialect=dialect)
    except PopddlError as exc:
        return None, None, list(exc.diagnostics)
    diags.extend(dfile.diagnostics)
    pfile = None
    if problem_path is not None:
        try:
            pfile = parse_file(problem_path, dialect=dialect)
        except PopddlError as exc:
            diags.extend(exc.diagnostics)
            pfile = ast.PddlFile((), path=str(problem_path))
        else:
            diags.extend(pfile.diagnostics)
    problems = (pfile or dfile).problems
    wanted = problems[0].domain_name if len(problems) == 1 else None
    domain, notes = _pick(dfile.definitions, ast.Domain, wanted, domain_path, "domain")
    diags.extend(notes)
    if domain is None:
        diags.append(
            Diagnostic(
                "error",
                "C070",
                "no domain definition in this file",
                file=str(domain_path),
                line=1,
                column=1,
                expected="'(define (domain NAME) ...)'",
                found="only problem definitions" if dfile.definitions else "no definition",
            )
        )
        return None, None, sorted(diags, key=_order)
    problem = None
    if pfile is not None or dfile.problems:
        source = pfile if pfile is not None else dfile
        where = problem_path or domain_path
        problem, notes = _pick(source.definitions, ast.Problem, None, where, "problem")
        diags.extend(notes)
        if problem is None and not has_errors(diags):
            diags.append(
                Diagnostic(
                    "error",
                    "C071",
                    "no problem definition in this file",
                    file=str(where),
                    line=1,
                    column=1,
                    expected="'(define (problem NAME) ...)'",
                    found="only domain definitions" if source.definitions else "no definition",
                )
            )
        if problem is not None and dialect == "auto" and problem.dialect != domain.dialect:
            own, why = detect_dialect(problem)
            if own is not None and own != domain.dialect:
                sp = problem.span
                diags.append(
                    Diagnostic(
                        "warning",
                        "P103",
                        f"dialect of problem '{problem.name}': it follows its "
                        f"domain ({domain.dialect}) although it shows {why}",
                        file=sp.file if sp else None,
                        line=sp.line if sp else None,
                        column=sp.column if sp else None,
                        breadcrumb=(f"problem '{problem.name}'",),
                    )
                )
            problem = replace(problem, dialect=domain.dialect)
    diags.extend(check(domain, problem))
    diags.sort(key=_order)
    return domain, problem, diags


def load(
    domain_path: str | Path, problem_path: str | Path | None = None, dialect: str = "auto"
) -> tuple[ast.Domain, ast.Problem | None, list[Diagnostic]]:
    """Parse and check a domain (and problem) file; raise :class:`PopddlError` on errors.

    The domain file may also hold the problem (mdpsim style); then it is used when no
    problem path is given. The problem takes the domain's dialect unless ``dialect`` is
    given. Returns the warnings and hints with the trees.
    """
    domain, problem, diags = analyze(domain_path, problem_path, dialect)
    if has_errors(diags) or domain is None:
        raise PopddlError(diags)
    return domain, problem, diags


def errors_only(diagnostics: Iterable[Diagnostic]) -> list[Diagnostic]:
    return [d for d in diagnostics if d.is_error]
