"""Feedback from a real robot, as the authors' terminal runtime takes it.

After each proposed action the operator reports whether it succeeded and which observable
literals were seen. A script gives the same answers in the authors' ``feedback.json`` form,
a list of ``{"success": true, "observations": ["obs_in(blue_block,green_drawer)", ...]}``
(one entry per step, consumed in order; a literal may be negated as
``"not obs_in(...)"``, ``"(not (obs_in ...))"`` or ``"!obs_in(...)"``).

Bad feedback never crashes a run: an unknown literal or a malformed entry produces a clear
message and the step is asked again (the console asks the operator; a script moves on to
its next entry, which answers the same step). A script that runs out ends the run cleanly.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.problems.scene import fact_key, parse_fact


@dataclass(frozen=True)
class Answer:
    success: bool
    observations: tuple[tuple[bool, str], ...]  # (positive?, canonical literal "pred(a,b)")
    source: str


class FeedbackExhausted(Exception):
    """The script has no more entries."""


def parse_literal(text: str) -> tuple[bool, str]:
    """``"not obs_in(a,b)"`` -> ``(False, "obs_in(a,b)")``; raises ValueError."""
    t = text.strip()
    positive = True
    m = re.fullmatch(r"\(\s*not\s+(\(.*\))\s*\)", t, flags=re.S)
    if m:
        positive, t = False, m.group(1)
    elif t.lower().startswith("not "):
        positive, t = False, t[4:]
    elif t.startswith("!") or t.startswith("~"):
        positive, t = False, t[1:]
    return positive, fact_key(*parse_fact(t))


def check_answer(data, observables: set[str] | None, source: str) -> Answer:
    """Validate one feedback entry; raise PopddlError saying what is wrong."""

    def bad(message, expected=None, found=None):
        return PopddlError(
            Diagnostic("error", "R030", message, file=source, expected=expected, found=found)
        )

    if not isinstance(data, dict) or "success" not in data:
        raise bad(
            "feedback entry is malformed",
            '{"success": true|false, "observations": [...]}',
            repr(data),
        )
    if not isinstance(data["success"], bool):
        raise bad("'success' must be true or false", "true or false", repr(data["success"]))
    extra = set(data) - {"success", "observations"}
    if extra:
        raise bad(
            "unexpected keys in feedback entry",
            '"success" and "observations"',
            ", ".join(sorted(extra)),
        )
    obs = data.get("observations", [])
    if not isinstance(obs, list):
        raise bad("'observations' must be a list of literals", "a list", repr(obs))
    lits = []
    for item in obs:
        if not isinstance(item, str):
            raise bad(
                "an observation must be a literal string",
                '"obs_in(blue_block,green_drawer)"',
                repr(item),
            )
        try:
            positive, key = parse_literal(item)
        except ValueError:
            raise bad(
                "cannot read observed literal", "pred(arg1,arg2) or not pred(...)", repr(item)
            ) from None
        if observables is not None and key not in observables:
            near = sorted(observables)
            shown = ", ".join(near[:12]) + (" ..." if len(near) > 12 else "")
            raise bad(
                f"unknown observable literal '{key}'",
                f"one of {shown}" if near else "no observations here",
                item,
            )
        lits.append((positive, key))
    return Answer(data["success"], tuple(lits), source)


class ScriptFeedback:
    """Answers from a ``feedback.json`` list, in order."""

    def __init__(self, path: str | Path):
        self.path = str(path)
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise PopddlError(
                Diagnostic("error", "R031", "feedback script not found", file=self.path)
            ) from None
        except json.JSONDecodeError as exc:
            raise PopddlError(
                Diagnostic(
                    "error",
                    "R031",
                    f"feedback script is not valid JSON: {exc.msg}",
                    file=self.path,
                    line=exc.lineno,
                    column=exc.colno,
                )
            ) from None
        if not isinstance(data, list):
            raise PopddlError(
                Diagnostic(
                    "error",
                    "R031",
                    "feedback script must be a list of entries",
                    file=self.path,
                    expected='[{"success": ..., "observations": [...]}, ...]',
                    found=type(data).__name__,
                )
            )
        self.entries = data
        self.position = 0

    def next(self, action: str) -> tuple[object, str]:
        if self.position >= len(self.entries):
            raise FeedbackExhausted()
        entry = self.entries[self.position]
        self.position += 1
        return entry, f"{self.path} > entry {self.position}"


class ConsoleFeedback:
    """Asks the operator: ``y``/``n`` for success, then literals separated by commas or ``;``."""

    def __init__(self, ask: Callable[[str], str] = input, say: Callable[[str], None] = print):
        self.ask = ask
        self.say = say

    def next(self, action: str) -> tuple[object, str]:
        try:
            ok = self.ask(f"Did '{action}' succeed? [y/n] ").strip().lower()
            obs = self.ask(
                "Observed literals (e.g. obs_in(blue_block,green_drawer), not obs_x(a)); empty for none: "
            )
        except EOFError:
            raise FeedbackExhausted() from None
        success = {"y": True, "yes": True, "n": False, "no": False}.get(ok, ok)
        items = [s.strip() for s in re.split(r"[;]|,(?![^()]*\))", obs) if s.strip()]
        return {"success": success, "observations": items}, "console"


def ask_until_valid(
    source, action: str, observables: set[str] | None, report: Callable[[str], None]
) -> Answer:
    """Ask ``source`` until it gives a valid answer; each bad one is reported, never raised."""
    while True:
        data, where = source.next(action)
        try:
            return check_answer(data, observables, where)
        except PopddlError as exc:
            for d in exc.diagnostics:
                report(d.format() + "\n    the step is asked again")


def iter_script(path) -> Iterator[object]:
    yield from ScriptFeedback(path).entries
