"""Secrets in server text: redacted before they are printed, logged or cached."""

from __future__ import annotations

import logging

import pytest

from popddl.diagnostics import PopddlError
from popddl.llm.redact import MARK, redact, register_secret
from popddl.llm.testing import Reply

from .conftest import TEST_KEY


def test_redact_removes_keys_tokens_and_url_credentials(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "env-secret-0123456789abcdef")
    register_secret("my-own-configured-key-42")
    text = ("key my-own-configured-key-42, env env-secret-0123456789abcdef, masked "
            "my-o********y-42, header Authorization: Bearer abc.def-ghi_jkl, openai "
            "sk-proj-AbC123xyz789, pair api_key=hunter2hunter2, url https://bob:pw1234@host/v1")
    clean = redact(text)
    for secret in ("my-own-configured-key-42", "env-secret-0123456789abcdef", "my-o****",
                   "abc.def-ghi_jkl", "sk-proj-AbC123xyz789", "hunter2hunter2", "bob:pw1234"):
        assert secret not in clean, (secret, clean)
    assert clean.count(MARK) >= 7
    assert "https://[redacted]@host/v1" in clean
    assert redact("plain text about sky-blue boxes and tokens") == \
        "plain text about sky-blue boxes and tokens"
    assert redact(None) is None
    answer = '{"token": "abcdefgh", "url": "http://a:bcdefg@h"} Bearer abcdefghij sk-abcdefgh1'
    assert redact(answer, pairs=False) == \
        '{"token": "abcdefgh", "url": "http://a:bcdefg@h"} Bearer [redacted] [redacted]'


def test_a_401_quoting_the_key_is_redacted_in_the_diagnostic(server, make_client):
    server.enqueue(Reply.error(401, f"Incorrect API key provided: {TEST_KEY}. Header was "
                                    f"'Bearer {TEST_KEY}'"))
    client = make_client()
    with pytest.raises(PopddlError) as exc:
        client.complete("stage", [{"role": "user", "content": "hi"}])
    d = exc.value.diagnostics[0]
    assert d.code == "M011"
    shown = d.format() + repr(d)
    assert TEST_KEY not in shown and MARK in d.found


def test_retried_errors_quoting_the_key_are_redacted_in_the_log(server, make_client, caplog):
    server.enqueue(Reply.error(500, f"upstream rejected sk-{TEST_KEY[3:]}"),
                   Reply.text("fine"))
    with caplog.at_level(logging.INFO, logger="popddl.llm"):
        answer = make_client().complete("stage", [{"role": "user", "content": "hi"}])
    assert answer.text == "fine"
    logged = "\n".join(r.getMessage() for r in caplog.records)
    assert "HTTP 500" in logged and MARK in logged and TEST_KEY[3:] not in logged


def test_an_answer_echoing_the_key_is_cached_without_it(server, make_client, tmp_path):
    server.enqueue(Reply.text(f"your key is {TEST_KEY}, and Bearer {TEST_KEY}"))
    client = make_client(cache_dir=tmp_path / "cache")
    answer = client.complete("stage", [{"role": "user", "content": "echo"}])
    assert TEST_KEY not in answer.text and answer.text.startswith(f"your key is {MARK}")
    files = [p for p in (tmp_path / "cache").rglob("*") if p.is_file()]
    assert files and all(TEST_KEY not in p.read_text(errors="replace") for p in files)
