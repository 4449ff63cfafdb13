"""`popddl execute`: the success flag selects an effect / no-effect mode of the action."""

import json

import numpy as np
import pytest

from popddl.belief import ParticleBelief
from popddl.cli import main
from popddl.execution.execute import execute, outcome_labels
from popddl.execution.feedback import ScriptFeedback
from popddl.ground import load_model

OPEN = "(open_object_on_left yellow_drawer)"


def _generated(tmp, task):
    from popddl.tabletop.domain import reference_domain

    domain = tmp / "domain.pddl"
    domain.write_text(reference_domain())
    problem = tmp / f"{task}.pddl"
    args = ["problem", "generate", "--domain", str(domain), "--task", task]
    assert main([*args, "--seed", "0", "--out", str(problem)]) == 0
    return load_model(str(problem), str(problem))


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """cups_then_blocks: a cup in front of each drawer, drawers closed."""
    return _generated(tmp_path_factory.mktemp("labels"), "cups_then_blocks")


@pytest.fixture(scope="module")
def drawers(tmp_path_factory):
    """block_in_drawer: cups on the green top, so the drawers can be opened."""
    return _generated(tmp_path_factory.mktemp("labels"), "block_in_drawer")


def _states(model, n=200):
    return ParticleBelief.initial(model, n, np.random.default_rng(0)).sample(n, np.random.default_rng(1))


def test_modes_are_labelled_by_what_they_change(model, drawers):
    # The world's drawer opening sometimes fails: one mode opens it, one leaves it shut.
    labels = outcome_labels(drawers, drawers.action_index(OPEN), _states(drawers))
    assert sorted(labels) == ["effect", "no effect"]
    states = _states(model)
    # Looking into a cup changes nothing whatever happens.
    look = model.action_index("(look_into_object_in_front_of_object_on_left green_cup yellow_drawer)")
    assert set(outcome_labels(model, look, states)) == {"no effect"}
    # Picking a cup: success, spilling its liquid (changes the state of a full cup), nothing.
    pick = model.action_index("(pick_up_object_in_front_of_object_on_left green_cup yellow_drawer)")
    assert outcome_labels(model, pick, states).count("effect") == 2
    # An action that applies in no believed state cannot be labelled (cups block the drawer).
    assert outcome_labels(model, model.action_index(OPEN), states) is None


def _run(model, tmp_path, entries, action_name=OPEN, steps=None):
    script = tmp_path / "feedback.json"
    script.write_text(json.dumps(entries))
    rng = np.random.default_rng(3)
    action = model.action_index(action_name)
    said = []
    log = execute(
        model,
        ParticleBelief.initial(model, 300, rng),
        lambda belief, rng: action,
        ScriptFeedback(str(script)),
        rng,
        max_steps=steps or len(entries),
        log_path=tmp_path / "steps.jsonl",
        say=said.append,
    )
    return log.records, said


def test_a_reported_failure_keeps_the_drawer_shut_and_a_success_opens_it(drawers, tmp_path):
    entries = [{"success": False, "observations": []}, {"success": True, "observations": []}]
    records, said = _run(drawers, tmp_path, entries)
    first, second = records
    assert first["outcome_label"] == "failure" and first["success_evidence"]
    assert "(open yellow_drawer)" not in first["belief"]
    assert second["outcome_label"] == "success" and second["success_evidence"]
    assert "(open yellow_drawer)" in second["belief"]
    assert not any("warning" in line for line in said)
    logged = [json.loads(x) for x in (tmp_path / "steps.jsonl").read_text().splitlines()]
    assert [r["outcome_label"] for r in logged] == ["failure", "success"]
    assert set(first["outcome_modes"]).isdisjoint(second["outcome_modes"])


def test_a_failure_selects_every_mode_that_leaves_the_asked_about_facts(model, tmp_path):
    # Picking a cup: grasped (0.97), spilled without a grasp (0.01) or nothing (0.02). The
    # spill leaves the gripper and the cup's place as they were, so it is a failure mode
    # like the empty branch: "n" keeps both, "y" keeps only the grasp.
    from popddl.execution.execute import label_action

    pick = "(pick_up_object_in_front_of_object_on_left green_cup yellow_drawer)"
    labels = label_action(model, model.action_index(pick), _states(model))
    assert labels.labels == ("success", "failure", "failure")
    assert "(gripper_holding green_cup)" in labels.target
    entries = [{"success": False, "observations": []}, {"success": True, "observations": []}]
    records, _said = _run(model, tmp_path, entries, action_name=pick)
    first, second = records
    assert first["outcome_label"] == "failure" and first["outcome_modes"] == [1, 2]
    assert "(gripper_holding green_cup)" not in first["belief"]
    assert second["outcome_label"] == "success" and second["outcome_modes"] == [0]
    assert "(gripper_holding green_cup)" in second["belief"]


def test_a_sensing_action_is_not_asked_whether_it_succeeded(model, tmp_path):
    records, said = _run(
        model,
        tmp_path,
        [{"observations": []}],
        action_name="(look_into_object_in_front_of_object_on_left green_cup yellow_drawer)",
    )
    assert records[0]["outcome_label"] == "no effect"
    assert records[0]["asked"]["success"] is False
    assert not records[0]["success_evidence"]
    assert not any("warning" in line for line in said)


def test_a_failure_of_a_skill_the_model_thinks_cannot_fail_keeps_the_state(tmp_path):
    # The learned pick from a left drawer never failed in the demonstrations: one mode.
    # "n" is a contradiction: the belief keeps the state (gripper empty), with a warning.
    from popddl.execution.execute import label_action

    m = _generated(tmp_path, "cups_then_blocks")
    pick = "(pick_up_object_in_front_of_object_on_left green_cup yellow_drawer)"
    a = m.action_index(pick)
    m.set_outcome_probabilities(a, [1.0] + [0.0] * (m.outcome_count(a) - 1))
    labels = label_action(m, a, _states(m))
    assert labels.kind == "act" and labels.failure == ()
    records, said = _run(m, tmp_path, [{"success": False, "observations": []}], action_name=pick)
    assert "(gripper_holding green_cup)" not in records[0]["belief"]
    assert any("contradiction" in line and "no failure mode" in line for line in said)
