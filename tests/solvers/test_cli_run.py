"""``popddl run`` / ``popddl solve`` on the shipped examples, and the RockSample generator."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from popddl.cli import main
from popddl.solvers.exact import ExactSolver
from popddl.solvers.toys import RockSample

ROOT = Path(__file__).resolve().parents[2]
TIGER = [str(ROOT / "examples/tiger/domain.pddl"), str(ROOT / "examples/tiger/problem.pddl")]
CLASSIC = [str(ROOT / "examples/tiger-classic/domain.pddl"),
           str(ROOT / "examples/tiger-classic/problem.pddl")]

pytestmark = pytest.mark.skipif(importlib.util.find_spec("popddl.ground") is None
                                or not Path(TIGER[0]).exists(),
                                reason="grounder or examples/tiger not present")


def run_cli(capsys, *args):
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_solve_exact_prints_the_tiger_optimum(capsys):
    code, out, _ = run_cli(capsys, "solve", *TIGER, "--exact", "--json")
    assert code == 0
    assert json.loads(out)["value"] == pytest.approx(3.770, abs=5e-4)
    code, out, _ = run_cli(capsys, "solve", *TIGER, "--exact", "--discount", "1.0")
    assert code == 0 and "5.1599" in out


@pytest.mark.parametrize("solver", ["despot", "pomcp", "exact"])
def test_run_json_summary(capsys, solver):
    code, out, err = run_cli(capsys, "run", *TIGER, "--solver", solver, "--episodes", "3",
                             "--trials", "30", "--seed", "4", "--json")
    assert code == 0, err
    data = json.loads(out)
    for key in ("episodes", "mean_return", "se_return", "mean_discounted_return",
                "se_discounted_return", "mean_steps", "planning_time_per_step"):
        assert key in data
    assert data["episodes"] == 3
    assert set(data["planning_time_per_step"]) == {"median", "max"}
    again = json.loads(run_cli(capsys, "run", *TIGER, "--solver", solver, "--episodes", "3",
                               "--trials", "30", "--seed", "4", "--json")[1])
    assert again["mean_return"] == data["mean_return"]  # same seed, same episodes


def test_run_verbose_and_text_summary(capsys):
    code, out, _ = run_cli(capsys, "run", *CLASSIC, "--episodes", "1", "--trials", "10",
                           "--max-steps", "4", "--verbose", "--engine", "numpy", "--K", "50")
    assert code == 2  # --K is not an option: click usage error
    code, out, _ = run_cli(capsys, "run", *CLASSIC, "--episodes", "1", "--trials", "10",
                           "--max-steps", "4", "--verbose", "--engine", "numpy",
                           "--scenarios", "50")
    assert code == 0
    assert out.count("episode 0 step") == 4
    assert "mean discounted return" in out and "planning time per step" in out
    assert "mean steps: 4.00" in out


def test_run_usage_errors(capsys):
    code, _, err = run_cli(capsys, "run", *TIGER, "--trials", "5", "--time-per-move", "0.1")
    assert code == 2 and "not both" in err


def test_run_bad_model_is_a_located_error(tmp_path, capsys):
    bad = tmp_path / "domain.pddl"
    bad.write_text("(define (domain broken)\n  (:action a :parameters ( :effect (and))\n")
    code, _, err = run_cli(capsys, "run", str(bad), TIGER[1], "--episodes", "1")
    assert code == 1
    assert "domain.pddl:" in err and "Traceback" not in err


def test_rocksample_generator_matches_the_hand_written_model(tmp_path):
    spec = importlib.util.spec_from_file_location("rs_gen", ROOT / "examples/rocksample/generate.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert gen.main(["4", "2", "--out", str(tmp_path), "--seed", "3"]) == 0
    from popddl.ground import load_model

    compiled = load_model(tmp_path / "domain.pddl", tmp_path / "problem.pddl")
    toy = RockSample(4, 2, seed=3)
    assert compiled.num_actions == toy.num_actions
    v_compiled = ExactSolver(compiled, horizon=5, gamma=0.95).solve().value
    v_toy = ExactSolver(toy, horizon=5, gamma=0.95).solve().value
    assert v_compiled == pytest.approx(v_toy, abs=1e-6)
    # the generated check accuracy falls with distance
    text = (tmp_path / "domain.pddl").read_text()
    assert "check_0_good_" in text and "(:goal (exited))" in (tmp_path / "problem.pddl").read_text()
    assert np.isfinite(v_toy)


def test_classic_tiger_example_matches_the_hand_written_model(capsys):
    from popddl.solvers.toys import classic_tiger

    code, out, _ = run_cli(capsys, "solve", *CLASSIC, "--exact", "--horizon", "40", "--json")
    assert code == 0
    expected = ExactSolver(classic_tiger(), horizon=40, gamma=0.95).solve().value
    assert json.loads(out)["value"] == pytest.approx(expected, abs=1e-9)
