"""Every reference file parses; each known defect gets its precise diagnostic."""

from __future__ import annotations

import pytest

from popddl.diagnostics import PopddlError
from popddl.lang import ast, load, parse_file
from popddl.lang.parser import parse_bytes

from .conftest import REFERENCE_PDDL, dialect_of, ref


def codes_at(diags, code):
    return sorted((d.line, d.column) for d in diags if d.code == code)


def test_reference_files_are_present():
    assert len(REFERENCE_PDDL) >= 20


@pytest.mark.parametrize("path", REFERENCE_PDDL, ids=lambda p: p.name)
def test_every_reference_file_parses(path):
    pf = parse_file(path, dialect=dialect_of(path))
    assert pf.definitions
    for d in pf.definitions:
        assert d.span is not None and d.span.file == str(path)
        if dialect_of(path) == "ppddl":
            assert d.dialect == "ppddl"


def test_official_problem_undeclared_on_left_is_reported_with_location():
    domain = ref("po_pddl_official/example_problem/domain.pddl")
    problem = ref("po_pddl_official/example_problem/problem_online.pddl")
    with pytest.raises(PopddlError) as info:
        load(domain, problem)
    errors = [d for d in info.value.diagnostics if d.is_error]
    assert {d.code for d in errors} == {"C002"}
    assert all("'on_left'" in d.message and d.file == str(problem) for d in errors)
    # (on_left yellow_drawer) in :init, then two (prob (on_left ...) p) in :init-belief.
    assert codes_at(errors, "C002") == [(13, 5), (20, 11), (28, 11)]
    assert errors[0].breadcrumb[-1] == "init" and errors[1].breadcrumb[-1] == "init-belief"


def test_official_domain_alone_is_valid_and_po_pddl():
    domain, problem, diags = load(ref("po_pddl_official/example_problem/domain.pddl"))
    assert problem is None and domain.dialect == "po-pddl"
    assert not [d for d in diags if d.severity != "hint"]
    assert len(domain.actions) == 17 and len(domain.observations) == 14
    # Marker constants and zero-weight outcomes are read as written.
    zero = domain.observations[0].distribution.branches[1]
    assert zero.weight == 0.0 and isinstance(zero.effect, ast.Not)


def test_rectangle_tireworld_bare_dead_atom_is_read_with_warnings():
    pf = parse_file(ref("ppddl/ippc08/rectangle-tireworld/domain.pddl"), dialect="ppddl")
    assert codes_at(pf.diagnostics, "P101") == [(63, 6), (78, 6), (95, 6), (110, 6), (125, 6), (140, 6)]
    move_r = next(a for a in pf.domains[0].actions if a.name == "move-r")
    when = move_r.effect.effects[1]
    assert isinstance(when, ast.When) and when.effect == ast.Atom("dead")


def test_rectangle_tireworld_variable_case_is_insensitive():
    domain, _, diags = load(
        ref("ppddl/ippc08/rectangle-tireworld/domain.pddl"),
        ref("ppddl/ippc08/rectangle-tireworld/p01-x5-y5-h2-v2-u0-s1.pddl"),
        dialect="ppddl",
    )
    move_l = next(a for a in domain.actions if a.name == "move-l")
    assert move_l.parameters[0].name == "x"  # declared ?X, used ?x
    assert not [d for d in diags if d.code in ("C007", "C008")]


def test_search_and_rescue_dash_without_space():
    path = ref("ppddl/ippc08/search-and-rescue/domain.pddl")
    pf = parse_file(path, dialect="ppddl")
    [w] = [d for d in pf.diagnostics if d.code == "P102"]
    assert (w.line, w.column) == (120, 23) and "zone" in w.message
    assert w.breadcrumb[-2:] == ("action 'takeoff'", "parameters")
    takeoff = next(a for a in pf.domains[0].actions if a.name == "takeoff")
    assert takeoff.parameters == (ast.TypedVar("loc", "zone"),)
    end = next(a for a in pf.domains[0].actions if a.name == "end-mission")
    assert end.parameters == ()
    assert ":mdp" in pf.domains[0].requirements


def test_sysadmin_duplicate_requirement_is_a_hint():
    _, _, diags = load(
        ref("ppddl/ippc08/sysAdmin-SLP/domain.pddl"),
        ref("ppddl/ippc08/sysAdmin-SLP/p01-n4-l1-s1.pddl"),
        dialect="ppddl",
    )
    [h] = [d for d in diags if d.code == "C019"]
    assert h.severity == "hint" and ":equality" in h.message


@pytest.mark.parametrize(
    ("problem", "atom"),
    [("p01.pddl", "l-3-1"), ("p02.pddl", "l-5-1"), ("p03.pddl", "l-7-1")],
)
def test_triangle_tireworld_duplicated_init_atom(problem, atom):
    d, p, diags = load(
        ref("ppddl/ippc08/triangle-tireworld/domain.pddl"),
        ref(f"ppddl/ippc08/triangle-tireworld/{problem}"),
        dialect="ppddl",
    )
    [w] = [d for d in diags if d.code == "C025"]
    assert w.severity == "warning" and f"(spare-in {atom})" in w.message
    assert w.line == 4  # the init is on one line
    assert p.init.count(ast.Atom("spare-in", (ast.Name(atom),))) == 2
    changetire = next(a for a in d.actions if a.name == "changetire")
    assert changetire.parameters == ()  # the domain gives it no :parameters


def test_ex_blocksworld_crlf_positions():
    path = ref("ppddl/ippc08/ex-blocksworld/domain.pddl")
    assert b"\r\n" in path.read_bytes()
    d = parse_file(path, dialect="ppddl").domains[0]
    text = path.read_bytes().decode().split("\r\n")
    first = d.actions[0]
    assert text[first.span.line - 1][first.span.column - 1 :].startswith("(:action")


def test_mdpsim_copying_is_not_utf8():
    path = ref("ppddl/mdpsim/COPYING")
    data = path.read_bytes()
    with pytest.raises(PopddlError) as info:
        parse_bytes(data, file=str(path))
    [d] = info.value.diagnostics
    assert d.code == "P001" and d.line is not None and d.column is not None
    line = data.split(b"\n")[d.line - 1]
    assert line.decode("latin-1")[d.column - 1] == "\xe5"


def test_domain_and_problem_in_one_file():
    domain, problem, _ = load(ref("ppddl/mdpsim/tiger.pddl"), dialect="ppddl")
    assert domain.name == "tiger-domain" and problem.name == "tiger-problem"
    assert problem.init == (
        ast.Probabilistic((ast.Branch(0.5, ast.Atom("tiger-on-left")),)),
    )


def test_rationals_and_leading_dot_decimals():
    bw = parse_file(ref("ppddl/ippc08/blocksworld/domain.pddl"), dialect="ppddl").domains[0]
    weights = [b.weight for b in bw.actions[0].effect.branches]
    assert weights == [0.75, 0.25]
    rect = parse_file(ref("ppddl/ippc08/rectangle-tireworld/domain.pddl"), dialect="ppddl")
    prob = rect.domains[0].actions[0].effect.effects[-1]
    assert [b.weight for b in prob.branches] == [0.8, 0.2]
