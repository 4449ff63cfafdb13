"""The on-disk answer cache: one JSON file per request, keyed by what determines the answer.

The key is the SHA-256 of a canonical JSON document holding the model, the messages (every
image replaced by the hash of its bytes), the answer schema and the sampling parameters
(temperature, max_tokens, seed). The stage name is not part of the key, so two stages asking
the very same question share one answer, and the way the schema is sent (``response_format``
or text fallback) is not either, so a rerun against a server that lacks JSON mode still hits.

Entries are written atomically (temporary file, then rename) to ``<dir>/<key[:2]>/<key>.json``;
an interrupted run leaves only whole entries, so rerunning resumes where it stopped.

Beside the entries, ``<dir>/endpoints.json`` remembers per base URL the structured-output
form the server accepted (see :mod:`popddl.llm.client`), so the next run starts with it
instead of asking again in forms the server rejects.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from popddl.llm.errors import llm_error
from popddl.llm.images import hashed_messages
from popddl.util.io import atomic_write_json

CACHE_FORMAT = 1
ENDPOINTS_FILE = "endpoints.json"
_ENDPOINTS_LOCK = threading.Lock()


def endpoint_label(base_url: str | None) -> str:
    """The name an endpoint is remembered under: its base URL without a trailing slash."""
    return (base_url or "https://api.openai.com/v1").rstrip("/")


def request_key(
    model: str,
    messages: list[dict[str, Any]],
    schema: dict[str, Any] | None,
    params: dict[str, Any],
) -> tuple[str, dict[str, Any]]:
    """The cache key and the canonical request it was computed from (images hashed)."""
    canonical = {
        "format": CACHE_FORMAT,
        "model": model,
        "messages": hashed_messages(messages),
        "schema": schema,
        "params": {k: v for k, v in sorted(params.items()) if v is not None},
    }
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest(), canonical


@dataclass(frozen=True, slots=True)
class CachedAnswer:
    text: str
    finish_reason: str | None
    input_tokens: int
    output_tokens: int
    model: str | None
    # the server reported no usage, so the token counts are the client's estimate
    usage_estimated: bool = False


class ResponseCache:
    """Answers on disk. With ``replay_only`` a miss is an error (M040) instead of a request."""

    def __init__(self, directory: str | os.PathLike, *, replay_only: bool = False):
        self.directory = Path(directory)
        self.replay_only = replay_only
        if self.directory.exists() and not self.directory.is_dir():
            raise llm_error("M042", "the cache directory is not a directory",
                            file=str(self.directory), expected="a directory (or a new path)",
                            found="a file")

    def __repr__(self) -> str:
        return f"ResponseCache({str(self.directory)!r}, replay_only={self.replay_only})"

    def path_for(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.json"

    def get(self, key: str) -> CachedAnswer | None:
        path = self.path_for(key)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise llm_error("M041", f"cannot read cache entry: {exc.strerror}", file=str(path)) from None
        try:
            entry = json.loads(text)
            if entry.get("key") != key:
                raise ValueError("entry holds another key")
            answer = entry["answer"]
            return CachedAnswer(
                text=str(answer["text"]),
                finish_reason=answer.get("finish_reason"),
                input_tokens=int(answer.get("input_tokens", 0)),
                output_tokens=int(answer.get("output_tokens", 0)),
                model=answer.get("model"),
                usage_estimated=bool(answer.get("usage_estimated", False)),
            )
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise llm_error(
                "M041", f"cache entry is damaged ({exc}); delete it to ask again",
                file=str(path), expected=f"a popddl cache entry for key {key}",
            ) from None

    def miss(self, stage: str, key: str) -> Exception:
        """The replay-only error for a request that is not cached."""
        return llm_error(
            "M040",
            f"replay-only mode: stage {stage!r} asked a question that is not in the cache",
            file=str(self.path_for(key)),
            breadcrumb=(f"stage {stage}",),
            expected=f"a cached answer with key {key}",
            found="no cache entry (run once without replay-only to record it)",
            extra={"stage": stage, "key": key},
        )

    def put(self, key: str, stage: str, request: dict[str, Any], answer: CachedAnswer) -> Path:
        entry = {
            "key": key,
            "stage": stage,
            "request": request,
            "answer": {
                "text": answer.text,
                "finish_reason": answer.finish_reason,
                "input_tokens": answer.input_tokens,
                "output_tokens": answer.output_tokens,
                "model": answer.model,
                "usage_estimated": answer.usage_estimated,
            },
        }
        try:
            return atomic_write_json(self.path_for(key), entry)
        except OSError as exc:
            raise llm_error(
                "M042", f"cannot write the cache entry: {exc.strerror or exc}",
                file=str(self.path_for(key)), breadcrumb=(f"stage {stage}",),
                expected="a writable cache directory",
            ) from None

    # ------------------------------------------------------------ endpoint knowledge

    @property
    def endpoints_path(self) -> Path:
        return self.directory / ENDPOINTS_FILE

    def _endpoints(self) -> dict[str, Any]:
        try:
            data = json.loads(self.endpoints_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError):
            return {}  # unreadable: forget it, the client negotiates again and rewrites it
        endpoints = data.get("endpoints") if isinstance(data, dict) else None
        return endpoints if isinstance(endpoints, dict) else {}

    def structured_form(self, base_url: str | None) -> str | None:
        """The structured-output form last accepted by the server at ``base_url``."""
        entry = self._endpoints().get(endpoint_label(base_url))
        form = entry.get("structured_output") if isinstance(entry, dict) else None
        return form if isinstance(form, str) else None

    def remember_structured_form(self, base_url: str | None, form: str) -> None:
        """Record that the server at ``base_url`` accepted answer schemas sent as ``form``."""
        with _ENDPOINTS_LOCK:
            endpoints = self._endpoints()
            label = endpoint_label(base_url)
            entry = endpoints.get(label) if isinstance(endpoints.get(label), dict) else {}
            if entry.get("structured_output") == form:
                return
            endpoints[label] = {**entry, "structured_output": form}
            try:
                atomic_write_json(self.endpoints_path, {"format": CACHE_FORMAT,
                                                        "endpoints": endpoints})
            except OSError as exc:
                raise llm_error(
                    "M042", f"cannot write the endpoint record: {exc.strerror or exc}",
                    file=str(self.endpoints_path), expected="a writable cache directory",
                ) from None

    def __len__(self) -> int:
        if not self.directory.is_dir():
            return 0
        return sum(1 for _ in self.directory.glob("??/*.json"))
