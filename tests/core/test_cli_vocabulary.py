"""One vocabulary: the same names, spellings and checks on every command (docs/cli.md)."""

import json
from pathlib import Path

import click
import pytest

from popddl.cli import main

from .cli_commands import all_commands

ROOT = Path(__file__).resolve().parents[2]
DOMAIN = ROOT / "examples/tiger/domain.pddl"
PROBLEM = ROOT / "examples/tiger/problem.pddl"


@pytest.fixture
def combined(tmp_path):
    path = tmp_path / "tiger.pddl"
    path.write_text(DOMAIN.read_text() + "\n" + PROBLEM.read_text())
    return str(path)


_commands = all_commands




def test_every_option_has_help_and_shared_names_are_spelt_alike():
    for name, cmd in _commands():
        for p in cmd.params:
            if isinstance(p, click.Option) and not p.hidden:
                assert p.help, f"{name} {p.opts} has no help text"
            if isinstance(p, click.Option) and p.name == "dialect":
                assert list(p.type.choices) == ["auto", "po-pddl", "ppddl"], name
            if isinstance(p, click.Option) and p.name in ("K", "D"):
                assert len(p.opts) == 2, f"{name}: -K/--scenarios and -D/--depth together"


def test_every_help_page_renders(capsys):
    for name, _cmd in _commands():
        assert main([*name.split(), "--help"]) == 0, name
        assert "Usage: popddl" in capsys.readouterr().out


def test_popddl_is_a_hidden_alias_of_po_pddl(combined, capsys):
    for cmd in (["check", combined], ["ground", combined], ["solve", combined, "--horizon", "2"]):
        assert main([*cmd, "--dialect", "popddl"]) == 0, capsys.readouterr().err
        assert main([*cmd, "--dialect", "po-pddl"]) == 0
    dialect = next(o for o in dict(_commands())["run"].params if o.name == "dialect")
    assert "popddl" not in dialect.type.choices  # accepted, not advertised


def test_run_and_solve_read_one_combined_file_and_run_records_its_configuration(combined, capsys):
    assert main(["solve", combined, "--horizon", "3", "--json"]) == 0
    solved = json.loads(capsys.readouterr().out)
    assert main(["solve", str(DOMAIN), str(PROBLEM), "--horizon", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == solved["value"]
    assert main(["run", combined, "--episodes", "2", "--trials", "20", "-K", "30", "-D", "5",
                 "--seed", "7", "--json", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    config = out["config"]
    assert config["solver"] == "despot" and config["seed"] == 7 and config["scenarios"] == 30
    assert config["depth"] == 5 and config["trials"] == 20 and config["problem"] is None
    assert out["episodes"] == 2


def test_problem_generate_lambda_is_a_deprecated_prior_weight(tmp_path, capsys):
    from popddl.tabletop.domain import reference_domain

    domain = tmp_path / "d.pddl"
    domain.write_text(reference_domain())
    args = ["problem", "generate", "--domain", str(domain), "--task", "push_box"]
    assert main([*args, "--lambda", "0.3", "--out", str(tmp_path / "a.pddl")]) == 0
    err = capsys.readouterr()
    assert "deprecated" in err.err and "prior weight 0.3" in err.out
    assert main([*args, "--prior-weight", "0.3", "--out", str(tmp_path / "b.pddl")]) == 0
    assert (tmp_path / "a.pddl").read_text() == (tmp_path / "b.pddl").read_text()
    assert main([*args, "--prior-weight", "nan", "--out", str(tmp_path / "c.pddl")]) == 2
    assert not (tmp_path / "c.pddl").exists()


def test_run_verbose_prints_the_marginals(combined, capsys):
    assert main(["run", combined, "--episodes", "1", "--trials", "10", "--max-steps", "2",
                 "--verbose", "--show-states", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "belief: uncertain facts: P(" in out or "belief: certain" in out
    assert "    state 1: " in out
