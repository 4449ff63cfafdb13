"""Stage 8: the learned model as a PO-PDDL AST (deterministic, shared by every backend).

The text is produced by :func:`popddl.lang.writer.write` from these nodes, never by string
templates. Two encodings of "which action just ran" for observation rules:

* ``last-action`` (the authors' current syntax): ``:last-action OP`` (``init`` for the
  initial observation). The rule's parameters are not bound to the action's arguments, so
  the condition carries the successor-state literals the action guarantees (its context),
  which pick out the objects it acted on.
* ``marker`` (the paper's appendix, the authors' example domain): a constant per operator
  mode of type ``last_action_marker``, predicates ``last_action_N_param``; every outcome
  clears the markers and sets its own with the action's arguments, and a rule's condition
  tests the marker, which binds the arguments exactly.
"""

from __future__ import annotations

from popddl.lang import ast
from popddl.learn.artifacts import (
    Concepts,
    LiftedLiteral,
    ObservationModel,
    ObservationRuleSpec,
    OperatorModel,
)

MARKER_TYPE = "last_action_marker"


def _term(a: str):
    return ast.Var(a[1:]) if a.startswith("?") else ast.Name(a)


def _atom(pred: str, args) -> ast.Atom:
    return ast.Atom(pred, tuple(_term(a) for a in args))


def _literal(lit: LiftedLiteral):
    atom = _atom(lit.predicate, lit.args)
    return atom if lit.value else ast.Not(atom)


def _params(types) -> tuple[ast.TypedVar, ...]:
    return tuple(ast.TypedVar(f"arg{k}", t) for k, t in enumerate(types))


def _and(items):
    items = tuple(items)
    return items[0] if len(items) == 1 else ast.And(items)


def _and_effect(items):
    items = tuple(items)
    return items[0] if len(items) == 1 else ast.AndEffect(items)


def marker_name(op: str, label: str) -> str:
    return f"{op}_{label}"


def _marker_pred(arity: int) -> str:
    return f"last_action_{arity}_param"


def _marker_vars(arity: int) -> tuple[ast.TypedVar, ...]:
    return (ast.TypedVar("m", MARKER_TYPE), *tuple(ast.TypedVar(f"x{k}", "object") for k in range(arity)))


def _clear_markers(arities, keep: tuple[str, int] | None = None):
    """Effects that delete every marker atom (but the one this outcome sets, to avoid
    asserting and deleting one atom in one outcome)."""
    out = []
    for n in sorted(arities):
        vs = _marker_vars(n)
        atom = ast.Atom(_marker_pred(n), tuple(ast.Var(v.name) for v in vs))
        body = ast.Not(atom)
        if keep is not None and keep[1] == n:
            same = [ast.Equals(ast.Var("m"), ast.Name(keep[0]))] + [
                ast.Equals(ast.Var(f"x{k}"), ast.Var(f"arg{k}")) for k in range(n)
            ]
            body = ast.When(ast.Not(_and(same)), body)
        out.append(ast.ForallEffect(vs, body))
    return out


def _no_marker(arities):
    out = []
    for n in sorted(arities):
        vs = _marker_vars(n)
        out.append(
            ast.Forall(vs, ast.Not(ast.Atom(_marker_pred(n), tuple(ast.Var(v.name) for v in vs))))
        )
    return out


def _action(op: OperatorModel, encoding: str, arities) -> ast.Action:
    pre = [_literal(lit) for lit in op.precondition]
    for c in op.constraints:
        args = [c.param, "?v"] if c.var_position == 1 else ["?v", c.param]
        pre.append(
            ast.Forall((ast.TypedVar("v", c.var_type),), ast.Not(_atom(c.predicate, args)))
        )
    outcomes = []
    for m in op.modes:
        eff = [_literal(lit) for lit in m.effect]
        if encoding == "marker":
            n = len(op.param_types)
            name = marker_name(op.name, m.label)
            eff += _clear_markers(arities, keep=(name, n))
            eff.append(
                ast.Atom(
                    _marker_pred(n),
                    (ast.Name(name), *tuple(ast.Var(f"arg{k}") for k in range(n))),
                )
            )
        outcomes.append((m.probability, eff))
    parts = []
    if op.reward is not None and op.reward != 0:
        amount = round(-op.reward, 6)
        parts.append(ast.RewardEffect("decrease" if amount > 0 else "increase", "total-reward", abs(amount)))
    if len(outcomes) == 1:
        parts += outcomes[0][1]
    elif outcomes:
        parts.append(
            ast.Probabilistic(tuple(ast.Branch(p, ast.AndEffect(tuple(e))) for p, e in outcomes))
        )
    effect = ast.AndEffect(tuple(parts))
    return ast.Action(
        name=op.name,
        parameters=_params(op.param_types),
        precondition=_and(pre) if pre else None,
        effect=effect,
    )


def _rule(r: ObservationRuleSpec, op: OperatorModel | None, encoding: str, arities):
    truth = _atom(r.predicate, r.pattern)
    cond = [_literal(lit) for lit in r.condition] + [truth if r.truth else ast.Not(truth)]
    var_types = dict(r.var_types)
    last_action = None
    if encoding == "marker":
        if op is None:
            cond = _no_marker(arities) + cond
        else:
            n = len(op.param_types)
            for k in range(n):
                var_types.setdefault(f"?arg{k}", op.param_types[k])
            markers = [
                ast.Atom(
                    _marker_pred(n),
                    (ast.Name(marker_name(op.name, m.label)), *tuple(ast.Var(f"arg{k}") for k in range(n))),
                )
                for m in op.modes
            ]
            cond = [markers[0] if len(markers) == 1 else ast.Or(tuple(markers)), *cond]
    else:
        last_action = "init" if op is None else op.name
        cond = [_literal(lit) for lit in r.context] + cond
    order = sorted(var_types, key=lambda v: (not v.startswith("?arg"), int(v.lstrip("?argobs") or 0)))
    params = tuple(ast.TypedVar(v[1:], var_types[v]) for v in order)
    obs = _atom(f"obs_{r.predicate}", r.pattern)
    p = r.p_positive
    none = r.p_unreported
    branches = [ast.Branch(p, obs), ast.Branch(round(1.0 - p - none, 6), ast.Not(obs))]
    if none > 0:  # an unknown reading: the rule reports nothing
        branches.append(ast.Branch(none, ast.AndEffect()))
    dist = ast.Probabilistic(tuple(branches))
    return ast.ObservationRule(
        name=r.name,
        last_action=last_action,
        parameters=params,
        condition=_and(cond),
        distribution=dist,
    )


def build_domain(
    name: str,
    concepts: Concepts,
    operators: list[OperatorModel],
    observables: list[str],
    observations: ObservationModel | None,
    encoding: str = "last-action",
) -> ast.Domain:
    ptypes = {p.name: p.param_types for p in concepts.predicates}
    types = [ast.TypeDecl(t.name, t.parent) for t in concepts.types]
    predicates = [
        ast.PredicateDecl(p.name, tuple(ast.TypedVar(f"x{k}", t) for k, t in enumerate(p.param_types)))
        for p in concepts.predicates
    ]
    constants: list[ast.ObjectDecl] = []
    arities = sorted({len(op.param_types) for op in operators})
    marker = encoding == "marker" and bool(operators)
    if marker:
        types.append(ast.TypeDecl(MARKER_TYPE))
        for op in operators:
            for m in op.modes:
                constants.append(ast.ObjectDecl(marker_name(op.name, m.label), MARKER_TYPE))
        for n in arities:
            predicates.append(ast.PredicateDecl(_marker_pred(n), _marker_vars(n)))
    obs_decls = []
    if observables:
        obs_decls.append(ast.PredicateDecl("obs-nothing"))
        for p in observables:
            obs_decls.append(
                ast.PredicateDecl(
                    f"obs_{p}", tuple(ast.TypedVar(f"x{k}", t) for k, t in enumerate(ptypes[p]))
                )
            )
    enc = "marker" if marker else "last-action"
    actions = [_action(op, enc, arities) for op in operators]
    by_name = {op.name: op for op in operators}
    rules = [
        _rule(r, by_name.get(r.operator) if r.operator else None, enc, arities)
        for r in (observations.rules if observations else [])
    ]
    requirements = [
        ":strips",
        ":typing",
        ":negative-preconditions",
        ":universal-preconditions",
        ":probabilistic-effects",
        ":fluents",
    ]
    if marker:
        requirements += [":conditional-effects", ":equality"]
    return ast.Domain(
        name=name,
        requirements=tuple(requirements),
        types=tuple(types),
        constants=tuple(constants),
        predicates=tuple(predicates),
        observables=tuple(obs_decls),
        functions=(ast.PredicateDecl("total-reward"),),
        actions=tuple(actions),
        observations=tuple(rules),
    )
