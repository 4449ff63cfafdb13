"""Stage 1, the deterministic part: lifting action texts into operator interfaces."""

import pytest

from popddl.diagnostics import PopddlError
from popddl.learn.lifting import is_perception, lift_action

OBJ = {
    "pink_cup": "cup",
    "green_cup": "cup",
    "yellow_drawer": "drawer",
    "green_drawer": "drawer",
    "black_box": "box",
    "red_block": "block",
}


def lift(text, objects=OBJ):
    return lift_action(text, objects, episode="e", step=1)


def test_the_briefs_example_lifts_mentions_to_typed_parameters():
    lifted, cats = lift("pick up the pink cup in front of the yellow drawer on the left")
    assert lifted.operator == "pick_up_object_in_front_of_object_on_left"
    assert lifted.args == ("pink_cup", "yellow_drawer")
    assert cats == {"pink_cup": "cup", "yellow_drawer": "drawer"}
    assert lifted.template == "pick up {0} in front of {1} on the left"


def test_side_specific_skills_stay_separate_operators():
    left, _ = lift("open the yellow drawer on the left")
    right, _ = lift("open the green drawer on the right")
    assert left.operator == "open_object_on_left"
    assert right.operator == "open_object_on_right"


def test_colour_words_shared_by_two_objects_are_matched_by_whole_names():
    lifted, _ = lift("place the green cup on the top of the green drawer on the right")
    assert lifted.operator == "place_object_on_top_of_object_on_right"
    assert lifted.args == ("green_cup", "green_drawer")


def test_three_mentions():
    lifted, _ = lift("push the black box on the green drawer on the right to the yellow drawer on the left")
    assert lifted.operator == "push_object_on_object_on_right_to_object_on_left"
    assert lifted.args == ("black_box", "green_drawer", "yellow_drawer")


def test_text_only_mentions_use_category_nouns():
    lifted, cats = lift_action("look into the pink cup in front of the yellow drawer on the left", None, episode="e", step=2)
    assert lifted.operator == "look_into_object_in_front_of_object_on_left"
    assert cats == {"pink_cup": "cup", "yellow_drawer": "drawer"}


def test_unknown_object_is_a_located_error():
    with pytest.raises(PopddlError) as exc:
        lift_action("pick up the purple cup in front of the yellow drawer on the left", OBJ, episode="episode7", step=3)
    d = exc.value.diagnostics[0]
    assert d.code == "L103"
    assert d.breadcrumb == ("episode episode7", "step 3")
    assert "purple" not in d.expected and "cup" in d.found


def test_phrase_with_only_objects_is_rejected():
    with pytest.raises(PopddlError) as exc:
        lift("the pink cup")
    assert exc.value.diagnostics[0].code == "L103"


def test_perception_kinds():
    assert is_perception("look_into_object_on_left", "manipulation")
    assert is_perception("reach_object", "observe")
    assert not is_perception("open_object_on_left", "manipulation")
