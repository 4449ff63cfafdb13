"""The initial scene observation that problem generation starts from.

A scene is what perception reports before the first action: the objects with their
categories (types) and a visual state that gives each ground fact as ``1`` (seen true),
``0`` (seen false) or ``null`` (unknown: hidden from view). Facts are written as in the
dataset, ``pred(arg1,arg2)`` and ``gripper_empty()``, so a dataset step's ``visual_state``
can be used directly.

JSON form (``--scene SCENE.json``)::

    {"objects": {"blue_block": "block", "green_drawer": "drawer"},
     "visual_state": {"in(blue_block,green_drawer)": null, "open(green_drawer)": 0},
     "constraints": [{"exactly_one": ["in(blue_block,green_drawer)", "in(blue_block,yellow_drawer)"]}]}

``constraints`` is optional; without it, structural constraints are inferred (see
:mod:`popddl.problems.generate`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.util.io import read_json

_FACT = re.compile(r"^\s*([A-Za-z][\w\-]*)\s*\(\s*([^()]*)\)\s*$")


def parse_fact(key: str) -> tuple[str, tuple[str, ...]]:
    """``"in(blue_block, green_drawer)"`` -> ``("in", ("blue_block", "green_drawer"))``.

    Also accepts the PDDL form ``"(in blue_block green_drawer)"``. Names are lower-cased.
    Raises ``ValueError`` for anything else (callers turn it into a located diagnostic).
    """
    text = key.strip()
    if text.startswith("(") and text.endswith(")"):
        parts = text[1:-1].split()
        if parts and all(re.fullmatch(r"[A-Za-z][\w\-]*", p) for p in parts):
            return parts[0].lower(), tuple(p.lower() for p in parts[1:])
        raise ValueError(key)
    match = _FACT.match(text)
    if not match:
        raise ValueError(key)
    args = tuple(a.strip().lower() for a in match.group(2).split(",") if a.strip())
    if any(not re.fullmatch(r"[A-Za-z][\w\-]*", a) for a in args):
        raise ValueError(key)
    return match.group(1).lower(), args


def fact_key(predicate: str, args: tuple[str, ...]) -> str:
    """The dataset spelling of a ground fact."""
    return f"{predicate}({','.join(args)})"


@dataclass(frozen=True)
class Constraint:
    """A structural constraint over hidden facts: ``exactly_one`` or ``at_most_one``."""

    kind: str
    facts: tuple[tuple[str, tuple[str, ...]], ...]


@dataclass(frozen=True)
class Scene:
    objects: dict[str, str]
    facts: dict[tuple[str, tuple[str, ...]], int | None]
    constraints: tuple[Constraint, ...] = ()
    source: str = "<scene>"
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def known_true(self) -> list[tuple[str, tuple[str, ...]]]:
        return [f for f, v in self.facts.items() if v == 1]

    @property
    def unknown(self) -> list[tuple[str, tuple[str, ...]]]:
        return [f for f, v in self.facts.items() if v is None]

    @staticmethod
    def from_dict(data: object, source: str = "<scene>") -> Scene:
        def fail(message: str, breadcrumb: tuple[str, ...] = (), expected=None, found=None):
            return PopddlError(
                Diagnostic(
                    "error",
                    "R010",
                    message,
                    file=source,
                    breadcrumb=breadcrumb,
                    expected=expected,
                    found=found,
                )
            )

        if not isinstance(data, dict):
            raise fail(
                "a scene must be a JSON object", expected="an object", found=type(data).__name__
            )
        objects = data.get("objects")
        state = data.get("visual_state", data.get("facts"))
        if not isinstance(objects, dict) or not objects:
            raise fail(
                "scene has no objects",
                ("objects",),
                expected='"objects": {name: category, ...}',
                found=repr(objects),
            )
        for name, category in objects.items():
            if not isinstance(category, str) or not re.fullmatch(r"[A-Za-z][\w\-]*", name):
                raise fail(
                    "bad object entry",
                    ("objects", str(name)),
                    expected="name: category",
                    found=repr(category),
                )
        if not isinstance(state, dict):
            raise fail(
                "scene has no visual state",
                ("visual_state",),
                expected='"visual_state": {"pred(a,b)": 1 | 0 | null, ...}',
                found=repr(state),
            )
        lowered = {k.lower(): v.lower() for k, v in objects.items()}
        facts: dict[tuple[str, tuple[str, ...]], int | None] = {}
        for key, value in state.items():
            try:
                fact = parse_fact(key)
            except ValueError:
                raise fail(
                    "cannot read fact",
                    ("visual_state", key),
                    expected="pred(arg1,arg2)",
                    found=repr(key),
                ) from None
            if value not in (0, 1, None):
                raise fail(
                    "bad fact value",
                    ("visual_state", key),
                    expected="1, 0 or null",
                    found=repr(value),
                )
            for arg in fact[1]:
                if arg not in lowered:
                    raise fail(
                        f"fact names unknown object '{arg}'",
                        ("visual_state", key),
                        expected="one of " + ", ".join(sorted(lowered)),
                        found=arg,
                    )
            facts[fact] = None if value is None else int(value)
        constraints = []
        for i, entry in enumerate(data.get("constraints") or []):
            if not isinstance(entry, dict) or len(entry) != 1:
                raise fail(
                    "bad constraint",
                    ("constraints", str(i)),
                    expected='{"exactly_one": [...]}',
                    found=repr(entry),
                )
            ((kind, members),) = entry.items()
            if (
                kind not in ("exactly_one", "at_most_one")
                or not isinstance(members, list)
                or len(members) < 2
            ):
                raise fail(
                    "bad constraint",
                    ("constraints", str(i)),
                    expected='"exactly_one" or "at_most_one" with a list of at least two facts',
                    found=repr(entry),
                )
            parsed = []
            for m in members:
                try:
                    parsed.append(parse_fact(m))
                except (ValueError, AttributeError):
                    raise fail(
                        "cannot read fact",
                        ("constraints", str(i)),
                        expected="pred(arg1,arg2)",
                        found=repr(m),
                    ) from None
            constraints.append(Constraint(kind, tuple(parsed)))
        return Scene(lowered, facts, tuple(constraints), source)


def load_scene(path: str | Path) -> Scene:
    data = read_json(path, "R010", "scene")
    return Scene.from_dict(data, str(path))
