"""``popddl check``: exit codes, text and --json output."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from popddl.cli import app, main

from .conftest import EXAMPLES, ref


def run(*args):
    result = CliRunner().invoke(app, ["check", *map(str, args)])
    # CliRunner turns a crash into exit code 1 with the exception kept aside (no traceback
    # in the output), so an expected exit 1 would not tell a crash from a diagnostic
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(
        result.exception
    )
    return result


def test_valid_example_exits_0_with_summary():
    r = run(EXAMPLES / "hidden-item/domain.pddl", EXAMPLES / "hidden-item/problem.pddl")
    assert r.exit_code == 0, r.output
    assert "observation rules:" in r.output and "ok: 0 error(s)" in r.output
    assert "po-pddl (:observables section, :observation rules" in r.output


def test_json_shape():
    r = run(EXAMPLES / "tiger/domain.pddl", EXAMPLES / "tiger/problem.pddl", "--json")
    assert r.exit_code == 0
    data = json.loads(r.output)
    assert set(data) == {"ok", "diagnostics", "summary"} and data["ok"] is True
    s = data["summary"]
    for key in ("types", "predicates", "observables", "actions", "observation_rules", "objects"):
        assert isinstance(s[key], int)
    assert s["actions"] == 2 and s["observation_rules"] == 2 and s["dialect"] == "po-pddl"
    for d in data["diagnostics"]:
        assert {"severity", "code", "message", "file", "line", "column"} <= set(d)


def test_official_problem_errors_exit_1_and_locate_on_left():
    domain = ref("po_pddl_official/example_problem/domain.pddl")
    problem = ref("po_pddl_official/example_problem/problem_online.pddl")
    r = run(domain, problem, "--json")
    assert r.exit_code == 1
    data = json.loads(r.output)
    assert data["ok"] is False
    errs = [d for d in data["diagnostics"] if d["severity"] == "error"]
    assert [(d["code"], d["line"], d["column"]) for d in errs] == [
        ("C002", 13, 5), ("C002", 20, 11), ("C002", 28, 11)
    ]
    text = run(domain, problem)
    assert text.exit_code == 1 and "problem_online.pddl:13:5: error[C002]" in text.output


def test_syntax_error_exits_1_with_location(tmp_path):
    bad = tmp_path / "bad.pddl"
    bad.write_text("(define (domain x)\n  (:action a :effect (and (p) )\n")
    r = run(bad)
    assert r.exit_code == 1
    assert "bad.pddl:3:1: error[P012]" in r.output


def test_non_utf8_exits_1(tmp_path):
    bad = tmp_path / "latin.pddl"
    bad.write_bytes(b"(define (domain caf\xe9))")
    r = run(bad, "--json")
    assert r.exit_code == 1
    [d] = json.loads(r.output)["diagnostics"]
    assert (d["code"], d["line"], d["column"]) == ("P001", 1, 20)


@pytest.mark.parametrize(
    "args", [["missing.pddl"], ["--dialect", "strips", "x"], ["--bogus"], []]
)
def test_usage_errors_exit_2(args):
    assert run(*args).exit_code == 2


def test_dialect_option_changes_the_verdict():
    tiger = ref("ppddl/mdpsim/bomb-toilet-domain.pddl")
    problem = ref("ppddl/mdpsim/bomb-toilet-problem.pddl")
    auto = json.loads(run(tiger, problem, "--json").output)
    ppddl = json.loads(run(tiger, problem, "--json", "--dialect", "ppddl").output)
    assert "C024" in {d["code"] for d in auto["diagnostics"]}
    assert ppddl["summary"]["dialect"] == "ppddl" and not ppddl["diagnostics"]
    assert ppddl["summary"]["dialect_reason"] == "--dialect"
    assert auto["summary"]["dialect_reason"].startswith("default")


def test_main_returns_exit_codes(capsys):
    ok = main(["check", str(EXAMPLES / "tiger/domain-last-action.pddl"),
               str(EXAMPLES / "tiger/problem-last-action.pddl")])
    assert ok == 0
    bad = main(["check", str(ref("po_pddl_official/example_problem/domain.pddl")),
                str(ref("po_pddl_official/example_problem/problem_online.pddl"))])
    assert bad == 1
    assert main(["check", "no-such-file.pddl"]) == 2
    capsys.readouterr()


def test_missing_grounder_is_a_diagnostic(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "popddl.ground", None)  # import fails
    r = run(EXAMPLES / "tiger/domain.pddl", EXAMPLES / "tiger/problem.pddl", "--json")
    assert r.exit_code == 0
    codes = [d["code"] for d in json.loads(r.output)["diagnostics"]]
    assert "C080" in codes


def test_failing_grounder_is_a_diagnostic(monkeypatch):
    import types

    fake = types.ModuleType("popddl.ground")

    def boom(domain, problem):
        raise RuntimeError("bug")

    fake.ground_summary = boom
    import sys

    monkeypatch.setitem(sys.modules, "popddl.ground", fake)
    r = run(EXAMPLES / "tiger/domain.pddl", EXAMPLES / "tiger/problem.pddl", "--json")
    assert r.exit_code == 0 and "C081" in r.output


def test_examples_pass_check():
    pairs = [
        ("tiger/domain.pddl", "tiger/problem.pddl"),
        ("tiger/domain-last-action.pddl", "tiger/problem-last-action.pddl"),
        ("hidden-item/domain.pddl", "hidden-item/problem.pddl"),
        ("hidden-item/domain.pddl", "hidden-item/problem-oneof.pddl"),
    ]
    for d, p in pairs:
        r = run(EXAMPLES / d, EXAMPLES / p, "--json")
        data = json.loads(r.output)
        assert r.exit_code == 0 and data["ok"], r.output
        assert not [x for x in data["diagnostics"] if x["severity"] != "hint"], r.output


def test_summary_counts_of_the_hidden_item_example():
    r = run(EXAMPLES / "hidden-item/domain.pddl", EXAMPLES / "hidden-item/problem.pddl", "--json")
    s = json.loads(r.output)["summary"]
    # one item, two containers: in(key, c) x2, open(c) x2, holding(key); nothing static
    assert (s["ground_atoms_fluent"], s["ground_atoms_static"]) == (5, 0)
    # open(c) x2 and take(key, c) x2
    assert s["ground_actions"] == 4
    # obs-seen(key, c) x2; each of the two rules over both containers
    assert (s["ground_observables"], s["ground_observation_rules"]) == (2, 4)
    # two joint factors over where the key is, the lids surely closed
    assert s["initial_belief_support"] == 2
    assert (s["types"], s["predicates"], s["actions"], s["observation_rules"], s["objects"]) == (
        2, 3, 2, 2, 3)


@pytest.mark.parametrize("content", [b"", b"\xff\xfe(define", b"(define (domain x"])
def test_bad_files_exit_1_with_a_located_error(tmp_path, content):
    path = tmp_path / "d.pddl"
    path.write_bytes(content)
    r = run(path, "--json")
    data = json.loads(r.output)
    assert r.exit_code == 1 and data["ok"] is False
    [d] = data["diagnostics"]
    assert d["severity"] == "error" and d["file"] == str(path) and d["line"] >= 1


def test_a_directory_or_bad_option_is_a_usage_error(tmp_path):
    assert run(tmp_path).exit_code == 2  # a directory
    assert run(EXAMPLES / "tiger/domain.pddl", "--dialect", "pddl3").exit_code == 2
    assert run(EXAMPLES / "tiger/domain.pddl", "--bogus").exit_code == 2
