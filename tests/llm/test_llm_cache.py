"""The answer cache: reruns cost nothing, replay-only refuses misses, keys mean something."""

from __future__ import annotations

import json

import pytest
from pydantic import BaseModel

from popddl.diagnostics import PopddlError
from popddl.llm.cache import CachedAnswer, ResponseCache, request_key
from popddl.llm.client import LLMClient
from popddl.llm.config import LLMConfig
from popddl.llm.images import Image
from popddl.llm.messages import user_message
from popddl.llm.testing import Reply

JPEG_A = b"\xff\xd8\xff\xe0" + b"a" * 20
JPEG_B = b"\xff\xd8\xff\xe0" + b"b" * 20


class Goal(BaseModel):
    goal: str


def run_stages(client: LLMClient) -> list:
    return [
        client.ask("goal", [user_message("goal for task 1")], Goal),
        client.ask("goal", [user_message("goal for task 2")], Goal),
        client.ask_text("review", [user_message("review", [Image(JPEG_A, "image/jpeg")])],
                        role="vision"),
    ]


def test_second_run_sends_no_request_and_reproduces(server, make_client, tmp_path):
    server.on("task 1", Reply.text("not json"), Reply.json({"goal": "(open drawer)"}))
    server.on("task 2", Reply.json({"goal": "(holding cup)"}))
    server.on("review", Reply.text("looks consistent"))
    first = run_stages(make_client(cache_dir=tmp_path / "c"))
    sent = server.request_count
    assert sent == 4  # one repair turn included
    rerun = make_client(cache_dir=tmp_path / "c")
    assert run_stages(rerun) == first
    assert server.request_count == sent
    summary = rerun.accounting.summary()
    goal = summary["stages"]["goal"]
    assert goal["calls"] == goal["cache_hits"] == 3 and goal["http_requests"] == 0
    assert goal["repairs"] == 1  # the replayed repair turn is still a repair
    assert goal["input_tokens"] > 0 and goal["sent_input_tokens"] == 0
    # replay reports what the run costs, as the first run measured it
    assert goal["input_tokens"] == make_client_summary_tokens(tmp_path / "c", "goal")


def make_client_summary_tokens(cache_dir, stage):
    total = 0
    for path in cache_dir.glob("??/*.json"):
        entry = json.loads(path.read_text())
        if entry["stage"] == stage:
            total += entry["answer"]["input_tokens"]
    return total


def test_replay_only_refuses_a_miss_naming_stage_and_key(server, make_client, tmp_path):
    server.on("goal", Reply.json({"goal": "g"}))
    make_client(cache_dir=tmp_path / "c").ask("goal", [user_message("goal a")], Goal)
    replay = make_client(cache_dir=tmp_path / "c", replay_only=True)
    assert replay.ask("goal", [user_message("goal a")], Goal).goal == "g"
    before = server.request_count
    with pytest.raises(PopddlError) as exc:
        replay.ask("initial_state", [user_message("goal b")], Goal)
    d = exc.value.diagnostics[0]
    assert d.code == "M040"
    assert "'initial_state'" in d.message
    key = d.extra["key"]
    assert len(key) == 64 and key in d.expected and key in d.file
    assert server.request_count == before


def test_replay_only_needs_a_cache_dir():
    with pytest.raises(PopddlError) as exc:
        LLMClient(LLMConfig(base_url="http://127.0.0.1:9/v1", replay_only=True))
    assert exc.value.diagnostics[0].code == "M001"


def test_key_depends_on_model_messages_schema_images_and_params():
    msgs = [user_message("q", [Image(JPEG_A, "image/jpeg")])]
    base = request_key("m", msgs, None, {"temperature": 0.0})[0]
    assert request_key("m", msgs, None, {"temperature": 0.0})[0] == base
    # same image bytes under another label: same key
    relabelled = [user_message("q", [Image(JPEG_A, "image/jpeg", label="other")])]
    assert request_key("m", relabelled, None, {"temperature": 0.0})[0] == base
    variants = [
        request_key("m2", msgs, None, {"temperature": 0.0}),
        request_key("m", [user_message("q2", [Image(JPEG_A, "image/jpeg")])], None, {"temperature": 0.0}),
        request_key("m", [user_message("q", [Image(JPEG_B, "image/jpeg")])], None, {"temperature": 0.0}),
        request_key("m", msgs, Goal.model_json_schema(), {"temperature": 0.0}),
        request_key("m", msgs, None, {"temperature": 0.7}),
    ]
    keys = {k for k, _ in variants}
    assert len(keys) == 5 and base not in keys
    # the canonical request holds a hash, not the image itself
    canonical = request_key("m", msgs, None, {})[1]
    url = canonical["messages"][0]["content"][1]["image_url"]["url"]
    assert url.startswith("data:image/jpeg;sha256:") and "base64" not in url


def test_entries_are_whole_files_and_damage_is_reported(tmp_path):
    cache = ResponseCache(tmp_path)
    key, canonical = request_key("m", [user_message("q")], None, {})
    cache.put(key, "s", canonical, CachedAnswer("answer", "stop", 10, 2, "m"))
    assert cache.get(key) == CachedAnswer("answer", "stop", 10, 2, "m")
    assert len(cache) == 1
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == [f"{key}.json"]  # no temp files
    cache.path_for(key).write_text('{"key": "')
    with pytest.raises(PopddlError) as exc:
        cache.get(key)
    assert exc.value.diagnostics[0].code == "M041"
    other, _ = request_key("m", [user_message("other")], None, {})
    cache.path_for(other).parent.mkdir(parents=True, exist_ok=True)
    cache.path_for(other).write_text(json.dumps({"key": key, "answer": {"text": "x"}}))
    with pytest.raises(PopddlError, match="another key"):
        cache.get(other)


def test_refusals_and_failures_are_not_cached(server, make_client, tmp_path):
    server.enqueue(Reply.refusal())
    server.on("q", Reply.text("fine"))
    client = make_client(cache_dir=tmp_path / "c")
    with pytest.raises(PopddlError):
        client.ask_text("s", [user_message("q")])
    assert len(client.cache) == 0
    assert client.ask_text("s", [user_message("q")]) == "fine"
    assert len(client.cache) == 1


def test_twin_questions_in_flight_are_sent_once(server, make_client, tmp_path):
    server.on("same", Reply.text("one answer").after(0.2))
    client = make_client(cache_dir=tmp_path / "c", max_concurrency=4)
    answers = client.map(lambda _: client.ask_text("s", [user_message("same question")]), range(4))
    assert answers == ["one answer"] * 4
    assert server.request_count == 1
    stage = client.accounting.summary()["stages"]["s"]
    assert (stage["calls"], stage["cache_hits"], stage["http_requests"]) == (4, 3, 1)


def test_unwritable_cache_is_m042(server, make_client, tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a file where the cache directory should be")
    with pytest.raises(PopddlError) as exc:
        make_client(cache_dir=blocker)
    assert exc.value.diagnostics[0].code == "M042"

    import popddl.llm.cache as cache_module

    def disk_full(path, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cache_module, "atomic_write_json", disk_full)
    server.on("q", Reply.text("fine"))
    with pytest.raises(PopddlError) as exc:
        make_client(cache_dir=tmp_path / "c").ask_text("goal", [user_message("q")])
    d = exc.value.diagnostics[0]
    assert d.code == "M042" and d.breadcrumb == ("stage goal",)
    assert "No space left on device" in d.message


def test_a_recorded_cache_served_over_http(server, make_client, tmp_path):
    """Record a run into a cache, then serve that cache from a second server to a client
    with no cache: the same answers, repairs included, with the recorded token counts."""
    from popddl.llm.testing import ReplayServer

    server.on("task 1", Reply.text("not json", usage=(50, 3)),
              Reply.json({"goal": "(open drawer)"}, usage=(90, 8)))
    server.on("task 2", Reply.json({"goal": "(holding cup)"}, usage=(60, 5)))
    server.on("review", Reply.text("looks consistent", usage=(700, 4)))
    first = run_stages(make_client(cache_dir=tmp_path / "c"))
    with ReplayServer.from_cache(tmp_path / "c") as recorded:
        client = LLMClient(LLMConfig(base_url=recorded.base_url, timeout_sec=5, max_retries=0))
        assert run_stages(client) == first
        assert recorded.request_count == 4  # every turn, the repair included
        stages = client.accounting.summary()["stages"]
        assert (stages["goal"]["input_tokens"], stages["goal"]["output_tokens"]) == (200, 16)
        assert (stages["review"]["input_tokens"], stages["review"]["output_tokens"]) == (700, 4)
        assert stages["goal"]["repairs"] == 1 and stages["goal"]["cache_hits"] == 0
        # a question the recorded run never asked
        with pytest.raises(PopddlError) as exc:
            client.ask_text("goal", [user_message("task 3")])
        assert "no recorded answer" in exc.value.diagnostics[0].found
