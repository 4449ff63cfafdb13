import json
import re
from pathlib import Path

import pytest

from popddl.diagnostics import PopddlError
from popddl.tabletop.skills import SKILLS, action_text, parse_action_text, trained_skills
from popddl.tabletop.state import WorldState

AUTHORS = Path(__file__).resolve().parents[3] / "shared" / "reference" / "po_pddl_official" / "example_data"
OBJECT_WORDS = re.compile(r"\bthe (pink|green|yellow|blue|red|black) (cup|drawer|block|box)\b")


def lift(text: str) -> str:
    """The learner's lifting rule: object mentions -> 'object', drop 'the', join with '_'."""
    words = OBJECT_WORDS.sub("object", text.lower())
    return "_".join(w for w in words.split() if w != "the")


def everything() -> WorldState:
    return WorldState.build({"pink_cup": "front:yellow_drawer", "green_cup": "front:green_drawer",
                             "blue_block": "in:green_drawer", "red_block": "in:yellow_drawer",
                             "yellow_block": "top:green_drawer", "green_block": "gripper",
                             "black_box": "top:green_drawer"})


def test_round_trip_and_lifting_for_every_trained_skill():
    ground = trained_skills(everything())
    # 41 manipulation skills, 2 drawer looks, and the 2 cup looks for either cup
    assert len(ground) == 41 + 2 + 4
    for skill, args in ground:
        text = action_text(skill, args)
        assert parse_action_text(text) == (skill, args)
        assert lift(text) == skill, text


def test_the_authors_action_texts_parse_to_their_operator_names():
    texts = set()
    for file in AUTHORS.glob("*/annotations.json"):
        for step in json.loads(file.read_text())["steps"]:
            if step.get("action_text"):
                texts.add(step["action_text"])
    assert len(texts) > 20
    for text in texts:
        skill, args = parse_action_text(text)
        assert skill == lift(text)
        assert action_text(skill, args) == text  # we phrase exactly as they do


@pytest.mark.parametrize("text,expected", [
    ("pick up the pink cup in front of the yellow drawer on the left",
     ("pick_up_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"))),
    ("place the pink cup on the top of the green drawer on the right",
     ("place_object_on_top_of_object_on_right", ("pink_cup", "green_drawer"))),
    ("push the black box on the green drawer on the right to the yellow drawer on the left",
     ("push_object_on_object_on_right_to_object_on_left",
      ("black_box", "green_drawer", "yellow_drawer"))),
    ("look into the green drawer on the right", ("look_into_object_on_right", ("green_drawer",))),
    ("open the yellow drawer on the left", ("open_object_on_left", ("yellow_drawer",))),
    # the paper's short instruction list
    ("open the yellow drawer", ("open_object_on_left", ("yellow_drawer",))),
    ("pick up the green cup on the right of the table",
     ("pick_up_object_in_front_of_object_on_right", ("green_cup", "green_drawer"))),
    ("place the red block into the green drawer",
     ("place_object_into_object_on_right", ("red_block", "green_drawer"))),
    ("push the black box on the green drawer to the yellow drawer",
     ("push_object_on_object_on_right_to_object_on_left",
      ("black_box", "green_drawer", "yellow_drawer"))),
    ("  Pick up the blue block in the green drawer on the right. ",
     ("pick_up_object_in_object_on_right", ("blue_block", "green_drawer"))),
])
def test_parse_examples(text, expected):
    assert parse_action_text(text) == expected


def test_look_into_the_cup_on_a_side_needs_the_scene():
    with pytest.raises(PopddlError) as err:
        parse_action_text("look into the cup on the left")
    assert err.value.diagnostics[0].code == "R402"
    assert parse_action_text("look into the cup on the left", everything()) == (
        "look_into_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"))


def test_wrong_side_and_unknown_text_are_located_errors():
    with pytest.raises(PopddlError) as err:
        parse_action_text("open the yellow drawer on the right", where={"file": "x.json"})
    d = err.value.diagnostics[0]
    assert d.code == "R404" and "on the left" in d.message and d.file == "x.json"
    with pytest.raises(PopddlError) as err:
        parse_action_text("dance with the pink cup")
    assert err.value.diagnostics[0].code == "R402"
    with pytest.raises(PopddlError) as err:
        parse_action_text("pick up the purple cup in front of the yellow drawer on the left")
    assert err.value.diagnostics[0].code == "R402"
    with pytest.raises(PopddlError) as err:
        action_text("open_object_on_left", ("pink_cup",))
    assert err.value.diagnostics[0].code == "R403"


def test_every_skill_has_a_side_consistent_template():
    for spec in SKILLS.values():
        assert spec.name == lift(spec.template.format(*["the pink cup"] * len(spec.arg_kinds))
                                 .replace("the the", "the")) or "{" not in spec.template
