"""A .pomdp/.pomdpx file where DOMAIN PROBLEM stand: check, ground, solve, run, convert."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from popddl.cli import main

DATA = Path(__file__).parent.parent / "data" / "pomdp-files"
TIGER = DATA / "tiger.symbolic.pomdp"


def test_check_json_summary(capsys):
    assert main(["check", str(DATA / "parr95.95.pomdp"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["summary"]["ground_atoms_fluent"] == 7
    assert out["summary"]["ground_actions"] == 3


def test_format_option_reads_any_file_name(tmp_path, capsys):
    other = tmp_path / "tiger.txt"
    shutil.copy(TIGER, other)
    assert main(["check", str(other), "--format", "pomdp"]) == 0
    assert main(["check", str(other)]) == 1  # read as PDDL, which it is not
    capsys.readouterr()


def test_ground_dump(capsys):
    assert main(["ground", str(TIGER), "--dump", "reachable", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sizes"]["fluent_atoms"] == 2 and out["sizes"]["ground_actions"] == 3


def test_run_on_pomdpx(tmp_path, capsys):
    x = tmp_path / "tiger.pomdpx"
    assert main(["convert", str(TIGER), "--to", "pomdpx", "--out", str(x)]) == 0
    capsys.readouterr()
    assert main(["run", str(x), "--episodes", "3", "--trials", "30", "--max-steps", "10",
                 "--seed", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["episodes"] == 3 and out["mean_steps"] == 10  # classic Tiger never ends


def test_solve_finite_horizon_on_a_pomdp_file(capsys):
    assert main(["solve", str(TIGER), "--exact", "--horizon", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == -1.0  # listen is best for 1 step


def test_a_second_file_is_an_error(capsys):
    assert main(["solve", str(TIGER), str(TIGER), "--exact"]) == 1
    assert "F091" in capsys.readouterr().err


def test_failed_conversion_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.pomdp"
    bad.write_text("discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\nT: 0 : 0 : 5 1\n")
    out = tmp_path / "out.pomdpx"
    assert main(["convert", str(bad), "--to", "pomdpx", "--out", str(out)]) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]
    assert f"{bad}:5:12: error[F004]" in capsys.readouterr().err
