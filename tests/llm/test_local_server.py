"""Against a real model: SmolLM2-135M-Instruct on llama-cpp-python's server, started with
``popddl llm serve`` (the ``local-llm`` extra). Skipped, with the reason, without the extra.

The model is tiny, so these tests assert what the client and the pipeline must do whatever
the model answers: negotiate the form the server takes, get schema-valid JSON back for every
answer schema of the learning stages, end ``popddl learn --backend llm`` in a checked domain
or a located M error naming the stage (never a traceback), count the requests the server
logged, and replay the whole run from the cache with no request at all.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from popddl.llm import serve as local

pytestmark = pytest.mark.local_llm

_MISSING = local.missing_modules()
if _MISSING:
    pytest.skip(f"the local-llm extra is not installed (missing {', '.join(_MISSING)}): "
                f"{local.INSTALL_COMMAND}", allow_module_level=True)

from pydantic import BaseModel  # noqa: E402

from popddl.llm import inference, stages  # noqa: E402
from popddl.llm.client import LLMClient  # noqa: E402
from popddl.llm.config import load_config  # noqa: E402
from popddl.llm.messages import system_message, user_message  # noqa: E402

# Generation is bounded so that a model looping inside a list still ends in time: given a
# grammar, SmolLM2-135M fills lists and strings until the limit as often as not, and a shared
# 2-core machine decodes it at 1 to 25 tokens per second depending on the load.
MAX_TOKENS = 128
SCHEMA_MAX_TOKENS = 64
POST = re.compile(r'"POST /v1/chat/completions HTTP/1\.1" (\d+)')


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Served:
    def __init__(self, process: subprocess.Popen, log: Path, port: int):
        self.process, self.log, self.port = process, log, port

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def text(self) -> str:
        return self.log.read_text(encoding="utf-8", errors="replace")

    def posts(self) -> list[int]:
        """The HTTP status of every chat completion request in the server's access log."""
        return [int(m) for m in POST.findall(self.text())]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """``popddl llm serve`` in a process of its own, its output in a log file."""
    log = tmp_path_factory.mktemp("llama") / "serve.log"
    port = _free_port()
    with log.open("wb") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "popddl.llm", "serve", "--port", str(port)],
            stdout=out, stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    server = Served(process, log, port)
    deadline = time.monotonic() + 240
    while "export POPDDL_LLM_BASE_URL=" not in server.text():
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            pytest.fail(f"popddl llm serve did not come up:\n{server.text()[-3000:]}")
        time.sleep(0.25)
    yield server
    process.send_signal(signal.SIGINT)  # what Ctrl-C sends
    try:
        code = process.wait(60)
    except subprocess.TimeoutExpired:
        process.kill()
        raise
    assert code == 0 and "stopped the server" in server.text()


@pytest.fixture
def settings(served, tmp_path):
    """A config file pointing at the server, as `popddl llm serve` prints it."""
    env = local.environment(served.port)
    path = tmp_path / "llm.toml"
    path.write_text(
        "[llm]\n"
        f'base_url = "{env["POPDDL_LLM_BASE_URL"]}"\n'
        f'text_model = "{env["POPDDL_LLM_TEXT_MODEL"]}"\n'
        f'vision_model = "{env["POPDDL_LLM_VISION_MODEL"]}"\n'
        f"max_concurrency = {env['POPDDL_LLM_MAX_CONCURRENCY']}\n"
        f"timeout_sec = {env['POPDDL_LLM_TIMEOUT']}\n"
        f"max_tokens = {MAX_TOKENS}\n"
        # one answer per question: bounds the run (a repair turn resends the whole prompt)
        "repair_attempts = 0\n"
        "seed = 0\n"
        f'cache_dir = "{tmp_path / "cache"}"\n', encoding="utf-8")
    return path


def _run(args, config: Path, **env) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if not k.startswith(("POPDDL_LLM_", "OPENAI_"))}
    popddl = [sys.executable, "-c", "from popddl.cli import entry; entry()"]
    return subprocess.run([*popddl, *args], capture_output=True,
                          text=True, timeout=1800,
                          env={**environ, "POPDDL_LLM_CONFIG": str(config), **env})


def test_serve_prints_the_settings_and_listens_on_loopback_only(served):
    text = served.text()
    for name in local.environment(served.port):
        assert f"export {name}=" in text
    with socket.socket() as sock:  # listening on 127.0.0.1
        assert sock.connect_ex(("127.0.0.1", served.port)) == 0
    assert "--host 127.0.0.1" in " ".join(local.server_command(Path("m.gguf"), served.port))


def test_ping_negotiates_the_form_the_server_takes(served, settings):
    before = len(served.posts())
    started = time.monotonic()
    done = _run(["llm", "ping"], settings)
    wall = time.monotonic() - started
    assert done.returncode == 0, done.stderr
    line = done.stdout.strip()
    print(f"\n{line}\n(wall {wall:.2f} s including the interpreter start)")
    # llama-cpp-python's server rejects json_schema (a 500 naming the field): the schema goes
    # out at once as json_object + schema, and the server's own token counts are used
    assert "2 request(s), 1 rejected form(s)" in line
    assert "output tokens (server)" in line and line.endswith("json_object_schema")
    assert "retry" not in done.stderr
    assert served.posts()[before:] == [500, 200]
    remembered = json.loads((settings.parent / "cache" / "endpoints.json").read_text())
    assert remembered["endpoints"][served.base_url]["structured_output"] == "json_object_schema"
    shown = _run(["llm", "config"], settings)
    assert json.loads(shown.stdout)["structured_output"]["form"] == "json_object_schema"


def _schema_questions() -> list[tuple[str, type[BaseModel], str]]:
    """One short question per answer schema the learning stages ask with. Each shows a short
    answer to copy: a 135M model given free rein fills lists until the token limit, and the
    point here is that every schema goes through the server's grammar and comes back valid."""
    return [
        ("concepts", stages.ConceptsAnswer, "A robot opened a drawer. Answer like "
         '{"types": [{"name": "container", "parent": "object"}], "categories": '
         '{"drawer": "container"}, "predicates": [{"name": "open", "param_types": '
         '["container"]}], "operators": [{"name": "open", "param_types": ["container"], '
         '"kind": "manipulation", "phrases": ["open the drawer"]}]}'),
        ("grounding", stages.GroundingAnswer, "Step 1 was 'open the drawer'. Answer like "
         '{"steps": [{"index": 1, "operator": "open", "args": ["drawer"]}]}'),
        ("goal", stages.GoalAnswer, "Instruction: open the drawer. Answer like "
         '{"goal": [{"fact": "open(drawer)", "value": true}]}'),
        ("visual_state", stages.VisualStateAnswer, "Scene: the drawer is open. Is "
         'open(drawer) true? Answer like {"facts": {"open(drawer)": 1}}'),
        ("visual_state", stages.VisualStatesAnswer, "Step 1: the drawer is open. Answer like "
         '{"steps": [{"step": 1, "facts": {"open(drawer)": 1}}]}'),
        ("effects", inference.EffectsAnswer, "Before: the drawer is closed. After: it is "
         'open. Answer like {"add": ["open(drawer)"], "delete": []}'),
        ("initial_state", inference.InitialStateAnswer, "At the start the drawer was closed. "
         'Answer like {"facts": {"open(drawer)": 0}, "sources": {"open(drawer)": "observed"}, '
         '"revise_effects": [], "drop_goal": []}'),
        ("review", inference.ReviewAnswer, "Operator open adds open(drawer); after the step "
         'the drawer was open. Answer like {"consistent": true, "mismatches": []}'),
        ("contradiction_check", inference.ContradictionVerdict, "The drawer was read as "
         'closed right after it was opened. Answer like {"verdict": "perception_error", '
         '"reason": "a misreading"}'),
        ("observables", inference.ObservablesAnswer, "Candidate: in_front_of. Answer like "
         '{"observables": [{"predicate": "in_front_of", "name": "obs_in_front_of", '
         '"meaning": "seen in front"}]}'),
        ("active_observation", inference.IntentAnswer, "The robot looked behind the cup and "
         'saw the box. Answer like {"fact": "in_front_of(cup, box)", "outcome": "positive"}'),
    ]


def test_learn_with_the_llm_backend_then_replay_from_the_cache(served, settings, tmp_path):
    from popddl.learn.synthetic import generate
    from popddl.llm.recorded import text_only_copy

    generate(tmp_path / "data", episodes=1, seed=0)
    text_only_copy(tmp_path / "data", tmp_path / "demos")  # scene descriptions, as the paper
    demos = tmp_path / "demos"
    before = len(served.posts())
    started = time.monotonic()
    first = _run(["learn", str(demos), "--out", str(tmp_path / "run"), "--backend", "llm"],
                 settings)
    wall = time.monotonic() - started
    statuses = served.posts()[before:]
    sent = len(statuses)
    _assert_clean_outcome(first, tmp_path / "run", settings)
    print(f"\nlearn: exit {first.returncode} in {wall:.1f} s, {sent} request(s) in the "
          f"server log ({statuses.count(500)} rejected for their form)\n"
          f"{first.stdout[-1500:]}{first.stderr[-1500:]}")
    # every answered request is in the cache, once
    assert len(list((settings.parent / "cache").glob("??/*.json"))) == statuses.count(200)
    if first.returncode == 0:
        usage = json.loads((tmp_path / "run" / "report.json").read_text())["llm_usage"]
        total = usage["total"]
        assert total["http_requests"] == sent and total["token_counts"] == "server"
    # the same run again, from the cache alone: not one request reaches the server
    again = _run(["learn", str(demos), "--out", str(tmp_path / "replayed"), "--backend", "llm"],
                 settings, POPDDL_LLM_REPLAY_ONLY="1")
    assert len(served.posts()) - before == sent
    assert again.returncode == first.returncode, again.stderr
    if first.returncode == 0:
        assert (tmp_path / "replayed" / "domain.pddl").read_text() == \
            (tmp_path / "run" / "domain.pddl").read_text()
        usage = json.loads((tmp_path / "replayed" / "report.json").read_text())["llm_usage"]
        assert usage["total"]["http_requests"] == 0
        assert usage["total"]["cache_hits"] == usage["total"]["calls"] > 0
    else:
        assert _codes(again.stderr) == _codes(first.stderr)


def test_one_schema_constrained_answer_per_stage_schema(served, settings):
    """Every answer schema goes out as json_object + schema, the server turns each into a
    grammar (HTTP 200, not a 500), and every answer the model finished validates; answers cut
    at the token limit are counted, not failed (a 135M model's lists run long)."""
    from popddl.llm.client import StructuredAnswerError, parse_structured

    config = load_config(settings).model_copy(update={"cache_dir": None,
                                                      "max_tokens": SCHEMA_MAX_TOKENS})
    client = LLMClient(config)
    before = len(served.posts())
    rows, finished = [], 0
    for stage, schema, question in _schema_questions():
        started = time.monotonic()
        answer = client.complete(stage, [system_message("Answer with one short JSON object."),
                                         user_message(question)],
                                 schema=schema.model_json_schema())
        outcome = answer.finish_reason
        if answer.finish_reason == "stop":
            try:
                assert isinstance(parse_structured(answer.text, schema), schema)
            except StructuredAnswerError as exc:
                pytest.fail(f"{schema.__name__}: a finished answer that does not validate "
                            f"({exc}): {answer.text!r}")
            finished += 1
            outcome = "valid"
        rows.append(f"{schema.__name__:<22}{outcome:<8}{answer.output_tokens:>4} tokens "
                    f"{time.monotonic() - started:6.1f} s")
    print("\n" + "\n".join(rows))
    statuses = served.posts()[before:]
    assert statuses == [500] + [200] * len(rows)  # one rejection, then every schema taken
    assert finished >= 1, rows
    summary = client.accounting.summary()
    assert summary["total"]["token_counts"] == "server"
    assert summary["total"]["retries"] == 0 and summary["total"]["format_fallbacks"] == 1
    assert client.response_mode == "json_object_schema"


def _codes(stderr: str) -> list[str]:
    return re.findall(r"error\[(M\d{3})\]", stderr)


def _assert_clean_outcome(done: subprocess.CompletedProcess, run: Path, settings: Path) -> None:
    """A domain that passes `popddl check`, or a located M error naming the stage."""
    assert "Traceback" not in done.stderr, done.stderr
    if done.returncode == 0:
        checked = _run(["check", str(run / "domain.pddl")], settings)
        assert checked.returncode == 0, checked.stdout + checked.stderr
        return
    assert done.returncode == 1, done.stderr
    codes = _codes(done.stderr)
    assert codes and all(c.startswith("M") for c in codes), done.stderr
    assert re.search(r"stage '?\w+", done.stderr), done.stderr
    assert not (run / "domain.pddl").exists()
