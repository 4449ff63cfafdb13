"""``--budget``: one parser, one meaning on every command."""

import time
from pathlib import Path

import numpy as np
import pytest

from popddl.cli import main
from popddl.diagnostics import PopddlError
from popddl.solvers.budget import Budget, clock, parse_budget

ROOT = Path(__file__).resolve().parents[2]
TIGER = [str(ROOT / "examples/tiger/domain.pddl"), str(ROOT / "examples/tiger/problem.pddl")]


@pytest.mark.parametrize(
    "text, kind, amount",
    [("trials:200", "trials", 200), ("time:0.5", "time", 0.5), ("CPU: 2", "cpu", 2.0),
     (" trials:1 ", "trials", 1)],
)
def test_parse(text, kind, amount):
    b = parse_budget(text)
    assert (b.kind, b.amount) == (kind, amount)
    assert parse_budget(str(b)) == b


@pytest.mark.parametrize(
    "text, why",
    [("200", "no ':'"), ("steps:3", "unknown kind 'steps'"), ("trials:0", "at least one"),
     ("trials:2.5", "whole number"), ("time:-1", "positive finite"), ("time:nan", "positive"),
     ("cpu:inf", "positive finite"), ("time:", "not a number"),
     ("trials:" + "9" * 23, "more than"), ("time:1e9", "more than")],
)
def test_bad_budgets_are_located_errors(text, why):
    with pytest.raises(PopddlError) as info:
        parse_budget(text, "--budget")
    d = info.value.diagnostics[0]
    assert d.code == "U010" and why in d.message and d.file == "--budget"
    assert "trials:N" in d.expected


def test_solver_fields():
    assert Budget("trials", 7).solver_fields() == {"trials": 7, "time_per_move": None,
                                                  "clock": "wall"}
    assert Budget("cpu", 0.2).solver_fields() == {"trials": None, "time_per_move": 0.2,
                                                 "clock": "cpu"}
    assert clock("cpu") is time.process_time and clock("wall") is time.perf_counter


def test_a_cpu_budget_does_not_count_sleeping():
    """A search on the CPU clock is not cut short by time spent off the CPU."""
    from popddl.belief.exact import ExactBelief
    from popddl.solvers.despot import Despot, DespotConfig
    from popddl.solvers.toys import Tiger

    class SleepyTiger(Tiger):
        def step(self, *a, **k):
            time.sleep(0.002)
            return super().step(*a, **k)

    model = SleepyTiger()
    states, probs = model.initial_belief().enumerate()
    runs = {}
    for kind in ("time", "cpu"):
        cfg = DespotConfig(K=20, D=5, epsilon=-1.0, **Budget(kind, 0.1).solver_fields())
        from popddl.solvers.bounds import TrivialUpperBound

        d = Despot(model, cfg, TrivialUpperBound(10.0, cfg.gamma))
        t0 = time.perf_counter()
        d.plan(ExactBelief(states, probs), np.random.default_rng(0))
        runs[kind] = (d.stats.trials, time.perf_counter() - t0)
    assert runs["cpu"][1] > runs["time"][1]  # sleeping is wall time, not CPU time
    assert runs["cpu"][0] > runs["time"][0]


@pytest.mark.skipif(not Path(TIGER[0]).exists(), reason="examples/tiger missing")
def test_run_budget_and_its_deprecated_aliases(capsys):
    import json

    assert main(["run", *TIGER, "--episodes", "2", "--budget", "trials:20", "--json"]) == 0
    new = json.loads(capsys.readouterr().out)
    assert main(["run", *TIGER, "--episodes", "2", "--trials", "20", "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["mean_return"] == new["mean_return"]
    assert "deprecated" in out.err
    assert main(["run", *TIGER, "--budget", "trials:x"]) == 2
    assert "invalid search budget 'trials:x'" in capsys.readouterr().err
    assert main(["run", *TIGER, "--budget", "trials:5", "--trials", "5"]) == 2
    assert main(["run", *TIGER, "--episodes", "1", "--budget", "cpu:0.01", "--json"]) == 0


def test_bench_rejects_a_bad_budget(capsys, tmp_path):
    assert main(["bench", "--budget", "time:0", "--out", str(tmp_path / "o")]) == 2
    assert "--budget" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
