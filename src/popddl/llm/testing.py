"""A local OpenAI-compatible server that answers from recorded replies, for tests and demos.

It speaks real HTTP on 127.0.0.1 (an ephemeral port) from a background thread, so the client
under test goes through the whole ``openai``/HTTP stack. Each ``POST /v1/chat/completions`` is
answered, in this order, by

1. the next reply queued with :meth:`ReplayServer.enqueue` (fault sequences: 429, then OK);
2. the first rule added with :meth:`ReplayServer.on` whose text occurs in a user turn (each rule walks through its replies; the last one repeats);
3. a reply recorded under the request's :func:`replay_key` (``recordings``);
4. with :meth:`ReplayServer.from_cache`, the answer a popddl cache directory holds for the
   request (text, finish reason and the token counts first reported);
5. ``fallback``, else HTTP 404 with a message naming the key.

Replies can be answers (JSON or free text), refusals, ``content_filter`` stops, HTTP errors
(429 with ``Retry-After``, 500, 401, ...), malformed bodies, or any of these after a delay
(longer than the client's timeout to provoke one). The server counts requests and the
largest number it had in flight at once.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from popddl.llm.images import hashed_messages
from popddl.llm.messages import last_user_text


@dataclass(frozen=True)
class Reply:
    """One scripted server reply. Build with the class methods."""

    kind: str  # "answer" | "refusal" | "status" | "raw"
    content: str = ""  # the answer, refusal or error message
    finish_reason: str = "stop"
    status: int = 200
    headers: tuple[tuple[str, str], ...] = ()
    delay_sec: float = 0.0
    usage: tuple[int, int] | None = None  # (input, output); None: estimated
    send_usage: bool = True  # False: the completion has no usage (as some servers send)
    body: bytes = b""

    @classmethod
    def json(cls, value: Any, **kw) -> Reply:
        return cls("answer", content=json.dumps(value), **kw)

    @classmethod
    def text(cls, text: str, **kw) -> Reply:
        return cls("answer", content=text, **kw)

    @classmethod
    def refusal(cls, text: str = "I can't help with that.") -> Reply:
        return cls("refusal", content=text)

    @classmethod
    def content_filter(cls) -> Reply:
        return cls("answer", content="", finish_reason="content_filter")

    @classmethod
    def error(cls, status: int, message: str = "scripted error", *, retry_after: float | None = None) -> Reply:
        headers = (("Retry-After", f"{retry_after:g}"),) if retry_after is not None else ()
        return cls("status", content=message, status=status, headers=headers)

    @classmethod
    def raw(cls, body: bytes, status: int = 200) -> Reply:
        """A body that is not a chat completion (e.g. truncated JSON)."""
        return cls("raw", body=body, status=status)

    def after(self, seconds: float) -> Reply:
        """The same reply, sent only after ``seconds``."""
        return replace(self, delay_sec=seconds)


def replay_key(body: Mapping[str, Any]) -> str:
    """The key a recorded reply is filed under: model, messages (images hashed) and
    response_format of the request body."""
    canonical = {
        "model": body.get("model"),
        "messages": hashed_messages(list(body.get("messages", []))),
        "response_format": body.get("response_format"),
    }
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def cache_key(body: Mapping[str, Any]) -> str:
    """The popddl cache key of a request body sent in ``json_schema`` or ``json_object_schema``
    form (or schema-less): the same key :class:`popddl.llm.client.LLMClient` filed the
    answer under."""
    from popddl.llm.cache import request_key

    schema = None
    response_format = body.get("response_format") or {}
    if response_format.get("type") == "json_schema":
        schema = response_format.get("json_schema", {}).get("schema")
    elif response_format.get("type") == "json_object":
        schema = response_format.get("schema")
    params = {
        "temperature": body.get("temperature"),
        "max_tokens": body.get("max_tokens", body.get("max_completion_tokens")),
        "seed": body.get("seed"),
    }
    return request_key(str(body.get("model")), list(body.get("messages", [])), schema, params)[0]


@dataclass
class _Rule:
    contains: str
    replies: list[Reply]
    served: int = 0


@dataclass
class ReceivedRequest:
    body: dict[str, Any]
    headers: dict[str, str] = field(repr=False)
    key: str = ""

    @property
    def last_user_text(self) -> str:
        return last_user_text(self.body.get("messages", []))

    @property
    def user_text(self) -> str:
        """The text of every user turn, joined (image parts left out)."""
        return "\n".join(
            last_user_text([m]) for m in self.body.get("messages", []) if m.get("role") == "user"
        )


class ReplayServer:
    """``with ReplayServer() as server: LLMConfig(base_url=server.base_url, ...)``.

    With ``api_key`` set, requests whose bearer token differs get HTTP 401.
    """

    def __init__(
        self,
        recordings: Mapping[str, Reply] | None = None,
        *,
        fallback: Reply | None = None,
        api_key: str | None = None,
    ):
        self.recordings = dict(recordings or {})
        self.fallback = fallback
        self.api_key = api_key
        self.requests: list[ReceivedRequest] = []
        self._cache = None
        self.max_in_flight = 0
        self._in_flight = 0
        self._queue: deque[Reply] = deque()
        self._rules: list[_Rule] = []
        self._lock = threading.Lock()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    @classmethod
    def from_cache(cls, directory, **options) -> ReplayServer:
        """A server answering from a popddl cache directory: a recorded run, replayed over
        HTTP to any OpenAI client. Requests must send their schema as ``response_format``
        ``json_schema`` (or have none), since the text fallback changes the messages."""
        from popddl.llm.cache import ResponseCache

        server = cls(**options)
        server._cache = ResponseCache(directory)
        return server

    # ---------------------------------------------------------------- scripting
    def enqueue(self, *replies: Reply) -> ReplayServer:
        with self._lock:
            self._queue.extend(replies)
        return self

    def on(self, contains: str, *replies: Reply) -> ReplayServer:
        if not replies:
            raise ValueError("a rule needs at least one reply")
        with self._lock:
            self._rules.append(_Rule(contains, list(replies)))
        return self

    def record(self, key: str, reply: Reply) -> ReplayServer:
        with self._lock:
            self.recordings[key] = reply
        return self

    @property
    def request_count(self) -> int:
        with self._lock:
            return len(self.requests)

    # ---------------------------------------------------------------- lifecycle
    @property
    def base_url(self) -> str:
        if self._httpd is None:
            raise RuntimeError("ReplayServer is not running")
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> ReplayServer:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            # headers and body go out in separate writes; without this, Nagle's algorithm
            # and the client's delayed ACK add about 40 ms to every reply
            disable_nagle_algorithm = True

            def log_message(self, format, *args):  # keep test output quiet
                pass

            def do_POST(self):
                server._handle(self)

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._httpd.block_on_close = False
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="ReplayServer",
                                        kwargs={"poll_interval": 0.05}, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None

    def __enter__(self) -> ReplayServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- serving
    def _choose(self, request: ReceivedRequest) -> Reply | None:
        with self._lock:
            if self._queue:
                return self._queue.popleft()
            text = request.user_text
            for rule in self._rules:
                if rule.contains in text:
                    reply = rule.replies[min(rule.served, len(rule.replies) - 1)]
                    rule.served += 1
                    return reply
            if request.key in self.recordings:
                return self.recordings[request.key]
        if self._cache is not None:
            try:
                cached = self._cache.get(cache_key(request.body))
            except Exception as exc:  # a damaged entry: tell the client, keep serving
                return Reply.error(500, f"cache entry unreadable: {exc}")
            if cached is not None:
                return Reply.text(cached.text, finish_reason=cached.finish_reason or "stop",
                                  usage=(cached.input_tokens, cached.output_tokens))
        return self.fallback

    def _handle(self, handler: BaseHTTPRequestHandler) -> None:
        length = int(handler.headers.get("Content-Length", 0))
        raw = handler.rfile.read(length)
        if not handler.path.rstrip("/").endswith("/chat/completions"):
            return _send(handler, 404, {"error": {"message": f"no route {handler.path}"}})
        try:
            body = json.loads(raw)
        except json.JSONDecodeError:
            return _send(handler, 400, {"error": {"message": "request body is not JSON"}})
        request = ReceivedRequest(body, {k.lower(): v for k, v in handler.headers.items()},
                                  replay_key(body))
        with self._lock:
            self.requests.append(request)
            self._in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self._in_flight)
        try:
            if self.api_key is not None and \
                    handler.headers.get("Authorization") != f"Bearer {self.api_key}":
                return _send(handler, 401, {"error": {"message": "Incorrect API key provided"}})
            reply = self._choose(request)
            if reply is None:
                return _send(handler, 404, {"error": {
                    "message": f"no recorded answer for request key {request.key}"}})
            if reply.delay_sec:
                time.sleep(reply.delay_sec)
            self._reply(handler, body, reply)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up (timeout) before the reply was ready
        finally:
            with self._lock:
                self._in_flight -= 1

    def _reply(self, handler, body, reply: Reply) -> None:
        if reply.kind == "raw":
            return _send_bytes(handler, reply.status, reply.body, "application/json")
        if reply.kind == "status":
            return _send(handler, reply.status, {"error": {"message": reply.content, "type": "scripted"}},
                         reply.headers)
        prompt_chars = len(json.dumps(hashed_messages(body.get("messages", []))))
        # a rough four characters per token, like the usual rule of thumb
        usage = reply.usage or (max(1, prompt_chars // 4), max(1, len(reply.content) // 4))
        message: dict[str, Any] = {"role": "assistant", "content": reply.content, "refusal": None}
        if reply.kind == "refusal":
            message = {"role": "assistant", "content": None, "refusal": reply.content}
        with self._lock:
            n = len(self.requests)
        completion = {
            "id": f"chatcmpl-replay-{n}",
            "object": "chat.completion",
            "created": 0,
            "model": body.get("model", "replay"),
            "choices": [{"index": 0, "message": message, "finish_reason": reply.finish_reason,
                         "logprobs": None}],
            "usage": {"prompt_tokens": usage[0], "completion_tokens": usage[1],
                      "total_tokens": usage[0] + usage[1]},
        }
        if not reply.send_usage:
            del completion["usage"]
        _send(handler, 200, completion, reply.headers)


def _send(handler, status: int, payload: dict, headers=()) -> None:
    _send_bytes(handler, status, json.dumps(payload).encode("utf-8"), "application/json", headers)


def _send_bytes(handler, status: int, data: bytes, content_type: str, headers=()) -> None:
    handler.send_response(status)
    handler.send_header("Content-Type", content_type)
    handler.send_header("Content-Length", str(len(data)))
    for name, value in headers:
        handler.send_header(name, value)
    handler.end_headers()
    handler.wfile.write(data)
    handler.wfile.flush()
