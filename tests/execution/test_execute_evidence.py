"""`popddl execute`: the operator's answers are evidence, checked at once, asked when they fit."""

import json

import numpy as np
import pytest

from popddl.belief import ParticleBelief
from popddl.belief.display import describe, marginals
from popddl.cli import main
from popddl.execution.execute import execute
from popddl.execution.feedback import ConsoleFeedback, Questions, ScriptFeedback
from popddl.ground import load_model

OPEN = "(open_object_on_right green_drawer)"
LOOK = "(look_into_object_on_right green_drawer)"


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    from popddl.tabletop.domain import reference_domain

    tmp = tmp_path_factory.mktemp("evidence")
    domain = tmp / "domain.pddl"
    domain.write_text(reference_domain())
    problem = tmp / "task.pddl"
    assert main(["problem", "generate", "--domain", str(domain), "--task", "block_in_drawer",
                 "--seed", "1", "--out", str(problem)]) == 0
    return load_model(str(problem))


def _run(model, tmp_path, plan, entries):
    script = tmp_path / "feedback.json"
    script.write_text(json.dumps(entries))
    rng = np.random.default_rng(0)
    actions = iter([model.action_index(a) for a in plan])
    said = []
    log = execute(model, ParticleBelief.initial(model, 400, rng), lambda b, r: next(actions),
                  ScriptFeedback(str(script)), rng, max_steps=len(plan), say=said.append)
    return log.records, said


def test_a_contradicting_observation_is_named_and_the_belief_recovers(model, tmp_path):
    # Twice "not in green" (the look is nearly certain), then "in green": zero likelihood
    # under the belief. The warning names the literal; the belief is rebuilt from b0
    # through the actions done, without the earlier observations, and now says "green".
    plan = [OPEN, LOOK, LOOK]
    entries = [
        {"success": True, "observations": ["not obs_in(blue_block,green_drawer)"]},
        {"observations": ["not obs_in(blue_block,green_drawer)"]},
        {"observations": ["obs_in(blue_block,green_drawer)"]},
    ]
    records, _said = _run(model, tmp_path, plan, entries)
    assert records[1]["uncertain"].get("(in blue_block green_drawer)", 0.0) < 0.01
    warning = [w for w in records[2]["warnings"] if "contradiction" in w]
    assert warning and "obs_in(blue_block,green_drawer) was seen" in warning[0]
    assert "restarted from the initial belief" in warning[0]
    assert "(in blue_block green_drawer)" in records[2]["belief"]
    assert "(in blue_block green_drawer)" not in records[2]["uncertain"]  # now certain


def test_a_partial_report_leaves_the_other_observables_unknown(model, tmp_path):
    # Only the blue block is reported after opening: the red block's place stays as
    # uncertain as before instead of the report being impossible.
    records, _said = _run(model, tmp_path, [OPEN],
                         [{"success": True, "observations": ["obs_in(blue_block,green_drawer)"]}])
    after = records[0]["uncertain"]
    assert "(in blue_block green_drawer)" not in after  # certain now
    assert 0.2 < after["(in red_block green_drawer)"] < 0.8
    assert not records[0]["warnings"]


def test_console_checks_each_answer_at_once_and_asks_only_what_fits():
    prompts, said = [], []
    answers = iter(["maybe", "n", "obs_in(purple_block,green_drawer)", "obs_in(a,b)"])

    def ask(prompt):
        prompts.append(prompt)
        return next(answers)

    console = ConsoleFeedback(ask=ask, say=said.append)
    entry, _ = console.next("(open d)", Questions(observables={"obs_in(a,b)"}))
    assert entry == {"success": False, "observations": ["obs_in(a,b)"]}
    # "maybe" is refused before the literals are asked; the unknown literal is refused
    # before the next question
    assert [p.startswith("Did") for p in prompts] == [True, True, False, False]
    assert "please answer y or n" in said[0] and "unknown observable literal" in said[1]
    # a look cannot fail: only the literals are asked; the report asks nothing
    prompts.clear()
    answers = iter([""])
    entry, _ = console.next("(look d)", Questions(success=False))
    assert entry == {"observations": []} and not prompts[0].startswith("Did")
    prompts.clear()
    assert console.next("(report_completion)", Questions(success=False,
                                                          observations=False))[0] == {}
    assert prompts == []


def test_the_report_is_not_asked_whether_it_succeeded(model, tmp_path):
    records, _said = _run(model, tmp_path, ["(report_completion)"], [{}])
    assert records[0]["asked"] == {"success": False, "observations": False}
    assert records[0]["outcome_label"] == "final"


def test_belief_display_prints_the_marginals_of_uncertain_facts(model):
    belief = ParticleBelief.initial(model, 400, np.random.default_rng(0))
    text = describe(belief, model, top=2)
    probs = marginals(belief, model)
    assert text.startswith("uncertain facts: ")
    assert "P(in blue_block green_drawer)=" in text and "(gripper_empty)" not in text.split("\n")[0]
    assert probs["(gripper_empty)"] == 1.0
    assert text.count("\n    state ") == 2


def test_success_of_an_action_the_belief_thinks_inapplicable_is_a_contradiction(model, tmp_path):
    # Picking the blue block from the green drawer needs the drawer open; after a failed
    # open the belief holds it shut, yet the operator reports the pick succeeded. The
    # belief is rebuilt from b0 through the actions done, restricted to a successful pick.
    pick = "(pick_up_object_in_object_on_right blue_block green_drawer)"
    records, _ = _run(model, tmp_path, [OPEN, pick],
                      [{"success": False, "observations": []},
                       {"success": True, "observations": []}])
    assert records[1]["action_kind"] == "unknown"
    assert any("applies in no believed state" in w for w in records[1]["warnings"])
    assert "(gripper_holding blue_block)" in records[1]["belief"]
    assert records[1]["outcome_label"] == "success"
