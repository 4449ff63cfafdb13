from __future__ import annotations

import pytest

from popddl.llm.client import LLMClient
from popddl.llm.config import LLMConfig
from popddl.llm.testing import ReplayServer

TEST_KEY = "sk-popddl-test-7f3a9c1e5b"


@pytest.fixture
def server():
    with ReplayServer(api_key=TEST_KEY) as running:
        yield running


@pytest.fixture
def make_client(server, tmp_path):
    """A client on the replay server with short timeouts; backoff sleeps are recorded, not
    slept, so retry tests stay fast (timeouts themselves are real)."""
    sleeps: list[float] = []

    def make(**settings) -> LLMClient:
        options = {
            "base_url": server.base_url,
            "api_key": TEST_KEY,
            "timeout_sec": 2.0,
            "max_retries": 2,
            "backoff_base_sec": 0.5,
            "backoff_jitter": 0.0,
            "max_concurrency": 4,
            **settings,
        }
        rng = options.pop("rng", None)
        client = LLMClient(LLMConfig(**options), rng=rng, sleep=sleeps.append)
        client.sleeps = sleeps
        return client

    return make


def pytest_terminal_summary(terminalreporter):
    """Say why the real-server tests did not run (pytest -q lists no skip reasons)."""
    for report in terminalreporter.stats.get("skipped", []):
        if "test_local_server" in report.nodeid and isinstance(report.longrepr, tuple):
            terminalreporter.write_line(f"tests/llm/test_local_server.py skipped: "
                                        f"{report.longrepr[2]}")
            return


@pytest.fixture
def pick_up_changed_nothing():
    """:func:`script_a_pick_up_that_changed_nothing`, for the tests of this folder."""
    return script_a_pick_up_that_changed_nothing


def script_a_pick_up_that_changed_nothing(server, offline):
    """Make the replay server's VLM review say that the first step of a ``pick_up``
    operator in ``offline``'s learned run changed nothing (every effect fact of that step
    reported as unchanged), and every other step is consistent. Returns the step mode, the
    step's index in its episode and the effect facts that were denied."""
    from popddl.llm.testing import Reply

    ops = offline.artifacts["operators"]
    recon = {t.name: t for t in offline.artifacts["reconstruction"].episodes}
    grounding = offline.artifacts["grounding"]
    sm = next(sm for sm in ops.step_modes if sm.operator.startswith("pick_up"))
    ep = next(e for e in grounding.episodes if e.name == sm.episode)
    k = next(i for i, s in enumerate(ep.steps) if s.index == sm.step)
    effect = recon[sm.episode].effects[k]
    nothing = Reply.json({"consistent": False, "mismatches": [
        {"fact": g.fact, "part": "effect", "model_value": int(g.value),
         "observed_value": int(not g.value)} for g in effect]})
    marker = f"Its effect mode {sm.mode} is used in step {sm.step} of episode {sm.episode}:"
    server.on(marker, nothing, Reply.json({"consistent": True}))
    return sm, k, effect
