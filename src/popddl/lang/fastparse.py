"""A fast reader for the common case of ``grammar.lark``: plain, well-formed input.

The LALR parser and the tree builder in :mod:`popddl.lang.parser` cost about 12 µs per
token in Python (RockSample(15,15): 278,000 tokens, several seconds). This module reads
the same grammar by recursive descent over whole words and builds the AST directly.

It is a *fast path*, not a second definition of the language: it accepts an input only
when every word is exactly one token of the kind the grammar expects at that place, and
gives up (returns ``None``) on anything else: a syntax error, a builder error, a
construct that draws a warning (a bare atom, ``-type`` without a space), a keyword used
as a name, a non-ASCII word, white space lark does not skip. The caller then runs the
lark parser, which produces the diagnostic (or the result) exactly as before. So the
language accepted and every diagnostic stay those of the grammar; ``tests/lang/
test_fastparse.py`` compares both paths on every reference and example file and on
thousands of mutated inputs (ASTs with spans, and diagnostics).
"""

from __future__ import annotations

import re

from popddl.lang import ast
from popddl.lang.ast import Span
from popddl.lang.parser import _EMPTY, _BuildError, parse_number

# lark's terminals (grammar.lark), matched as lark's lexer does: a prefix match that
# must cover the whole word
_NAME = re.compile(r"[a-z][a-z0-9_\-]*", re.I)
_VARIABLE = re.compile(r"\?[a-z][a-z0-9_\-]*", re.I)
_NUMBER = re.compile(r"[+-]?(?:\d+\/\d+|(?:\d+(?:\.\d*)?|\.\d+)(?:e[+-]?\d+)?)", re.I)
_REQUIREMENT = re.compile(r":[a-z][a-z0-9_\-]*", re.I)

_WORDS = re.compile(r"[()]|[^\s();]+")
# white space Python's \s knows and lark's WS (`[ \t\f\r\n]`) does not
_ODD_SPACE = re.compile(r"[^\S \t\f\r\n]")

# every word the grammar spells out: never read one of them as a name here
_KEYWORDS = frozenset({
    "define", "domain", "problem", "and", "or", "not", "imply", "exists", "forall", "all",
    "when", "probabilistic", "increase", "decrease", "assign", "prob", "joint", "oneof",
    "maximize", "minimize",
})
_SECTION_KEYWORDS = frozenset({
    ":requirements", ":types", ":constants", ":predicates", ":observables", ":functions",
    ":action", ":observation", ":parameters", ":precondition", ":effect", ":last-action",
    ":condition", ":distribution", ":domain", ":objects", ":init", ":init-belief", ":goal",
    ":goal-reward", ":metric",
})


class GiveUp(Exception):
    """Not a plain input: let the lark parser read it."""


class _Tok:
    """The few token attributes the shared builder methods read."""

    __slots__ = ("column", "end_column", "end_line", "end_pos", "line", "start_pos", "type",
                 "value")

    def __init__(self, value: str, line: int, column: int, pos: int, type_: str):
        self.value = value
        self.line = self.end_line = line
        self.column = column
        self.end_column = column + len(value)
        self.start_pos = pos
        self.end_pos = pos + len(value)
        self.type = type_


class _MetaAt:
    """A lark-style meta from token indexes (what ``parser._Meta`` holds)."""

    __slots__ = ("column", "empty", "end_column", "end_line", "line", "start_pos")


_END = "\x00end"  # two sentinels after the last word: no bounds checks while reading


def tokenize(text: str):
    """Words, lines, columns and offsets; parentheses are words of their own."""
    values: list[str] = []
    lines: list[int] = []
    cols: list[int] = []
    offsets: list[int] = []
    offset = 0
    finditer = _WORDS.finditer
    for lineno, line in enumerate(text.split("\n"), 1):
        cut = line.find(";")
        body = line if cut < 0 else line[:cut]  # a comment runs to the end of the line
        if body and not body.isspace():
            found = [(m.group(), m.start()) for m in finditer(body)]
            values += [w for w, _ in found]
            starts = [a for _, a in found]
            cols += [a + 1 for a in starts]
            offsets += [offset + a for a in starts]
            lines += [lineno] * len(found)
        offset += len(line) + 1
    values += [_END, _END]
    lines += [0, 0]
    cols += [0, 0]
    offsets += [offset, offset]
    return values, lines, cols, offsets


class FastReader:
    """Recursive descent over the words of ``text``; builds the AST of :class:`_Builder`."""

    def __init__(self, builder, text: str):
        self.b = builder
        self.file = builder.file
        self.text = text
        self.v, self.l, self.c, self.o = tokenize(text)
        self.n = len(self.v) - 2
        self.names: dict[str, str | None] = {}  # word -> lower-case name, None: not a name

    # -- tokens

    def expect(self, i: int, what: str) -> int:
        if self.v[i] != what:
            raise GiveUp
        return i + 1

    def keyword(self, i: int) -> str:
        """The lower-cased word at ``i`` (a keyword candidate; "" if not ASCII)."""
        w = self.v[i]
        return w.lower() if w.isascii() else ""

    def span(self, i: int, j: int) -> ast.Span:
        """From the first character of word ``i`` to the last of word ``j``."""
        return ast.Span(self.file, self.l[i], self.c[i], self.l[j],
                        self.c[j] + len(self.v[j]) - 1)

    def meta(self, i: int, j: int) -> _MetaAt:
        m = _MetaAt()
        m.empty = False
        m.line, m.column, m.start_pos = self.l[i], self.c[i], self.o[i]
        m.end_line, m.end_column = self.l[j], self.c[j] + len(self.v[j])
        return m

    def tok(self, i: int, type_: str) -> _Tok:
        return _Tok(self.v[i], self.l[i], self.c[i], self.o[i], type_)

    def lower_name(self, w: str) -> str | None:
        """``w`` lower-cased if it is one NAME token and no keyword, else None (cached)."""
        try:
            return self.names[w]
        except KeyError:
            pass
        m = _NAME.match(w) if w.isascii() else None
        low = w.lower() if m is not None and m.end() == len(w) else None
        if low in _KEYWORDS:
            low = None
        self.names[w] = low
        return low

    def name(self, i: int):
        """(lower-case name, span, offset) as ``_Builder.name`` gives it."""
        w = self.v[i]
        low = self.lower_name(w)
        if low is None:
            raise GiveUp
        c = self.c[i]
        line = self.l[i]
        return (low, ast.Span(self.file, line, c, line, c + len(w) - 1), self.o[i])

    def number(self, i: int) -> float:
        w = self.v[i]
        m = _NUMBER.match(w)
        if m is None or m.end() != len(w) or not w.isascii():
            raise GiveUp
        try:
            return parse_number(w)
        except ValueError:
            raise GiveUp from None

    # -- the file

    def definitions(self) -> tuple:
        out = []
        i = 0
        while i < self.n:
            i, d = self.definition(i)
            out.append(d)
        return tuple(out)

    def definition(self, i: int):
        first = i
        i = self.expect(i, "(")
        if self.keyword(i) != "define":
            raise GiveUp
        i = self.expect(i + 1, "(")
        kind = self.keyword(i)
        if kind not in ("domain", "problem"):
            raise GiveUp
        name = self.name(i + 1)
        i = self.expect(i + 2, ")")
        items = []
        item = self.domain_item if kind == "domain" else self.problem_item
        while self.v[i] != ")":
            i, value = item(i)
            items.append(value)
        meta = self.meta(first, i)
        build = self.b.domain if kind == "domain" else self.b.problem
        return i + 1, build(meta, [name, *items])

    # -- typed lists

    def typed_vars(self, i: int):
        items = []
        while True:
            w = self.v[i]
            if w == ")":
                return i, self.b.typed_vars(None, items)
            if w == "-":
                i, marker = self.type_marker(i)
                items.append(marker)
                continue
            m = _VARIABLE.match(w)
            if m is None or m.end() != len(w) or not w.isascii():
                raise GiveUp
            items.append(self.tok(i, "VARIABLE"))
            i += 1

    def typed_names(self, i: int):
        items = []
        while True:
            w = self.v[i]
            if w == ")":
                return i, self.b.typed_names(None, items)
            if w == "-":
                i, marker = self.type_marker(i)
                items.append(marker)
                continue
            items.append(self.name(i))
            i += 1

    def type_marker(self, i: int):
        end = self.o[i] + 1
        if end >= len(self.text) or not self.text[end].isspace():
            raise GiveUp  # `-type` draws P102 (or is an error): lark's path says which
        tname = self.name(i + 1)[0]
        return i + 2, ("-", tname, self.o[i])

    # -- domain

    def domain_item(self, i: int):
        first = i
        i = self.expect(i, "(")
        key = self.keyword(i)
        i += 1
        b = self.b
        if key == ":requirements":
            reqs = []
            while self.v[i] != ")":
                w = self.v[i]
                m = _REQUIREMENT.match(w)
                if (m is None or m.end() != len(w) or not w.isascii()
                        or w.lower() in _SECTION_KEYWORDS):
                    raise GiveUp
                reqs.append(w.lower())
                i += 1
            return i + 1, ("requirements", tuple(reqs), self.meta(first, i))
        if key in (":types", ":constants"):
            i, items = self.typed_names(i)
            meta = self.meta(first, i)
            value = b.types(meta, [items]) if key == ":types" else b.constants(meta, [items])
            return i + 1, value
        if key in (":predicates", ":observables"):
            decls = []
            while self.v[i] != ")":
                i, d = self.predicate_decl(i)
                decls.append(d)
            return i + 1, (key[1:], tuple(decls), self.meta(first, i))
        if key == ":functions":
            decls = []
            while self.v[i] != ")":
                if self.v[i] == "-":
                    self.name(i + 1)  # `- number`: the function type, dropped
                    i += 2
                    continue
                i, d = self.predicate_decl(i)
                decls.append(d)
            return i + 1, ("functions", tuple(decls), self.meta(first, i))
        if key == ":action":
            name = self.name(i)
            i += 1
            parts = []
            while self.v[i] != ")":
                part = self.keyword(i)
                at = i
                if part == ":parameters":
                    i = self.expect(i + 1, "(")
                    i, params = self.typed_vars(i)
                    parts.append(("parameters", params, self.meta(at, i)))
                    i += 1
                elif part == ":precondition":
                    i, gd = self.maybe_gd(i + 1)
                    parts.append(("precondition", gd, self.meta(at, i - 1)))
                elif part == ":effect":
                    i, eff = self.maybe_effect(i + 1)
                    parts.append(("effect", eff, self.meta(at, i - 1)))
                else:
                    raise GiveUp
            return i + 1, b.action(self.meta(first, i), [name, *parts])
        if key == ":observation":
            name = self.name(i)
            i += 1
            parts = []
            while self.v[i] != ")":
                part = self.keyword(i)
                at = i
                if part == ":last-action":
                    parts.append(("last_action", self.name(i + 1)[0], self.meta(at, i + 1)))
                    i += 2
                elif part == ":parameters":
                    i = self.expect(i + 1, "(")
                    i, params = self.typed_vars(i)
                    parts.append(("parameters", params, self.meta(at, i)))
                    i += 1
                elif part == ":condition":
                    i, gd = self.maybe_gd(i + 1)
                    parts.append(("condition", gd, self.meta(at, i - 1)))
                elif part == ":distribution":
                    i, eff = self.maybe_effect(i + 1)
                    parts.append(("distribution", eff, self.meta(at, i - 1)))
                else:
                    raise GiveUp
            return i + 1, b.observation(self.meta(first, i), [name, *parts])
        raise GiveUp

    def predicate_decl(self, i: int):
        first = i
        i = self.expect(i, "(")
        name = self.name(i)
        if name[0] in _KEYWORDS:
            raise GiveUp
        i, params = self.typed_vars(i + 1)
        return i + 1, ast.PredicateDecl(name[0], params, self.span(first, i))

    # -- conditions

    def maybe_gd(self, i: int):
        """``gd`` or ``()`` (returns the index after it, and the value)."""
        if self.v[i] == "(" and self.v[i + 1] == ")":
            return i + 2, _EMPTY
        return self.gd(i)

    def gd(self, i: int):
        first = i
        if self.v[i] != "(":
            raise GiveUp
        key = self.keyword(i + 1)
        i += 2
        if key == "and" or key == "or":
            args = []
            while self.v[i] != ")":
                i, g = self.gd(i)
                args.append(g)
            node = ast.And if key == "and" else ast.Or
            return i + 1, node(tuple(args), self.span(first, i))
        if key == "not":
            i, g = self.gd(i)
            i = self.expect(i, ")")
            return i, ast.Not(g, self.span(first, i - 1))
        if key == "imply":
            i, g1 = self.gd(i)
            i, g2 = self.gd(i)
            i = self.expect(i, ")")
            return i, ast.Imply(g1, g2, self.span(first, i - 1))
        if key == "=":
            i, t1 = self.term(i)
            i, t2 = self.term(i)
            i = self.expect(i, ")")
            return i, ast.Equals(t1, t2, self.span(first, i - 1))
        if key in ("forall", "all", "exists"):
            i = self.expect(i, "(")
            i, params = self.typed_vars(i)
            i, body = self.gd(i + 1)
            i = self.expect(i, ")")
            node = ast.Exists if key == "exists" else ast.Forall
            return i, node(params, body, self.span(first, i - 1))
        return self.atom_rest(first)

    def atom_rest(self, first: int):
        """``(name term*)`` starting at the ``(`` at ``first``."""
        v, names, file = self.v, self.names, self.file
        pred = names.get(v[first + 1]) or self.lower_name(v[first + 1])
        if pred is None:
            raise GiveUp
        i = first + 2
        terms = []
        w = v[i]
        while w != ")":
            i, t = self.term(i)
            terms.append(t)
            w = v[i]
        ls, cs = self.l, self.c
        return i + 1, ast.Atom(pred, tuple(terms), Span(file, ls[first], cs[first], ls[i], cs[i]))

    def term(self, i: int):
        w = self.v[i]
        line, c = self.l[i], self.c[i]
        if w[:1] == "?":
            m = _VARIABLE.match(w) if w.isascii() else None
            if m is None or m.end() != len(w):
                raise GiveUp
            return i + 1, ast.Var(w[1:].lower(), Span(self.file, line, c, line, c + len(w) - 1))
        low = self.names.get(w) or self.lower_name(w)
        if low is None:
            raise GiveUp
        return i + 1, ast.Name(low, Span(self.file, line, c, line, c + len(w) - 1))

    def atom(self, i: int):
        if self.v[i] != "(":
            raise GiveUp
        return self.atom_rest(i)

    # -- effects

    def maybe_effect(self, i: int):
        if self.v[i] == "(" and self.v[i + 1] == ")":
            return i + 2, _EMPTY
        return self.effect(i)

    def effect(self, i: int):
        first = i
        if self.v[i] != "(":
            raise GiveUp  # a bare atom: P101 is lark's path's to give
        key = self.keyword(i + 1)
        i += 2
        if key == "and":
            effs = []
            while self.v[i] != ")":
                i, e = self.effect(i)
                effs.append(e)
            return i + 1, ast.AndEffect(tuple(effs), self.span(first, i))
        if key == "not":
            i, a = self.atom(i)
            i = self.expect(i, ")")
            return i, ast.Not(a, self.span(first, i - 1))
        if key == "when":
            i, g = self.gd(i)
            i, e = self.effect(i)
            i = self.expect(i, ")")
            return i, ast.When(g, e, self.span(first, i - 1))
        if key in ("forall", "all"):
            i = self.expect(i, "(")
            i, params = self.typed_vars(i)
            i, e = self.effect(i + 1)
            i = self.expect(i, ")")
            return i, ast.ForallEffect(params, e, self.span(first, i - 1))
        if key == "probabilistic":
            branches = []
            while self.v[i] != ")":
                at = i
                weight = self.number(i)
                i, e = self.effect(i + 1)
                branches.append(ast.Branch(weight, e, self.span(at, i - 1)))
            return i + 1, ast.Probabilistic(tuple(branches), self.span(first, i))
        if key in ("increase", "decrease", "assign"):
            i = self.expect(i, "(")
            fluent = self.name(i)[0]
            i = self.expect(i + 1, ")")
            value = self.number(i)
            i = self.expect(i + 1, ")")
            return i, ast.RewardEffect(key, fluent, value, self.span(first, i - 1))
        return self.atom_rest(first)

    # -- problem

    def problem_item(self, i: int):
        first = i
        i = self.expect(i, "(")
        key = self.keyword(i)
        i += 1
        b = self.b
        if key == ":domain":
            name = self.name(i)[0]
            i = self.expect(i + 1, ")")
            return i, ("domain", name, self.meta(first, i - 1))
        if key == ":requirements":
            return self.domain_item(first)
        if key == ":objects":
            i, items = self.typed_names(i)
            return i + 1, b.objects(self.meta(first, i), [items])
        if key == ":init":
            items = []
            while self.v[i] != ")":
                i, item = self.init_item(i)
                items.append(item)
            return i + 1, b.init(self.meta(first, i), items)
        if key == ":init-belief":
            entries = []
            while self.v[i] != ")":
                i, e = self.belief_entry(i)
                entries.append(e)
            return i + 1, ("init_belief", tuple(entries), self.meta(first, i))
        if key == ":goal":
            i, gd = self.maybe_gd(i)
            i = self.expect(i, ")")
            return i, ("goal", gd, self.meta(first, i - 1))
        if key == ":goal-reward":
            value = self.number(i)
            i = self.expect(i + 1, ")")
            return i, ("goal_reward", value, self.meta(first, i - 1))
        if key == ":metric":
            direction = self.keyword(i)
            if direction not in ("maximize", "minimize"):
                raise GiveUp
            i = self.expect(i + 1, "(")
            fluent = self.name(i)[0]
            i = self.expect(i + 1, ")")
            i = self.expect(i, ")")
            meta = self.meta(first, i - 1)
            return i, ("metric", ast.Metric(direction, fluent, self.span(first, i - 1)), meta)
        raise GiveUp

    def init_item(self, i: int):
        if self.v[i] == "(" and self.v[i + 1] == "=":
            first = i
            i = self.expect(i + 2, "(")
            fluent = self.name(i)[0]
            i = self.expect(i + 1, ")")
            value = self.number(i)
            i = self.expect(i + 1, ")")
            return i, ast.FunctionInit(fluent, value, self.span(first, i - 1))
        return self.effect(i)

    def literal(self, i: int):
        if self.v[i] == "(" and self.keyword(i + 1) == "not":
            first = i
            i, a = self.atom(i + 2)
            i = self.expect(i, ")")
            return i, ast.Not(a, self.span(first, i - 1))
        return self.atom(i)

    def conjunction(self, i: int):
        if self.v[i] == "(" and self.keyword(i + 1) == "and":
            i += 2
            lits = []
            while self.v[i] != ")":
                i, lit = self.literal(i)
                lits.append(lit)
            return i + 1, tuple(lits)
        i, lit = self.literal(i)
        return i, (lit,)

    def belief_entry(self, i: int):
        first = i
        if self.v[i] != "(":
            raise GiveUp
        key = self.keyword(i + 1)
        if key == "prob":
            i, a = self.atom(i + 2)
            p = self.number(i)
            i = self.expect(i + 1, ")")
            return i, ast.BeliefProb(a, p, self.span(first, i - 1))
        if key == "joint":
            p = self.number(i + 2)
            i, lits = self.conjunction(i + 3)
            i = self.expect(i, ")")
            return i, ast.BeliefJoint(p, lits, self.span(first, i - 1))
        if key == "oneof":
            i += 2
            alts = []
            while self.v[i] != ")":
                i, lits = self.conjunction(i)
                alts.append(lits)
            return i + 1, ast.BeliefOneOf(tuple(alts), self.span(first, i))
        i, lit = self.literal(i)
        return i, ast.BeliefFact(lit, lit.span)


def read(builder, text: str):
    """The definitions of ``text`` built by ``builder``, or None if it is not plain input."""
    if _ODD_SPACE.search(text):
        return None
    try:
        return FastReader(builder, text).definitions()
    except (GiveUp, _BuildError, RecursionError, IndexError):
        return None
