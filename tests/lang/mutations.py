"""Mutations of PDDL text for fuzzing: deleted, duplicated, swapped and replaced tokens,
truncation and odd bytes. Shared by ``test_fuzz.py`` (Hypothesis draws the operations) and
``benchmarks/fuzz_lang.py`` (a seeded numpy Generator draws them).

An operation is ``(kind, u, v, k)``: ``u`` and ``v`` in [0, 1) pick positions, ``k`` picks
a payload, so any source of numbers can drive it.
"""

from __future__ import annotations

import re

from popddl.diagnostics import PopddlError
from popddl.lang import check, parse_text, write
from popddl.lang.parser import parse_bytes

KINDS = ("delete", "duplicate", "swap", "replace", "truncate", "bytes")
_TOKENS = re.compile(r"\(|\)|;[^\n]*|[^\s()]+|\s+")
PAYLOAD_TOKENS = (
    "(", ")", "-", "?x", ":effect", ":init-belief", "1/0", "1e999", "-3/4", ".", "and",
    "probabilistic", "(joint 0.5", "(not", "oneof", "#", "\"", "|", "(:action", "?",
)
PAYLOAD_BYTES = (b"\x00", b"\xff", b"\xe9", b"\xc3\xa9", b"\r", b"\r\n", b"\t", b"\x1b",
                 b"\xef\xbb\xbf", b"\xf0\x9f\x90\x85", b"\\", b"\x7f")


def mutate(data: bytes, ops) -> bytes:
    text = data.decode("utf-8", errors="surrogateescape")
    for kind, u, v, k in ops:
        tokens = _TOKENS.findall(text) or [""]
        i = int(u * len(tokens)) % len(tokens)
        j = int(v * len(tokens)) % len(tokens)
        if kind == "delete":
            del tokens[i]
        elif kind == "duplicate":
            tokens.insert(i, tokens[i])
        elif kind == "swap":
            tokens[i], tokens[j] = tokens[j], tokens[i]
        elif kind == "replace":
            tokens[i] = PAYLOAD_TOKENS[k % len(PAYLOAD_TOKENS)]
        text = "".join(tokens)
        if kind == "truncate":
            text = text[: int(u * (len(text) + 1))]
        elif kind == "bytes":
            raw = text.encode("utf-8", errors="surrogateescape")
            at = int(u * (len(raw) + 1))
            raw = raw[:at] + PAYLOAD_BYTES[k % len(PAYLOAD_BYTES)] + raw[at:]
            text = raw.decode("utf-8", errors="surrogateescape")
    return text.encode("utf-8", errors="surrogateescape")


def outcome(data: bytes, dialect: str = "auto") -> str:
    """'ok' or 'diagnostic'; raises AssertionError for anything else (the fuzz failure)."""
    try:
        pf = parse_bytes(data, file="fuzz.pddl", dialect=dialect)
    except PopddlError as exc:
        assert exc.diagnostics, "PopddlError without diagnostics"
        for d in exc.diagnostics:
            assert d.line is not None and d.column is not None, d.format()
            assert d.line >= 1 and d.column >= 1, d.format()
        return "diagnostic"
    # what parses must write back to the same tree (mutants reach corners that the
    # hand-written round-trip cases do not)
    for defn in pf.definitions:
        back = parse_text(write(defn), dialect=defn.dialect).definitions
        assert back == (defn,), write(defn)
    # and check without crashing, every diagnostic located
    domains, problems = pf.domains, pf.problems
    if domains:
        for d in check(domains[0], problems[0] if problems else None):
            assert d.line is not None, d.format()
    return "ok"
