"""Secrets out of server text before it is printed, logged or cached.

:func:`redact` replaces the configured API key (every key a client was built with, and
``POPDDL_LLM_API_KEY`` / ``OPENAI_API_KEY`` from the environment), masked copies of it
(``sk-abcd****wxyz``, as OpenAI's 401 quotes a key), and anything shaped like a secret:
``Bearer <token>``, ``sk-``/``rk-``/``pk-`` style keys, ``api_key=...``/``token: ...``
pairs and ``user:password@`` in URLs. It is applied by :func:`popddl.llm.errors.llm_error`
to every LLM-layer diagnostic, by a filter on the ``popddl.llm`` logger to every log
record, and by the client to each answer's text before it is cached or returned.
"""

from __future__ import annotations

import logging
import os
import re
import threading

MARK = "[redacted]"
KEY_VARIABLES = ("POPDDL_LLM_API_KEY", "OPENAI_API_KEY")
_MIN = 8  # shorter "keys" (a local server's "no-key") are not secrets worth hiding

_registered: set[str] = set()
_lock = threading.Lock()

_PATTERNS = (
    (re.compile(r"(?i)\bBearer\s+[A-Za-z0-9._~+/=*-]{6,}"), "Bearer " + MARK),
    (re.compile(r"(?i)\b(authorization\s*[:=]\s*)\S+"), r"\g<1>" + MARK),
    (re.compile(r"\b(?:sk|rk|pk)[-_][A-Za-z0-9*._-]{6,}"), MARK),
    (re.compile(r"(?i)\b(api[_-]?key|access[_-]?token|token|secret|password)"
                r"(\"?'?\s*[:=]\s*\"?'?)([^\s\"',;&]{6,})"), r"\g<1>\g<2>" + MARK),
    (re.compile(r"(://)[^/\s:@]+:[^/\s@]+@"), r"\g<1>" + MARK + "@"),
)


def register_secret(value: str | None) -> None:
    """Redact ``value`` from now on (a client registers its configured key)."""
    if value and len(value) >= _MIN:
        with _lock:
            _registered.add(value)


def secrets() -> list[str]:
    """The literal secrets redacted now, longest first."""
    with _lock:
        found = set(_registered)
    found.update(v for v in (os.environ.get(n) for n in KEY_VARIABLES) if v and len(v) >= _MIN)
    return sorted(found, key=len, reverse=True)


def redact(text, *, pairs: bool = True):
    """``text`` without secrets (anything not a string comes back unchanged).
    ``pairs=False`` (a model's answer) leaves ``token: ...``-style pairs and URLs alone:
    only the known keys, their masked copies, bearer tokens and key-shaped words go."""
    if not isinstance(text, str) or not text:
        return text
    for secret in secrets():
        text = text.replace(secret, MARK)
        # a masked copy: the key's first characters, then stars (and maybe its last ones)
        masked = re.escape(secret[:4]) + r"[A-Za-z0-9._-]*\*{3,}[A-Za-z0-9*._-]*"
        text = re.sub(masked, MARK, text)
    for pattern, replacement in _PATTERNS if pairs else _PATTERNS[:1] + _PATTERNS[2:3]:
        text = pattern.sub(replacement, text)
    return text


def redact_fields(fields: dict) -> dict:
    """Strings in a diagnostic's fields (and in its tuples, lists and ``extra``) redacted."""
    def clean(value):
        if isinstance(value, str):
            return redact(value)
        if isinstance(value, (list, tuple)):
            return type(value)(clean(v) for v in value)
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        return value

    return {k: clean(v) for k, v in fields.items()}


class RedactingFilter(logging.Filter):
    """Redacts a log record's formatted message (its arguments are folded in)."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            message = record.getMessage()
        except (TypeError, ValueError):
            return True
        clean = redact(message)
        if clean != message:
            record.msg, record.args = clean, ()
        return True


def install_log_filter(name: str = "popddl.llm") -> None:
    logger = logging.getLogger(name)
    if not any(isinstance(f, RedactingFilter) for f in logger.filters):
        logger.addFilter(RedactingFilter())


install_log_filter()
