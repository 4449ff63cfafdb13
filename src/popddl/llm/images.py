"""Images as chat content parts: bytes with a media type, sent as base64 data URLs.

The cache never stores the base64 text: :func:`hashed_messages` replaces every data URL by
the SHA-256 of its bytes, which is also what the cache key is computed from.
"""

from __future__ import annotations

import base64
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from popddl.llm.errors import llm_error

_MAGIC = ((b"\xff\xd8\xff", "image/jpeg"), (b"\x89PNG\r\n\x1a\n", "image/png"),
          (b"GIF8", "image/gif"))


@dataclass(frozen=True, slots=True)
class Image:
    """One image to show a VLM. ``label`` (e.g. ``"episode3 step 2 head t=12.5s"``) is for
    error messages and logs only; it is not sent and not part of the cache key."""

    data: bytes
    media_type: str
    label: str = ""

    @classmethod
    def from_file(cls, path: str | os.PathLike, *, label: str | None = None) -> Image:
        path = Path(path)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise llm_error(
                "M054", f"cannot read image file: {exc.strerror}", file=str(path)
            ) from None
        media = sniff_media_type(data)
        if media is None:
            # judged by the bytes, not the suffix: a renamed file would confuse the server
            raise llm_error(
                "M054", "not an image file popddl can send", file=str(path),
                expected="JPEG, PNG, GIF or WebP bytes", found=repr(data[:8]),
            )
        return cls(data, media, label or str(path))

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    def data_url(self) -> str:
        return f"data:{self.media_type};base64,{base64.b64encode(self.data).decode('ascii')}"

    def part(self, detail: str = "auto") -> dict[str, Any]:
        """The OpenAI ``image_url`` content part."""
        return {"type": "image_url", "image_url": {"url": self.data_url(), "detail": detail}}


def sniff_media_type(data: bytes) -> str | None:
    for magic, media in _MAGIC:
        if data.startswith(magic):
            return media
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    return None


def _hash_data_url(url: str) -> str:
    head, _, payload = url.partition(",")
    digest = hashlib.sha256(base64.b64decode(payload)).hexdigest()
    return f"{head.split(';')[0]};sha256:{digest}"


def hashed_messages(messages: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """A copy of ``messages`` with every data URL replaced by ``data:<type>;sha256:<hex>``."""
    out = []
    for message in messages:
        content = message.get("content")
        if isinstance(content, list):
            parts = []
            for part in content:
                if part.get("type") == "image_url":
                    url = part["image_url"]["url"]
                    if url.startswith("data:"):
                        url = _hash_data_url(url)
                    part = {**part, "image_url": {**part["image_url"], "url": url}}
                parts.append(part)
            message = {**message, "content": parts}
        out.append(message)
    return out


def image_count(messages: list[dict[str, Any]]) -> int:
    return sum(
        1
        for m in messages
        if isinstance(m.get("content"), list)
        for p in m["content"]
        if p.get("type") == "image_url"
    )
