"""Node positions are read from the tokens (cheaper than lark's propagate_positions);
this checks they equal what propagate_positions would give, node for node."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from lark import Lark, Tree

from popddl.lang import parser as P

from .conftest import EXAMPLE_PDDL, REFERENCE_PDDL


def spans(node, out):
    if isinstance(node, tuple):
        for x in node:
            spans(x, out)
    elif dataclasses.is_dataclass(node):
        for f in dataclasses.fields(node):
            value = getattr(node, f.name)
            if f.name == "span":
                out.append((type(node).__name__, value))
            else:
                spans(value, out)
    return out


class _LarkMetaBuilder(P._Builder):
    def transform(self, tree):
        kids = []
        for c in tree.children:
            if type(c) is Tree:
                kids.append(self.transform(c))
            elif c.type not in P._STRUCTURAL:
                kids.append(c)
        return getattr(self, tree.data)(tree.meta, kids)


@pytest.fixture(scope="module")
def lark_positions():
    text = (Path(P.__file__).with_name("grammar.lark")).read_text()
    return Lark(text, parser="lalr", propagate_positions=True, maybe_placeholders=False)


@pytest.mark.parametrize("path", REFERENCE_PDDL[:4] + EXAMPLE_PDDL, ids=lambda p: p.name)
def test_spans_match_propagate_positions(path, lark_positions):
    text = path.read_text()
    ours = P._Builder(str(path), text).transform(P.grammar().parse(text))[0]
    theirs = _LarkMetaBuilder(str(path), text).transform(lark_positions.parse(text))
    a, b = spans(ours, []), spans(theirs, [])
    assert len(a) == len(b) > 10
    assert a == b
    assert all(s is not None for _, s in a)
