"""AST -> canonical PO-PDDL text.

The canonical form: sections in a fixed order (requirements, types, constants, predicates,
observables, functions, actions, observation rules; problem: domain, requirements, objects,
init, init-belief, goal, goal-reward, metric), two-space indentation, an expression on one
line when it fits in 88 columns and otherwise one argument per line, names lower-case,
numbers that read back to the same float (integers without ``.0``, others by ``repr``).
``parse_text(write(x), dialect=x.dialect) == x`` for every tree the parser can produce.
Names that the grammar could not read back (``and`` as a predicate, ``a.b``) raise
ValueError instead of producing a file that would not parse.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from popddl.lang import ast
from popddl.util.io import atomic_write_text

WIDTH = 88
_NAME = re.compile(r"[a-z][a-z0-9_\-]*\Z")
# Words the grammar reads as keywords where a predicate or observable name may stand.
RESERVED = frozenset(
    [
        "and",
        "or",
        "not",
        "imply",
        "exists",
        "forall",
        "all",
        "when",
        "probabilistic",
        "increase",
        "decrease",
        "assign",
        "prob",
        "joint",
        "oneof",
    ]
)


def number(x: float) -> str:
    """Shortest text that reads back to exactly ``x``."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write the non-finite number {x!r}")
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _name(n: str, *, predicate: bool = False) -> str:
    if not _NAME.match(n):
        raise ValueError(
            f"{n!r} is not a PDDL name (lower-case letter, then letters, digits, - or _)"
        )
    if predicate and n in RESERVED:
        raise ValueError(f"{n!r} is a keyword and cannot name a predicate or observable")
    return n


def _var(n: str) -> str:
    if not _NAME.match(n):
        raise ValueError(f"'?{n}' is not a PDDL variable")
    return "?" + n


# ---------------------------------------------------------------------------------------
# S-expressions with line breaking


@dataclass
class _Pair:
    """``weight effect`` inside ``probabilistic``: kept together on one line."""

    weight: str
    item: object


def _flat(node) -> str:
    if isinstance(node, str):
        return node
    if isinstance(node, _Pair):
        return f"{node.weight} {_flat(node.item)}"
    return "(" + " ".join(_flat(x) for x in node) + ")"


def _fmt(node, indent: int) -> str:
    flat = _flat(node)
    if isinstance(node, str) or indent + len(flat) <= WIDTH:
        return flat
    if isinstance(node, _Pair):
        return f"{node.weight} " + _fmt(node.item, indent + len(node.weight) + 1)
    head = []
    i = 0
    while i < len(node) and isinstance(node[i], str):
        head.append(node[i])
        i += 1
    if not node[i:]:
        return flat
    pad = " " * (indent + 2)
    lines = ["(" + " ".join(head)]
    lines += [pad + _fmt(child, indent + 2) for child in node[i:]]
    return "\n".join(lines) + "\n" + " " * indent + ")"


def _term(t: ast.Term) -> str:
    return _var(t.name) if isinstance(t, ast.Var) else _name(t.name)


def _typed(items, make) -> str:
    """``?a ?b - t ?c - u``; untyped lists (all ``object``) stay bare, as PPDDL writes them."""
    if all(t == "object" for _, t in items):
        return " ".join(make(n) for n, _ in items)
    parts: list[str] = []
    i = 0
    while i < len(items):
        j = i
        while j < len(items) and items[j][1] == items[i][1]:
            j += 1
        parts.extend(make(n) for n, _ in items[i:j])
        parts += ["-", _name(items[i][1])]
        i = j
    return " ".join(parts)


def _params(params) -> str:
    return "(" + _typed([(p.name, p.type) for p in params], _var) + ")"


def _sexp(node):
    """A condition, effect or distribution as nested lists of strings."""
    if isinstance(node, ast.Atom):
        return [_name(node.predicate, predicate=True), *(_term(t) for t in node.args)]
    if isinstance(node, ast.Not):
        return ["not", _sexp(node.arg)]
    if isinstance(node, ast.Equals):
        return ["=", _term(node.left), _term(node.right)]
    if isinstance(node, ast.And):
        return ["and", *(_sexp(a) for a in node.args)]
    if isinstance(node, ast.Or):
        return ["or", *(_sexp(a) for a in node.args)]
    if isinstance(node, ast.Imply):
        return ["imply", _sexp(node.antecedent), _sexp(node.consequent)]
    if isinstance(node, ast.Forall):
        return ["forall", _params(node.params), _sexp(node.body)]
    if isinstance(node, ast.Exists):
        return ["exists", _params(node.params), _sexp(node.body)]
    if isinstance(node, ast.AndEffect):
        return ["and", *(_sexp(e) for e in node.effects)]
    if isinstance(node, ast.When):
        return ["when", _sexp(node.condition), _sexp(node.effect)]
    if isinstance(node, ast.ForallEffect):
        return ["forall", _params(node.params), _sexp(node.effect)]
    if isinstance(node, ast.Probabilistic):
        return ["probabilistic", *(_Pair(number(b.weight), _sexp(b.effect)) for b in node.branches)]
    if isinstance(node, ast.RewardEffect):
        if node.op not in ("increase", "decrease", "assign"):
            raise ValueError(f"unknown reward operation {node.op!r}")
        return [node.op, f"({_name(node.fluent)})", number(node.amount)]
    if isinstance(node, ast.FunctionInit):
        return ["=", f"({_name(node.fluent)})", number(node.value)]
    if isinstance(node, ast.BeliefFact):
        return _sexp(node.literal)
    if isinstance(node, ast.BeliefProb):
        return ["prob", _sexp(node.atom), number(node.probability)]
    if isinstance(node, ast.BeliefJoint):
        return ["joint", number(node.probability), ["and", *(_sexp(x) for x in node.literals)]]
    if isinstance(node, ast.BeliefOneOf):
        return ["oneof", *(["and", *(_sexp(x) for x in alt)] for alt in node.alternatives)]
    raise TypeError(f"cannot write {type(node).__name__} as an expression")


# ---------------------------------------------------------------------------------------
# Definitions


def _section(lines: list[str], keyword: str, items: list[str]) -> None:
    if not items:
        lines.append(f"  ({keyword})")
        return
    one = f"  ({keyword} " + " ".join(items) + ")"
    if len(one) <= WIDTH and "\n" not in one:
        lines.append(one)
        return
    lines.append(f"  ({keyword}")
    lines.extend("    " + item for item in items)
    lines.append("  )")


def _decl(d: ast.PredicateDecl) -> str:
    inner = _typed([(p.name, p.type) for p in d.params], _var)
    return f"({_name(d.name, predicate=True)}{' ' + inner if inner else ''})"


def _typed_lines(pairs) -> list[str]:
    """One line per run of names sharing a type, as authors write `:objects`."""
    if all(t == "object" for _, t in pairs):
        return [" ".join(_name(n) for n, _ in pairs)] if pairs else []
    out, i = [], 0
    while i < len(pairs):
        j = i
        while j < len(pairs) and pairs[j][1] == pairs[i][1]:
            j += 1
        suffix = f" - {_name(pairs[i][1])}"
        line: list[str] = []
        for n, _ in pairs[i:j]:
            # Long runs (the authors' marker constants) wrap, each line keeping its type.
            if line and len(" ".join([*line, n]) + suffix) > WIDTH - 4:
                out.append(" ".join(line) + suffix)
                line = []
            line.append(_name(n))
        out.append(" ".join(line) + suffix)
        i = j
    return out


def _keyword_part(lines: list[str], keyword: str, node) -> None:
    text = _fmt(_sexp(node), 4)
    if len(keyword) + 5 + len(text.split("\n")[0]) <= WIDTH and "\n" not in text:
        lines.append(f"    {keyword} {text}")
    else:
        lines.append(f"    {keyword}")
        lines.append("      " + _fmt(_sexp(node), 6))


def write_domain(d: ast.Domain) -> str:
    lines = [f"(define (domain {_name(d.name)})"]
    if d.requirements:
        _section(lines, ":requirements", [_requirement(r) for r in d.requirements])
    if d.types:
        _section(lines, ":types", _typed_lines([(t.name, t.parent) for t in d.types]))
    if d.constants:
        _section(lines, ":constants", _typed_lines([(c.name, c.type) for c in d.constants]))
    if d.predicates:
        _section(lines, ":predicates", [_decl(p) for p in d.predicates])
    if d.observables:
        _section(lines, ":observables", [_decl(p) for p in d.observables])
    if d.functions:
        _section(lines, ":functions", [_decl(p) for p in d.functions])
    for a in d.actions:
        lines.append("")
        lines.append(f"  (:action {_name(a.name)}")
        lines.append(f"    :parameters {_params(a.parameters)}")
        if a.precondition is not None:
            _keyword_part(lines, ":precondition", a.precondition)
        if a.effect is not None:
            _keyword_part(lines, ":effect", a.effect)
        lines.append("  )")
    for r in d.observations:
        lines.append("")
        lines.append(f"  (:observation {_name(r.name)}")
        if r.last_action is not None:
            lines.append(f"    :last-action {_name(r.last_action)}")
        lines.append(f"    :parameters {_params(r.parameters)}")
        if r.condition is not None:
            _keyword_part(lines, ":condition", r.condition)
        if r.distribution is not None:
            _keyword_part(lines, ":distribution", r.distribution)
        lines.append("  )")
    lines.append(")")
    return "\n".join(lines) + "\n"


def _requirement(r: str) -> str:
    if not re.match(r":[a-z][a-z0-9_\-]*\Z", r):
        raise ValueError(f"{r!r} is not a requirement such as :strips")
    return r


def write_problem(p: ast.Problem) -> str:
    lines = [f"(define (problem {_name(p.name)})", f"  (:domain {_name(p.domain_name)})"]
    if p.requirements:
        _section(lines, ":requirements", [_requirement(r) for r in p.requirements])
    if p.objects:
        _section(lines, ":objects", _typed_lines([(o.name, o.type) for o in p.objects]))
    if p.init is not None:
        _section(lines, ":init", [_fmt(_sexp(i), 4) for i in p.init])
    if p.init_belief is not None:
        _section(lines, ":init-belief", [_fmt(_sexp(e), 4) for e in p.init_belief])
    if p.goal is not None:
        text = _fmt(_sexp(p.goal), 4)
        if "\n" in text or len(text) + 10 > WIDTH:
            lines += ["  (:goal", "    " + text, "  )"]
        else:
            lines.append(f"  (:goal {text})")
    if p.goal_reward is not None:
        lines.append(f"  (:goal-reward {number(p.goal_reward)})")
    if p.metric is not None:
        if p.metric.direction not in ("maximize", "minimize"):
            raise ValueError(f"unknown metric direction {p.metric.direction!r}")
        lines.append(f"  (:metric {p.metric.direction} ({_name(p.metric.fluent)}))")
    lines.append(")")
    return "\n".join(lines) + "\n"


def write(node) -> str:
    """Canonical text for a Domain, Problem, PddlFile, condition, effect or belief entry."""
    if isinstance(node, ast.PddlFile):
        return "\n".join(write(d) for d in node.definitions)
    if isinstance(node, ast.Domain):
        return write_domain(node)
    if isinstance(node, ast.Problem):
        return write_problem(node)
    return _fmt(_sexp(node), 0)


def write_file(path, node) -> None:
    """Write ``node`` canonically to ``path``; the text is built first and the file
    replaced atomically, so a failure never leaves a partial file."""
    atomic_write_text(path, write(node))
