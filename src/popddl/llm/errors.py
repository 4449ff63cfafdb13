"""The ``M`` diagnostic codes of the LLM/VLM layer, in one place so docs and tests agree.

Configuration:
    M001  configuration value invalid or missing (no API key for a hosted endpoint, ...)
    M002  configuration file unreadable or not valid TOML/JSON
Requests:
    M010  request failed after all retries (timeout, connection error, 429, 5xx)
    M011  request rejected by the server (4xx other than 429: bad key, unknown model, ...)
    M012  the server's answer is not a chat completion (no choices, no message)
    M013  nothing listens at a loopback endpoint (connection refused; not retried)
    M014  ``popddl llm serve``: the ``local-llm`` extra is missing, or the server did not start
    M020  the model refused (``refusal`` field, or finish reason ``content_filter``)
    M030  structured answer still invalid after the repair budget
Cache:
    M040  replay-only mode and the request is not in the cache
    M041  cache entry unreadable or for another request
    M042  cache entry cannot be written (directory not writable, disk full, ...)
Images, video and frame manifests:
    M050  video file missing
    M051  video file unreadable or without a video stream
    M052  requested time span outside the video, or a step without a span
    M053  frame manifest invalid
    M054  image file missing or of an unsupported type
    M055  output file (sampled frames, manifest) cannot be written
    M056  an episode named by a saved stage cannot be read again (a resumed run)
Prompts:
    M060  prompt file not found
    M061  prompt template variable missing or unused
Baselines:
    M070  an LLM method needs an endpoint and none is configured
    M071  the LLM-written POMDP program failed while planning
    M072  a goal condition cannot be read
    M073  the sandbox stopped an LLM-written program (a refused operation or a limit)
    M074  the sandbox for LLM-written programs cannot start
"""

from __future__ import annotations

from popddl.diagnostics import PopddlError, error

CODES: dict[str, str] = {
    "M001": "configuration value invalid or missing",
    "M002": "configuration file unreadable or malformed",
    "M010": "request failed after all retries",
    "M011": "request rejected by the server",
    "M012": "malformed chat completion from the server",
    "M013": "nothing listening at a loopback endpoint",
    "M014": "local model server unavailable",
    "M020": "the model refused to answer",
    "M030": "structured answer invalid after the repair budget",
    "M040": "cache miss in replay-only mode",
    "M041": "cache entry unreadable",
    "M042": "cache entry cannot be written",
    "M050": "video file missing",
    "M051": "video file unreadable",
    "M052": "time span outside the video",
    "M053": "frame manifest invalid",
    "M054": "image file missing or unsupported",
    "M055": "output file cannot be written",
    "M056": "episode unreadable for a later LLM stage",
    "M060": "prompt file not found",
    "M061": "prompt template variable missing or unused",
    "M070": "no LLM endpoint for an LLM method",
    "M071": "LLM-written POMDP program failed",
    "M072": "goal condition unreadable",
    "M073": "LLM-written program stopped by the sandbox",
    "M074": "sandbox cannot start",
}


def llm_error(code: str, message: str, **where) -> PopddlError:
    """Like :func:`popddl.diagnostics.error`, but only for the codes listed above, and with
    secrets redacted (:mod:`popddl.llm.redact`) from every text field."""
    if code not in CODES:
        raise ValueError(f"unknown LLM diagnostic code {code}")
    from popddl.llm.redact import redact, redact_fields  # server text may quote the key

    return error(code, redact(message), **redact_fields(where))


def line_col(text: str, offset: int) -> tuple[int, int]:
    """1-based line and column of a character offset in ``text``."""
    line = text.count("\n", 0, offset) + 1
    start = text.rfind("\n", 0, offset) + 1
    return line, offset - start + 1
