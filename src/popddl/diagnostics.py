"""Diagnostics shared by every part of popddl.

A diagnostic says where (file, line, column, and a breadcrumb such as
``action 'open' > precondition`` or ``episode3 > step 2``), what was expected and what was
found, under a stable code. Library code raises :class:`PopddlError` carrying one or more
diagnostics; the command line prints them and exits 1, never with a traceback.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Literal

Severity = Literal["error", "warning", "hint"]


@dataclass(frozen=True, slots=True)
class Diagnostic:
    severity: Severity
    code: str
    message: str
    file: str | None = None
    line: int | None = None
    column: int | None = None
    breadcrumb: tuple[str, ...] = ()
    expected: str | None = None
    found: str | None = None
    extra: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def is_error(self) -> bool:
        return self.severity == "error"

    def location(self) -> str:
        if self.file is None:
            return ""
        if self.line is None:
            return self.file
        if self.column is None:
            return f"{self.file}:{self.line}"
        return f"{self.file}:{self.line}:{self.column}"

    def format(self) -> str:
        """One human-readable line (plus detail lines) in the compiler style."""
        head = self.location()
        text = f"{head}: " if head else ""
        text += f"{self.severity}[{self.code}]: {self.message}"
        details = []
        if self.breadcrumb:
            details.append("in " + " > ".join(self.breadcrumb))
        if self.expected is not None:
            details.append(f"expected {self.expected}")
        if self.found is not None:
            details.append(f"found {self.found}")
        for d in details:
            text += f"\n    {d}"
        return text

    def to_json(self) -> dict:
        data = asdict(self)
        data["breadcrumb"] = list(self.breadcrumb)
        if not data["extra"]:
            del data["extra"]
        return data


class PopddlError(Exception):
    """An error in the user's input, described by diagnostics (at least one an error)."""

    def __init__(self, diagnostics: Diagnostic | Sequence[Diagnostic]):
        if isinstance(diagnostics, Diagnostic):
            diagnostics = [diagnostics]
        self.diagnostics: tuple[Diagnostic, ...] = tuple(diagnostics)
        super().__init__("\n".join(d.format() for d in self.diagnostics))


def error(code: str, message: str, **where) -> PopddlError:
    """Shorthand: ``raise error("D001", "episode has no steps", file=path)``."""
    return PopddlError(Diagnostic("error", code, message, **where))


def has_errors(diagnostics: Iterable[Diagnostic]) -> bool:
    return any(d.is_error for d in diagnostics)


def diagnostics_json(diagnostics: Iterable[Diagnostic]) -> str:
    return json.dumps([d.to_json() for d in diagnostics], indent=2)
