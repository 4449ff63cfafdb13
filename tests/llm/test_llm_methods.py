"""The LLM baselines (VLM-Planner, pomdp_coder*) with recorded answers over HTTP."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from popddl.bench.runner import TrialJob
from popddl.bench.tasks import TASKS
from popddl.diagnostics import PopddlError
from popddl.learn import pipeline
from popddl.learn.synthetic import generate
from popddl.llm.coder import (
    Program,
    ProgramError,
    check_source,
    coverage,
    goal_function,
    learn_program,
    records_from_run,
)
from popddl.llm.methods import get_method, run_llm_trial
from popddl.llm.testing import Reply
from popddl.sandbox import Limits

from .programs import informed_program, naive_program


def job(method_id: str, task: str = "push_box", seed: int = 3, **settings):
    from popddl.bench.methods import METHODS

    return TrialJob(METHODS[method_id], 5, TASKS[task], 0, seed, seed + 1, settings)


@pytest.fixture(scope="module")
def tabletop_run(tmp_path_factory):
    from popddl.tabletop.demos import generate_dataset

    root = tmp_path_factory.mktemp("tabletop")
    generate_dataset(root / "demos", seed=0, workers=1)
    return root, pipeline.learn(root / "demos", root / "learn")


def test_without_an_endpoint_both_methods_say_so(monkeypatch, tmp_path):
    for var in ("POPDDL_LLM_BASE_URL", "OPENAI_BASE_URL", "POPDDL_LLM_API_KEY", "OPENAI_API_KEY",
                "POPDDL_LLM_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    for method_id in ("vlm-planner", "pomdp-coder"):
        with pytest.raises(PopddlError) as exc:
            get_method(method_id).prepare(tmp_path, tmp_path / "work")
        d = exc.value.diagnostics[0]
        assert d.code == "M070" and method_id in d.message and "POPDDL_LLM_BASE_URL" in d.expected
        with pytest.raises(PopddlError, match="needs an LLM endpoint"):
            run_llm_trial(job(method_id), {method_id: {}})
    assert not (tmp_path / "work").exists()


def test_vlm_planner_pushes_the_box_then_reports(server, make_client, tabletop_run, tmp_path):
    root, _ = tabletop_run
    server.on("What happened so far:\n\n(nothing yet)", Reply.json(
        {"action": "push the black box on the green drawer on the right to the yellow drawer "
                   "on the left", "reason": "the goal"}))
    server.on("What happened so far:", Reply.json({"action": "done"}))
    method = get_method("vlm-planner", make_client())
    prepared = method.prepare(root / "demos", tmp_path / "work")
    result = method.run_trial(job("vlm-planner"), prepared)
    assert result.outcome == "success", result.explanation
    assert result.actions == ["push_object_on_object_on_right_to_object_on_left("
                              "black_box,green_drawer,yellow_drawer)", "report_completion()"]
    first, second = server.requests
    assert "Episode episode0:" in first.user_text  # the demonstrations
    assert "The black box stands" in first.user_text  # the scene description
    assert "1. push the black box on the green drawer on the right to the yellow drawer on " \
           "the left: success" in second.user_text
    assert len(result.planning_times) == 2 and result.steps == 2


def test_vlm_planner_answer_outside_the_skills_is_repaired(server, make_client, tabletop_run,
                                                           tmp_path):
    root, _ = tabletop_run
    server.on("Choose the next skill", Reply.json({"action": "teleport the box"}),
              Reply.json({"action": "done"}))
    method = get_method("vlm-planner", make_client(), max_demonstrations=2)
    prepared = method.prepare(root / "demos", tmp_path / "work")
    assert "Episode episode2:" not in Path(prepared["demonstrations"]).read_text()
    result = method.run_trial(job("vlm-planner"), prepared)
    assert result.outcome == "false_report" and result.actions == ["report_completion()"]
    assert "'teleport the box' is not one of the skills" in \
        server.requests[1].body["messages"][-1]["content"]


def test_program_sandbox_rules():
    assert check_source("import os\n" + naive_program())[0].startswith("line 1: imports")
    assert any("'__class__'" in p for p in check_source(
        naive_program() + "\nx = ().__class__\n"))
    assert any("'open'" in p for p in check_source(naive_program() + "\nf = open\n"))
    assert any("'gi_frame'" in p for p in check_source(
        naive_program() + "\ng = (x for x in [1])\nh = g.gi_frame\n"))
    assert check_source("def reward(s, a, n):\n    return 0\n") == [
        "function sample_initial_state is missing", "function sample_next_state is missing",
        "function sample_observation is missing"]
    looping = naive_program().replace("return dict(state)", "while True:\n        pass")
    program = Program(looping, limits=Limits(call_cpu_sec=0.2, cpu_sec=2, wall_sec=20))
    with pytest.raises(ProgramError, match=r"more than 0.2 s of CPU in one call") as exc:
        program.next_state({}, {"name": "x", "args": []}, None)
    assert exc.value.limit == "call" and exc.value.code == "M073"
    assert program.reward({}, {}, {}) == 0.0  # one call over its budget: the next one runs
    broken = Program(naive_program().replace("return 0.0", "return 1 / 0"))
    with pytest.raises(ProgramError, match="ZeroDivisionError") as exc:
        broken.reward({}, {}, {})
    assert exc.value.limit is None and exc.value.code == "M071"
    for p in (program, broken):
        p.close()


def test_goal_conditions():
    goal = goal_function("(and (imply (has_dark_liquid pink_cup) (on_top_of pink_cup d)) "
                         "(or (open d) (not (open e))))")
    assert goal({"has_dark_liquid(pink_cup)": False})
    assert not goal({"has_dark_liquid(pink_cup)": True})
    assert goal({"has_dark_liquid(pink_cup)": True, "on_top_of(pink_cup,d)": True})
    assert not goal({"open(e)": True})
    with pytest.raises(PopddlError) as exc:
        goal_function("(and (open d)")
    assert exc.value.diagnostics[0].code == "M072"


@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("coder")
    generate(root / "data", episodes=8, seed=0)
    return pipeline.learn(root / "data", root / "run")


def test_coverage_feedback_repairs_the_program(server, make_client, synthetic_run):
    art = synthetic_run.artifacts
    records = records_from_run(art)
    assert len(records.transitions) == sum(len(e.steps) for e in art["grounding"].episodes)
    informed = informed_program(records, art["review"].operators,
                                art["observability"].observables)
    server.on("Write a POMDP model", Reply.json({"code": "import os"}),
              Reply.json({"code": naive_program()}), Reply.json({"code": informed}))
    client = make_client()
    learned = learn_program(client, records, np.random.default_rng(0), coverage_rounds=1)
    assert learned.rounds == 1 and learned.program.code == informed
    naive, good = learned.history
    assert naive < good
    cov = learned.coverage
    assert cov.by_component["reward"] == (len(records.transitions),) * 2
    assert cov.by_component["transition"][0] >= 0.9 * cov.by_component["transition"][1]
    # the sandbox problem went back through the repair loop, coverage through its own prompt
    texts = [r.body["messages"][-1]["content"] for r in server.requests]
    assert "imports are not available" in texts[1]
    assert f"reproduces {round(naive * cov.total)} of {cov.total}" in texts[2]
    assert "the program produced" in texts[2]
    usage = client.accounting.summary()["stages"]["pomdp_coder"]
    assert usage["calls"] == 3 and usage["repairs"] == 1  # the coverage rewrite is a new ask


def test_coverage_counts_a_raising_program_as_uncovered(synthetic_run):
    records = records_from_run(synthetic_run.artifacts)
    program = Program(naive_program().replace("return dict(state)", "return state['nope']"))
    cov = coverage(program, records, np.random.default_rng(0), samples=2)
    assert cov.by_component["transition"] == (0, len(records.transitions))
    assert any(str(m["produced"]).startswith("error: KeyError") for m in cov.mismatches)


def test_pomdp_coder_plans_on_its_program(server, make_client, tabletop_run, tmp_path):
    root, run = tabletop_run
    records = records_from_run(run.artifacts)
    program = informed_program(records, run.artifacts["review"].operators,
                               run.artifacts["observability"].observables)
    server.on("Write a POMDP model", Reply.json({"code": program}))
    method = get_method("pomdp-coder", make_client(), coverage_rounds=1, particles=32,
                        lookahead=8, depth=1)
    prepared = method.prepare(root / "demos", tmp_path / "work", learn_run=root / "learn")
    saved = json.loads((tmp_path / "work" / "coverage.json").read_text())
    assert saved["covered"] == prepared["covered"] <= saved["total"]
    assert saved["llm_usage"]["calls"] == len(saved["coverage_history"]) == 2  # one rewrite
    assert saved["llm_usage"]["input_tokens"] > 0
    assert (tmp_path / "work" / "program.py").read_text() == program
    result = method.run_trial(job("pomdp-coder"), prepared)
    assert result.outcome == "success", (result.explanation, result.actions)
    assert result.actions[-1] == "report_completion()"
    assert any(a.startswith("push_object_on_object_on_right_to_object_on_left(black_box")
               for a in result.actions)
    again = method.run_trial(job("pomdp-coder"), prepared)
    assert again.actions == result.actions  # the same seeds give the same trial


def test_a_program_failing_while_planning_is_m071(make_client, tabletop_run, tmp_path):
    program = tmp_path / "program.py"
    program.write_text(naive_program().replace("return dict(state)", "return state['nope']"))
    method = get_method("pomdp-coder", make_client(), particles=4, lookahead=2)
    with pytest.raises(PopddlError) as exc:
        method.run_trial(job("pomdp-coder"), {"program": str(program)})
    assert exc.value.diagnostics[0].code == "M071"
    assert "KeyError" in exc.value.diagnostics[0].found


def test_popddl_bench_runs_the_vlm_planner_on_a_configured_endpoint(server, tmp_path,
                                                                    monkeypatch):
    """``popddl bench --methods vlm-planner`` over loopback: the method is registered, the
    endpoint comes from the environment, and the trial is scored like any other."""
    from popddl.cli import main as popddl_main

    from .conftest import TEST_KEY

    server.on("What happened so far:\n\n(nothing yet)", Reply.json(
        {"action": "push the black box on the green drawer on the right to the yellow drawer "
                   "on the left", "reason": "the goal"}))
    server.on("What happened so far:", Reply.json({"action": "done"}))
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", TEST_KEY)
    monkeypatch.setenv("POPDDL_LLM_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "bench"
    rc = popddl_main(["bench", "--methods", "vlm-planner", "--tasks", "push_box", "--trials",
                      "1", "--workers", "1", "--no-figure", "--out", str(out), "--json"])
    assert rc == 0
    rows = json.loads((out / "results.json").read_text())["results"]
    assert [(r["method"], r["task"], r["success_rate"]) for r in rows] == [
        ("vlm-planner", "push_box", 1.0)]
    assert server.request_count == 2
