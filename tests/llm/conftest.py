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
