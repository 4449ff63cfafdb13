"""The client over real HTTP against the replay server."""

from __future__ import annotations

import logging
import threading

import numpy as np
import pytest
from pydantic import BaseModel, Field

from popddl.diagnostics import PopddlError
from popddl.llm.client import LLMClient, StructuredAnswerError, extract_json, parse_structured
from popddl.llm.config import LLMConfig
from popddl.llm.images import Image
from popddl.llm.messages import system_message, user_message
from popddl.llm.testing import ReplayServer, Reply

from .conftest import TEST_KEY

PNG_1PX = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010806000000"
    "1f15c4890000000d49444154789c6360f8cfc0f01f0005000201e2d3c3"
    "5f0000000049454e44ae426082"
)


class Predicates(BaseModel):
    predicates: list[str] = Field(min_length=1)
    reason: str


GOOD = {"predicates": ["open(drawer)", "holding(cup)"], "reason": "seen in the steps"}


def codes(exc: pytest.ExceptionInfo) -> list[str]:
    return [d.code for d in exc.value.diagnostics]


def test_structured_call_over_http(server, make_client):
    server.on("predicates", Reply.json(GOOD, usage=(120, 30)))
    client = make_client()
    value = client.ask("concepts", [system_message("You model robot tasks."),
                                    user_message("Name the predicates.")], Predicates)
    assert value == Predicates(**GOOD)
    assert server.request_count == 1
    body = server.requests[0].body
    assert body["temperature"] == 0.0  # the paper's setting is the default
    assert body["model"] == "gpt-5.4"
    assert body["response_format"]["type"] == "json_schema"
    assert body["response_format"]["json_schema"]["schema"]["required"] == ["predicates", "reason"]
    assert server.requests[0].headers["authorization"] == f"Bearer {TEST_KEY}"
    stage = client.accounting.summary()["stages"]["concepts"]
    assert (stage["calls"], stage["input_tokens"], stage["output_tokens"]) == (1, 120, 30)
    assert stage["cost_equivalent_tokens"] == pytest.approx(30 + 120 / 6)


def test_vision_role_sends_images_as_data_url_parts(server, make_client):
    server.on("scene", Reply.json(GOOD))
    client = make_client(vision_model="my-vlm", text_model="my-llm", image_detail="low")
    image = Image(PNG_1PX, "image/png")
    client.ask("visual_state", [user_message("Describe the scene.", [image, image])],
               Predicates, role="vision")
    body = server.requests[0].body
    assert body["model"] == "my-vlm"
    parts = body["messages"][0]["content"]
    assert parts[0] == {"type": "text", "text": "Describe the scene."}
    assert [p["type"] for p in parts[1:]] == ["image_url", "image_url"]
    assert parts[1]["image_url"]["url"] == image.data_url()
    assert parts[1]["image_url"]["url"].startswith("data:image/png;base64,iVBOR")


def test_repair_loop_fixes_malformed_answer(server, make_client):
    server.on("predicates",
              Reply.text('{"predicates": ["open(drawer)", '),  # cut-off JSON
              Reply.text('Here you go:\n```json\n{"predicates": [], "reason": "x"}\n```'),
              Reply.json(GOOD))
    client = make_client(repair_attempts=2)
    value = client.ask("concepts", [user_message("Name the predicates.")], Predicates)
    assert value.predicates == GOOD["predicates"]
    assert server.request_count == 3
    second, third = server.requests[1].body["messages"], server.requests[2].body["messages"]
    # the model sees its own answer and what was wrong with it
    assert second[1] == {"role": "assistant", "content": '{"predicates": ["open(drawer)", '}
    assert "invalid JSON" in second[2]["content"]
    assert "at predicates: List should have at least 1 item" in third[4]["content"]
    assert client.accounting.summary()["stages"]["concepts"]["repairs"] == 2


def test_repair_budget_exhausted_is_m030(server, make_client):
    server.on("predicates", Reply.text("I think the predicates are open and holding."))
    client = make_client(repair_attempts=1)
    with pytest.raises(PopddlError) as exc:
        client.ask("concepts", [user_message("Name the predicates.")], Predicates)
    assert codes(exc) == ["M030"]
    d = exc.value.diagnostics[0]
    assert "stage 'concepts'" in d.message and "2 answer(s)" in d.message
    assert d.found == "the answer holds no JSON object"
    assert len(d.extra["keys"]) == 2
    assert server.request_count == 2
    assert client.accounting.summary()["stages"]["concepts"]["failures"] == 1


def test_timeout_retries_then_m010(server, make_client):
    server.on("slow", Reply.json(GOOD).after(1.0))
    client = make_client(timeout_sec=0.2, max_retries=2, backoff_base_sec=0.5)
    with pytest.raises(PopddlError) as exc:
        client.ask_text("effects", [user_message("slow question")])
    assert codes(exc) == ["M010"]
    assert "after 3 attempt(s)" in exc.value.diagnostics[0].message
    assert "timeout" in exc.value.diagnostics[0].found
    assert server.request_count == 3
    assert client.sleeps == [0.5, 1.0]  # exponential backoff, no jitter
    stage = client.accounting.summary()["stages"]["effects"]
    assert (stage["http_requests"], stage["retries"], stage["failures"]) == (3, 2, 1)


def test_429_then_success_honours_retry_after(server, make_client):
    server.enqueue(Reply.error(429, "rate limited", retry_after=3), Reply.error(503))
    server.on("predicates", Reply.json(GOOD))
    client = make_client(max_retries=3, backoff_base_sec=0.25)
    assert client.ask("concepts", [user_message("predicates?")], Predicates).reason
    assert server.request_count == 3
    assert client.sleeps == [3.0, 0.5]
    assert client.accounting.summary()["stages"]["concepts"]["retries"] == 2


def test_4xx_is_not_retried(server, make_client):
    server.enqueue(Reply.error(404, "The model `gpt-x` does not exist"))
    client = make_client(max_retries=3)
    with pytest.raises(PopddlError) as exc:
        client.ask_text("goal", [user_message("hi")])
    assert codes(exc) == ["M011"]
    assert "does not exist" in exc.value.diagnostics[0].found
    assert server.request_count == 1 and client.sleeps == []


def test_wrong_key_is_m011_without_the_key(server, make_client):
    client = make_client(api_key="sk-wrong-secret-42")
    with pytest.raises(PopddlError) as exc:
        client.ask_text("goal", [user_message("hi")])
    assert codes(exc) == ["M011"] and "HTTP 401" in exc.value.diagnostics[0].found
    assert "sk-wrong-secret-42" not in str(exc.value)


@pytest.mark.parametrize("reply", [Reply.refusal("I won't do that."), Reply.content_filter()])
def test_refusal_is_m020(server, make_client, reply):
    server.on("hi", reply)
    client = make_client()
    with pytest.raises(PopddlError) as exc:
        client.ask("concepts", [user_message("hi")], Predicates)
    assert codes(exc) == ["M020"]
    assert exc.value.diagnostics[0].found.startswith("refusal: ")
    assert server.request_count == 1  # neither retried nor "repaired"


def test_malformed_http_body_is_m012(server, make_client):
    server.enqueue(Reply.raw(b'{"choices": [{"message": '))
    with pytest.raises(PopddlError) as exc:
        make_client().ask_text("goal", [user_message("hi")])
    assert codes(exc) == ["M012"]


def test_concurrency_limit_respected(server, make_client):
    server.on("q", Reply.json(GOOD).after(0.3))
    client = make_client(max_concurrency=2)
    threads = [threading.Thread(target=client.ask_text, args=("s", [user_message(f"q{i}")]))
               for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert server.request_count == 6
    assert server.max_in_flight == 2


def test_map_runs_in_parallel_in_order_and_collects_errors(server, make_client):
    server.on("fail", Reply.error(400, "bad"))
    server.on("q", Reply.json(GOOD).after(0.3))
    client = make_client(max_concurrency=3)
    answers = client.map(lambda i: client.ask_text("s", [user_message(f"q{i}")]), range(3))
    assert answers == [client.ask_text("s", [user_message("q0")])] * 3
    assert server.max_in_flight == 3
    with pytest.raises(PopddlError) as exc:
        client.map(lambda m: client.ask_text("s", [user_message(m)]), ["fail 1", "q", "fail 2"])
    assert codes(exc) == ["M011", "M011"]


def test_server_without_json_schema_falls_back_to_text(server, make_client):
    server.enqueue(Reply.error(400, "response_format json_schema is not supported"),
                   Reply.error(422, "response_format.schema: extra fields not permitted"),
                   Reply.error(400, "'response_format' of type 'json_object' is not supported"))
    server.on("predicates", Reply.text("Sure.\n" + '{"predicates": ["a"], "reason": "b"}' + "\nDone."))
    client = make_client(response_format="json_schema")
    assert client.ask("c", [user_message("predicates?")], Predicates).predicates == ["a"]
    assert client.response_mode == "text"
    forms = [r.body.get("response_format", {}) for r in server.requests]
    assert [f.get("type") for f in forms] == ["json_schema", "json_object", "json_object", None]
    assert "schema" in forms[1] and "schema" not in forms[2]
    assert "JSON Schema" in server.requests[2].body["messages"][-1]["content"]  # in the prompt
    assert "JSON Schema" in server.requests[3].body["messages"][-1]["content"]
    assert client.sleeps == []
    assert client.accounting.summary()["stages"]["c"]["format_fallbacks"] == 3


def test_text_mode_appends_schema_to_image_turn(server, make_client):
    server.on("scene", Reply.json(GOOD))
    client = make_client(response_format="text")
    client.ask("v", [user_message("scene", [Image(PNG_1PX, "image/png")])], Predicates)
    body = server.requests[0].body
    assert "response_format" not in body
    parts = body["messages"][0]["content"]
    assert [p["type"] for p in parts] == ["text", "image_url", "text"]
    assert "JSON Schema" in parts[2]["text"]


def test_seeded_jitter_is_reproducible():
    def delays(seed):
        client = LLMClient(LLMConfig(base_url="http://127.0.0.1:9/v1", backoff_jitter=0.5),
                           rng=np.random.default_rng(seed))
        return [client._backoff(a, None) for a in range(4)]

    assert delays(7) == delays(7)
    assert delays(7) != delays(8)
    for attempt, d in enumerate(delays(7)):
        assert 0.5 * 2**attempt <= d <= 1.5 * 2**attempt


def test_hosted_endpoint_without_key_is_m001():
    client = LLMClient(LLMConfig(base_url=None, api_key=None))
    with pytest.raises(PopddlError) as exc:
        client.ask_text("s", [user_message("hi")])
    assert codes(exc) == ["M001"]


def test_key_never_in_logs_reprs_or_cache(server, make_client, tmp_path, caplog):
    caplog.set_level(logging.DEBUG)  # every logger, the SDK's and httpx's included
    server.enqueue(Reply.error(500), Reply.error(401, "bad key"))
    server.on("predicates", Reply.text("no json"), Reply.json(GOOD))
    client = make_client(cache_dir=tmp_path / "cache", max_retries=1)
    with pytest.raises(PopddlError) as exc:
        client.ask("c", [user_message("predicates?")], Predicates)
    client.ask("c", [user_message("predicates?")], Predicates)
    texts = [caplog.text, repr(client), str(client.config), repr(client.config),
             str(client.config.redacted()), str(exc.value), str(client.accounting.summary())]
    texts += [p.read_text() for p in (tmp_path / "cache").rglob("*.json")]
    assert len(texts) > 8 and "POST chat/completions" in caplog.text
    for text in texts:
        assert TEST_KEY not in text
    assert client.config.redacted()["api_key"] == "set"


def test_extract_json_variants():
    assert extract_json('{"a": 1}') == {"a": 1}
    assert extract_json('<think>maybe {"a": 0}</think>\n{"a": 2}') == {"a": 2}
    assert extract_json('Answer:\n```json\n{"a": [1, {"b": "}"}]}\n```\nThanks') == {"a": [1, {"b": "}"}]}
    assert extract_json('noise {bad} then {"a": 3} trailing {') == {"a": 3}
    with pytest.raises(StructuredAnswerError, match="JSON list, not an object"):
        extract_json("[1, 2]")
    with pytest.raises(StructuredAnswerError, match="empty"):
        extract_json("  ")
    with pytest.raises(StructuredAnswerError, match="cut off"):
        parse_structured('{"predicates": [', Predicates, finish_reason="length")


def test_replay_server_recordings_by_key():
    from popddl.llm.testing import replay_key

    body = {"model": "m", "messages": [{"role": "user", "content": "hello"}]}
    with ReplayServer({replay_key(body): Reply.text("recorded")}) as srv:
        client = LLMClient(LLMConfig(base_url=srv.base_url, text_model="m", timeout_sec=2,
                                     temperature=None, max_retries=0))
        assert client.ask_text("s", [user_message("hello")]) == "recorded"
        with pytest.raises(PopddlError) as exc:
            client.ask_text("s", [user_message("other")])
        assert "no recorded answer for request key" in exc.value.diagnostics[0].found


def test_caller_check_problems_are_repaired(server, make_client):
    server.on("predicates", Reply.json({"predicates": ["flying(cup)"], "reason": "r"}),
              Reply.json(GOOD))

    def known(value: Predicates) -> list[str]:
        return [f"unknown predicate {p.split('(')[0]!r}" for p in value.predicates
                if p.split("(")[0] not in ("open", "holding")]

    client = make_client()
    assert client.ask("c", [user_message("predicates?")], Predicates, check=known) == Predicates(**GOOD)
    assert "unknown predicate 'flying'" in server.requests[1].body["messages"][-1]["content"]


def _closed_port() -> int:
    import socket

    with socket.socket() as sock:  # a port that was free a moment ago and has no listener
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_nothing_listening_on_loopback_fails_at_once_with_m013(host):
    sleeps: list[float] = []
    client = LLMClient(LLMConfig(base_url=f"http://{host}:{_closed_port()}/v1", max_retries=4,
                                 backoff_base_sec=0.1, backoff_jitter=0.0, timeout_sec=2),
                       sleep=sleeps.append)
    with pytest.raises(PopddlError) as exc:
        client.ask_text("s", [user_message("hi")])
    assert codes(exc) == ["M013"] and exc.value.diagnostics[0].found == "connection refused"
    assert "popddl llm serve" in exc.value.diagnostics[0].expected
    assert sleeps == []
    assert client.accounting.summary()["stages"]["s"]["http_requests"] == 1


def test_refused_hosted_endpoint_is_retried_with_a_warning_then_m010(monkeypatch, caplog):
    # a refusal from a remote host may be a restart or a load balancer: bounded retries, said
    monkeypatch.setattr("popddl.llm.client._is_loopback", lambda url: False)
    sleeps: list[float] = []
    client = LLMClient(LLMConfig(base_url=f"http://127.0.0.1:{_closed_port()}/v1", max_retries=2,
                                 backoff_base_sec=0.1, backoff_jitter=0.0, timeout_sec=2),
                       sleep=sleeps.append)
    with caplog.at_level(logging.WARNING, logger="popddl.llm"), \
            pytest.raises(PopddlError) as exc:
        client.ask_text("s", [user_message("hi")])
    assert codes(exc) == ["M010"] and "connection error" in exc.value.diagnostics[0].found
    assert sleeps == [0.1, 0.2]
    retries = [r.getMessage() for r in caplog.records if "retry" in r.getMessage()]
    assert len(retries) == 2 and "retry 1 of 2 in 0.10 s" in retries[0]


def test_retry_after_is_capped_by_backoff_max(server, make_client):
    server.enqueue(Reply.error(429, retry_after=3600))
    server.on("q", Reply.text("ok"))
    client = make_client(backoff_max_sec=5.0)
    assert client.ask_text("s", [user_message("q")]) == "ok"
    assert client.sleeps == [5.0]


def test_max_tokens_renamed_when_the_server_asks(server, make_client):
    server.enqueue(Reply.error(400, "Unsupported parameter: 'max_tokens' is not supported with "
                                    "this model. Use 'max_completion_tokens' instead."))
    server.on("q", Reply.text("ok"))
    client = make_client(max_tokens=256)
    assert client.ask_text("s", [user_message("q")]) == "ok"
    first, second = (r.body for r in server.requests)
    assert first["max_tokens"] == 256 and "max_completion_tokens" not in first
    assert second["max_completion_tokens"] == 256 and "max_tokens" not in second
    assert client.sleeps == []


def test_temperature_rejection_hints_at_the_setting(server, make_client):
    server.enqueue(Reply.error(400, "Unsupported value: 'temperature' does not support 0.0"))
    with pytest.raises(PopddlError) as exc:
        make_client().ask_text("s", [user_message("q")])
    assert codes(exc) == ["M011"] and 'temperature to "none"' in exc.value.diagnostics[0].message
