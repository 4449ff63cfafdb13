"""Reading a goal condition given as PDDL text on the command line or by a task.

The goal arrives as one condition, e.g. ``"(and (in blue_block yellow_drawer) (not (open
yellow_drawer)))"``. It is read here into :mod:`popddl.lang.ast` nodes, then checked against
the domain's predicates and the scene's objects, so a typo is reported with its column
instead of surfacing later as an unsatisfiable goal.
"""

from __future__ import annotations

import re

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.lang import ast

_TOKEN = re.compile(r"\s*(?:(;[^\n]*)|(\()|(\))|([^\s()]+))")


def _tokens(text: str, source: str):
    pos = 0
    out = []
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            break
        if m.group(1) is None:
            start = m.start(2) if m.group(2) else m.start(3) if m.group(3) else m.start(4)
            tok = m.group(2) or m.group(3) or m.group(4)
            line = text.count("\n", 0, start) + 1
            col = start - (text.rfind("\n", 0, start) + 1) + 1
            out.append((tok, line, col))
        pos = m.end()
    return out


def parse_goal(text: str, source: str = "<goal>") -> ast.Condition:
    toks = _tokens(text, source)
    index = 0

    def fail(message, tok=None, expected=None):
        if tok is None:
            line = text.count("\n") + 1
            col = len(text) - (text.rfind("\n") + 1) + 1
            found = "end of text"
        else:
            found, line, col = repr(tok[0]), tok[1], tok[2]
        return PopddlError(
            Diagnostic(
                "error",
                "R012",
                message,
                file=source,
                line=line,
                column=col,
                breadcrumb=("goal",),
                expected=expected,
                found=found,
            )
        )

    def peek():
        return toks[index] if index < len(toks) else None

    def take():
        nonlocal index
        tok = peek()
        if tok is None:
            raise fail("goal ends early", None, "')' or more of the condition")
        index += 1
        return tok

    def expect(sym):
        tok = take()
        if tok[0] != sym:
            raise fail(f"expected '{sym}'", tok, f"'{sym}'")
        return tok

    def term():
        tok = take()
        if tok[0] in "()":
            raise fail("expected an object name or variable", tok, "a name")
        if tok[0].startswith("?"):
            return ast.Var(tok[0][1:].lower())
        return ast.Name(tok[0].lower())

    def params():
        expect("(")
        out = []
        pending = []
        while peek() is not None and peek()[0] != ")":
            tok = take()
            if tok[0] == "-":
                typ = take()[0].lower()
                out.extend(ast.TypedVar(n, typ) for n in pending)
                pending = []
            elif tok[0].startswith("?"):
                pending.append(tok[0][1:].lower())
            else:
                raise fail("expected a variable", tok, "?name")
        expect(")")
        out.extend(ast.TypedVar(n) for n in pending)
        return tuple(out)

    def condition():
        expect("(")
        head = take()
        word = head[0].lower()
        if word == ")":
            raise fail("empty condition", head, "a predicate or connective")
        if word == "and" or word == "or":
            args = []
            while peek() is not None and peek()[0] != ")":
                args.append(condition())
            expect(")")
            return ast.And(tuple(args)) if word == "and" else ast.Or(tuple(args))
        if word == "not":
            inner = condition()
            expect(")")
            return ast.Not(inner)
        if word == "imply":
            a = condition()
            b = condition()
            expect(")")
            return ast.Imply(a, b)
        if word in ("forall", "exists", "all"):
            ps = params()
            body = condition()
            expect(")")
            return ast.Exists(ps, body) if word == "exists" else ast.Forall(ps, body)
        if word == "=":
            a, b = term(), term()
            expect(")")
            return ast.Equals(a, b)
        if word == "(":
            raise fail("expected a predicate or connective", head, "a name")
        args = []
        while peek() is not None and peek()[0] != ")":
            args.append(term())
        expect(")")
        return ast.Atom(word, tuple(args))

    if not toks:
        raise fail("the goal is empty", None, "a condition such as (and (open d1))")
    result = condition()
    if peek() is not None:
        raise fail("text after the goal condition", peek(), "end of the goal")
    return result


def atoms_of(cond: ast.Condition):
    """Every atom of a condition (quantified ones included, with their variables)."""
    if isinstance(cond, ast.Atom):
        yield cond
    elif isinstance(cond, ast.Not):
        yield from atoms_of(cond.arg)
    elif isinstance(cond, (ast.And, ast.Or)):
        for a in cond.args:
            yield from atoms_of(a)
    elif isinstance(cond, ast.Imply):
        yield from atoms_of(cond.antecedent)
        yield from atoms_of(cond.consequent)
    elif isinstance(cond, (ast.Forall, ast.Exists)):
        yield from atoms_of(cond.body)


def names_of(cond: ast.Condition) -> set[str]:
    """Object names the condition mentions."""
    out: set[str] = set()

    def walk(c):
        if isinstance(c, ast.Atom):
            out.update(t.name for t in c.args if isinstance(t, ast.Name))
        elif isinstance(c, ast.Equals):
            out.update(t.name for t in (c.left, c.right) if isinstance(t, ast.Name))
        elif isinstance(c, ast.Not):
            walk(c.arg)
        elif isinstance(c, (ast.And, ast.Or)):
            for a in c.args:
                walk(a)
        elif isinstance(c, ast.Imply):
            walk(c.antecedent)
            walk(c.consequent)
        elif isinstance(c, (ast.Forall, ast.Exists)):
            walk(c.body)

    walk(cond)
    return out
