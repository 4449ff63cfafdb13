"""The online-adaptation experiment end to end (short budget): strict JSON, one estimate per
step, and a failed right-drawer grasp lowers that grasp's estimated success."""

from __future__ import annotations

import json

from popddl.bench.adaptation import run_adaptation
from popddl.bench.episode import prepare
from popddl.bench.methods import resolve_methods
from popddl.bench.runner import BenchConfig


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"non-JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_adaptation_experiment_writes_strict_json_and_updates_estimates(tmp_path):
    artifacts = prepare(BenchConfig(seed=0), tmp_path, resolve_methods(["po-pddl"]))
    result = run_adaptation(artifacts, tmp_path, seed=0, time_per_move=0.02, max_steps=15,
                            episodes=2)
    saved = _strict((tmp_path / "adaptation.json").read_text())
    assert saved["runs"] and len(saved["runs"]) == len(result["runs"]) == 2
    for run in saved["runs"]:
        for action, series in run["success_estimates"].items():
            assert len(series) == len(run["actions"])
            known = [v for v in series if v is not None]
            assert known and all(0.0 <= v <= 1.0 for v in known)
            if "on_right" in action and run["right_grasp_failures"]:
                # the learned right-drawer grasp succeeds with probability about 0.99; a
                # failure observed at test time must pull the posterior well below it
                assert min(known) < 0.9
