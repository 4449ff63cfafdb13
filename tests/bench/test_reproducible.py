"""One seed, one answer: results.json of two runs differs only in the measured fields."""

import json

import numpy as np
import pytest

from popddl.bench.results import MEASURED_FIELDS, comparable
from popddl.cli import main


def _bench(out, workers, extra=()):
    args = ["bench", "--tasks", "push_box,cup_with_water", "--methods", "po-pddl,det-pddl",
            "--trials", "2", "--seed", "5", "-K", "60", "--budget", "trials:3", "--no-figure",
            "--workers", str(workers), "--out", str(out), *extra]
    assert main(args) == 0
    return json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_workers_1_and_2_give_the_same_results(tmp_path, capsys):
    one = _bench(tmp_path / "one", 1)
    two = _bench(tmp_path / "two", 2)
    capsys.readouterr()
    assert comparable(one) == comparable(two)
    # what was stripped is only the measured block and fields, and they were there
    assert one["provenance"]["execution"]["workers"] == 1
    assert two["provenance"]["execution"]["workers"] == 2
    assert "planning_time_per_step" in one["episodes"][0]
    assert "planning_time_per_step" not in comparable(one)["episodes"][0]
    # the reward is charged from the work done, the same in both runs
    ep = one["episodes"][0]
    assert ep["work_per_step"] and all(1 <= w <= 3 for w in ep["work_per_step"])
    assert ep["charged_latency_per_step"] > 0
    rewards = [e["cumulative_reward"] for e in one["episodes"]]
    assert rewards == [e["cumulative_reward"] for e in two["episodes"]]
    # every row reports how many first-drawn scenes already satisfied the goal
    assert all(isinstance(r["goal_at_start"], int) for r in one["results"])
    assert not any(e["goal_at_start"] for e in one["episodes"] if e["task"] == "push_box")


def test_comparable_drops_exactly_the_measured_fields():
    data = {"config": {"seed": 1}, "provenance": {"load_average_start": [1.0]},
            "results": [{"method": "m", "planning_time_per_step": 0.1, "success_rate": 1.0}],
            "episodes": [{"planning_times": [0.1], "planning_time_median": 0.1,
                          "cumulative_reward": 3.0}]}
    out = comparable(data)
    assert out == {"config": {"seed": 1}, "results": [{"method": "m", "success_rate": 1.0}],
                   "episodes": [{"cumulative_reward": 3.0}]}
    assert "cumulative_reward" not in MEASURED_FIELDS


def test_scenes_that_satisfy_the_goal_are_redrawn():
    from popddl.tabletop.environment import sample_scene
    from popddl.tabletop.tasks import get_task

    task = get_task("cups_then_blocks")
    held = 0
    for i in range(40):
        info: dict = {}
        state = sample_scene(task, np.random.default_rng(i), {}, info)
        assert not task.goal_holds(state)
        held += info["goal_at_start"]
        kept = sample_scene(task, np.random.default_rng(i), {"scenes": "any"})
        assert task.goal_holds(kept) == info["goal_at_start"]
    assert 5 < held < 35  # about half of this task's first draws are already solved
