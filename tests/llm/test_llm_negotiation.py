"""Structured-output negotiation and token accounting, over HTTP against the replay server."""

from __future__ import annotations

import json
import threading

import pytest
from pydantic import BaseModel

from popddl.llm.cli import main as llm_main
from popddl.llm.client import FORMS
from popddl.llm.messages import user_message
from popddl.llm.testing import Reply

from .conftest import TEST_KEY

# what llama-cpp-python's server answers to a json_schema response_format (its pydantic
# validation error, reported as a 500)
LLAMA_CPP_PYTHON_500 = ("[{'type': 'literal_error', 'loc': ('body', 'response_format', 'type'), "
                        "'msg': \"Input should be 'text' or 'json_object'\", "
                        "'input': 'json_schema', 'ctx': {'expected': \"'text' or 'json_object'\"}}]")


class Pong(BaseModel):
    answer: int


def forms(server) -> list[str | None]:
    out = []
    for request in server.requests:
        rf = request.body.get("response_format")
        if rf is None:
            out.append(None)
        elif rf["type"] == "json_object" and "schema" in rf:
            out.append("json_object_schema")
        else:
            out.append(rf["type"])
    return out


def test_a_500_naming_the_field_leads_to_json_object_with_schema_at_once(server, make_client):
    server.enqueue(Reply.error(500, LLAMA_CPP_PYTHON_500))
    server.on("2 + 3", Reply.json({"answer": 5}))
    client = make_client(max_retries=4)
    assert client.ask("ping", [user_message("2 + 3?")], Pong).answer == 5
    assert forms(server) == ["json_schema", "json_object_schema"]
    second = server.requests[1].body
    assert second["response_format"]["schema"] == Pong.model_json_schema()
    assert second["messages"] == [user_message("2 + 3?")]  # the grammar carries the schema
    assert client.sleeps == []  # not a transient fault: no backoff, no retry
    usage = client.accounting.summary()["stages"]["ping"]
    assert (usage["http_requests"], usage["retries"], usage["format_fallbacks"]) == (2, 0, 1)
    assert client.response_mode == "json_object_schema"


def test_a_500_that_names_no_format_is_a_transient_fault(server, make_client):
    server.enqueue(Reply.error(500, "upstream model crashed"))
    server.on("2 + 3", Reply.json({"answer": 5}))
    client = make_client()
    assert client.ask("ping", [user_message("2 + 3?")], Pong).answer == 5
    assert forms(server) == ["json_schema", "json_schema"]
    assert client.sleeps == [0.5]
    assert client.response_mode == "json_schema"


def test_rejections_without_a_schema_are_not_format_fallbacks(server, make_client):
    # a plain text request has no form to give up: a 400 stays an M011
    from popddl.diagnostics import PopddlError

    server.enqueue(Reply.error(400, "response_format is not allowed here"))
    client = make_client()
    with pytest.raises(PopddlError) as exc:
        client.ask_text("s", [user_message("hi")])
    assert [d.code for d in exc.value.diagnostics] == ["M011"]
    assert client.response_mode == "json_schema"


def test_concurrent_rejections_move_one_form_only(server, make_client):
    # four requests in flight are all rejected for json_schema: the client must not read
    # that as four rejections in a row and skip to text
    server.enqueue(*[Reply.error(400, "unsupported response_format json_schema").after(0.3)] * 4)
    server.on("question", Reply.json({"answer": 1}))
    client = make_client(max_concurrency=4)
    barrier = threading.Barrier(4)

    def ask(i):
        barrier.wait()
        return client.ask("s", [user_message(f"question {i}")], Pong).answer

    assert client.map(ask, range(4)) == [1, 1, 1, 1]
    assert client.response_mode == "json_object_schema"
    assert forms(server)[4:] == ["json_object_schema"] * 4
    assert client.accounting.summary()["stages"]["s"]["format_fallbacks"] == 4


def test_the_working_form_is_remembered_per_base_url(server, make_client, tmp_path,
                                                     monkeypatch, capsys):
    cache = tmp_path / "cache"
    server.enqueue(Reply.error(500, LLAMA_CPP_PYTHON_500))
    server.on("question", Reply.json({"answer": 1}))
    make_client(cache_dir=cache).ask("s", [user_message("question 1")], Pong)
    saved = json.loads((cache / "endpoints.json").read_text())
    assert saved["endpoints"] == {server.base_url: {"structured_output": "json_object_schema"}}
    # a new client (a new run) starts with the form that worked: no rejected request
    again = make_client(cache_dir=cache)
    assert again.response_mode == "json_object_schema"
    again.ask("s", [user_message("question 2")], Pong)
    assert forms(server) == ["json_schema", "json_object_schema", "json_object_schema"]
    # another endpoint is negotiated on its own
    other = make_client(cache_dir=cache, base_url=server.base_url.replace("127.0.0.1",
                                                                          "localhost"))
    assert other.response_mode == "json_schema"
    # and `popddl llm config` shows it
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_CACHE_DIR", str(cache))
    assert llm_main(["config"]) == 0
    shown = json.loads(capsys.readouterr().out)["structured_output"]
    assert shown["form"] == "json_object_schema" and "negotiated" in shown["source"]
    assert "endpoints.json" in shown["source"]


def test_config_without_cache_says_negotiation_is_per_run(monkeypatch, capsys):
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", "http://127.0.0.1:9/v1")
    monkeypatch.delenv("POPDDL_LLM_CACHE_DIR", raising=False)
    monkeypatch.delenv("POPDDL_LLM_CONFIG", raising=False)
    assert llm_main(["config"]) == 0
    shown = json.loads(capsys.readouterr().out)["structured_output"]
    assert shown["form"] == "json_schema" and "no cache_dir" in shown["source"]


def test_ping_negotiates_and_remembers(server, tmp_path, monkeypatch, capsys):
    server.enqueue(Reply.error(500, LLAMA_CPP_PYTHON_500))
    server.on("2 + 3", Reply.json({"answer": 5}, usage=(31, 4)))
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", TEST_KEY)
    monkeypatch.setenv("POPDDL_LLM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("POPDDL_LLM_TEXT_MODEL", "local")
    assert llm_main(["ping"]) == 0
    out = capsys.readouterr().out
    assert "answer 5 (right), 2 request(s), 1 rejected form(s), 0 repair(s)" in out
    assert "31 input + 4 output tokens (server)" in out
    assert out.rstrip().endswith("schema sent as json_object_schema")
    saved = json.loads((tmp_path / "cache" / "endpoints.json").read_text())
    assert saved["endpoints"][server.base_url]["structured_output"] == "json_object_schema"
    assert not list((tmp_path / "cache").glob("??/*.json"))  # the answer itself not cached


def test_a_damaged_endpoint_record_is_renegotiated(server, make_client, tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "endpoints.json").write_text("{not json")
    server.on("question", Reply.json({"answer": 1}))
    client = make_client(cache_dir=cache)
    assert client.response_mode == "json_schema"
    client.ask("s", [user_message("question")], Pong)
    assert json.loads((cache / "endpoints.json").read_text())["endpoints"][server.base_url] == {
        "structured_output": "json_schema"}


def test_forms_are_the_documented_ladder():
    assert FORMS == ("json_schema", "json_object_schema", "json_object", "text")


# ---------------------------------------------------------------------- token accounting

def test_server_usage_is_used_and_said_so(server, make_client):
    server.on("q", Reply.json({"answer": 1}, usage=(1234, 56)))
    client = make_client()
    answer = client.complete("s", [user_message("q")])
    assert (answer.input_tokens, answer.output_tokens, answer.usage_estimated) == (1234, 56, False)
    stage = client.accounting.summary()["stages"]["s"]
    assert (stage["input_tokens"], stage["output_tokens"]) == (1234, 56)
    assert stage["token_counts"] == "server" and stage["calls_without_usage"] == 0


def test_missing_usage_is_estimated_and_said_so(server, make_client, tmp_path):
    text = "x" * 400  # 100 tokens at four characters each
    server.on("q", Reply.text(text, send_usage=False))
    client = make_client(cache_dir=tmp_path / "c")
    answer = client.complete("s", [user_message("q")])
    assert answer.usage_estimated and answer.output_tokens == 100
    assert answer.input_tokens == pytest.approx(len(json.dumps([user_message("q")])) / 4, abs=1)
    stage = client.accounting.summary()["stages"]["s"]
    assert stage["token_counts"] == "estimated" and stage["calls_without_usage"] == 1
    assert stage["output_tokens"] == 100
    # the cache keeps the mark: a replay still says the counts were estimated
    replay = make_client(cache_dir=tmp_path / "c")
    again = replay.complete("s", [user_message("q")])
    assert again.from_cache and again.usage_estimated
    assert replay.accounting.summary()["total"]["token_counts"] == "estimated"


def test_mixed_usage_is_reported_as_mixed(server, make_client):
    server.on("alpha", Reply.text("a", usage=(10, 1)))
    server.on("beta", Reply.text("b", send_usage=False))
    client = make_client()
    client.complete("s", [user_message("beta")])
    client.complete("s", [user_message("alpha")])
    total = client.accounting.summary()["total"]
    assert total["token_counts"] == "mixed" and total["calls_without_usage"] == 1
    assert total["input_tokens"] > 10


def test_an_answer_cut_off_inside_its_object_is_said_to_be_cut_off(server, make_client):
    # a grammar-constrained answer stopped at max_tokens: the first inner object that parses
    # ({"name": "container", ...}) must not be judged as the answer
    from popddl.llm.client import StructuredAnswerError, parse_structured

    class Types(BaseModel):
        types: list[dict[str, str]]
        predicates: list[str]

    cut = '{"types": [{"name": "container", "parent": "object"}, {"name": "cup'
    with pytest.raises(StructuredAnswerError, match="cut off at the token limit"):
        parse_structured(cut, Types, finish_reason="length")
    # a finished object followed by more text is still read
    done = '{"types": [], "predicates": ["open"]} and then the model went on and on'
    assert parse_structured(done, Types, finish_reason="length").predicates == ["open"]
    server.on("types?", Reply.text(cut, finish_reason="length"), Reply.json(
        {"types": [], "predicates": []}))
    client = make_client()
    assert client.ask("concepts", [user_message("types?")], Types).predicates == []
    repair = server.requests[1].body["messages"][-1]["content"]
    assert "cut off at the token limit" in repair and "Field required" not in repair


def test_a_failed_llm_learn_run_still_writes_what_it_cost(server, make_client, tmp_path):
    from popddl.diagnostics import PopddlError
    from popddl.learn.synthetic import generate
    from popddl.llm.stages import learn_with_llm

    generate(tmp_path / "data", episodes=1, seed=0)
    server.fallback = Reply.text("no idea", usage=(100, 3))
    with pytest.raises(PopddlError) as exc:
        learn_with_llm(tmp_path / "data", tmp_path / "run",
                       client=make_client(repair_attempts=0), stages=("grounding",))
    assert [d.code for d in exc.value.diagnostics] == ["M030"]
    usage = json.loads((tmp_path / "run" / "llm_usage.json").read_text())
    assert usage["failed"] is True and usage["total"]["http_requests"] == server.request_count
    assert usage["total"]["input_tokens"] == 100 * server.request_count
    assert not (tmp_path / "run" / "domain.pddl").exists()
