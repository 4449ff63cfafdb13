import math

import pytest

from popddl.bench.metrics import (
    EpisodeResult,
    StepEvent,
    Subtask,
    aggregate,
    mean_se,
    task_progress,
)

CATS = {
    "pink_cup": "cup",
    "green_cup": "cup",
    "green_drawer": "drawer",
    "yellow_drawer": "drawer",
    "black_box": "box",
    "blue_block": "block",
}
PUSH = Subtask("push the box", "becomes_true", "on_top_of", ("black_box", "yellow_drawer"))
LOOK = Subtask("look into one of the cups", "action", "look into cup")
PICK = Subtask("pick one of the cups", "becomes_true", "gripper_holding", ("?c",), (("?c", "cup"),))
PLACE = Subtask(
    "place the same cup on the green drawer", "becomes_true", "on_top_of", ("?c", "green_drawer")
)
REPORT = Subtask("report", "report")
TASK3 = ((LOOK, PUSH), PICK, PLACE, REPORT)


def ev(action, before=(), after=(), success=True, reported=False, goal=False):
    return StepEvent(action, success, frozenset(before), frozenset(after), reported, goal)


BOX_G = ("on_top_of", ("black_box", "green_drawer"))
BOX_Y = ("on_top_of", ("black_box", "yellow_drawer"))


def test_full_episode_scores_one():
    events = [
        ev("push_object_on_object_on_right_to_object_on_left", [BOX_G], [BOX_Y]),
        ev("look_into_cup_on_left", [BOX_Y], [BOX_Y]),
        ev("pick_up pink_cup", [BOX_Y], [BOX_Y, ("gripper_holding", ("pink_cup",))]),
        ev(
            "place",
            [("gripper_holding", ("pink_cup",))],
            [("on_top_of", ("pink_cup", "green_drawer"))],
        ),
        ev("report_completion", reported=True, goal=True),
    ]
    frac, names = task_progress(TASK3, events, CATS)
    assert frac == 1.0 and names[-1] == "report"


def test_group_in_any_order_and_order_enforced_after_it():
    # the cup is picked before the group is complete: it does not count yet
    events = [
        ev("look into cup on the right"),
        ev("pick", [], [("gripper_holding", ("pink_cup",))]),
        ev("push", [BOX_G], [BOX_Y]),
        ev(
            "place",
            [("gripper_holding", ("pink_cup",))],
            [("on_top_of", ("pink_cup", "green_drawer"))],
        ),
    ]
    frac, names = task_progress(TASK3, events, CATS)
    assert names == ["look into one of the cups", "push the box"]
    assert frac == pytest.approx(2 / 5)


def test_same_object_binding_and_failed_actions():
    events = [
        ev("look into cup", success=False),  # a failed look achieves nothing
        ev("look into cup"),
        ev("push", [BOX_G], [BOX_Y]),
        ev("pick", [], [("gripper_holding", ("green_cup",))]),
        # a different cup lands on the drawer: not "the same cup"
        ev("place", [], [("on_top_of", ("pink_cup", "green_drawer"))]),
        ev("report_completion", reported=True, goal=False),  # a false report scores nothing
    ]
    frac, names = task_progress(TASK3, events, CATS)
    assert names == ["look into one of the cups", "push the box", "pick one of the cups"]
    assert frac == pytest.approx(3 / 5)


def test_category_of_pattern_variable_is_checked():
    events = [ev("pick", [], [("gripper_holding", ("blue_block",))])]
    assert task_progress((PICK,), events, CATS) == (0.0, [])


def test_mean_and_standard_error():
    assert mean_se([1.0, 2.0, 3.0, 4.0]) == (2.5, pytest.approx(math.sqrt(5 / 3) / 2))
    assert mean_se([7.0]) == (7.0, 0.0)
    assert all(math.isnan(x) for x in mean_se([]))


def test_aggregate_counts_failures_by_reason():
    def r(i, outcome, reward):
        return EpisodeResult(
            "m",
            "t",
            i,
            i,
            outcome,
            outcome == "success",
            3,
            1.0 if outcome == "success" else 0.5,
            reward,
            reward,
            [0.1, 0.3],
            2,
        )

    row = aggregate(
        [
            r(0, "success", 400.0),
            r(1, "step_limit", -50.0),
            r(2, "false_report", -150.0),
            r(3, "success", 420.0),
        ]
    )
    assert row["success_rate"] == 0.5
    assert row["failures"] == {"step_limit": 1, "false_report": 1}
    assert row["task_progress"] == 0.75
    assert row["planning_time_per_step"] == pytest.approx(0.2)
    assert row["median_planning_time"] == pytest.approx(0.2)
    assert row["observation_calls"] == 2
