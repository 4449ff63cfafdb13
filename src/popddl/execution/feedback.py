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
class Questions:
    """What makes sense to ask after an action: whether it succeeded (not for a sensing
    action or the final report, which cannot fail in the model), and which literals were
    seen (only when the model has observation rules for the action)."""

    success: bool = True
    observations: bool = True
    observables: set[str] | None = None


@dataclass(frozen=True)
class Answer:
    success: bool | None  # None: not asked (the action cannot fail in the model)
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


def check_answer(
    data, observables: set[str] | None, source: str, need_success: bool = True
) -> Answer:
    """Validate one feedback entry; raise PopddlError saying what is wrong. ``success`` may
    be left out when it was not asked (``need_success=False``)."""

    def bad(message, expected=None, found=None):
        return PopddlError(
            Diagnostic("error", "R030", message, file=source, expected=expected, found=found)
        )

    if not isinstance(data, dict) or (need_success and "success" not in data):
        raise bad(
            "feedback entry is malformed",
            '{"success": true|false, "observations": [...]}',
            _short(repr(data)),
        )
    if "success" in data and not isinstance(data["success"], bool):
        raise bad("'success' must be true or false", "true or false", _short(repr(data["success"])))
    extra = set(data) - {"success", "observations"}
    if extra:
        raise bad(
            "unexpected keys in feedback entry",
            '"success" and "observations"',
            ", ".join(sorted(extra)),
        )
    obs = data.get("observations", [])
    if not isinstance(obs, list):
        raise bad("'observations' must be a list of literals", "a list", _short(repr(obs)))
    lits = []
    for item in obs:
        if not isinstance(item, str):
            raise bad(
                "an observation must be a literal string",
                '"obs_in(blue_block,green_drawer)"',
                _short(repr(item)),
            )
        try:
            positive, key = parse_literal(item)
        except ValueError:
            raise bad(
                "cannot read observed literal", "pred(arg1,arg2) or not pred(...)", _short(repr(item))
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
    return Answer(data.get("success"), tuple(lits), source)


def _short(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


MAX_SCRIPT_BYTES = 64 * 1024 * 1024
MAX_NESTING = 64  # an entry is 3 levels deep; anything far deeper is not a feedback script


def _nesting_depth(text: str) -> int:
    """How deeply ``[``/``{`` nest outside strings (a linear scan: no recursion)."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _script_error(path: str, message: str, **where) -> PopddlError:
    return PopddlError(Diagnostic("error", "R031", message, file=path, **where))


def read_script(path: str | Path) -> list:
    """The entries of a feedback script, or a located R031 error (never a traceback)."""
    name = str(path)
    p = Path(path)
    if not p.exists():
        raise _script_error(name, "feedback script not found")
    if p.is_dir():
        raise _script_error(name, "feedback script is a folder",
                            expected="a feedback.json file", found="a folder")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise _script_error(name, f"cannot read the feedback script: {exc.strerror or exc}") from None
    if len(raw) > MAX_SCRIPT_BYTES:
        raise _script_error(name, "feedback script is too large",
                            expected=f"at most {MAX_SCRIPT_BYTES} bytes", found=f"{len(raw)} bytes")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        before = raw[: exc.start]
        line = before.count(b"\n") + 1
        column = len(before[before.rfind(b"\n") + 1 :].decode("utf-8", errors="replace")) + 1
        raise _script_error(name, "feedback script is not UTF-8 text", line=line, column=column,
                            expected="UTF-8 JSON", found=f"byte 0x{raw[exc.start]:02X}") from None
    depth = _nesting_depth(text) if text.count("[") + text.count("{") > MAX_NESTING else 0
    if depth > MAX_NESTING:
        raise _script_error(name, "feedback script is nested too deeply",
                            expected=f"a list of entries (at most {MAX_NESTING} levels)",
                            found=f"{depth} levels")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _script_error(name, f"feedback script is not valid JSON: {exc.msg}",
                            line=exc.lineno, column=exc.colno) from None
    except (RecursionError, ValueError) as exc:  # e.g. an integer of more than 4300 digits
        raise _script_error(name, f"feedback script cannot be read: {exc}") from None
    if not isinstance(data, list):
        raise _script_error(name, "feedback script must be a list of entries",
                            expected='[{"success": ..., "observations": [...]}, ...]',
                            found=type(data).__name__)
    return data


class ScriptFeedback:
    """Answers from a ``feedback.json`` list, in order."""

    def __init__(self, path: str | Path):
        self.path = str(path)
        self.entries = read_script(path)
        self.position = 0

    def next(self, action: str, questions: Questions | None = None) -> tuple[object, str]:
        if self.position >= len(self.entries):
            raise FeedbackExhausted()
        entry = self.entries[self.position]
        self.position += 1
        return entry, f"{self.path} > entry {self.position}"


YES = {"y": True, "yes": True, "n": False, "no": False}


def split_literals(text: str) -> list[str]:
    """``"a(x,y), not b(z); c()"`` -> three literals (commas inside parentheses kept)."""
    return [s.strip() for s in re.split(r"[;]|,(?![^()]*\))", text) if s.strip()]


class ConsoleFeedback:
    """Asks the operator, one question at a time, each answer checked at once: ``y``/``n``
    for success (only for actions that can fail), then the observed literals separated by
    commas or ``;`` (only for actions with observation rules), asked again until valid."""

    def __init__(self, ask: Callable[[str], str] = input, say: Callable[[str], None] = print):
        self.ask = ask
        self.say = say

    def _ask(self, prompt: str) -> str:
        while True:
            try:
                return self.ask(prompt)
            except UnicodeDecodeError:
                self.say("  could not read that answer (not UTF-8 text); please type it again")

    def next(self, action: str, questions: Questions | None = None) -> tuple[object, str]:
        q = questions or Questions()
        entry: dict = {}
        try:
            if q.success:
                while True:
                    ok = self._ask(f"Did '{action}' succeed? [y/n] ").strip().lower()
                    if ok in YES:
                        entry["success"] = YES[ok]
                        break
                    self.say(f"  please answer y or n (got {ok!r})")
            if q.observations:
                while True:
                    items = split_literals(self._ask(
                        "Observed literals (e.g. obs_in(blue_block,green_drawer), "
                        "not obs_x(a)); empty for none: "))
                    try:
                        check_answer({"success": True, "observations": items}, q.observables,
                                     "console")
                    except PopddlError as exc:
                        for d in exc.diagnostics:
                            self.say(d.format() + "\n    type the literals again")
                        continue
                    entry["observations"] = items
                    break
        except EOFError:
            raise FeedbackExhausted() from None
        return entry, "console"


def ask_until_valid(
    source,
    action: str,
    observables: set[str] | None,
    report: Callable[[str], None],
    questions: Questions | None = None,
) -> Answer:
    """Ask ``source`` until it gives a valid answer; each bad one is reported, never raised."""
    q = questions or Questions(observables=observables)
    while True:
        data, where = source.next(action, q)
        try:
            return check_answer(data, observables, where, need_success=q.success)
        except PopddlError as exc:
            for d in exc.diagnostics:
                report(d.format() + "\n    the step is asked again")


def iter_script(path) -> Iterator[object]:
    yield from ScriptFeedback(path).entries
