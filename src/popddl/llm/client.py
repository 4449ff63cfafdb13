"""The OpenAI-compatible chat client every LLM/VLM stage goes through.

One call, :meth:`LLMClient.complete`, is one question: it is looked up in the cache, else
sent (at most ``max_concurrency`` requests in flight, bounded retries with exponential
backoff on timeouts, connection errors, 429 and 5xx), and its answer is cached and counted.
:meth:`LLMClient.ask` adds structured answers: the pydantic schema is sent as
``response_format`` when the server takes it (else stated in the prompt), the JSON object is
pulled out of the answer text, validated, and on failure the validation problems are shown to
the model for at most ``repair_attempts`` more turns before an M030 error.

Errors are :class:`popddl.diagnostics.PopddlError` with the codes in :mod:`popddl.llm.errors`.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel, ValidationError

from popddl.diagnostics import PopddlError
from popddl.llm.accounting import Accounting
from popddl.llm.cache import CachedAnswer, ResponseCache, request_key
from popddl.llm.config import LLMConfig, Role, load_config
from popddl.llm.errors import llm_error
from popddl.llm.images import image_count
from popddl.llm.messages import assistant_message, user_message
from popddl.llm.prompts import render
from popddl.llm.redact import redact, register_secret

__all__ = [
    "Answer",
    "LLMClient",
    "LLMConfig",
    "StructuredAnswerError",
    "extract_json",
    "load_config",
    "parse_structured",
]

log = logging.getLogger("popddl.llm")

T = TypeVar("T", bound=BaseModel)
R = TypeVar("R")

# Used only for local servers that ignore the key; hosted endpoints need a real one.
_NO_KEY = "no-key"
_DOWNGRADE = {"json_schema": "json_object", "json_object": "text"}


@dataclass(frozen=True, slots=True)
class Answer:
    """One answer: its text and where it came from."""

    text: str
    finish_reason: str | None
    key: str
    from_cache: bool
    input_tokens: int
    output_tokens: int


class StructuredAnswerError(ValueError):
    """An answer that holds no usable JSON object; the message is what the model is shown."""


class _Retryable(Exception):
    def __init__(self, description: str, retry_after: float | None = None):
        super().__init__(description)
        self.retry_after = retry_after


class LLMClient:
    """A configured endpoint with its cache, accounting and request policy.

    ``rng`` supplies the backoff jitter (``None``: no jitter, delays exactly
    ``backoff_base_sec * 2**attempt``). ``sleep`` is injectable so callers can run the
    retry policy without waiting.
    """

    def __init__(
        self,
        config: LLMConfig | None = None,
        *,
        cache: ResponseCache | None = None,
        accounting: Accounting | None = None,
        rng: np.random.Generator | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ):
        self.config = config if config is not None else load_config()
        register_secret(self.config.key_value())  # never printed, logged or cached
        if cache is None and self.config.cache_dir is not None:
            cache = ResponseCache(self.config.cache_dir, replay_only=self.config.replay_only)
        if self.config.replay_only and cache is None:
            raise llm_error(
                "M001", "replay-only mode needs a cache to replay from",
                expected="cache_dir (or POPDDL_LLM_CACHE_DIR) set", found="no cache directory",
            )
        self.cache = cache
        self.accounting = accounting if accounting is not None else Accounting()
        self._rng = rng
        self._rng_lock = threading.Lock()
        self._sleep = sleep
        self._semaphore = threading.BoundedSemaphore(self.config.max_concurrency)
        self._mode = self.config.response_format
        self._completion_tokens = False  # send max_tokens as max_completion_tokens
        self._openai = None
        self._openai_lock = threading.Lock()
        self._key_locks: dict[str, threading.Lock] = {}
        self._key_locks_guard = threading.Lock()

    def __repr__(self) -> str:
        c = self.config
        return (
            f"LLMClient(base_url={c.base_url!r}, text_model={c.text_model!r}, "
            f"vision_model={c.vision_model!r}, cache={self.cache!r})"
        )

    @property
    def response_mode(self) -> str:
        """How schemas are sent now (``json_schema`` may have been downgraded)."""
        return self._mode

    # ------------------------------------------------------------------ structured answers

    def ask(
        self,
        stage: str,
        messages: Sequence[dict[str, Any]],
        schema: type[T],
        *,
        role: Role = "text",
        check: Callable[[T], Sequence[str]] | None = None,
    ) -> T:
        """The answer to ``messages`` as an instance of ``schema``, repaired if need be.

        ``check`` adds the caller's own rules (names must exist, arities match, ...): it
        returns problems in words, and a non-empty list is repaired like a schema error."""
        json_schema = schema.model_json_schema()
        convo = list(messages)
        problems = ""
        turns: list[Answer] = []
        for turn in range(self.config.repair_attempts + 1):
            answer = self.complete(stage, convo, role=role, schema=json_schema, repair=turn > 0)
            turns.append(answer)
            try:
                value = parse_structured(answer.text, schema, finish_reason=answer.finish_reason)
                found = list(check(value)) if check is not None else []
                if not found:
                    return value
                more = f"; and {len(found) - 8} more" if len(found) > 8 else ""
                raise StructuredAnswerError("; ".join(found[:8]) + more)
            except StructuredAnswerError as exc:
                problems = str(exc)
                log.info("stage %s: answer %s unusable (%s)", stage, answer.key[:12], problems)
            convo = [
                *convo,
                assistant_message(answer.text),
                user_message(render("repair", problems=problems,
                                    schema=json.dumps(json_schema, indent=1))),
            ]
        self.accounting.record(stage, started=self.accounting.now(), failures=1)
        raise llm_error(
            "M030",
            f"stage {stage!r}: no valid {schema.__name__} after "
            f"{len(turns)} answer(s) ({self.config.repair_attempts} repair turn(s))",
            breadcrumb=(f"stage {stage}",),
            expected=f"a JSON object matching {schema.__name__}",
            found=problems,
            extra={"stage": stage, "keys": [a.key for a in turns]},
        )

    def ask_text(self, stage: str, messages: Sequence[dict[str, Any]], *, role: Role = "text") -> str:
        return self.complete(stage, messages, role=role).text

    def map(self, fn: Callable[[Any], R], items: Iterable[Any]) -> list[R]:
        """``[fn(x) for x in items]`` on ``max_concurrency`` threads, in order. Every item runs;
        the diagnostics of all failed items are raised together."""
        items = list(items)
        with ThreadPoolExecutor(max_workers=self.config.max_concurrency) as pool:
            futures = [pool.submit(fn, item) for item in items]
        results: list[R] = []
        diagnostics = []
        for future in futures:
            exc = future.exception()
            if isinstance(exc, PopddlError):
                diagnostics.extend(exc.diagnostics)
            elif exc is not None:
                raise exc
            else:
                results.append(future.result())
        if diagnostics:
            raise PopddlError(diagnostics)
        return results

    # ------------------------------------------------------------------ one question

    def complete(
        self,
        stage: str,
        messages: Sequence[dict[str, Any]],
        *,
        role: Role = "text",
        schema: dict[str, Any] | None = None,
        repair: bool = False,
    ) -> Answer:
        """One answer to ``messages``: from the cache, else from the server (then cached)."""
        messages = list(messages)
        model = self.config.model_for(role)
        params = {
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
            "seed": self.config.seed,
        }
        key, canonical = request_key(model, messages, schema, params)
        if self.cache is None:
            return self._answer(stage, key, canonical, model, messages, schema, params, repair)
        # one request per key at a time: a twin question asked concurrently waits for the
        # first one's answer and then reads it from the cache instead of paying again
        with self._key_lock(key):
            return self._answer(stage, key, canonical, model, messages, schema, params, repair)

    def _key_lock(self, key: str) -> threading.Lock:
        with self._key_locks_guard:
            return self._key_locks.setdefault(key, threading.Lock())

    def _answer(self, stage, key, canonical, model, messages, schema, params, repair) -> Answer:
        started = self.accounting.now()
        extra = {"repairs": 1 if repair else 0}
        if self.cache is not None:
            cached = self.cache.get(key)
            if cached is not None:
                log.debug("stage %s: cache hit %s", stage, key[:12])
                self.accounting.record(
                    stage, started=started, calls=1, cache_hits=1,
                    input_tokens=cached.input_tokens, output_tokens=cached.output_tokens,
                    **extra,
                )
                return Answer(cached.text, cached.finish_reason, key, True,
                              cached.input_tokens, cached.output_tokens)
            if self.cache.replay_only:
                self.accounting.record(stage, started=started, failures=1)
                raise self.cache.miss(stage, key)
        counts = {"http_requests": 0, "retries": 0}
        try:
            completion = self._send(stage, model, messages, schema, params, counts)
            answer = self._read(stage, key, completion)
        except PopddlError:
            self.accounting.record(stage, started=started, failures=1, **counts)
            raise
        usage_known = getattr(completion, "usage", None) is not None
        self.accounting.record(
            stage, started=started, calls=1, **counts, **extra,
            input_tokens=answer.input_tokens, output_tokens=answer.output_tokens,
            sent_input_tokens=answer.input_tokens, sent_output_tokens=answer.output_tokens,
            calls_without_usage=0 if usage_known else 1,
        )
        if self.cache is not None:
            self.cache.put(key, stage, canonical, CachedAnswer(
                answer.text, answer.finish_reason, answer.input_tokens, answer.output_tokens,
                getattr(completion, "model", None),
            ))
        return answer

    # ------------------------------------------------------------------ HTTP

    def _client(self):
        with self._openai_lock:
            if self._openai is None:
                import openai

                key = self.config.key_value()
                if not key:
                    if self.config.base_url is None:
                        raise llm_error(
                            "M001", "no API key for the hosted OpenAI endpoint",
                            expected="POPDDL_LLM_API_KEY or OPENAI_API_KEY set, api_key in the "
                            "config file, or base_url pointing at a local server",
                            found="no key",
                        )
                    key = _NO_KEY
                # retries are ours (seeded, counted, with the documented policy), not the SDK's
                self._openai = openai.OpenAI(
                    api_key=key, base_url=self.config.base_url,
                    timeout=self.config.timeout_sec, max_retries=0,
                )
            return self._openai

    def _payload(self, model, messages, schema, params) -> dict[str, Any]:
        payload: dict[str, Any] = {"model": model, "messages": messages}
        payload.update({k: v for k, v in params.items() if v is not None})
        if self._completion_tokens and "max_tokens" in payload:
            payload["max_completion_tokens"] = payload.pop("max_tokens")
        if schema is None:
            return payload
        if self._mode == "json_schema":
            payload["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": _schema_name(schema), "schema": schema, "strict": False},
            }
            return payload
        if self._mode == "json_object":
            payload["response_format"] = {"type": "json_object"}
        payload["messages"] = _append_to_last_user(
            messages, render("structured_suffix", schema=json.dumps(schema, indent=1))
        )
        return payload

    def _send(self, stage, model, messages, schema, params, counts):
        import openai

        client = self._client()
        attempt = 0
        last = ""
        while True:
            payload = self._payload(model, messages, schema, params)
            try:
                counts["http_requests"] += 1
                with self._semaphore:
                    log.debug("stage %s: POST chat/completions model=%s images=%d attempt=%d",
                              stage, model, image_count(messages), attempt + 1)
                    return client.chat.completions.create(**payload)
            except (json.JSONDecodeError, openai.APIResponseValidationError) as exc:
                # a proxy or server bug, not a model mistake: repeating the request won't help
                raise llm_error(
                    "M012", f"stage {stage!r}: the server's reply is not a chat completion",
                    breadcrumb=self._where(stage), expected="a JSON chat completion body",
                    found=f"{type(exc).__name__}: {str(exc)[:200]}",
                ) from None
            except openai.APITimeoutError:
                failure = _Retryable(f"no answer within {self.config.timeout_sec:g} s (timeout)")
            except openai.APIConnectionError as exc:
                failure = _Retryable(f"connection error: {exc.__cause__ or exc}")
            except openai.APIStatusError as exc:
                status = exc.status_code
                if status == 429 or status >= 500:
                    failure = _Retryable(f"HTTP {status}: {_error_text(exc)}", _retry_after(exc))
                elif status in (400, 422) and schema is not None and self._mode in _DOWNGRADE \
                        and re.search(r"response_format|json_schema|json_object", _error_text(exc)):
                    # the server cannot take this way of sending the schema: use the next one
                    log.warning("server rejected response_format %s; falling back to %s",
                                self._mode, _DOWNGRADE[self._mode])
                    self._mode = _DOWNGRADE[self._mode]
                    continue
                elif status == 400 and params.get("max_tokens") is not None \
                        and not self._completion_tokens \
                        and "max_completion_tokens" in _error_text(exc):
                    # newer OpenAI models take the limit under its newer name only
                    self._completion_tokens = True
                    continue
                else:
                    text = _error_text(exc)
                    hint = ""
                    if "temperature" in text.lower():
                        hint = (" (this model may accept only its default temperature: set "
                                'temperature to "none" to send none)')
                    raise llm_error(
                        "M011", f"stage {stage!r}: the server rejected the request "
                        f"(HTTP {status}, not retried){hint}",
                        breadcrumb=self._where(stage),
                        expected="a chat completion", found=f"HTTP {status}: {text}",
                        extra={"status": status},
                    ) from None
            last = str(failure)
            if attempt >= self.config.max_retries:
                raise llm_error(
                    "M010", f"stage {stage!r}: request failed after {attempt + 1} attempt(s)",
                    breadcrumb=self._where(stage),
                    expected="a chat completion", found=last,
                )
            delay = self._backoff(attempt, failure.retry_after)
            log.info("stage %s: %s; retry %d in %.2f s", stage, last, attempt + 1, delay)
            counts["retries"] += 1
            self._sleep(delay)
            attempt += 1

    def _where(self, stage: str) -> tuple[str, ...]:
        return (f"endpoint {self.config.base_url or 'api.openai.com'}", f"stage {stage}")

    def _backoff(self, attempt: int, retry_after: float | None) -> float:
        c = self.config
        delay = min(c.backoff_max_sec, c.backoff_base_sec * 2.0**attempt)
        if self._rng is not None and c.backoff_jitter > 0:
            with self._rng_lock:
                delay *= 1.0 + c.backoff_jitter * float(self._rng.uniform(-1.0, 1.0))
        if retry_after is not None:
            delay = max(delay, min(retry_after, c.backoff_max_sec))
        return max(0.0, delay)

    def _read(self, stage: str, key: str, completion) -> Answer:
        choices = getattr(completion, "choices", None)
        if not choices or getattr(choices[0], "message", None) is None:
            raise llm_error(
                "M012", f"stage {stage!r}: the server's answer has no message",
                breadcrumb=self._where(stage),
                expected="choices[0].message", found=repr(completion)[:200],
            )
        choice = choices[0]
        message = choice.message
        refusal = getattr(message, "refusal", None)
        if refusal or choice.finish_reason == "content_filter":
            why = refusal or "finish reason content_filter"
            raise llm_error(
                "M020", f"stage {stage!r}: the model refused to answer",
                breadcrumb=(f"stage {stage}",), expected="an answer",
                found=f"refusal: {why}", extra={"stage": stage, "key": key},
            )
        usage = getattr(completion, "usage", None)
        return Answer(
            text=redact(message.content or "", pairs=False),
            finish_reason=choice.finish_reason,
            key=key,
            from_cache=False,
            input_tokens=int(getattr(usage, "prompt_tokens", 0) or 0),
            output_tokens=int(getattr(usage, "completion_tokens", 0) or 0),
        )


# ---------------------------------------------------------------------- answer parsing

_THINK = re.compile(r"<think>.*?</think>", re.S)
_FENCE = re.compile(r"```[A-Za-z0-9_-]*\s*\n(.*?)```", re.S)


def extract_json(text: str) -> dict[str, Any]:
    """The JSON object in an answer: the whole text, else a fenced block, else the first
    ``{...}`` that parses. Raises :class:`StructuredAnswerError` saying what was wrong."""
    text = _THINK.sub("", text).strip()
    if not text:
        raise StructuredAnswerError("the answer is empty")
    first_error: str | None = None
    candidates = [text, *(m[1] for m in _FENCE.finditer(text))]
    for candidate in candidates:
        try:
            value = json.loads(candidate)
        except json.JSONDecodeError as exc:
            first_error = first_error or f"invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
            continue
        if isinstance(value, dict):
            return value
        raise StructuredAnswerError(f"the answer is a JSON {type(value).__name__}, not an object")
    decoder = json.JSONDecoder()
    for match in re.finditer(r"\{", text):
        try:
            value, _ = decoder.raw_decode(text, match.start())
        except json.JSONDecodeError:
            continue
        if isinstance(value, dict):
            return value
    if "{" not in text:
        raise StructuredAnswerError("the answer holds no JSON object")
    raise StructuredAnswerError(first_error or "the answer holds no complete JSON object")


def parse_structured(text: str, schema: type[T], *, finish_reason: str | None = None) -> T:
    try:
        value = extract_json(text)
    except StructuredAnswerError as exc:
        if finish_reason == "length":
            raise StructuredAnswerError(f"{exc} (the answer was cut off at the token limit; "
                                        "answer more briefly)") from None
        raise
    try:
        return schema.model_validate(value)
    except ValidationError as exc:
        problems = []
        for err in exc.errors()[:8]:
            where = ".".join(str(p) for p in err["loc"]) or "(top level)"
            problems.append(f"at {where}: {err['msg']}")
        more = exc.error_count() - len(problems)
        if more > 0:
            problems.append(f"and {more} more")
        raise StructuredAnswerError("; ".join(problems)) from None


# ---------------------------------------------------------------------- helpers

def _schema_name(schema: dict[str, Any]) -> str:
    name = re.sub(r"[^A-Za-z0-9_-]", "_", str(schema.get("title", "answer")))
    return name[:64] or "answer"


def _append_to_last_user(messages: list[dict[str, Any]], text: str) -> list[dict[str, Any]]:
    out = list(messages)
    for i in range(len(out) - 1, -1, -1):
        if out[i].get("role") != "user":
            continue
        content = out[i]["content"]
        if isinstance(content, str):
            out[i] = {**out[i], "content": f"{content}\n\n{text}"}
        else:
            out[i] = {**out[i], "content": [*content, {"type": "text", "text": text}]}
        return out
    # no user turn to extend; strict chat templates still accept one trailing user turn
    return [*out, user_message(text)]


def _error_text(exc) -> str:
    body = getattr(exc, "body", None)
    if isinstance(body, dict):
        inner = body.get("error", body)
        if isinstance(inner, dict) and inner.get("message"):
            return str(inner["message"])[:300]
    return str(getattr(exc, "message", exc))[:300]


def _retry_after(exc) -> float | None:
    response = getattr(exc, "response", None)
    value = response.headers.get("retry-after") if response is not None else None
    try:
        return float(value) if value is not None else None
    except ValueError:
        return None
