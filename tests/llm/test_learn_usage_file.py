"""``popddl learn --backend llm`` writes what the model cost, whether the run succeeds or not."""

from __future__ import annotations

import json

from popddl.cli import main
from popddl.learn.synthetic import generate
from popddl.llm.testing import Reply

from .conftest import TEST_KEY


def _endpoint(monkeypatch, server):
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", TEST_KEY)
    monkeypatch.setenv("POPDDL_LLM_REPAIR_ATTEMPTS", "0")
    monkeypatch.setenv("POPDDL_LLM_MAX_RETRIES", "0")
    monkeypatch.delenv("POPDDL_LLM_CONFIG", raising=False)
    monkeypatch.delenv("POPDDL_LLM_CACHE_DIR", raising=False)


def test_a_failed_llm_learn_run_writes_its_usage_file(server, tmp_path, monkeypatch, capsys):
    generate(tmp_path / "data", episodes=1, seed=0)
    _endpoint(monkeypatch, server)
    server.fallback = Reply.text("no idea", usage=(100, 3))
    run = tmp_path / "run"
    assert main(["learn", str(tmp_path / "data"), "--out", str(run), "--backend", "llm"]) == 1
    assert "M030" in capsys.readouterr().err
    assert server.request_count >= 1
    usage = json.loads((run / "llm_usage.json").read_text())
    assert usage["failed"] is True
    assert usage["total"]["http_requests"] == server.request_count
    assert usage["total"]["input_tokens"] == 100 * server.request_count
    assert not (run / "domain.pddl").exists() and not (run / "report.json").exists()
    assert not list(run.glob(".*.tmp"))  # written atomically: no partial file left


def test_no_usage_file_before_the_backend_is_reached(server, tmp_path, monkeypatch):
    # the run is refused before any model call: there is nothing to account for
    generate(tmp_path / "data", episodes=1, seed=0)
    _endpoint(monkeypatch, server)
    inside = tmp_path / "data" / "run"
    assert main(["learn", str(tmp_path / "data"), "--out", str(inside), "--backend", "llm"]) == 1
    assert server.request_count == 0
    assert not (inside / "llm_usage.json").exists()


def test_an_offline_run_removes_an_earlier_llm_runs_usage_file(tmp_path):
    generate(tmp_path / "data", episodes=2, seed=0)
    run = tmp_path / "run"
    assert main(["learn", str(tmp_path / "data"), "--out", str(run)]) == 0
    (run / "llm_usage.json").write_text('{"failed": true}')
    assert main(["learn", str(tmp_path / "data"), "--out", str(run)]) == 0
    assert not (run / "llm_usage.json").exists()
    assert "llm_usage.json" not in json.loads((run / "report.json").read_text())["outputs"]
