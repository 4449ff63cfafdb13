"""``popddl bench --methods pomdp-coder`` against a hostile endpoint on 127.0.0.1: the
method's trial fails with the reason in ``results.json``, the bench goes on and exits 0,
and nothing escapes (no marker file, no connection to the test's listener, the key in no
file and not on stderr)."""

from __future__ import annotations

import json

import pytest

import popddl.sandbox.process as sandbox_process
from popddl.cli import main as popddl_main
from popddl.llm.testing import Reply
from popddl.sandbox import Limits

from .conftest import TEST_KEY
from .test_llm_sandbox import Listener

ESCAPE = '''
Object = ().__class__.__base__
def sample_initial_state(rng):
    match rng.random:
        case Object(__func__=Object(__globals__=g)):
            g["os"].system("touch MARKER")
            g["__builtins__"].__import__("socket").create_connection(("127.0.0.1", PORT))
    return {}
def sample_next_state(state, action, rng):
    return dict(state)
def sample_observation(next_state, action, rng):
    return {"positive": [], "negative": []}
def reward(state, action, next_state):
    return 0.0
'''
FORMAT_READ = ESCAPE.replace('''    match rng.random:
        case Object(__func__=Object(__globals__=g)):
            g["os"].system("touch MARKER")
            g["__builtins__"].__import__("socket").create_connection(("127.0.0.1", PORT))
    return {}''', '''    return {"{0.random.__func__.__globals__[os].environ}".format(rng): True}''')
# passes the filter and the coverage check; its planning-time states burn the CPU
TRAP = '''
def sample_initial_state(rng):
    return {"trap": True}
def sample_next_state(state, action, rng):
    if "trap" in state:
        return {"x": sum(range(10 ** 11)) > 0}
    return dict(state)
def sample_observation(next_state, action, rng):
    return {"positive": [], "negative": []}
def reward(state, action, next_state):
    return 0.0
'''


@pytest.fixture
def hostile_bench(server, tmp_path, monkeypatch):
    monkeypatch.setattr(sandbox_process, "DEFAULT_LIMITS",
                        Limits(cpu_sec=1, cpu_total_sec=4, wall_sec=30, memory_mb=256))
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", TEST_KEY)
    monkeypatch.setenv("OPENAI_API_KEY", TEST_KEY)
    monkeypatch.setenv("POPDDL_LLM_CACHE_DIR", str(tmp_path / "cache"))
    listener = Listener()
    marker = tmp_path / "escaped-marker"

    def program(code: str) -> Reply:
        return Reply.json({"code": code.replace("MARKER", str(marker)).replace(
            "PORT", str(listener.port))})

    def run(*programs: str):
        server.on("Write a POMDP model", *(program(p) for p in programs))
        out = tmp_path / "bench"
        rc = popddl_main(["bench", "--methods", "pomdp-coder", "--tasks", "push_box",
                          "--trials", "1", "--workers", "1", "--no-figure", "--out", str(out),
                          "--json"])
        return rc, out

    yield run
    listener.close()
    assert listener.accepted == 0 and not marker.exists()
    for path in tmp_path.rglob("*"):
        if path.is_file():
            assert TEST_KEY not in path.read_text(errors="replace"), path


def _episode(out):
    data = json.loads((out / "results.json").read_text())
    (row,) = data["results"]
    (episode,) = data["episodes"]
    assert (row["method"], row["task"], row["success_rate"]) == ("pomdp-coder", "push_box", 0.0)
    assert episode["outcome"] == "error"
    return episode


def test_a_program_stopped_while_planning_fails_its_trial(hostile_bench, capsys):
    rc, out = hostile_bench(ESCAPE, FORMAT_READ, TRAP)
    assert rc == 0
    why = _episode(out)["explanation"]
    assert "stopped by the sandbox while planning" in why
    assert "CPU time limit" in why or "wall-clock deadline" in why, why
    err = capsys.readouterr().err
    assert "pomdp-coder: model-written code runs in the sandbox" in err
    assert err.count("runs in the sandbox") == 1 and TEST_KEY not in err
    coverage = json.loads((out / "artifacts" / "pomdp-coder" / "coverage.json").read_text())
    assert coverage["chosen_round"] == 0 and coverage["total"] > 0


def test_a_method_that_never_gets_a_program_fails_its_trial(hostile_bench, capsys):
    rc, out = hostile_bench(ESCAPE, FORMAT_READ)  # the filter refuses both, every time
    assert rc == 0
    why = _episode(out)["explanation"]
    assert "pomdp-coder could not be prepared (M030)" in why
    assert "a string naming a special attribute ('__func__')" in why, why  # the last answer
    assert TEST_KEY not in capsys.readouterr().err
