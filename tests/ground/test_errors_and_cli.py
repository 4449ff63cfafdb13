"""Bad input gets located G-codes; ``popddl ground`` dumps every stage; summary and mutex."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ground.helpers import OFFICIAL, corrected_official_problem, parse_pair, reachable_states
from popddl.cli import main
from popddl.diagnostics import PopddlError
from popddl.ground import GroundConfig, compile_model, ground, ground_summary, load_model
from popddl.ground.dump import STAGES
from popddl.lang import parse_file

DOM = """(define (domain e) (:requirements :typing)
  (:types t)
  (:predicates (p ?x - t) (q ?x - t))
  (:action a :parameters (?x - t) :precondition (p ?x) :effect (q ?x)))
"""


def _diag(exc: pytest.ExceptionInfo):
    return exc.value.diagnostics[0]


def test_unknown_object_in_init_is_located():
    d, p = parse_pair(DOM, "(define (problem ep) (:domain e) (:objects o - t)\n  (:init (p o)\n   (p ghost)))")
    with pytest.raises(PopddlError) as exc:
        ground(d, p)
    diag = _diag(exc)
    assert diag.code == "G012" and diag.file == "problem.pddl"
    assert (diag.line, diag.column) == (3, 7)
    assert diag.found == "ghost" and "init" in " ".join(diag.breadcrumb)


def test_official_problem_defect_is_located():
    d = parse_file(OFFICIAL / "domain.pddl").domains[0]
    p = parse_file(OFFICIAL / "problem_online.pddl").problems[0]
    with pytest.raises(PopddlError) as exc:
        ground(d, p)
    diag = _diag(exc)
    assert diag.code == "G013" and diag.found == "on_left"
    assert diag.file.endswith("problem_online.pddl") and (diag.line, diag.column) == (13, 5)


def test_dnf_limit_gives_located_error():
    ors = " ".join(f"(or (p o{i}) (q o{i}))" for i in range(12))
    dom = DOM.replace(":precondition (p ?x)", f":precondition (and {ors})")
    objs = " ".join(f"o{i}" for i in range(12))
    d, p = parse_pair(dom, f"(define (problem ep) (:domain e) (:objects {objs} - t) (:init))")
    with pytest.raises(PopddlError) as exc:
        ground(d, p, GroundConfig(dnf_limit=1000))
    diag = _diag(exc)
    assert diag.code == "G004" and diag.line == 4 and "1000" in diag.expected
    assert "action 'a'" in diag.breadcrumb[0]
    # within the limit it grounds: 2**12 clauses
    t = ground(d, p, GroundConfig(dnf_limit=5000))
    assert len(t.norm.actions[0].pre) == 4096


def test_unknown_quantifier_type_and_empty_domain():
    dom = DOM.replace(":precondition (p ?x)", ":precondition (forall (?y - nosuch) (p ?y))")
    d, p = parse_pair(dom, "(define (problem ep) (:domain e) (:objects o - t) (:init))")
    with pytest.raises(PopddlError) as exc:
        ground(d, p)
    assert _diag(exc).code == "G002" and _diag(exc).found == "nosuch"
    dom = DOM.replace("(:types t)", "(:types t u)").replace(
        ":precondition (p ?x)", ":precondition (exists (?y - u) (p ?x))")
    d, p = parse_pair(dom, "(define (problem ep) (:domain e) (:objects o - t) (:init (p o)) (:goal (exists (?y - u) (q o))))")
    t = ground(d, p)
    codes = [x.code for x in t.diagnostics]
    assert "G003" in codes and "G019" in codes  # empty domain warned; goal can never hold
    assert t.actions == ()


def test_overlapping_belief_factors_rejected():
    d, p = parse_pair(DOM, "(define (problem ep) (:domain e) (:objects o - t)\n (:init-belief (p o) (prob (p o) 0.5)))")
    with pytest.raises(PopddlError) as exc:
        ground(d, p)
    assert _diag(exc).code == "G015" and _diag(exc).line == 2


def test_ppddl_sum_above_one_rejected():
    d, p = parse_pair("""(define (domain x) (:requirements :probabilistic-effects :rewards)
      (:predicates (a))
      (:action go :parameters () :effect (probabilistic 0.7 (a) 0.6 (not (a)))))""",
                      "(define (problem xp) (:domain x) (:init))", dialect="ppddl")
    with pytest.raises(PopddlError) as exc:
        ground(d, p)
    assert _diag(exc).code == "G008" and _diag(exc).line == 3


def test_load_model_raises_located_errors(tmp_path):
    bad = tmp_path / "bad.pddl"
    bad.write_text("(define (domain broken) (:predicates (p)) (:action a :parameters () :effect (q)))")
    with pytest.raises(PopddlError) as exc:
        load_model(bad)
    assert _diag(exc).file == str(bad)


def test_ground_summary_keys(tmp_path):
    d = parse_file(OFFICIAL / "domain.pddl").domains[0]
    p = parse_file(corrected_official_problem(tmp_path)).problems[0]
    s = ground_summary(d, p)
    assert s == {
        "ground_atoms_fluent": 77,
        "ground_atoms_static": 0,
        "ground_actions": 48,
        "ground_observables": 6,
        "ground_observation_rules": 44,
        "initial_belief_support": 16,
    }


@pytest.mark.parametrize("stage", STAGES)
def test_cli_dumps_every_stage(stage, tmp_path, capsys):
    prob = corrected_official_problem(tmp_path)
    assert main(["ground", str(OFFICIAL / "domain.pddl"), str(prob), "--dump", stage, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["stage"] == stage and data["sizes"]["ground_actions"] == 48
    assert set(data["timings_s"]) >= {"normalize", "ground", "mutex", "compile"}
    assert main(["ground", str(OFFICIAL / "domain.pddl"), str(prob), "--dump", stage]) == 0
    text = capsys.readouterr().out
    assert f"== {stage} ==" in text and "== timings (ms) ==" in text


def test_cli_ground_bad_input_exit_1(capsys):
    code = main(["ground", str(OFFICIAL / "domain.pddl"), str(OFFICIAL / "problem_online.pddl")])
    assert code == 1
    err = capsys.readouterr().err
    assert "problem_online.pddl:13:5" in err and "Traceback" not in err


def test_mutex_groups_hold_on_reachable_states(tmp_path):
    m = load_model(OFFICIAL / "domain.pddl", corrected_official_problem(tmp_path))
    task = m.task
    groups = [g for g in task.mutex_groups if g.invariant]
    names = [sorted(m.atom_names[i] for i in g.atoms) for g in groups]
    # an object's location and the gripper, as in the paper's "structural dependencies"
    assert ["(gripper_holding blue_block)", "(in blue_block green_drawer)", "(in blue_block yellow_drawer)",
            "(on_top_of blue_block green_drawer)", "(on_top_of blue_block yellow_drawer)"] in names
    assert ["(gripper_empty)", "(gripper_holding blue_block)", "(gripper_holding green_cup)",
            "(gripper_holding pink_cup)", "(gripper_holding red_block)"] in names
    states = reachable_states(m, np.random.default_rng(0), limit=200, walk=20, walks=30)
    for g in groups:
        bits = np.array([[(int(s[i >> 6]) >> (i & 63)) & 1 for i in g.atoms] for s in states])
        assert bits.sum(axis=1).max() <= 1


def test_mutex_rejects_non_invariant():
    d, p = parse_pair("""(define (domain mx) (:types t)
      (:predicates (at ?x - t) (flag))
      (:action jump :parameters (?x - t) :precondition (flag) :effect (at ?x)))""",
                      "(define (problem mp) (:domain mx) (:objects o1 o2 - t) (:init (flag) (at o1)))")
    t = ground(d, p)
    # 'jump' adds an at without deleting the old one: not a mutex
    assert not any(len(g.atoms) >= 2 and {t.atoms[i][0] for i in g.atoms} == {"at"} for g in t.mutex_groups)
    m = compile_model(t)
    assert m.mutex_groups == ()


def test_universal_over_empty_type_holds_and_does_nothing():
    dom = """(define (domain em) (:types t u)
      (:predicates (p ?x - t) (q ?y - u) (r ?x - t))
      (:action a :parameters (?x - t)
        :precondition (forall (?y - u) (and (r ?x) (not (q ?y))))
        :effect (forall (?y - u) (and (not (p ?x)) (not (q ?y))))))"""
    d, p = parse_pair(dom, "(define (problem emp) (:domain em) (:objects o - t) (:init (p o)))")
    t = ground(d, p)
    # (r o) is false, but the universal over the empty type u is true anyway; the
    # forall effect over no objects deletes nothing, so (p o) stays static
    assert [a.name for a in t.actions] == ["(a o)"]
    assert ("p", "o") in t.static_atoms
    assert "G003" in [x.code for x in t.diagnostics]


def test_cli_dialect_and_usage_errors(capsys):
    from ground.helpers import REF

    tiger = str(REF / "ppddl/mdpsim/tiger.pddl")
    assert main(["ground", tiger, "--dialect", "ppddl", "--dump", "actions", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    listen = next(a for a in data["data"] if a["action"] == "(listen)")
    assert sum(o["prob"] for o in listen["outcomes"]) == pytest.approx(1.0)
    assert main(["ground", tiger, "--dump", "nosuchstage"]) == 2
