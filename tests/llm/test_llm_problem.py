"""Problem inputs from an image and an instruction, by a (replayed) VLM."""

from __future__ import annotations

from popddl.lang import parse_domain
from popddl.llm.images import Image
from popddl.llm.problem import perceive_problem
from popddl.llm.testing import Reply

from .test_llm_client import PNG_1PX

DOMAIN = """
(define (domain drawers)
  (:requirements :strips :typing :negative-preconditions :probabilistic-effects)
  (:types block drawer - object)
  (:predicates (in ?b - block ?d - drawer) (open ?d - drawer) (holding ?b - block)
               (gripper_empty))
  (:observables (obs_in ?b - block ?d - drawer))
  (:action open_drawer :parameters (?d - drawer)
    :precondition (and (gripper_empty) (not (open ?d)))
    :effect (open ?d))
  (:action pick :parameters (?b - block ?d - drawer)
    :precondition (and (gripper_empty) (open ?d) (in ?b ?d))
    :effect (and (holding ?b) (not (in ?b ?d)) (not (gripper_empty))))
  (:observation see_in :parameters (?b - block ?d - drawer)
    :condition (in ?b ?d)
    :distribution (probabilistic 0.9 (obs_in ?b ?d) 0.1 (not (obs_in ?b ?d)))))
"""

OBJECTS = {"red_block": "block", "left_drawer": "drawer", "right_drawer": "drawer"}

GOOD = {
    "objects": OBJECTS,
    "facts": {"gripper_empty()": 1, "open(left_drawer)": 0, "open(right_drawer)": 0,
              "in(red_block,left_drawer)": None, "in(red_block, right_drawer)": None},
    "groups": [{"kind": "exactly_one",
                "facts": ["in(red_block,left_drawer)", "in(red_block, right_drawer)"]}],
    "goal": [[{"fact": "holding(red_block)", "value": True},
              {"fact": "open(left_drawer)", "value": False}]],
}


def test_problem_inputs_from_an_image(server, make_client):
    server.on("Task instruction", Reply.json(GOOD))
    domain = parse_domain(DOMAIN)
    client = make_client(vision_model="my-vlm", image_detail="low")
    result = perceive_problem(client, domain, "pick up the red block",
                              images=[Image(PNG_1PX, "image/png")], objects=OBJECTS)
    assert result.goal == "(and (holding red_block) (not (open left_drawer)))"
    assert result.scene["visual_state"]["in(red_block,right_drawer)"] is None  # canonical
    assert result.scene["constraints"] == [
        {"exactly_one": ["in(red_block,left_drawer)", "in(red_block,right_drawer)"]}]
    body = server.requests[0].body
    assert body["model"] == "my-vlm"
    assert body["messages"][1]["content"][1]["image_url"]["detail"] == "low"
    text = body["messages"][1]["content"][0]["text"]
    assert "- in(block, drawer) [partially observable]" in text
    assert "- open(drawer)\n" in text and "- red_block - block" in text

    # what popddl.problems makes of it
    from popddl.problems.generate import generate_problem
    from popddl.problems.scene import Scene

    problem = generate_problem(domain, Scene.from_dict(result.scene), result.goal)
    assert {f[0] for f in problem.certain} == {"gripper_empty"}
    assert problem.factors  # the block's drawer is uncertain
    assert "red_block" in problem.text()


def test_wrong_answers_are_repaired_with_reasons(server, make_client):
    bad = {**GOOD, "facts": {**GOOD["facts"], "flying(red_block)": 1},
           "groups": [{"kind": "exactly_one", "facts": ["open(left_drawer)", "open(right_drawer)"]}],
           "goal": [[{"fact": "in(left_drawer,red_block)", "value": True}],
                    [{"fact": "holding(red_block)", "value": True}]]}
    server.on("Task instruction", Reply.json(bad), Reply.json(
        {**GOOD, "goal": [[{"fact": "in(red_block,left_drawer)", "value": False}],
                          [{"fact": "holding(red_block)", "value": True}]]}))
    result = perceive_problem(make_client(), parse_domain(DOMAIN), "empty the left drawer",
                              scene_text="two closed drawers")
    assert result.goal == "(or (not (in red_block left_drawer)) (holding red_block))"
    repair = server.requests[1].body["messages"][-1]["content"]
    for reason in ("no predicate named 'flying'",
                   "'open(left_drawer)' must be a fact marked unknown (null)",
                   "'left_drawer' is a drawer, not a block"):
        assert reason in repair
    assert server.requests[0].body["model"] == "gpt-5.4"  # no images: the text model
    assert "Scene description: two closed drawers" in server.requests[0].user_text
