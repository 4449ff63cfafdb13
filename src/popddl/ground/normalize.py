"""Stage 1, normalize: types and objects, conditions to DNF, effects to outcome tables.

Everything stays lifted (action parameters remain variables), but quantifiers are expanded
over the objects of compatible type, except one common shape kept symbolic: a universally
quantified *negative* literal such as ``(forall (?m - marker ?x - object) (not (last ?m
?x)))``. Expanding it would create one literal per type-compatible tuple (hundreds of
thousands in the authors' domain); as a :class:`Pattern` it is resolved later against the
atoms that can actually become true, which is the same set of constraints on every
reachable state.

Terms are plain strings: ``"?x"`` for a variable, ``"x"`` for an object or constant.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.ground.config import GroundConfig
from popddl.lang import ast

# ---------------------------------------------------------------------------------------
# Lifted normal-form pieces


@dataclass(frozen=True, slots=True)
class Lit:
    """A literal over a predicate (or ``"="``); args are ``"?var"`` or object names."""

    pred: str
    args: tuple[str, ...]
    positive: bool = True

    def __str__(self) -> str:
        inner = f"({' '.join((self.pred, *self.args))})"
        return inner if self.positive else f"(not {inner})"


@dataclass(frozen=True, slots=True)
class Pattern:
    """"No atom matching ``(pred args)`` is true", the quantified variables ranging over
    the objects of their types (``qtypes``: variable -> type)."""

    pred: str
    args: tuple[str, ...]
    qtypes: tuple[tuple[str, str], ...]

    def __str__(self) -> str:
        qs = " ".join(f"{v} - {t}" for v, t in self.qtypes)
        return f"(forall ({qs}) (not ({' '.join((self.pred, *self.args))})))"


Clause = tuple  # tuple[Lit | Pattern, ...], a conjunction
DNF = tuple  # tuple[Clause, ...], a disjunction; () is false, ((),) is true
TRUE: DNF = ((),)
FALSE: DNF = ()


@dataclass(frozen=True, slots=True)
class Part:
    """One piece of an outcome: when ``cond`` holds in the pre-state, delete ``dels``, add
    ``adds`` and earn ``reward``. ``cond`` is TRUE for the unconditional part."""

    cond: DNF
    adds: tuple[Lit, ...]
    dels: tuple  # Lit | Pattern
    reward: float = 0.0


@dataclass(frozen=True, slots=True)
class Outcome:
    """One flattened outcome: its probability, its unconditional part and its ``when`` parts.

    ``label`` is the path of branch indices through the (nested) ``probabilistic`` effects,
    ``()`` for a deterministic effect and ``("residual",)`` for the PPDDL no-op branch.
    """

    prob: float
    base: Part
    conditional: tuple[Part, ...] = ()
    label: tuple = ()


@dataclass(frozen=True, slots=True)
class NormAction:
    name: str
    params: tuple[tuple[str, str], ...]  # (variable "?x", type)
    pre: DNF
    outcomes: tuple[Outcome, ...]
    span: ast.Span | None = None


@dataclass(frozen=True, slots=True)
class ObsBranch:
    prob: float
    true: tuple[Lit, ...]  # observables reported true
    false: tuple[Lit, ...]  # observables reported false


@dataclass(frozen=True, slots=True)
class NormRule:
    name: str
    last_action: str | None
    params: tuple[tuple[str, str], ...]
    cond: DNF
    branches: tuple[ObsBranch, ...]
    span: ast.Span | None = None


@dataclass(slots=True)
class NormTask:
    """The output of normalization: still lifted, but free of quantifiers and nesting."""

    domain: ast.Domain
    problem: ast.Problem | None
    dialect: str
    types: dict[str, str]  # type -> parent
    objects: tuple[str, ...]  # constants then objects, declaration order
    object_type: dict[str, str]
    objects_of: dict[str, tuple[str, ...]]  # type (and its subtypes) -> objects
    predicates: dict[str, tuple[str, ...]]  # name -> parameter types
    observables: dict[str, tuple[str, ...]]
    actions: tuple[NormAction, ...]
    rules: tuple[NormRule, ...]
    goal: DNF | None
    goal_reward: float
    diagnostics: list[Diagnostic] = field(default_factory=list)


# ---------------------------------------------------------------------------------------
# Helpers


def _where(span: ast.Span | None) -> dict:
    if span is None:
        return {}
    return {"file": span.file, "line": span.line, "column": span.column}


def located(code: str, message: str, span, crumbs=(), expected=None, found=None) -> PopddlError:
    return PopddlError(
        Diagnostic(
            "error",
            code,
            message,
            breadcrumb=tuple(crumbs),
            expected=expected,
            found=found,
            **_where(span),
        )
    )


class _Ctx:
    """What the recursive normalizers need: objects by type, limits, breadcrumbs."""

    def __init__(self, norm: NormTask, config: GroundConfig):
        self.norm = norm
        self.config = config
        self.crumbs: tuple[str, ...] = ()
        self.counter = itertools.count()
        self.file_span: ast.Span | None = None

    def objects_for(self, type_name: str, span) -> tuple[str, ...]:
        objs = self.norm.objects_of.get(type_name)
        if objs is None:
            raise located(
                "G002",
                f"unknown type '{type_name}' in a quantifier or parameter",
                span,
                self.crumbs,
                expected="a type declared in :types (or object)",
                found=type_name,
            )
        return objs

    def warn_empty(self, type_name: str, span) -> None:
        self.norm.diagnostics.append(
            Diagnostic(
                "warning",
                "G003",
                f"quantifier over type '{type_name}' ranges over no objects",
                breadcrumb=self.crumbs,
                **_where(span),
            )
        )


def _term(t: ast.Term, subst: dict[str, str]) -> str:
    if isinstance(t, ast.Var):
        return subst.get(t.name, "?" + t.name)
    return t.name


def _simplify_clause(lits) -> Clause | None:
    """Deduplicate; None if the conjunction is contradictory."""
    seen = set(lits)
    for lit in seen:
        if isinstance(lit, Lit) and Lit(lit.pred, lit.args, not lit.positive) in seen:
            return None
    return tuple(sorted(seen, key=_lit_key))


def _lit_key(lit) -> tuple:
    if isinstance(lit, Lit):
        return (0, lit.pred, lit.args, not lit.positive)
    return (1, lit.pred, lit.args, lit.qtypes)


def _dedupe(clauses) -> DNF:
    out = []
    seen = set()
    for c in clauses:
        if c not in seen:
            seen.add(c)
            out.append(c)
    return tuple(out)


def conj(a: DNF, b: DNF, ctx: _Ctx | None = None, span=None) -> DNF:
    """The DNF of ``a and b`` (clause product), with the configured size limit."""
    if not a or not b:
        return FALSE
    if a == TRUE:
        return b
    if b == TRUE:
        return a
    limit = ctx.config.dnf_limit if ctx is not None else 1 << 30
    if len(a) * len(b) > limit * 4:
        _too_big(ctx, span, len(a) * len(b))
    out = []
    for ca in a:
        for cb in b:
            c = _simplify_clause(ca + cb)
            if c is not None:
                out.append(c)
    out = _dedupe(out)
    if len(out) > limit:
        _too_big(ctx, span, len(out))
    return out


def _too_big(ctx: _Ctx | None, span, size: int):
    limit = ctx.config.dnf_limit if ctx is not None else None
    raise located(
        "G004",
        "condition too large in disjunctive normal form",
        span,
        ctx.crumbs if ctx is not None else (),
        expected=f"at most {limit} clauses (GroundConfig.dnf_limit)",
        found=f"{size} clauses",
    )


def disj(parts, ctx: _Ctx, span) -> DNF:
    out = _dedupe(c for p in parts for c in p)
    if len(out) > ctx.config.dnf_limit:
        _too_big(ctx, span, len(out))
    return out


# ---------------------------------------------------------------------------------------
# Conditions


def _literal_body(cond, positive: bool, out: list) -> bool:
    """Collect ``cond`` as a conjunction of (Atom/Equals, polarity); False if it is not one."""
    if isinstance(cond, ast.Atom | ast.Equals):
        out.append((cond, positive))
        return True
    if isinstance(cond, ast.Not):
        return _literal_body(cond.arg, not positive, out)
    if isinstance(cond, ast.And) and positive:
        return all(_literal_body(a, True, out) for a in cond.args)
    if isinstance(cond, ast.Or) and not positive:
        return all(_literal_body(a, False, out) for a in cond.args)
    return False


def _substitutions(params, ctx: _Ctx, span):
    """Every binding of the quantified variables to objects of their types."""
    domains = []
    for p in params:
        objs = ctx.objects_for(p.type, p.span or span)
        if not objs:
            ctx.warn_empty(p.type, p.span or span)
        domains.append(objs)
    names = [p.name for p in params]
    for combo in itertools.product(*domains):
        yield dict(zip(names, combo, strict=True))


def to_dnf(cond, subst: dict[str, str], positive: bool, ctx: _Ctx) -> DNF:
    """Negation normal form, quantifier expansion and distribution, in one pass."""
    if cond is None:
        return TRUE if positive else FALSE
    if isinstance(cond, ast.Atom):
        return ((Lit(cond.predicate, tuple(_term(a, subst) for a in cond.args), positive),),)
    if isinstance(cond, ast.Equals):
        left, right = _term(cond.left, subst), _term(cond.right, subst)
        if left == right:
            return TRUE if positive else FALSE
        if not left.startswith("?") and not right.startswith("?"):
            return FALSE if positive else TRUE
        args = tuple(sorted((left, right)))
        return ((Lit("=", args, positive),),)
    if isinstance(cond, ast.Not):
        return to_dnf(cond.arg, subst, not positive, ctx)
    if isinstance(cond, ast.Imply):
        if positive:  # not a or b
            return disj(
                [
                    to_dnf(cond.antecedent, subst, False, ctx),
                    to_dnf(cond.consequent, subst, True, ctx),
                ],
                ctx,
                cond.span,
            )
        return conj(
            to_dnf(cond.antecedent, subst, True, ctx),
            to_dnf(cond.consequent, subst, False, ctx),
            ctx,
            cond.span,
        )
    if isinstance(cond, ast.And | ast.Or):
        conjunctive = isinstance(cond, ast.And) == positive
        parts = [to_dnf(a, subst, positive, ctx) for a in cond.args]
        if conjunctive:
            out = TRUE
            for p in parts:
                out = conj(out, p, ctx, cond.span)
                if not out:
                    return FALSE
            return out
        return disj(parts, ctx, cond.span)
    if isinstance(cond, ast.Forall | ast.Exists):
        universal = isinstance(cond, ast.Forall) == positive
        if universal:
            pattern = _as_patterns(cond, subst, positive, ctx)
            if pattern is not None:
                return pattern
            out = TRUE
            for binding in _substitutions(cond.params, ctx, cond.span):
                out = conj(out, to_dnf(cond.body, {**subst, **binding}, positive, ctx), ctx, cond.span)
                if not out:
                    return FALSE
            return out
        parts = [
            to_dnf(cond.body, {**subst, **b}, positive, ctx)
            for b in _substitutions(cond.params, ctx, cond.span)
        ]
        return disj(parts, ctx, cond.span)
    raise located("G001", f"unsupported condition {type(cond).__name__}", getattr(cond, "span", None), ctx.crumbs)


def _as_patterns(cond, subst, positive, ctx: _Ctx) -> DNF | None:
    """A universal over a conjunction whose quantified literals are all negative atoms."""
    lits: list = []
    if not _literal_body(cond.body, positive, lits):
        return None
    qnames = {p.name for p in cond.params}
    for p in cond.params:
        if not ctx.objects_for(p.type, p.span or cond.span):  # unknown types are errors
            ctx.warn_empty(p.type, p.span or cond.span)
            return TRUE  # a universal over no objects holds
    fresh = {p.name: f"?_q{next(ctx.counter)}_{p.name}" for p in cond.params}
    qtypes_of = {fresh[p.name]: p.type for p in cond.params}
    inner = {**subst, **fresh}
    clause = []
    for node, pol in lits:
        names = _var_names(node)
        if not names & qnames:
            sub = to_dnf(node, subst, pol, ctx)
            if sub == FALSE:
                return FALSE
            if sub != TRUE:
                clause.extend(sub[0])
            continue
        if not isinstance(node, ast.Atom) or pol:
            return None
        args = tuple(_term(a, inner) for a in node.args)
        used = tuple((v, t) for v, t in qtypes_of.items() if v in args)
        clause.append(Pattern(node.predicate, args, used))
    c = _simplify_clause(clause)
    return FALSE if c is None else (c,)


def _var_names(node) -> set[str]:
    if isinstance(node, ast.Atom):
        return {a.name for a in node.args if isinstance(a, ast.Var)}
    return {a.name for a in (node.left, node.right) if isinstance(a, ast.Var)}


# ---------------------------------------------------------------------------------------
# Effects


def _combine(a: list[Outcome], b: list[Outcome], ctx: _Ctx, span) -> list[Outcome]:
    """Independent effects in one ``and``: the product of their outcome lists."""
    if len(a) * len(b) > ctx.config.max_outcomes:
        raise located(
            "G005",
            "too many outcomes after flattening probabilistic effects",
            span,
            ctx.crumbs,
            expected=f"at most {ctx.config.max_outcomes} (GroundConfig.max_outcomes)",
            found=f"{len(a) * len(b)}",
        )
    out = []
    for oa in a:
        for ob in b:
            base = Part(
                TRUE,
                oa.base.adds + ob.base.adds,
                oa.base.dels + ob.base.dels,
                oa.base.reward + ob.base.reward,
            )
            label = oa.label + ob.label
            out.append(Outcome(oa.prob * ob.prob, base, oa.conditional + ob.conditional, label))
    return out


_NOOP = Outcome(1.0, Part(TRUE, (), (), 0.0))


def flatten_effect(eff, subst: dict[str, str], ctx: _Ctx, dialect: str, reward_ok=True) -> list[Outcome]:
    """An effect tree as a list of outcomes whose probabilities sum to 1."""
    if eff is None:
        return [_NOOP]
    if isinstance(eff, ast.Atom):
        lit = Lit(eff.predicate, tuple(_term(a, subst) for a in eff.args))
        return [Outcome(1.0, Part(TRUE, (lit,), ()))]
    if isinstance(eff, ast.Not):
        if not isinstance(eff.arg, ast.Atom):
            raise located("G006", "negation in an effect must wrap an atom", eff.span, ctx.crumbs,
                          expected="(not (predicate ...))", found=type(eff.arg).__name__)
        lit = Lit(eff.arg.predicate, tuple(_term(a, subst) for a in eff.arg.args))
        return [Outcome(1.0, Part(TRUE, (), (lit,)))]
    if isinstance(eff, ast.RewardEffect):
        if not reward_ok:
            raise located("G006", "reward effect where only observables are allowed", eff.span, ctx.crumbs)
        if eff.fluent not in ("total-reward", "reward"):
            raise located("G007", f"unsupported numeric fluent '{eff.fluent}'", eff.span, ctx.crumbs,
                          expected="(total-reward) or (reward)", found=eff.fluent)
        amount = -eff.amount if eff.op == "decrease" else eff.amount
        return [Outcome(1.0, Part(TRUE, (), (), float(amount)))]
    if isinstance(eff, ast.AndEffect):
        out = [_NOOP]
        for e in eff.effects:
            out = _combine(out, flatten_effect(e, subst, ctx, dialect, reward_ok), ctx, eff.span)
        return out
    if isinstance(eff, ast.ForallEffect):
        lits: list = []
        if _delete_only(eff.effect, lits):
            fresh = {p.name: f"?_q{next(ctx.counter)}_{p.name}" for p in eff.params}
            for p in eff.params:
                if not ctx.objects_for(p.type, p.span or eff.span):
                    ctx.warn_empty(p.type, p.span or eff.span)
                    return [_NOOP]  # a forall over no objects does nothing
            qtypes_of = {fresh[p.name]: p.type for p in eff.params}
            inner = {**subst, **fresh}
            dels = []
            for atom in lits:
                args = tuple(_term(a, inner) for a in atom.args)
                used = tuple((v, t) for v, t in qtypes_of.items() if v in args)
                dels.append(Pattern(atom.predicate, args, used) if used else Lit(atom.predicate, args))
            return [Outcome(1.0, Part(TRUE, (), tuple(dels)))]
        out = [_NOOP]
        for b in _substitutions(eff.params, ctx, eff.span):
            out = _combine(out, flatten_effect(eff.effect, {**subst, **b}, ctx, dialect, reward_ok), ctx, eff.span)
        return out
    if isinstance(eff, ast.When):
        if not reward_ok:
            raise located("G006", "'when' inside an observation distribution", eff.span, ctx.crumbs)
        guard = to_dnf(eff.condition, subst, True, ctx)
        inner = flatten_effect(eff.effect, subst, ctx, dialect, reward_ok)
        out = []
        for o in inner:
            parts = [Part(conj(guard, p.cond, ctx, eff.span), p.adds, p.dels, p.reward) for p in (o.base, *o.conditional)]
            parts = [p for p in parts if p.cond and (p.adds or p.dels or p.reward)]
            out.append(Outcome(o.prob, Part(TRUE, (), ()), tuple(parts), o.label))
        return out
    if isinstance(eff, ast.Probabilistic):
        weights = [float(b.weight) for b in eff.branches]
        for b in eff.branches:
            if b.weight < 0:
                raise located("G008", "negative branch weight", b.span or eff.span, ctx.crumbs,
                              expected="a weight >= 0", found=str(b.weight))
        total = sum(weights)
        residual = 0.0
        if dialect == "ppddl":
            if total > 1.0 + ctx.config.probability_tolerance:
                raise located("G008", "PPDDL branch probabilities sum above 1", eff.span, ctx.crumbs,
                              expected="a sum <= 1", found=f"{total:g}")
            residual = max(0.0, 1.0 - total)
            if residual <= ctx.config.probability_tolerance:
                residual = 0.0
            scale = 1.0 / (total + residual) if total + residual > 0 else 0.0
        else:
            if total <= 0:
                raise located("G008", "probabilistic effect with no positive weight", eff.span, ctx.crumbs,
                              expected="at least one weight > 0", found="all weights 0")
            scale = 1.0 / total
        out = []
        for i, (w, b) in enumerate(zip(weights, eff.branches, strict=True)):
            if w <= 0:
                continue
            for o in flatten_effect(b.effect, subst, ctx, dialect, reward_ok):
                out.append(Outcome(o.prob * w * scale, o.base, o.conditional, (i, *o.label)))
        if residual > 0:
            out.append(Outcome(residual * scale, Part(TRUE, (), ()), (), ("residual",)))
        if len(out) > ctx.config.max_outcomes:
            raise located("G005", "too many outcomes after flattening probabilistic effects", eff.span,
                          ctx.crumbs, expected=f"at most {ctx.config.max_outcomes}", found=str(len(out)))
        return out
    raise located("G001", f"unsupported effect {type(eff).__name__}", getattr(eff, "span", None), ctx.crumbs)


def _delete_only(eff, out: list) -> bool:
    if isinstance(eff, ast.Not) and isinstance(eff.arg, ast.Atom):
        out.append(eff.arg)
        return True
    if isinstance(eff, ast.AndEffect):
        return all(_delete_only(e, out) for e in eff.effects)
    return False


# ---------------------------------------------------------------------------------------
# The stage


def _type_table(domain: ast.Domain) -> dict[str, str]:
    types = {"object": ""}
    for t in domain.types:
        if t.name != "object":
            types[t.name] = t.parent or "object"
    for t in domain.types:
        if t.parent not in types and t.parent != "":
            raise located("G002", f"type '{t.name}' has undeclared parent '{t.parent}'", t.span,
                          ("domain", ":types"), expected="a declared type", found=t.parent)
    return types


def _ancestors(t: str, types: dict[str, str], span) -> list[str]:
    chain = []
    seen = set()
    while t:
        if t in seen:
            raise located("G002", f"cyclic type hierarchy at '{t}'", span, ("domain", ":types"))
        seen.add(t)
        chain.append(t)
        t = types.get(t, "")
    return chain


def normalize(domain: ast.Domain, problem: ast.Problem | None, config: GroundConfig) -> NormTask:
    dialect = domain.dialect
    if problem is not None and problem.dialect == "ppddl":
        dialect = "ppddl"
    types = _type_table(domain)
    objects: list[str] = []
    object_type: dict[str, str] = {}
    decls = list(domain.constants) + (list(problem.objects) if problem is not None else [])
    for d in decls:
        if d.type not in types:
            raise located("G002", f"object '{d.name}' has undeclared type '{d.type}'", d.span,
                          ("objects",), expected="a declared type", found=d.type)
        if d.name in object_type:
            if object_type[d.name] != d.type:
                raise located("G009", f"object '{d.name}' declared twice with different types", d.span,
                              ("objects",), expected=object_type[d.name], found=d.type)
            continue
        object_type[d.name] = d.type
        objects.append(d.name)
    objects_of: dict[str, list[str]] = {t: [] for t in types}
    for o in objects:
        for t in _ancestors(object_type[o], types, None):
            objects_of[t].append(o)
    norm = NormTask(
        domain=domain,
        problem=problem,
        dialect=dialect,
        types=types,
        objects=tuple(objects),
        object_type=object_type,
        objects_of={t: tuple(v) for t, v in objects_of.items()},
        predicates={p.name: tuple(v.type for v in p.params) for p in domain.predicates},
        observables={p.name: tuple(v.type for v in p.params) for p in domain.observables},
        actions=(),
        rules=(),
        goal=None,
        goal_reward=0.0,
    )
    ctx = _Ctx(norm, config)
    actions = []
    for a in domain.actions:
        ctx.crumbs = (f"action '{a.name}'",)
        for p in a.parameters:
            ctx.objects_for(p.type, p.span or a.span)
        params = tuple(("?" + p.name, p.type) for p in a.parameters)
        ctx.crumbs = (f"action '{a.name}'", "precondition")
        pre = to_dnf(a.precondition, {}, True, ctx)
        ctx.crumbs = (f"action '{a.name}'", "effect")
        outcomes = flatten_effect(a.effect, {}, ctx, dialect)
        actions.append(NormAction(a.name, params, pre, tuple(outcomes), a.span))
    norm.actions = tuple(actions)
    schema_names = {a.name for a in domain.actions}
    rules = []
    for r in domain.observations:
        ctx.crumbs = (f"observation '{r.name}'",)
        if r.last_action not in (None, "init") and r.last_action not in schema_names:
            raise located("G011", f"observation '{r.name}' names an unknown :last-action", r.span,
                          ctx.crumbs, expected="init or an action name", found=r.last_action)
        for p in r.parameters:
            ctx.objects_for(p.type, p.span or r.span)
        params = tuple(("?" + p.name, p.type) for p in r.parameters)
        ctx.crumbs = (f"observation '{r.name}'", "condition")
        cond = to_dnf(r.condition, {}, True, ctx)
        ctx.crumbs = (f"observation '{r.name}'", "distribution")
        outs = flatten_effect(r.distribution, {}, ctx, dialect, reward_ok=False)
        branches = tuple(ObsBranch(o.prob, o.base.adds, tuple(o.base.dels)) for o in outs)
        rules.append(NormRule(r.name, r.last_action, params, cond, branches, r.span))
    norm.rules = tuple(rules)
    if problem is not None:
        if problem.goal is not None:
            ctx.crumbs = ("problem", ":goal")
            norm.goal = to_dnf(problem.goal, {}, True, ctx)
        norm.goal_reward = float(problem.goal_reward or 0.0)
    return norm


def format_dnf(d: DNF | None) -> str:
    if d is None:
        return "(none)"
    if d == TRUE:
        return "true"
    if d == FALSE:
        return "false"
    return " | ".join("(and " + " ".join(str(lit) for lit in c) + ")" if c else "true" for c in d)


def dump_normalized(norm: NormTask) -> list[dict]:
    """A JSON-ready view of the normalized actions, rules and goal."""
    out = []
    for a in norm.actions:
        outs = []
        for o in a.outcomes:
            outs.append({
                "prob": o.prob,
                "label": list(o.label),
                "add": [str(x) for x in o.base.adds],
                "del": [str(x) for x in o.base.dels],
                "reward": o.base.reward,
                "when": [
                    {"if": format_dnf(p.cond), "add": [str(x) for x in p.adds],
                     "del": [str(x) for x in p.dels], "reward": p.reward}
                    for p in o.conditional
                ],
            })
        out.append({
            "action": a.name,
            "parameters": [f"{v} - {t}" for v, t in a.params],
            "precondition": format_dnf(a.pre),
            "outcomes": outs,
        })
    for r in norm.rules:
        out.append({
            "observation": r.name,
            "last_action": r.last_action,
            "parameters": [f"{v} - {t}" for v, t in r.params],
            "condition": format_dnf(r.cond),
            "branches": [
                {"prob": b.prob, "true": [str(x) for x in b.true], "false": [str(x) for x in b.false]}
                for b in r.branches
            ],
        })
    out.append({"goal": format_dnf(norm.goal), "goal_reward": norm.goal_reward})
    return out
