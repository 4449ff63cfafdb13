"""Text -> AST for PO-PDDL, the paper's appendix dialect and PPDDL.

One LALR grammar (``grammar.lark``) is built lazily once per process. A bottom-up builder
(one method per grammar rule, in the style of a lark Transformer) turns the parse tree into
the frozen AST of :mod:`popddl.lang.ast`, with spans. Positions are taken from the tokens
the grammar keeps (parentheses, section keywords) rather than from lark's
``propagate_positions``, and the walk is a plain recursion rather than ``v_args``-wrapped
callbacks: on the authors' domain the parse is about 1.5x faster and the tree-to-AST step
about 4x faster, with identical spans
(``tests/lang/test_spans.py`` compares them node for node). Every
syntax problem becomes a :class:`popddl.diagnostics.PopddlError` whose diagnostic carries
file:line:column, a breadcrumb ("domain 'x' > action 'open' > effect"), what was expected
in words, what was found and a stable ``P`` code.

Dialect: ``"po-pddl"``, ``"ppddl"`` or ``"auto"``. ``auto`` decides per definition from
clear signs (see :func:`detect_dialect`); a problem takes the dialect of its domain when the
two are read together (same file here, or :func:`popddl.lang.check.load`).
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.lang import ast
from popddl.lang.writer import RESERVED
from popddl.util.gcpause import gc_paused

if TYPE_CHECKING:  # lark is imported when a file needs it (the fast reader does not)
    from lark import Lark, Token, Tree
    from lark.exceptions import UnexpectedInput

DIALECTS = ("auto", "po-pddl", "ppddl")

# ---------------------------------------------------------------------------------------
# The grammar, built once


@lru_cache(maxsize=1)
def grammar() -> Lark:
    """The shared LALR parser (building the tables costs ~50 ms, so do it once)."""
    from lark import Lark

    text = (Path(__file__).with_name("grammar.lark")).read_text(encoding="utf-8")
    return Lark(
        text,
        parser="lalr",
        lexer="contextual",
        propagate_positions=False,
        maybe_placeholders=False,
    )


# Words for terminals in "expected ..." messages (never lark's internal names).
_TERMINAL_WORDS = {
    "NAME": "a name",
    "VARIABLE": "a variable such as ?x",
    "NUMBER": "a number",
    "REQUIREMENT": "a requirement such as :strips",
    "$END": "end of input",
}


@lru_cache(maxsize=1)
def _terminal_words() -> dict[str, str]:
    words = dict(_TERMINAL_WORDS)
    for term in grammar().terminals:
        if term.name in words:
            continue
        if term.pattern.type == "str":
            words[term.name] = f"'{term.pattern.value}'"
    return words


def _expected_words(names) -> str:
    words = _terminal_words()
    out = sorted({words.get(n, n.lower().lstrip("_")) for n in names})
    # Punctuation first, keywords next, then the classes of tokens: easiest to read.
    out.sort(key=lambda w: (not w.startswith("'") or w[1:2].isalpha(), w.startswith("a"), w))
    if len(out) == 1:
        return out[0]
    if len(out) > 12:
        out = [*out[:12], "..."]
    return "one of " + ", ".join(out)


def _found_words(tok: Token) -> str:
    if tok.type == "$END":
        return "end of input"
    kind = {
        "NAME": "name",
        "VARIABLE": "variable",
        "NUMBER": "number",
        "REQUIREMENT": "keyword",
    }.get(tok.type)
    if kind:
        return f"{kind} '{tok.value}'"
    if tok.value and (tok.value[0].isalpha() or tok.value[0] == ":"):
        return f"keyword '{tok.value}'"
    return f"'{tok.value}'"


# ---------------------------------------------------------------------------------------
# Breadcrumbs: a cheap scan of the text before a position, used only when reporting.

_SCAN = re.compile(r";[^\n]*|\(|\)|[^\s()]+")
_PART_WORDS = {
    ":parameters": "parameters",
    ":precondition": "precondition",
    ":effect": "effect",
    ":last-action": "last-action",
    ":condition": "condition",
    ":distribution": "distribution",
}


def breadcrumb(text: str, pos: int) -> tuple[str, ...]:
    """Which definition / action / rule / section encloses character offset ``pos``."""
    stack: list[list] = []  # frames: [head, name, part]
    for m in _SCAN.finditer(text, 0, max(0, pos)):
        word = m.group()
        if word[0] == ";":
            continue
        if word == "(":
            stack.append([None, None, None])
        elif word == ")":
            if stack:
                frame = stack.pop()
                # `(domain x)` inside `(define ...)` names the definition.
                if stack and stack[-1][0] == "define" and frame[0] in ("domain", "problem"):
                    stack[-1][1] = (frame[0], frame[1])
        elif stack:
            frame = stack[-1]
            low = word.lower()
            if frame[0] is None:
                frame[0] = low
            elif frame[1] is None and frame[0] in ("domain", "problem", ":action", ":observation"):
                frame[1] = low
            elif frame[0] in (":action", ":observation") and low in _PART_WORDS:
                frame[2] = _PART_WORDS[low]
    crumbs: list[str] = []
    for head, name, part in stack:
        if head == "define":
            if name:
                crumbs.append(f"{name[0]} '{name[1]}'")
            else:
                crumbs.append("definition")
        elif head in (":action", ":observation"):
            kind = "action" if head == ":action" else "observation"
            crumbs.append(f"{kind} '{name}'" if name else kind)
            if part:
                crumbs.append(part)
        elif head is not None and head.startswith(":") and crumbs[-1:] != [head[1:]]:
            crumbs.append(head[1:])
    return tuple(crumbs)


def _line_col(text: str, pos: int) -> tuple[int, int]:
    line = text.count("\n", 0, pos) + 1
    start = text.rfind("\n", 0, pos) + 1
    return line, pos - start + 1


# ---------------------------------------------------------------------------------------
# Numbers


def parse_number(text: str) -> float:
    """``3/4``, ``.8``, ``1e-3``, ``-2`` -> float; ValueError for ``1/0`` or overflow."""
    if "/" in text:
        num, den = text.split("/")
        if float(den) == 0:
            raise ValueError("division by zero")
        value = int(num) / int(den)
    else:
        value = float(text)
    if not math.isfinite(value):
        raise ValueError("not a finite number")
    return value


# ---------------------------------------------------------------------------------------
# Tree -> AST


_STRUCTURAL = frozenset(
    ["LP", "RP"]
    + [
        "K_" + k
        for k in [
            "REQUIREMENTS",
            "TYPES",
            "CONSTANTS",
            "PREDICATES",
            "OBSERVABLES",
            "FUNCTIONS",
            "ACTION",
            "OBSERVATION",
            "PARAMETERS",
            "PRECONDITION",
            "EFFECT",
            "LAST_ACTION",
            "CONDITION",
            "DISTRIBUTION",
            "DOMAIN",
            "OBJECTS",
            "INIT",
            "INIT_BELIEF",
            "GOAL",
            "GOAL_REWARD",
            "METRIC",
        ]
    ]
)


class _Meta:
    """Where a rule matched: from its first to its last token (lark's Meta, cheaper)."""

    __slots__ = ("column", "empty", "end_column", "end_line", "line", "start_pos")

    def __init__(self, first: Token | None, last: Token | None):
        self.empty = first is None
        if first is not None:
            self.line, self.column, self.start_pos = first.line, first.column, first.start_pos
            self.end_line, self.end_column = last.end_line, last.end_column


class _Empty:
    """``()`` where a precondition, effect, condition or goal may stand."""


_EMPTY = _Empty()


class _BuildError(Exception):
    def __init__(self, code: str, message: str, pos: int, expected=None, found=None):
        super().__init__(message)
        self.code, self.message, self.pos = code, message, pos
        self.expected, self.found = expected, found


class _Builder:
    """Bottom-up tree -> AST, one method per rule (called with the rule's meta and the
    already-built children). A plain walk: lark's ``v_args`` wrappers cost a third of the
    parse time on large domains."""

    def __init__(self, file: str, text: str):
        self.file = file
        self.text = text
        self.warnings: list[Diagnostic] = []

    def transform(self, tree: Tree):
        """(value, first token, last token) of ``tree``; positions come from the tokens."""
        kids = []
        first = last = None
        for c in tree.children:
            if not isinstance(c, str):  # a subtree (lark's tokens are strings)
                value, f, t = self.transform(c)
                if f is not None:
                    first = first or f
                    last = t
                kids.append(value)
            else:
                first = first or c
                last = c
                if c.type not in _STRUCTURAL:
                    kids.append(c)
        value = getattr(self, tree.data)(_Meta(first, last), kids)
        return value, first, last

    # -- helpers

    def span(self, meta) -> ast.Span | None:
        if meta.empty:
            return None
        return ast.Span(self.file, meta.line, meta.column, meta.end_line, meta.end_column - 1)

    def tspan(self, tok: Token) -> ast.Span:
        return ast.Span(self.file, tok.line, tok.column, tok.end_line, tok.end_column - 1)

    def warn(self, code: str, message: str, pos: int, **kw) -> None:
        line, col = _line_col(self.text, pos)
        self.warnings.append(
            Diagnostic(
                "warning",
                code,
                message,
                file=self.file,
                line=line,
                column=col,
                breadcrumb=breadcrumb(self.text, pos),
                **kw,
            )
        )

    def number(self, tok: Token) -> float:
        try:
            return parse_number(tok.value)
        except ValueError as exc:
            raise _BuildError(
                "P023",
                f"invalid number '{tok.value}': {exc}",
                tok.start_pos,
                expected="a finite number such as 0.5, 3/4 or 1e-3",
                found=f"'{tok.value}'",
            ) from None

    # -- names, terms, typed lists

    def name(self, meta, children):
        tok = children[0]
        return (tok.value.lower(), self.tspan(tok), tok.start_pos)

    def var(self, meta, children):
        tok = children[0]
        return ast.Var(tok.value[1:].lower(), self.tspan(tok))

    def const(self, meta, children):
        name, span, _ = children[0]
        return ast.Name(name, span)

    def type_marker(self, meta, children):
        dash, (tname, _tspan, _tpos) = children
        end = dash.end_pos
        if end < len(self.text) and not self.text[end].isspace():
            # `?loc -zone` (search-and-rescue): a whitespace tokenizer would read one token.
            self.warn(
                "P102",
                f"no space between '-' and type '{tname}'; read as '- {tname}'",
                dash.start_pos,
                expected=f"'- {tname}'",
                found=f"'-{tname}'",
            )
        return ("-", tname, dash.start_pos)

    def _group(self, items, make, what):
        out, pending = [], []
        for item in items:
            if isinstance(item, tuple) and len(item) == 3 and item[0] == "-":
                _, tname, pos = item
                if not pending:
                    raise _BuildError(
                        "P021",
                        f"type '- {tname}' does not follow any {what}",
                        pos,
                        expected=f"one or more {what}s before '- {tname}'",
                        found=f"'- {tname}'",
                    )
                out.extend(make(p, tname) for p in pending)
                pending = []
            else:
                pending.append(item)
        out.extend(make(p, "object") for p in pending)
        return tuple(out)

    def typed_vars(self, meta, children):
        def make(tok, tname):
            return ast.TypedVar(tok.value[1:].lower(), tname, self.tspan(tok))

        return self._group(children, make, "variable")

    def typed_names(self, meta, children):
        return self._group(children, lambda n, t: (n[0], t, n[1]), "name")

    # -- domain

    def _not_a_keyword(self, name: str, pos: int) -> None:
        # `(on b1) and (on b2)` would otherwise read `and` as a bare atom, and
        # `(:predicates (when))` declare a predicate no writer could write back
        if name in RESERVED:
            raise _BuildError(
                "P024",
                f"keyword '{name}' cannot name a predicate or observable",
                pos,
                expected="a predicate name (or a parenthesis missing before the keyword?)",
                found=f"'{name}'",
            )

    def predicate_decl(self, meta, children):
        (name, _, pos), params = children
        self._not_a_keyword(name, pos)
        return ast.PredicateDecl(name, params, self.span(meta))

    def function_type(self, meta, children):
        return None  # `(f) - number`: the only function type there is

    def requirements(self, meta, children):
        return ("requirements", tuple(t.value.lower() for t in children), meta)

    def types(self, meta, children):
        decls = tuple(ast.TypeDecl(n, t, s) for n, t, s in children[0])
        return ("types", decls, meta)

    def constants(self, meta, children):
        return ("constants", tuple(ast.ObjectDecl(n, t, s) for n, t, s in children[0]), meta)

    def objects(self, meta, children):
        return ("objects", tuple(ast.ObjectDecl(n, t, s) for n, t, s in children[0]), meta)

    def predicates(self, meta, children):
        return ("predicates", tuple(children), meta)

    def observables(self, meta, children):
        return ("observables", tuple(children), meta)

    def functions(self, meta, children):
        return ("functions", tuple(c for c in children if c is not None), meta)

    def empty(self, meta, children):
        return _EMPTY

    def part_parameters(self, meta, children):
        return ("parameters", children[-1], meta)

    def part_precondition(self, meta, children):
        return ("precondition", children[-1], meta)

    def part_effect(self, meta, children):
        return ("effect", children[-1], meta)

    def part_condition(self, meta, children):
        return ("condition", children[-1], meta)

    def part_distribution(self, meta, children):
        return ("distribution", children[-1], meta)

    def part_last_action(self, meta, children):
        return ("last_action", children[-1][0], meta)

    def _parts(self, children, kind: str, allowed: tuple[str, ...]):
        seen: dict[str, object] = {}
        for key, value, meta in children:
            if key in seen:
                raise _BuildError(
                    "P020",
                    f"{kind} has a second '{_section_word(key)}'",
                    meta.start_pos,
                    expected=f"at most one '{_section_word(key)}' in {_article(kind)} {kind}",
                    found=f"a second '{_section_word(key)}'",
                )
            if key not in allowed:  # the grammar prevents this; keep the guard explicit
                raise _BuildError(
                    "P020", f"'{key}' is not allowed in {_article(kind)} {kind}", meta.start_pos
                )
            seen[key] = None if value is _EMPTY else value
        return seen

    def action(self, meta, children):
        (name, _, _), *parts = children
        p = self._parts(parts, "action", ("parameters", "precondition", "effect"))
        return ast.Action(
            name,
            p.get("parameters") or (),
            p.get("precondition"),
            p.get("effect"),
            self.span(meta),
        )

    def observation(self, meta, children):
        (name, _, _), *parts = children
        p = self._parts(
            parts, "observation rule", ("last_action", "parameters", "condition", "distribution")
        )
        return ast.ObservationRule(
            name,
            p.get("last_action"),
            p.get("parameters") or (),
            p.get("condition"),
            p.get("distribution"),
            self.span(meta),
        )

    def domain(self, meta, children):
        (name, _, _), *items = children
        actions, observations, sections = [], [], {}
        for item in items:
            if isinstance(item, ast.Action):
                actions.append(item)
            elif isinstance(item, ast.ObservationRule):
                observations.append(item)
            else:
                key, value, imeta = item
                if key in sections:
                    raise _BuildError(
                        "P020",
                        f"domain '{name}' has a second ':{key}' section",
                        imeta.start_pos,
                        expected=f"one ':{key}' section",
                        found=f"a second ':{key}' section",
                    )
                sections[key] = value
        return ast.Domain(
            name,
            requirements=sections.get("requirements", ()),
            types=sections.get("types", ()),
            constants=sections.get("constants", ()),
            predicates=sections.get("predicates", ()),
            observables=sections.get("observables", ()),
            functions=sections.get("functions", ()),
            actions=tuple(actions),
            observations=tuple(observations),
            span=self.span(meta),
        )

    # -- conditions

    def atom(self, meta, children):
        (name, _, pos), *terms = children
        self._not_a_keyword(name, pos)
        return ast.Atom(name, tuple(terms), self.span(meta))

    def and_(self, meta, children):
        return ast.And(tuple(children), self.span(meta))

    def or_(self, meta, children):
        return ast.Or(tuple(children), self.span(meta))

    def not_(self, meta, children):
        return ast.Not(children[0], self.span(meta))

    def imply(self, meta, children):
        return ast.Imply(children[0], children[1], self.span(meta))

    def equals(self, meta, children):
        return ast.Equals(children[0], children[1], self.span(meta))

    def forall_kw(self, meta, children):
        return None

    def forall(self, meta, children):
        _, params, body = children
        return ast.Forall(params, body, self.span(meta))

    def exists(self, meta, children):
        params, body = children
        return ast.Exists(params, body, self.span(meta))

    # -- effects

    def not_effect(self, meta, children):
        return ast.Not(children[0], self.span(meta))

    def and_effect(self, meta, children):
        return ast.AndEffect(tuple(children), self.span(meta))

    def when(self, meta, children):
        return ast.When(children[0], children[1], self.span(meta))

    def forall_effect(self, meta, children):
        _, params, effect = children
        return ast.ForallEffect(params, effect, self.span(meta))

    def branch(self, meta, children):
        tok, effect = children
        return ast.Branch(self.number(tok), effect, self.span(meta))

    def probabilistic(self, meta, children):
        return ast.Probabilistic(tuple(children), self.span(meta))

    def reward_op(self, meta, children):
        return children[0].value.lower()

    def reward(self, meta, children):
        op, (fluent, _, _), tok = children
        return ast.RewardEffect(op, fluent, self.number(tok), self.span(meta))

    def bare_atom(self, meta, children):
        name, span, pos = children[0]
        self._not_a_keyword(name, pos)
        # rectangle-tireworld writes `(when (unsafe ?x ?y) dead)`: accept, but say so.
        self.warn(
            "P101",
            f"atom '{name}' written without parentheses; read as '({name})'",
            pos,
            expected=f"'({name})'",
            found=f"'{name}'",
        )
        return ast.Atom(name, (), span)

    # -- problem

    def problem_domain(self, meta, children):
        return ("domain", children[0][0], meta)

    def _init_item(self, item, pos: int):
        # :init is a state (PPDDL: a distribution over states): literals, `and`,
        # `probabilistic`; no conditional, quantified or reward effects.
        if isinstance(item, (ast.Atom, ast.FunctionInit)):
            return
        if isinstance(item, ast.Not) and isinstance(item.arg, ast.Atom):
            return
        if isinstance(item, ast.AndEffect):
            for e in item.effects:
                self._init_item(e, pos)
            return
        if isinstance(item, ast.Probabilistic):
            for b in item.branches:
                self._init_item(b.effect, pos)
            return
        kind = {
            ast.When: "a conditional effect 'when'",
            ast.ForallEffect: "a 'forall' effect",
            ast.RewardEffect: "a reward effect",
        }.get(type(item), type(item).__name__)
        where = item.span
        at = _offset(self.text, where.line, where.column) if where else pos
        raise _BuildError(
            "P022",
            f"{kind} cannot appear in ':init'",
            at,
            expected="atoms, (not atom), (and ...), (probabilistic ...) or (= (f) v)",
            found=kind,
        )

    def init(self, meta, children):
        for item in children:
            self._init_item(item, meta.start_pos)
        return ("init", tuple(children), meta)

    def function_init(self, meta, children):
        (fluent, _, _), tok = children
        return ast.FunctionInit(fluent, self.number(tok), self.span(meta))

    def belief_fact(self, meta, children):
        return ast.BeliefFact(children[0], self.span(meta))

    def belief_prob(self, meta, children):
        atom, tok = children
        return ast.BeliefProb(atom, self.number(tok), self.span(meta))

    def conjunction(self, meta, children):
        return tuple(children)

    def belief_joint(self, meta, children):
        tok, lits = children
        return ast.BeliefJoint(self.number(tok), lits, self.span(meta))

    def belief_oneof(self, meta, children):
        return ast.BeliefOneOf(tuple(children), self.span(meta))

    def init_belief(self, meta, children):
        return ("init_belief", tuple(children), meta)

    def goal(self, meta, children):
        return ("goal", children[0], meta)

    def goal_reward(self, meta, children):
        return ("goal_reward", self.number(children[0]), meta)

    def direction(self, meta, children):
        return children[0].value.lower()

    def metric(self, meta, children):
        direction, (fluent, _, _) = children
        return ("metric", ast.Metric(direction, fluent, self.span(meta)), meta)

    def problem(self, meta, children):
        (name, _, _), *items = children
        sections: dict[str, object] = {}
        for key, value, imeta in items:
            if key in sections:
                raise _BuildError(
                    "P020",
                    f"problem '{name}' has a second ':{_section_word(key)[1:]}' section",
                    imeta.start_pos,
                    expected=f"one '{_section_word(key)}' section",
                    found=f"a second '{_section_word(key)}' section",
                )
            sections[key] = value
        if "domain" not in sections:
            raise _BuildError(
                "P025",
                f"problem '{name}' does not name its domain",
                meta.start_pos,
                expected="'(:domain NAME)'",
                found="no ':domain' section",
            )
        goal = sections.get("goal")
        return ast.Problem(
            name,
            sections["domain"],
            requirements=sections.get("requirements", ()),
            objects=sections.get("objects", ()),
            init=sections.get("init"),
            init_belief=sections.get("init_belief"),
            goal=None if goal is _EMPTY else goal,
            goal_reward=sections.get("goal_reward"),
            metric=sections.get("metric"),
            span=self.span(meta),
        )

    def start(self, meta, children):
        return tuple(children)


def _article(word: str) -> str:
    return "an" if word[0] in "aeiou" else "a"


def _section_word(key: str) -> str:
    return ":" + key.replace("_", "-")


def _offset(text: str, line: int, column: int) -> int:
    pos = 0
    for _ in range(line - 1):
        pos = text.index("\n", pos) + 1
    return pos + column - 1


# ---------------------------------------------------------------------------------------
# Dialect


def detect_dialect(defn: ast.Domain | ast.Problem) -> tuple[str | None, str]:
    """The dialect ``defn`` shows clear signs of, with the reason; (None, why) if none.

    PPDDL signs: the ``:rewards`` or ``:mdp`` requirement, the ``(reward)`` fluent (in an
    effect, ``:functions``, ``:init`` or the metric), a probabilistic ``:init``. PO-PDDL
    signs: ``:observables``, ``:observation`` rules, ``(total-reward)``, ``:init-belief``,
    the ``:pomdp`` requirement. Conflicting signs give (None, description of both).
    """
    ppddl: list[str] = []
    popddl: list[str] = []
    reqs = set(defn.requirements)
    for req in (":rewards", ":mdp"):
        if req in reqs:
            ppddl.append(f"requirement {req}")
    if ":pomdp" in reqs:
        popddl.append("requirement :pomdp")
    fluents: set[str] = set()
    if isinstance(defn, ast.Domain):
        if defn.observables:
            popddl.append(":observables section")
        if defn.observations:
            popddl.append(":observation rules")
        fluents.update(f.name for f in defn.functions)
        for a in defn.actions:
            fluents.update(r.fluent for r in _reward_effects(a.effect))
    else:
        if defn.init_belief is not None:
            popddl.append(":init-belief section")
        if defn.metric is not None:
            fluents.add(defn.metric.fluent)
        for item in defn.init or ():
            if isinstance(item, ast.FunctionInit):
                fluents.add(item.fluent)
            if isinstance(item, ast.Probabilistic) and "probabilistic :init" not in ppddl:
                ppddl.append("probabilistic :init")
    if "reward" in fluents:
        ppddl.append("the (reward) fluent")
    if "total-reward" in fluents:
        popddl.append("the (total-reward) fluent")
    if ppddl and popddl:
        return None, f"PPDDL signs ({', '.join(ppddl)}) and PO-PDDL signs ({', '.join(popddl)})"
    if ppddl:
        return "ppddl", ", ".join(ppddl)
    if popddl:
        return "po-pddl", ", ".join(popddl)
    return None, "no sign of either dialect"


def _reward_effects(effect):
    if effect is None:
        return
    if isinstance(effect, ast.RewardEffect):
        yield effect
    elif isinstance(effect, ast.AndEffect):
        for e in effect.effects:
            yield from _reward_effects(e)
    elif isinstance(effect, (ast.When, ast.ForallEffect)):
        yield from _reward_effects(effect.effect)
    elif isinstance(effect, ast.Probabilistic):
        for b in effect.branches:
            yield from _reward_effects(b.effect)


def _choose_dialects(defs, dialect: str, file: str, warnings: list[Diagnostic]):
    if dialect != "auto":
        return tuple(replace(d, dialect=dialect) for d in defs)
    out = []
    chosen_domain: dict[str, str] = {}
    # Domains first, so that a problem written before its domain still follows it.
    order = sorted(range(len(defs)), key=lambda i: not isinstance(defs[i], ast.Domain))
    results: dict[int, object] = {}
    for i in order:
        d = defs[i]
        found, why = detect_dialect(d)
        if isinstance(d, ast.Problem) and d.domain_name in chosen_domain:
            own = found
            found = chosen_domain[d.domain_name]
            if own is not None and own != found:
                warnings.append(
                    _dialect_warning(
                        d, file, f"it follows its domain ({found}) although it shows {why}"
                    )
                )
        elif found is None:
            if why.startswith("PPDDL signs"):
                warnings.append(
                    _dialect_warning(
                        d, file, f"read as po-pddl: {why}; pass the dialect explicitly"
                    )
                )
            found = "po-pddl"
        if isinstance(d, ast.Domain):
            chosen_domain[d.name] = found
        results[i] = replace(d, dialect=found)
    out = [results[i] for i in range(len(defs))]
    return tuple(out)


def _dialect_warning(d, file: str, why: str) -> Diagnostic:
    kind = "domain" if isinstance(d, ast.Domain) else "problem"
    sp = d.span
    return Diagnostic(
        "warning",
        "P103",
        f"dialect of {kind} '{d.name}': {why}",
        file=file,
        line=sp.line if sp else None,
        column=sp.column if sp else None,
        breadcrumb=(f"{kind} '{d.name}'",),
    )


# ---------------------------------------------------------------------------------------
# Public entry points


def _syntax_error(exc: UnexpectedInput, text: str, file: str) -> PopddlError:
    from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedToken

    if isinstance(exc, UnexpectedToken):
        tok = exc.token
        expected = _expected_words(exc.accepts or exc.expected)
        if tok.type == "$END":
            line, col = _line_col(text, len(text))
            crumbs = breadcrumb(text, len(text))
            return PopddlError(
                Diagnostic(
                    "error",
                    "P012",
                    "unexpected end of input (a ')' is missing?)",
                    file=file,
                    line=line,
                    column=col,
                    breadcrumb=crumbs,
                    expected=expected,
                    found="end of input",
                )
            )
        found = _found_words(tok)
        return PopddlError(
            Diagnostic(
                "error",
                "P010",
                f"syntax error: unexpected {found}",
                file=file,
                line=tok.line,
                column=tok.column,
                breadcrumb=breadcrumb(text, tok.start_pos),
                expected=expected,
                found=found,
            )
        )
    if isinstance(exc, UnexpectedCharacters):
        pos = exc.pos_in_stream
        char = text[pos] if pos < len(text) else ""
        found = f"character {char!r}" if char.isprintable() else f"character U+{ord(char):04X}"
        return PopddlError(
            Diagnostic(
                "error",
                "P011",
                f"syntax error: unexpected {found}",
                file=file,
                line=exc.line,
                column=exc.column,
                breadcrumb=breadcrumb(text, pos),
                expected="PDDL text: parentheses, names, ?variables, numbers or :keywords "
                "(';' starts a comment)",
                found=found,
            )
        )
    assert isinstance(exc, UnexpectedEOF)
    line, col = _line_col(text, len(text))
    return PopddlError(
        Diagnostic(
            "error",
            "P012",
            "unexpected end of input",
            file=file,
            line=line,
            column=col,
            breadcrumb=breadcrumb(text, len(text)),
            expected=_expected_words(exc.expected),
            found="end of input",
        )
    )


def parse_text(text: str, file: str = "<string>", dialect: str = "auto") -> ast.PddlFile:
    """Parse every definition in ``text``; raise :class:`PopddlError` on a syntax error."""
    if dialect not in DIALECTS:
        raise ValueError(f"dialect must be one of {', '.join(DIALECTS)}, not {dialect!r}")
    if text.startswith("\ufeff"):
        text = text[1:]
    if text.count("(") > MAX_DEPTH:
        _check_depth(text, file)
    with gc_paused():
        defs = None
        if FAST_READER:
            from popddl.lang import fastparse

            builder = _Builder(file, text)
            defs = fastparse.read(builder, text)
        if defs is None:
            builder = _Builder(file, text)
            defs = _lark_definitions(builder, text, file)
    warnings = builder.warnings
    defs = _choose_dialects(defs, dialect, file, warnings)
    return ast.PddlFile(defs, path=file, diagnostics=tuple(warnings))


# Plain input is read by :mod:`popddl.lang.fastparse` (the same AST, several times faster);
# anything it does not accept verbatim, errors and warnings included, goes through lark.
# The differential tests switch it off to compare both paths.
FAST_READER = True


def _lark_definitions(builder: _Builder, text: str, file: str) -> tuple:
    """The grammar's own path: lark's LALR parse, then the tree builder."""
    from lark.exceptions import UnexpectedInput

    try:
        tree = grammar().parse(text)
    except UnexpectedInput as exc:
        raise _syntax_error(exc, text, file) from None
    try:
        return builder.transform(tree)[0]
    except _BuildError as inner:
        line, col = _line_col(text, inner.pos)
        raise PopddlError(
            Diagnostic(
                "error",
                inner.code,
                inner.message,
                file=file,
                line=line,
                column=col,
                breadcrumb=breadcrumb(text, inner.pos),
                expected=inner.expected,
                found=inner.found,
            )
        ) from None


MAX_DEPTH = 200  # nesting limit: the tree passes are recursive, and no real model nests deeper
_PARENS = re.compile(r";[^\n]*|[()]")


def _check_depth(text: str, file: str) -> None:
    import numpy as np

    # the depth after each parenthesis (comments skipped, a stray ")" at depth 0 ignored) is
    # the running sum minus its running minimum below 0; only an input that does nest too
    # deeply is walked again, to say where
    step = np.fromiter(((1 if c == "(" else -1 if c == ")" else 0) for c in _PARENS.findall(text)),
                       dtype=np.int64)
    if len(step) == 0:
        return
    total = np.cumsum(step)
    depths = total - np.minimum(np.minimum.accumulate(total), 0)
    if int(depths.max()) <= MAX_DEPTH:
        return
    depth = 0
    for m in _PARENS.finditer(text):
        c = m.group()
        if c == "(":
            depth += 1
            if depth > MAX_DEPTH:
                line, col = _line_col(text, m.start())
                raise PopddlError(
                    Diagnostic(
                        "error",
                        "P014",
                        f"expressions nest deeper than {MAX_DEPTH} levels",
                        file=file,
                        line=line,
                        column=col,
                        breadcrumb=breadcrumb(text, m.start()),
                        expected=f"at most {MAX_DEPTH} nested parentheses",
                        found=f"level {depth}",
                    )
                )
        elif c == ")":
            depth = max(0, depth - 1)


def _decode(data: bytes, file: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        prefix = data[: exc.start]
        line = prefix.count(b"\n") + 1
        last = prefix.rfind(b"\n") + 1
        col = len(prefix[last:].decode("utf-8", errors="replace")) + 1
        raise PopddlError(
            Diagnostic(
                "error",
                "P001",
                f"file is not UTF-8 text (byte 0x{data[exc.start]:02X})",
                file=file,
                line=line,
                column=col,
                expected="UTF-8 text",
                found=f"byte 0x{data[exc.start]:02X}",
            )
        ) from None


def read_source(path: str | Path) -> str:
    """The decoded text of ``path``, or a located :class:`PopddlError`."""
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise PopddlError(
            Diagnostic(
                "error",
                "P002",
                f"cannot read file: {exc.strerror or exc}",
                file=file,
            )
        ) from None
    return _decode(data, file)


def parse_bytes(data: bytes, file: str = "<bytes>", dialect: str = "auto") -> ast.PddlFile:
    """Parse raw file contents; input that is not UTF-8 gets a located P001 diagnostic."""
    return parse_text(_decode(data, file), file=file, dialect=dialect)


def parse_file(path: str | Path, dialect: str = "auto") -> ast.PddlFile:
    return parse_text(read_source(path), file=str(path), dialect=dialect)


def _single(pf: ast.PddlFile, kind: type, word: str):
    found = [d for d in pf.definitions if isinstance(d, kind)]
    if len(found) != 1:
        what = f"{len(found)} {word} definitions" if found else f"no {word} definition"
        raise PopddlError(
            Diagnostic(
                "error",
                "P013",
                f"expected exactly one {word} definition, found {what}",
                file=pf.path,
                line=1,
                column=1,
                expected=f"one '(define ({word} NAME) ...)'",
                found=what,
            )
        )
    return found[0]


def parse_domain(source: str, file: str = "<string>", dialect: str = "auto") -> ast.Domain:
    """The single domain defined in ``source`` (text, or a path when ``source`` names a file)."""
    pf = _parse_source(source, file, dialect)
    return _single(pf, ast.Domain, "domain")


def parse_problem(source: str, file: str = "<string>", dialect: str = "auto") -> ast.Problem:
    pf = _parse_source(source, file, dialect)
    return _single(pf, ast.Problem, "problem")


def _parse_source(source, file, dialect) -> ast.PddlFile:
    if isinstance(source, Path) or (
        "(" not in source and source.strip() and Path(source).is_file()
    ):
        return parse_file(source, dialect=dialect)
    return parse_text(source, file=file, dialect=dialect)
