import numpy as np
import pytest

from popddl.diagnostics import PopddlError
from popddl.lang import ast
from popddl.problems import (
    REPORT_ACTION,
    REPORTED,
    EmpiricalPrior,
    Scene,
    generate_problem,
    parse_goal,
)

GOAL = "(and (in blue_block yellow_drawer) (not (open yellow_drawer)))"


def _factor(gen, first_fact):
    return next(f for f in gen.factors if f.facts[0] == first_fact)


def test_location_groups_are_exactly_one_and_uniform_without_evidence(
    drawer_domain, drawer_scene_dict
):
    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL)
    blue = _factor(gen, ("in", ("blue_block", "green_drawer")))
    assert blue.kind == "exactly_one"
    # support: the block is in exactly one of the two drawers
    assert blue.assignments.tolist() == [[True, False], [False, True]]
    assert np.allclose(blue.belief, [0.5, 0.5])
    assert blue.evidence == "none"
    liquid = _factor(gen, ("has_dark_liquid", ("pink_cup",)))
    assert liquid.kind == "independent" and liquid.assignments.shape == (2, 1)
    assert gen.certain == (("gripper_empty", ()),)


def test_lambda_mixes_empirical_and_uniform(drawer_domain, drawer_scene_dict):
    states = [
        {
            "in(blue_block,green_drawer)": 1,
            "in(blue_block,yellow_drawer)": 0,
            "has_dark_liquid(pink_cup)": 1,
        },
        {
            "in(blue_block,green_drawer)": 1,
            "in(blue_block,yellow_drawer)": 0,
            "has_dark_liquid(pink_cup)": 1,
        },
        {
            "in(blue_block,green_drawer)": 1,
            "in(blue_block,yellow_drawer)": 0,
            "has_dark_liquid(pink_cup)": 0,
        },
        {
            "in(blue_block,green_drawer)": 0,
            "in(blue_block,yellow_drawer)": 1,
            "has_dark_liquid(pink_cup)": None,
        },
    ]
    prior = EmpiricalPrior.from_dict({"initial_states": states})
    scene = Scene.from_dict(drawer_scene_dict)
    for lam in (0.0, 0.5, 1.0):
        gen = generate_problem(drawer_domain, scene, GOAL, prior, lam=lam)
        blue = _factor(gen, ("in", ("blue_block", "green_drawer")))
        assert np.allclose(blue.empirical, [0.75, 0.25])
        assert np.allclose(blue.belief, lam * np.array([0.75, 0.25]) + (1 - lam) * 0.5)
        liquid = _factor(gen, ("has_dark_liquid", ("pink_cup",)))
        # the state with an unknown value is no evidence about the liquid
        assert np.allclose(liquid.empirical, [2 / 3, 1 / 3])
        # the red block never appears in the demonstrations: empirical falls back to uniform
        red = _factor(gen, ("in", ("red_block", "green_drawer")))
        assert red.evidence == "none" and np.allclose(red.belief, 0.5)


def test_init_belief_entries_are_joint_factors(drawer_domain, drawer_scene_dict):
    prior = EmpiricalPrior.from_dict(
        {"facts": {"in(blue_block,green_drawer)": 0.9, "in(blue_block,yellow_drawer)": 0.1}}
    )
    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL, prior)
    joints = [e for e in gen.problem.init_belief if isinstance(e, ast.BeliefJoint)]
    blue_rows = [
        j
        for j in joints
        if j.literals[0]
        in (
            ast.Atom("in", (ast.Name("blue_block"), ast.Name("green_drawer"))),
            ast.Not(ast.Atom("in", (ast.Name("blue_block"), ast.Name("green_drawer")))),
        )
    ]
    assert [r.probability for r in blue_rows] == [pytest.approx(0.7), pytest.approx(0.3)]
    assert all(len(r.literals) == 2 for r in blue_rows)
    assert sum(isinstance(e, ast.BeliefProb) for e in gen.problem.init_belief) == 1
    assert ast.BeliefFact(ast.Atom("gripper_empty")) in gen.problem.init_belief


def test_none_of_them_is_feasible_when_a_demo_started_that_way(drawer_domain, drawer_scene_dict):
    prior = EmpiricalPrior.from_dict(
        {"initial_states": [{"in(blue_block,green_drawer)": 0, "in(blue_block,yellow_drawer)": 0}]}
    )
    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL, prior, lam=0.5)
    blue = _factor(gen, ("in", ("blue_block", "green_drawer")))
    assert blue.kind == "at_most_one"
    assert blue.assignments.tolist() == [[True, False], [False, True], [False, False]]
    assert np.allclose(blue.belief, 0.5 * np.array([0, 0, 1]) + 0.5 / 3)


def test_explicit_constraint_overrides_inference(drawer_domain, drawer_scene_dict):
    drawer_scene_dict["constraints"] = [
        {"at_most_one": ["in(blue_block,green_drawer)", "in(red_block,green_drawer)"]}
    ]
    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL)
    group = _factor(gen, ("in", ("blue_block", "green_drawer")))
    assert group.kind == "at_most_one" and group.facts[1] == ("in", ("red_block", "green_drawer"))
    assert len(group.belief) == 3


def test_report_action_and_goal(drawer_domain, drawer_scene_dict):
    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL)
    report = next(a for a in gen.domain.actions if a.name == REPORT_ACTION)
    assert report.precondition == ast.Not(ast.Atom(REPORTED))
    whens = [e for e in report.effect.effects if isinstance(e, ast.When)]
    assert whens[0].condition == parse_goal(GOAL)
    assert whens[0].effect == ast.RewardEffect("increase", "total-reward", 500.0)
    assert whens[1].condition == ast.Not(parse_goal(GOAL))
    assert whens[1].effect == ast.RewardEffect("decrease", "total-reward", 100.0)
    assert gen.problem.goal == ast.Atom(REPORTED)
    assert gen.problem.domain_name == "drawers-task"
    # goal objects are domain constants, not problem objects
    consts = {c.name for c in gen.domain.constants}
    assert consts == {"blue_block", "yellow_drawer"}
    assert not consts & {o.name for o in gen.problem.objects}


@pytest.mark.parametrize(
    "goal, message",
    [
        ("(and (inside blue_block yellow_drawer))", "predicate 'inside'"),
        ("(in blue_block purple_drawer)", "unknown object 'purple_drawer'"),
        ("(and (in blue_block yellow_drawer)", "goal ends early"),
        ("(open)", "takes 1 argument"),
    ],
)
def test_bad_goal_is_a_located_error(drawer_domain, drawer_scene_dict, goal, message):
    with pytest.raises(PopddlError) as info:
        generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), goal)
    assert message in str(info.value)


def test_goal_parse_error_has_a_column():
    with pytest.raises(PopddlError) as info:
        parse_goal("(and (open d1) ))")
    diag = info.value.diagnostics[0]
    assert (diag.line, diag.column) == (1, 17)


def test_bad_scene_is_a_located_error(drawer_domain, drawer_scene_dict):
    drawer_scene_dict["visual_state"]["open(blue drawer)"] = 1
    with pytest.raises(PopddlError, match="cannot read fact"):
        Scene.from_dict(drawer_scene_dict, "scene.json")
    del drawer_scene_dict["visual_state"]["open(blue drawer)"]
    drawer_scene_dict["objects"]["box"] = "crate"
    with pytest.raises(PopddlError, match="category 'crate'"):
        generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL)


def test_unknown_predicates_in_scene_are_dropped_with_a_warning(drawer_domain, drawer_scene_dict):
    drawer_scene_dict["objects"]["black_box"] = "movable_item"
    drawer_scene_dict["visual_state"]["on_left(yellow_drawer)"] = 1
    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL)
    assert any("on_left" in w.message for w in gen.warnings)
    assert ("on_left", ("yellow_drawer",)) not in gen.certain


def test_bad_lambda(drawer_domain, drawer_scene_dict):
    with pytest.raises(PopddlError, match="lambda"):
        generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL, lam=1.5)


def test_generated_text_round_trips_through_the_language(drawer_domain, drawer_scene_dict):
    from popddl.lang import parse_text

    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL)
    parsed = parse_text(gen.text(), "problem.pddl")
    assert parsed.domains[0] == gen.domain
    assert parsed.problems[0] == gen.problem


def _with_holding(domain):
    from dataclasses import replace

    extra = ast.PredicateDecl("holding", (ast.TypedVar("x", "movable_item"),))
    return replace(domain, predicates=(*domain.predicates, extra))


def test_partially_observable_scene_values_are_not_trusted(drawer_domain, drawer_scene_dict):
    # a passive glance reported the liquid and an empty drawer; the prior says these
    # predicates are partially observable, so both stay hidden
    drawer_scene_dict["visual_state"]["has_dark_liquid(pink_cup)"] = 1
    drawer_scene_dict["visual_state"]["in(red_block,green_drawer)"] = 0
    prior = EmpiricalPrior.from_dict({"facts": {}, "hidden_predicates": ["in", "has_dark_liquid"]})
    gen = generate_problem(drawer_domain, Scene.from_dict(drawer_scene_dict), GOAL, prior)
    assert ("has_dark_liquid", ("pink_cup",)) not in gen.certain
    assert _factor(gen, ("has_dark_liquid", ("pink_cup",))).kind == "independent"
    assert _factor(gen, ("in", ("red_block", "green_drawer"))).kind == "exactly_one"


def test_object_seen_somewhere_is_in_no_hidden_place(drawer_domain, drawer_scene_dict):
    domain = _with_holding(drawer_domain)
    drawer_scene_dict["visual_state"]["holding(red_block)"] = 1
    gen = generate_problem(
        domain,
        Scene.from_dict(drawer_scene_dict),
        GOAL,
        EmpiricalPrior.from_dict({"facts": {}, "hidden_predicates": ["in"]}),
    )
    assert not any(f.facts[0][1][0] == "red_block" for f in gen.factors)
    assert ("holding", ("red_block",)) in gen.certain


def test_object_seen_nowhere_is_hidden_in_exactly_one_place(drawer_domain, drawer_scene_dict):
    domain = _with_holding(drawer_domain)
    # a demonstration started with the block in no drawer, but this scene shows it nowhere
    drawer_scene_dict["visual_state"]["holding(blue_block)"] = 0
    states = [{"in(blue_block,green_drawer)": 0, "in(blue_block,yellow_drawer)": 0}]
    prior = EmpiricalPrior.from_dict({"initial_states": states, "hidden_predicates": ["in"]})
    gen = generate_problem(domain, Scene.from_dict(drawer_scene_dict), GOAL, prior)
    assert _factor(gen, ("in", ("blue_block", "green_drawer"))).kind == "exactly_one"
