"""Load demonstration datasets strictly, with located errors.

``load_dataset(dir)`` reads every episode folder (``<dir>/<episode>/annotations.json``),
sorted naturally by name (``episode2`` before ``episode10``); ``load_episode(path)`` reads
one folder or file. Anything malformed raises :class:`popddl.diagnostics.PopddlError` with a
``D`` code, the file, the line and column where we can find them, and a breadcrumb naming
the episode and the step.

Codes: D001 unreadable or unparsable JSON; D002 schema violation (unknown field, wrong type,
missing field); D003 step indices not 0, 1, 2, ... in order; D004 step times out of order
or overlapping; D005 episode totals inconsistent with the steps or fps; D006 an episode
folder without ``annotations.json``; D007 not a dataset folder, or no episodes; D008
``episode_name`` differs from the folder name; D009 step 0 with an action, or a later step
without one; D010 a malformed ``visual_state`` fact, an object not in ``objects``, scene data without an
``objects`` map, or scene data missing on some steps; D011 (popddl demos generate) an output folder that is not a dataset; D012 an ``extra_info`` other than
``"failure"`` or null.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError

from popddl.dataset.schema import EpisodeRecord, StepRecord
from popddl.diagnostics import Diagnostic, PopddlError

ANNOTATIONS = "annotations.json"
TIME_TOLERANCE = 0.051  # seconds: the data are rounded to 0.1 s (10 fps)
FACT_KEY = re.compile(r"^([a-z][a-z0-9_\-]*)\(([a-z0-9_\-]+(?:,[a-z0-9_\-]+)*)?\)$")


@dataclass(frozen=True)
class Dataset:
    root: Path
    episodes: tuple[EpisodeRecord, ...]
    paths: tuple[Path, ...]

    def __len__(self) -> int:
        return len(self.episodes)

    def __iter__(self) -> Iterator[EpisodeRecord]:
        return iter(self.episodes)

    @property
    def num_steps(self) -> int:
        """Executed steps (step 0, the initial observation, is not counted)."""
        return sum(len(e.steps) - 1 for e in self.episodes)

    @property
    def num_failures(self) -> int:
        return sum(1 for e in self.episodes for s in e.steps if s.failed)

    def groups(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for e in self.episodes:
            key = e.task_group or "(none)"
            counts[key] = counts.get(key, 0) + 1
        return counts


def natural_key(name: str) -> tuple:
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name))


MAX_REPORTED = 50  # diagnostics shown for a dataset with many bad episodes


def load_dataset(root: str | Path) -> Dataset:
    """Every episode of ``root``; a :class:`PopddlError` with the diagnostics of every bad
    episode (not only the first, so one run shows what to repair)."""
    root = Path(root)
    if not root.is_dir():
        exists = root.exists()
        raise PopddlError(Diagnostic(
            "error", "D007", "dataset path is a file, not a folder" if exists
            else "dataset folder not found", file=str(root),
            expected="a folder of episode folders",
            found="a file" if exists else "no such folder"))
    folders = sorted(
        (p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")),
        key=lambda p: natural_key(p.name),
    )
    if not folders:
        raise PopddlError(Diagnostic("error", "D007", "no episode folders in the dataset",
                                     file=str(root), expected="<dir>/<episode>/annotations.json",
                                     found="no sub-folders"))
    episodes = []
    problems: list[Diagnostic] = []
    bad = 0
    for folder in folders:
        try:
            episodes.append(load_episode(folder))
        except PopddlError as exc:
            bad += 1
            problems.extend(exc.diagnostics)
    if problems:
        if len(problems) > MAX_REPORTED:
            rest = len(problems) - MAX_REPORTED
            problems = [*problems[:MAX_REPORTED], Diagnostic(
                "error", "D007", f"... and {rest} more diagnostics", file=str(root))]
        problems.append(Diagnostic("error", "D007", f"{bad} of {len(folders)} episodes are invalid",
                                   file=str(root), expected="every episode valid",
                                   found=f"{bad} invalid"))
        raise PopddlError(problems)
    return Dataset(root, tuple(episodes), tuple(f / ANNOTATIONS for f in folders))


def load_episode(path: str | Path) -> EpisodeRecord:
    path = Path(path)
    file = path / ANNOTATIONS if path.is_dir() else path
    folder = file.parent
    if not file.is_file():
        raise PopddlError(Diagnostic("error", "D006", f"episode folder has no {ANNOTATIONS}",
                                     file=str(file), breadcrumb=(folder.name,),
                                     expected=f"{ANNOTATIONS}, a file",
                                     found="a folder" if file.exists() else "no such file"))
    try:
        raw = file.read_bytes()
    except OSError as exc:
        raise PopddlError(Diagnostic("error", "D001", f"cannot read the file: {exc.strerror or exc}",
                                     file=str(file), breadcrumb=(folder.name,))) from None
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is not an error
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        before = raw[: exc.start]
        line = before.count(b"\n") + 1
        column = len(before[before.rfind(b"\n") + 1 :].decode("utf-8", errors="replace")) + 1
        raise PopddlError(Diagnostic("error", "D001", "file is not UTF-8 text", file=str(file),
                                     line=line, column=column, breadcrumb=(folder.name,),
                                     expected="UTF-8 JSON",
                                     found=f"byte 0x{raw[exc.start]:02X}")) from None
    try:
        data = json.loads(text)
    except RecursionError:  # the json module recurses per nesting level
        raise PopddlError(Diagnostic("error", "D001", "JSON nested too deeply to read",
                                     file=str(file), breadcrumb=(folder.name,),
                                     expected="an episode object (a few levels deep)",
                                     found="nesting beyond the reader's limit")) from None
    except json.JSONDecodeError as exc:
        raise PopddlError(Diagnostic("error", "D001", f"not valid JSON: {exc.msg}", file=str(file),
                                     line=exc.lineno, column=exc.colno,
                                     breadcrumb=(folder.name,), expected="a JSON object",
                                     found=_snippet(text, exc.pos))) from None
    except ValueError as exc:  # e.g. an integer literal of more than 4300 digits
        raise PopddlError(Diagnostic("error", "D001", f"cannot read the JSON: {exc}",
                                     file=str(file), breadcrumb=(folder.name,),
                                     expected="an episode object")) from None
    episode_label = data.get("episode_name", folder.name) if isinstance(data, dict) else folder.name
    step_spans = _LazySpans(text)  # scanning the text is slow: only done for an error
    try:
        record = EpisodeRecord.model_validate(data, strict=True)
    except ValidationError as exc:
        raise PopddlError([_schema_diagnostic(err, file, str(episode_label), data, step_spans)
                           for err in exc.errors()]) from None
    _check_episode(record, file, folder, step_spans)
    return record


MAX_FRAMES = 10**12  # a year of 30 fps video is 1e9 frames


def _short_int(n: int) -> str:
    text = str(n)
    return text if len(text) <= 20 else f"an integer of {len(text)} digits"


def _snippet(text: str, pos: int) -> str:
    piece = text[pos : pos + 20].split("\n")[0]
    return repr(piece) if piece else "end of file"


def _schema_diagnostic(err: dict, file: Path, episode: str, data, spans) -> Diagnostic:
    loc = tuple(err.get("loc", ()))
    crumb = [episode]
    line = column = None
    if len(loc) >= 2 and loc[0] == "steps" and isinstance(loc[1], int):
        index = loc[1]
        step_label = index
        steps = data.get("steps") if isinstance(data, dict) else None
        if isinstance(steps, list) and index < len(steps) and isinstance(steps[index], dict):
            step_label = steps[index].get("step_index", index)
        crumb.append(f"step {step_label}")
        if index < len(spans):
            line, column = spans[index]
        field_path = loc[2:]
    else:
        field_path = loc
    where = ".".join(str(x) for x in field_path) or "episode"
    kind = err.get("type", "")
    if not field_path and kind in ("model_type", "dict_type"):
        message = "the file must hold one JSON object, the episode"
        expected = '{"episode_name": ..., "steps": [...], ...}'
    elif kind == "extra_forbidden":
        message = f"unknown field {where!r}"
        expected = "only the fields of docs/data-format.md"
    elif kind == "missing":
        message = f"missing field {where!r}"
        expected = f"a value for {where!r}"
    else:
        message = f"field {where!r}: {err.get('msg', 'invalid value')}"
        expected = err.get("msg")
    found = repr(err.get("input")) if kind != "missing" else "nothing"
    if len(found) > 60:
        found = found[:57] + "..."
    return Diagnostic("error", "D002", message, file=str(file), line=line, column=column,
                      breadcrumb=tuple(crumb), expected=expected, found=found)


def _check_episode(record: EpisodeRecord, file: Path, folder: Path, spans) -> None:
    name = record.episode_name
    problems: list[Diagnostic] = []

    def at(i: int | None, code: str, message: str, expected: str, found: str) -> None:
        crumb = (name,) if i is None else (name, f"step {record.steps[i].step_index}")
        line, column = spans[i] if i is not None and i < len(spans) else (None, None)
        problems.append(Diagnostic("error", code, message, file=str(file), line=line,
                                   column=column, breadcrumb=crumb, expected=expected, found=found))

    if name != folder.name and folder.name != "":
        at(None, "D008", "episode_name differs from its folder", repr(folder.name), repr(name))
    if not record.steps:
        at(None, "D003", "episode has no steps", "step 0 (the initial observation) at least",
           "an empty list")
    for i, step in enumerate(record.steps):
        if step.step_index != i:
            missing = step.step_index > i
            at(i, "D003", "missing step" if missing else "step index out of order",
               f"step_index {i}", f"step_index {step.step_index}")
            break
    previous_end = None
    previous_index = None
    valid: set[str] = set()
    if record.steps and record.steps[0].step_index == 0:  # first, so errors come in file order
        problems.extend(_check_visual(record.steps[0], record, file, name, spans, 0, valid))
    for i, step in enumerate(record.steps):
        if step.step_index == 0:
            if step.action_text is not None:
                at(i, "D009", "step 0 is the initial observation and takes no action",
                   "action_text null", repr(step.action_text))
            continue
        if not step.action_text:
            at(i, "D009", "step without an action text", "a non-empty action_text",
               repr(step.action_text))
        if step.extra_info not in (None, "failure"):
            # any other label would silently count as a success
            at(i, "D012", "unknown extra_info label", '"failure" (a failed attempt) or null',
               repr(step.extra_info))
        start, end = step.start_time_sec, step.end_time_sec
        if start is None or end is None:
            at(i, "D004", "step without start or end time", "start_time_sec and end_time_sec",
               f"{start!r} .. {end!r}")
            continue
        if end < start:
            at(i, "D004", "step ends before it starts", "end_time_sec >= start_time_sec",
               f"{start} .. {end}")
        if previous_end is not None and start < previous_end - TIME_TOLERANCE:
            at(i, "D004", f"step overlaps step {previous_index}",
               f"start_time_sec >= {previous_end}", f"{start}")
        previous_end, previous_index = end, step.step_index
        problems.extend(_check_visual(step, record, file, name, spans, i, valid))
    if previous_end is not None and record.total_duration_sec + TIME_TOLERANCE < previous_end:
        at(None, "D005", "total_duration_sec is shorter than the steps",
           f">= {previous_end}", f"{record.total_duration_sec}")
    if record.total_frames is not None:
        frames = record.total_duration_sec * record.fps
        if not (0 <= record.total_frames <= MAX_FRAMES and math.isfinite(frames)):
            # a float cannot hold 10**400: compare as a range first, never convert
            at(None, "D005", "total_frames is out of range",
               f"0 to {MAX_FRAMES}, about total_duration_sec * fps",
               _short_int(record.total_frames))
        elif abs(record.total_frames - frames) > 1.0 + 1e-9:
            at(None, "D005", "total_frames does not match total_duration_sec * fps",
               f"about {frames:.0f}", f"{record.total_frames}")
    if record.has_scene_data:
        # scene data is all or nothing: a step without it would read as "nothing seen"
        if record.objects is None:
            at(None, "D010", "episode has visual states but no objects map",
               '"objects": {"pink_cup": "cup", ...}', "no objects")
        for i, step in enumerate(record.steps):
            if step.visual_state is None:
                at(i, "D010", "step without a visual_state in an episode with scene data",
                   "a visual_state on every step", "null")
    if problems:
        raise PopddlError(problems)


def _check_visual(step: StepRecord, record: EpisodeRecord, file: Path, name: str, spans, i,
                  valid: set | None = None):
    """D010 for malformed facts; ``valid`` remembers keys already accepted in this episode
    (every step repeats the same keys, and large datasets have many steps)."""
    if step.visual_state is None:
        return []
    out = []

    def bad(message: str, expected: str, key: str) -> None:
        line, column = spans[i] if i < len(spans) else (None, None)
        out.append(Diagnostic("error", "D010", message, file=str(file), line=line, column=column,
                              breadcrumb=(name, f"step {step.step_index}"), expected=expected,
                              found=repr(key)))

    for key in step.visual_state:
        if valid is not None and key in valid:
            continue
        m = FACT_KEY.match(key)
        if m is None:
            bad("malformed fact in visual_state", "pred(arg1,arg2) or pred()", key)
            continue
        unknown = [a for a in (m[2].split(",") if m[2] else ())
                   if record.objects is not None and a not in record.objects]
        for arg in unknown:
            bad(f"fact names an unknown object {arg!r}", "an object listed in 'objects'", key)
        if not unknown and valid is not None:
            valid.add(key)
    return out


class _LazySpans:
    """The steps' positions in the file, computed on first use."""

    def __init__(self, text: str):
        self._text = text
        self._spans: list[tuple[int, int]] | None = None

    def _get(self) -> list[tuple[int, int]]:
        if self._spans is None:
            self._spans = _step_positions(self._text)
        return self._spans

    def __len__(self) -> int:
        return len(self._get())

    def __getitem__(self, i: int) -> tuple[int, int]:
        return self._get()[i]


def _step_positions(text: str) -> list[tuple[int, int]]:
    """1-based (line, column) of each object in the top-level ``steps`` array, found with
    a small scanner (the json module keeps no positions)."""
    positions: list[tuple[int, int]] = []
    stack: list[str] = []  # "o" object, "a" array, "s" = the steps array
    line, col = 1, 0
    i, n = 0, len(text)
    last_key = None
    pending_key = None
    while i < n:
        ch = text[i]
        col += 1
        if ch == "\n":
            line, col = line + 1, 0
        elif ch == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            pending_key = text[i + 1 : j]
            col += j - i
            i = j
        elif ch == ":":
            last_key = pending_key
        elif ch == "{":
            if stack and stack[-1] == "s":
                positions.append((line, col))
            stack.append("o")
            last_key = None
        elif ch == "[":
            is_steps = len(stack) == 1 and stack[0] == "o" and last_key == "steps"
            stack.append("s" if is_steps else "a")
        elif ch in "}]":
            if stack:
                stack.pop()
        elif ch == ",":
            last_key = None
        i += 1
    return positions
