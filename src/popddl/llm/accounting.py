"""What the LLM/VLM calls of a run cost, per stage.

``calls`` counts answers a stage received (from the server or the cache); the token counts
are those the server reported when the answer was first produced, so a run replayed from the
cache still reports what it would cost (the ``sent_*`` fields count only what this run
actually sent). Token counts are the server's ``usage`` where it reports one; where it does
not, the client estimates them (four characters per token) and ``token_counts`` says so:
``server``, ``estimated`` or ``mixed``. Cost-equivalent tokens follow the paper's table:
``N_eq = N_out + N_in / 6`` (the GPT-5.4 input/output price ratio).
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from popddl.util.io import atomic_write_json

INPUT_PRICE_RATIO = 6.0


def cost_equivalent(input_tokens: int, output_tokens: int) -> float:
    return output_tokens + input_tokens / INPUT_PRICE_RATIO


@dataclass
class StageUsage:
    calls: int = 0
    cache_hits: int = 0
    http_requests: int = 0  # including retried attempts
    retries: int = 0
    # requests the server rejected for their response_format; the next form went out at once
    format_fallbacks: int = 0
    repairs: int = 0  # extra turns spent fixing invalid structured answers
    failures: int = 0  # calls that ended in an M error
    input_tokens: int = 0
    output_tokens: int = 0
    sent_input_tokens: int = 0
    sent_output_tokens: int = 0
    calls_without_usage: int = 0  # answers whose server reported no usage (tokens estimated)
    call_seconds: float = 0.0  # summed over calls; exceeds wall time when calls overlap
    first_start: float | None = None
    last_end: float | None = None

    def to_json(self) -> dict[str, Any]:
        wall = 0.0 if self.first_start is None else self.last_end - self.first_start
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        del data["first_start"], data["last_end"]
        data["token_counts"] = token_source(self.calls, self.calls_without_usage)
        data["call_seconds"] = round(self.call_seconds, 3)
        data["wall_seconds"] = round(wall, 3)
        data["cost_equivalent_tokens"] = round(
            cost_equivalent(self.input_tokens, self.output_tokens), 3
        )
        data["sent_cost_equivalent_tokens"] = round(
            cost_equivalent(self.sent_input_tokens, self.sent_output_tokens), 3
        )
        return data


def token_source(calls: int, estimated: int) -> str:
    """Where the token counts of ``calls`` answers come from, ``estimated`` of them guessed."""
    if calls == 0:
        return "none"
    if estimated == 0:
        return "server"
    return "estimated" if estimated >= calls else "mixed"


_COUNTERS = ("calls", "cache_hits", "http_requests", "retries", "format_fallbacks", "repairs",
             "failures",
             "input_tokens", "output_tokens", "sent_input_tokens", "sent_output_tokens",
             "calls_without_usage")


class Accounting:
    """Thread-safe per-stage counters; :meth:`summary` is the learning report's section."""

    def __init__(self, clock=time.monotonic):
        self._clock = clock
        self._lock = threading.Lock()
        self._stages: dict[str, StageUsage] = {}

    def now(self) -> float:
        return self._clock()

    def record(self, stage: str, *, started: float, ended: float | None = None, **counts: int) -> None:
        """Add one call's counts (any of the :class:`StageUsage` counters) to ``stage``."""
        unknown = set(counts) - set(_COUNTERS)
        if unknown:
            raise TypeError(f"unknown usage counters {sorted(unknown)}")
        ended = self._clock() if ended is None else ended
        with self._lock:
            usage = self._stages.setdefault(stage, StageUsage())
            for name, value in counts.items():
                setattr(usage, name, getattr(usage, name) + int(value))
            usage.call_seconds += ended - started
            usage.first_start = started if usage.first_start is None else min(usage.first_start, started)
            usage.last_end = ended if usage.last_end is None else max(usage.last_end, ended)

    def stage(self, name: str) -> StageUsage:
        with self._lock:
            return self._stages.setdefault(name, StageUsage())

    def summary(self) -> dict[str, Any]:
        with self._lock:
            stages = {name: usage.to_json() for name, usage in self._stages.items()}
        total = {name: sum(s[name] for s in stages.values()) for name in _COUNTERS}
        total["token_counts"] = token_source(total["calls"], total["calls_without_usage"])
        total["call_seconds"] = round(sum(s["call_seconds"] for s in stages.values()), 3)
        starts = [u.first_start for u in self._stages.values() if u.first_start is not None]
        ends = [u.last_end for u in self._stages.values() if u.last_end is not None]
        total["wall_seconds"] = round(max(ends) - min(starts), 3) if starts else 0.0
        total["cost_equivalent_tokens"] = round(
            cost_equivalent(total["input_tokens"], total["output_tokens"]), 3
        )
        total["sent_cost_equivalent_tokens"] = round(
            cost_equivalent(total["sent_input_tokens"], total["sent_output_tokens"]), 3
        )
        return {"stages": stages, "total": total, "input_price_ratio": INPUT_PRICE_RATIO}

    def write(self, path: str | os.PathLike) -> Path:
        return atomic_write_json(path, self.summary())
