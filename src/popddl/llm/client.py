"""The OpenAI-compatible chat client every LLM/VLM stage goes through.

One call, :meth:`LLMClient.complete`, is one question: it is looked up in the cache, else
sent (at most ``max_concurrency`` requests in flight, bounded retries with exponential
backoff on timeouts, connection errors, 429 and 5xx; a refused connection to a loopback
address is not retried), and its answer is cached and counted, with the server's own token
counts where it reports them.
:meth:`LLMClient.ask` adds structured answers: the pydantic schema goes out in the first of
the :data:`FORMS` the server accepts, the JSON object is pulled out of the answer text,
validated, and on failure the validation problems are shown to the model for at most
``repair_attempts`` more turns before an M030 error.

Structured-output negotiation: a request the server rejects for its ``response_format`` (a
400 or 422 naming it, or a 500 whose message names it) is sent again at once in the next
form, never retried as a transient fault. The form that worked is remembered per base URL in
the cache directory (``endpoints.json``), so later runs start with it.

Errors are :class:`popddl.diagnostics.PopddlError` with the codes in :mod:`popddl.llm.errors`.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import math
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
from popddl.llm.cache import CachedAnswer, ResponseCache, endpoint_label, request_key
from popddl.llm.config import LLMConfig, Role, load_config
from popddl.llm.errors import llm_error
from popddl.llm.images import hashed_messages, image_count
from popddl.llm.messages import assistant_message, user_message
from popddl.llm.prompts import render
from popddl.llm.redact import redact, register_secret

__all__ = [
    "FORMS",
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
# The ways to send an answer schema, tried in this order (see _payload):
#   json_schema         response_format {"type": "json_schema", "json_schema": {...}} (OpenAI,
#                       vLLM, Ollama >= 0.5, recent llama.cpp servers)
#   json_object_schema  response_format {"type": "json_object", "schema": {...}} (llama-cpp-
#                       python's server, llama.cpp's llama-server): a grammar from the schema
#   json_object         response_format {"type": "json_object"}, the schema in the prompt
#   text                no response_format, the schema in the prompt
FORMS: tuple[str, ...] = ("json_schema", "json_object_schema", "json_object", "text")
_NEXT_FORM = {FORMS[i]: FORMS[i + 1] for i in range(len(FORMS) - 1)}
# what a rejection must name to count as one of the request's response_format
_FORMAT_REJECTION = re.compile(r"response_format|json_schema|json_object|schema|grammar", re.I)
# a rough four characters per token, for servers that report no usage
_CHARS_PER_TOKEN = 4


@dataclass(frozen=True, slots=True)
class Answer:
    """One answer: its text and where it came from."""

    text: str
    finish_reason: str | None
    key: str
    from_cache: bool
    input_tokens: int
    output_tokens: int
    # the server reported no usage: the token counts are the client's estimate
    usage_estimated: bool = False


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
        # the form schemas are sent in now: the configured start of the ladder, or the later
        # form this server accepted last time (remembered in the cache directory)
        self._mode_lock = threading.Lock()
        self._remembered = None
        if self.cache is not None:
            self._remembered = self.cache.structured_form(self.config.base_url)
        self._mode = _later_form(self.config.response_format, self._remembered)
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
        """How schemas are sent now: one of :data:`FORMS` (negotiated down if the server
        rejected the earlier ones)."""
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
                    calls_without_usage=int(cached.usage_estimated), **extra,
                )
                return Answer(cached.text, cached.finish_reason, key, True,
                              cached.input_tokens, cached.output_tokens, cached.usage_estimated)
            if self.cache.replay_only:
                self.accounting.record(stage, started=started, failures=1)
                raise self.cache.miss(stage, key)
        counts = {"http_requests": 0, "retries": 0, "format_fallbacks": 0}
        try:
            completion, sent = self._send(stage, model, messages, schema, params, counts)
            answer = self._read(stage, key, completion, sent)
        except PopddlError:
            self.accounting.record(stage, started=started, failures=1, **counts)
            raise
        self.accounting.record(
            stage, started=started, calls=1, **counts, **extra,
            input_tokens=answer.input_tokens, output_tokens=answer.output_tokens,
            sent_input_tokens=answer.input_tokens, sent_output_tokens=answer.output_tokens,
            calls_without_usage=int(answer.usage_estimated),
        )
        if self.cache is not None:
            self.cache.put(key, stage, canonical, CachedAnswer(
                answer.text, answer.finish_reason, answer.input_tokens, answer.output_tokens,
                getattr(completion, "model", None), answer.usage_estimated,
            ))
            if schema is not None:
                self._remember_form(sent["form"])
        return answer

    def _remember_form(self, form: str) -> None:
        """Note in the cache that this endpoint accepted schemas sent as ``form``."""
        with self._mode_lock:
            if form == self._remembered or self.cache is None:
                return
            self._remembered = form
        self.cache.remember_structured_form(self.config.base_url, form)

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

    def _payload(self, model, messages, schema, params, form) -> dict[str, Any]:
        payload: dict[str, Any] = {"model": model, "messages": messages}
        payload.update({k: v for k, v in params.items() if v is not None})
        if self._completion_tokens and "max_tokens" in payload:
            payload["max_completion_tokens"] = payload.pop("max_tokens")
        if schema is None:
            return payload
        if form == "json_schema":
            payload["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": _schema_name(schema), "schema": schema, "strict": False},
            }
            return payload
        if form == "json_object_schema":
            # the server turns the schema into a grammar: the answer keeps to it, so the
            # prompt need not repeat it (small local models have small contexts)
            payload["response_format"] = {"type": "json_object", "schema": schema}
            return payload
        if form == "json_object":
            payload["response_format"] = {"type": "json_object"}
        payload["messages"] = _append_to_last_user(
            messages, render("structured_suffix", schema=json.dumps(schema, indent=1))
        )
        return payload

    def _fall_back(self, sent_form: str, why: str) -> None:
        """The server rejected ``sent_form``: move on to the next form (once, even when
        several requests in flight were rejected for the same form)."""
        with self._mode_lock:
            if FORMS.index(self._mode) > FORMS.index(sent_form):
                return  # another request already moved past it
            self._mode = _NEXT_FORM[sent_form]
        log.warning("%s rejected response_format %s (%s); sending schemas as %s from now on",
                    endpoint_label(self.config.base_url), sent_form, why[:120], self._mode)

    def _send(self, stage, model, messages, schema, params, counts):
        import openai

        client = self._client()
        attempt = 0
        last = ""
        while True:
            form = self._mode if schema is not None else "none"
            payload = self._payload(model, messages, schema, params, form)
            try:
                counts["http_requests"] += 1
                with self._semaphore:
                    log.debug("stage %s: POST chat/completions model=%s images=%d attempt=%d "
                              "form=%s", stage, model, image_count(messages), attempt + 1, form)
                    completion = client.chat.completions.create(**payload)
                return completion, {"form": form, "messages": payload["messages"],
                                    "schema": schema}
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
                if _refused(exc) and _is_loopback(self.config.base_url):
                    # nothing listens on this machine: waiting will not start a server
                    raise llm_error(
                        "M013", f"stage {stage!r}: nothing is listening at "
                        f"{self.config.base_url} (connection refused, not retried)",
                        breadcrumb=self._where(stage),
                        expected="a running OpenAI-compatible server at base_url (start the "
                        "packaged one with `popddl llm serve`, or set POPDDL_LLM_BASE_URL)",
                        found="connection refused",
                    ) from None
                failure = _Retryable(f"connection error: {exc.__cause__ or exc}")
            except openai.APIStatusError as exc:
                status = exc.status_code
                text = _error_text(exc)
                if form in _NEXT_FORM and _rejects_format(status, text):
                    # the server cannot take this way of sending the schema: the next one
                    # goes out at once (this is not a transient fault, waiting won't help)
                    counts["format_fallbacks"] += 1
                    self._fall_back(form, f"HTTP {status}: {text}")
                    continue
                if status == 429 or status >= 500:
                    failure = _Retryable(f"HTTP {status}: {text}", _retry_after(exc))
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
            log.warning("stage %s: %s; retry %d of %d in %.2f s", stage, last, attempt + 1,
                        self.config.max_retries, delay)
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

    def _read(self, stage: str, key: str, completion, sent: dict[str, Any]) -> Answer:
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
            input_tokens=_token_count(usage, sent, message.content)[0],
            output_tokens=_token_count(usage, sent, message.content)[1],
            usage_estimated=_usage_missing(usage),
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
    if finish_reason == "length" and _outer_object_unfinished(text):
        # the object was cut off: an inner {...} that happens to parse is not the answer,
        # and judging it against the schema would only confuse the repair turn
        raise StructuredAnswerError(
            "the answer was cut off at the token limit before its JSON object ended; "
            "answer more briefly")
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

def _outer_object_unfinished(text: str) -> bool:
    """Whether the first ``{`` of the answer opens an object that never closes."""
    text = _THINK.sub("", text)
    start = text.find("{")
    if start < 0:
        return False
    try:
        json.JSONDecoder().raw_decode(text, start)
    except json.JSONDecodeError:
        return True
    return False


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


def _later_form(a: str, b: str | None) -> str:
    if b not in FORMS:
        return a
    return a if FORMS.index(a) >= FORMS.index(b) else b


def _rejects_format(status: int, text: str) -> bool:
    """Whether an error reply rejects the request's way of sending the schema: a 400/422,
    or a 500 (llama-cpp-python's server reports its validation errors so), naming it."""
    return (status in (400, 422) or status >= 500) and bool(_FORMAT_REJECTION.search(text))


def _refused(exc: BaseException) -> bool:
    seen = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        if isinstance(current, ConnectionRefusedError):
            return True
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return False


def _is_loopback(base_url: str | None) -> bool:
    if not base_url:
        return False
    from urllib.parse import urlsplit

    host = (urlsplit(base_url).hostname or "").strip("[]")
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _usage_missing(usage) -> bool:
    return getattr(usage, "prompt_tokens", None) is None or \
        getattr(usage, "completion_tokens", None) is None


def _token_count(usage, sent: dict[str, Any], text: str | None) -> tuple[int, int]:
    """Input and output tokens: the server's ``usage``, else the estimate."""
    if not _usage_missing(usage):
        return int(usage.prompt_tokens), int(usage.completion_tokens)
    return _estimate_tokens(sent["messages"], sent["schema"], text or "")


def _estimate_tokens(messages, schema, text: str) -> tuple[int, int]:
    """Input and output tokens at four characters per token: the request's messages (image
    data replaced by hashes, so images count as a few tokens only) and schema, the answer."""
    sent = json.dumps(hashed_messages(list(messages)), ensure_ascii=False)
    if schema is not None:
        sent += json.dumps(schema, ensure_ascii=False)
    return (max(1, math.ceil(len(sent) / _CHARS_PER_TOKEN)),
            math.ceil(len(text) / _CHARS_PER_TOKEN))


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
