"""Chat messages in the OpenAI format, with images as content parts."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from popddl.llm.images import Image


def system_message(text: str) -> dict[str, Any]:
    return {"role": "system", "content": text}


def user_message(text: str, images: Iterable[Image] = (), *, detail: str = "auto") -> dict[str, Any]:
    """A user turn; with images, the text comes first, then one part per image in order."""
    images = list(images)
    if not images:
        return {"role": "user", "content": text}
    parts: list[dict[str, Any]] = [{"type": "text", "text": text}]
    parts.extend(image.part(detail) for image in images)
    return {"role": "user", "content": parts}


def assistant_message(text: str) -> dict[str, Any]:
    return {"role": "assistant", "content": text}


def last_user_text(messages: list[dict[str, Any]]) -> str:
    """The text of the last user turn (image parts left out)."""
    for message in reversed(messages):
        if message.get("role") != "user":
            continue
        content = message.get("content")
        if isinstance(content, str):
            return content
        if isinstance(content, list):
            return "\n".join(p.get("text", "") for p in content if p.get("type") == "text")
    return ""
