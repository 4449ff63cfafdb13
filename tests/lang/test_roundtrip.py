"""parse(write(x)) == x for the reference files, the examples and generated trees."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from popddl.lang import ast, parse_file, parse_text, write
from popddl.lang.writer import number

from . import strategies as S
from .conftest import EXAMPLE_PDDL, REFERENCE_PDDL, dialect_of


def roundtrip(x, dialect: str):
    text = write(x)
    back = parse_text(text, dialect=dialect)
    return text, back


@pytest.mark.parametrize("path", REFERENCE_PDDL + EXAMPLE_PDDL, ids=lambda p: p.name)
def test_files_round_trip(path):
    pf = parse_file(path, dialect=dialect_of(path))
    for d in pf.definitions:
        text, back = roundtrip(d, d.dialect)
        assert back.definitions == (d,), text
    # the whole file at once; the canonical text is a fixed point of write . parse
    text = write(pf)
    assert write(parse_text(text, dialect=pf.definitions[0].dialect)) == text


def test_canonical_text_of_a_small_domain():
    d = parse_text(
        "(define (domain D) (:types b - object) (:predicates (P ?x - b))"
        "(:action A :parameters (?x - b) :precondition (P ?x) :effect (probabilistic 3/4 (not (P ?x)) .25 (and))))"
    ).domains[0]
    assert write(d) == (
        "(define (domain d)\n"
        "  (:types b)\n"
        "  (:predicates (p ?x - b))\n"
        "\n"
        "  (:action a\n"
        "    :parameters (?x - b)\n"
        "    :precondition (p ?x)\n"
        "    :effect (probabilistic 0.75 (not (p ?x)) 0.25 (and))\n"
        "  )\n"
        ")\n"
    )


def test_numbers_are_exact():
    for x in (0.1, 1 / 3, 0.636364, 1e-300, 5e-324, 1e22, -2.5, 3.0, 123456789012345.0):
        assert float(number(x)) == x
    assert number(10.0) == "10"
    with pytest.raises(ValueError):
        number(float("nan"))


def test_writer_refuses_names_that_would_not_read_back():
    with pytest.raises(ValueError):
        write(ast.Atom("and"))
    with pytest.raises(ValueError):
        write(ast.Atom("p", (ast.Name("a.b"),)))
    with pytest.raises(ValueError):
        write(ast.Atom("Upper"))


def test_writes_conditions_and_effects():
    assert write(ast.Not(ast.Atom("p", (ast.Var("x"),)))) == "(not (p ?x))"
    eff = ast.When(ast.Atom("q"), ast.RewardEffect("decrease", "total-reward", 1.5))
    assert write(eff) == "(when (q) (decrease (total-reward) 1.5))"
    assert write(ast.BeliefJoint(0.5, (ast.Atom("a"),))) == "(joint 0.5 (and (a)))"


def test_long_expressions_break_lines_and_still_round_trip():
    big = ast.AndEffect(tuple(ast.Atom(f"pred-{i}", (ast.Var("x"), ast.Name("obj"))) for i in range(20)))
    text = write(big)
    assert "\n" in text and max(len(line) for line in text.splitlines()) <= 88
    d = ast.Domain("d", actions=(ast.Action("a", (ast.TypedVar("x"),), None, big),))
    assert parse_text(write(d)).domains[0] == d


SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@SETTINGS
@given(S.domains)
def test_generated_domains_round_trip(d):
    _, back = roundtrip(d, d.dialect)
    assert back.definitions == (d,)


@SETTINGS
@given(S.problems)
def test_generated_problems_round_trip(p):
    _, back = roundtrip(p, p.dialect)
    assert back.definitions == (p,)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.one_of(S.domains, S.problems), max_size=3), st.sampled_from(["po-pddl", "ppddl"]))
def test_generated_files_round_trip(defs, dialect):
    from dataclasses import replace

    defs = tuple(replace(d, dialect=dialect) for d in defs)
    pf = ast.PddlFile(defs)
    _, back = roundtrip(pf, dialect)
    assert back == pf


def test_write_file_is_atomic_and_refuses_bad_trees(tmp_path):
    from popddl.lang import write_file

    target = tmp_path / "out" / "d.pddl"
    d = ast.Domain("d", predicates=(ast.PredicateDecl("p"),))
    write_file(target, d)
    assert parse_file(target).domains[0] == d
    before = target.read_text()
    with pytest.raises(ValueError):
        write_file(target, ast.Domain("d", predicates=(ast.PredicateDecl("not"),)))
    assert target.read_text() == before  # untouched
    assert [p.name for p in target.parent.iterdir()] == ["d.pddl"]  # no temporary left
