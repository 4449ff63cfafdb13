"""Short closed-loop episodes on the simulated tabletop, one per task, with fixed seeds.

Search budgets are trial counts (not seconds) so the episodes are reproducible, and small
so the file stays fast.
"""

from pathlib import Path

import pytest

from popddl.bench.episode import prepare, run_trial
from popddl.bench.methods import resolve_methods
from popddl.bench.runner import BenchConfig, plan_jobs
from popddl.execution.outcome import OUTCOMES

TASKS = ["push_box", "block_in_drawer", "cup_with_water", "cups_then_blocks", "box_cups_blocks"]


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    return prepare(BenchConfig(), Path(out), resolve_methods(["po-pddl", "oracle"]))


def _job(task, method, seed=3):
    config = BenchConfig(
        tasks=[task],
        methods=[method],
        trials=1,
        seed=seed,
        time_per_move=None,
        K=50,
        extra={"trials": 20, "particles": 300},
    )
    return plan_jobs(config)[2][0]


@pytest.mark.parametrize("task", TASKS)
def test_oracle_episode_per_task(artifacts, task):
    r = run_trial(_job(task, "oracle"), artifacts)
    assert r.outcome in OUTCOMES and r.outcome != "error", r.explanation
    assert (
        1 <= r.steps <= {"push_box": 5, "block_in_drawer": 10, "cup_with_water": 10}.get(task, 15)
    )
    assert 0.0 <= r.task_progress <= 1.0
    assert len(r.planning_times) == r.steps
    assert 0 <= r.observation_calls <= r.steps
    assert r.explanation
    if r.success:
        assert r.actions[-1] == "(report_completion)" and r.cumulative_reward > 0


def test_push_box_is_solved_by_both(artifacts):
    for method in ("oracle", "po-pddl"):
        r = run_trial(_job("push_box", method), artifacts)
        assert r.success, (method, r.actions)
        assert r.actions == [
            "(push_object_on_object_on_right_to_object_on_left black_box green_drawer yellow_drawer)",
            "(report_completion)",
        ]
        assert r.task_progress == 1.0
        # +500 minus the push's duration and the (tiny) planning latency
        assert 450 < r.cumulative_reward < 500


def test_same_seed_same_episode(artifacts):
    a = run_trial(_job("cups_then_blocks", "po-pddl", seed=5), artifacts)
    b = run_trial(_job("cups_then_blocks", "po-pddl", seed=5), artifacts)
    assert a.actions == b.actions and a.outcome == b.outcome
