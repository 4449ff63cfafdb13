"""The robot's skills: catalogue, parameters, instruction text, and execution semantics.

A *skill* is named by the operator name the learner gets when it lifts an instruction
(every object mention becomes ``object``, ``the`` is dropped, words are joined with
``_``): "pick up the pink cup in front of the yellow drawer on the left" is the skill
``pick_up_object_in_front_of_object_on_left`` with arguments ``("pink_cup",
"yellow_drawer")``. That is also the authors' naming in their learned domain.

The robot was trained on the paper's 41 manipulation and 4 looking instructions only
(:func:`trained`); an instruction that parses but is not one of them (for instance placing
a cup on the yellow drawer's top) fails when executed, with the reason said.

All numbers live in :data:`DEFAULT_SKILL_TABLE` (one row per skill), held by a frozen
:class:`WorldConfig`; :meth:`WorldConfig.degraded` makes a skill unreliable (the paper's
adaptation experiment degrades right-drawer grasps).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.tabletop.state import (
    BOX,
    DRAWER_ON,
    DRAWERS,
    GRIPPER,
    SIDE,
    WorldState,
    category,
    place_front,
    place_in,
    place_top,
    spoken,
)

REPORT = "report_goal"
"""The pseudo-skill "report goal completion" (the bench adds it; it never moves anything)."""


# ---------------------------------------------------------------------------------------
# Parameters: the one documented table


@dataclass(frozen=True, slots=True)
class SkillParameters:
    """One skill's numbers.

    ``success``: probability that the skill achieves its effect when its physical
    preconditions hold. ``knock_over``: probability, for a skill handling a cup that holds
    liquid, of knocking it over (irreversible; taken out of the failure mass, so
    ``success`` is unchanged). Durations in seconds: normal(``duration_mean``,
    ``duration_sd``), clipped to +-40% and rounded to the 0.1 s of a 10 fps video.
    """

    success: float
    duration_mean: float
    duration_sd: float = 0.6
    knock_over: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.success <= 1.0:
            raise ValueError(f"success probability {self.success} outside [0, 1]")
        if not 0.0 <= self.knock_over <= 1.0 - self.success:
            raise ValueError("knock_over must fit in the failure mass 1 - success")
        if self.duration_mean <= 0 or self.duration_sd < 0:
            raise ValueError("durations must be positive")


_KNOCK = 0.01  # rare: the paper's irreversible failure
# Means: the authors' learned action costs (averages of their 29 demonstrations) where they
# exist; our estimates (marked) for skills their data never shows. Success: left-drawer block
# grasps 7 in 11 as in their data; the rest high but not certain (our choice).
DEFAULT_SKILL_TABLE: tuple[tuple[str, SkillParameters], ...] = (
    ("open_object_on_left", SkillParameters(0.98, 25.6)),
    ("open_object_on_right", SkillParameters(0.98, 24.5)),
    ("close_object_on_left", SkillParameters(0.99, 22.9)),
    ("close_object_on_right", SkillParameters(0.99, 22.9)),
    ("pick_up_object_in_front_of_object_on_left", SkillParameters(0.97, 22.6, knock_over=_KNOCK)),
    ("pick_up_object_in_front_of_object_on_right", SkillParameters(0.97, 22.4, knock_over=_KNOCK)),
    ("place_object_in_front_of_object_on_left", SkillParameters(0.97, 23.0, knock_over=_KNOCK)),  # est.
    ("place_object_in_front_of_object_on_right", SkillParameters(0.97, 23.0, knock_over=_KNOCK)),  # est.
    ("pick_up_object_on_top_of_object_on_left", SkillParameters(0.97, 23.0, knock_over=_KNOCK)),  # est.
    ("pick_up_object_on_top_of_object_on_right", SkillParameters(0.97, 23.0, knock_over=_KNOCK)),  # est.
    ("place_object_on_top_of_object_on_left", SkillParameters(0.98, 20.7, knock_over=_KNOCK)),
    ("place_object_on_top_of_object_on_right", SkillParameters(0.97, 24.1, knock_over=_KNOCK)),
    ("pick_up_object_in_object_on_left", SkillParameters(7 / 11, 23.5)),
    ("pick_up_object_in_object_on_right", SkillParameters(0.97, 23.5)),
    ("place_object_into_object_on_left", SkillParameters(0.98, 20.9)),
    ("place_object_into_object_on_right", SkillParameters(0.98, 22.7)),
    ("push_object_on_object_on_right_to_object_on_left", SkillParameters(0.97, 21.9)),
    ("push_object_on_object_on_left_to_object_on_right", SkillParameters(0.97, 21.9)),  # est.
    ("look_into_object_in_front_of_object_on_left", SkillParameters(0.99, 15.0, 0.0)),
    ("look_into_object_in_front_of_object_on_right", SkillParameters(0.99, 15.0, 0.0)),
    ("look_into_object_on_left", SkillParameters(0.99, 15.0, 0.0)),
    ("look_into_object_on_right", SkillParameters(0.99, 15.0, 0.0)),
)


@dataclass(frozen=True, slots=True)
class WorldConfig:
    """Everything the simulator's dynamics depend on (the perception has its own config)."""

    skills: tuple[tuple[str, SkillParameters], ...] = DEFAULT_SKILL_TABLE

    def params(self, skill: str) -> SkillParameters:
        for name, params in self.skills:
            if name == skill:
                return params
        raise KeyError(skill)

    def with_params(self, skill: str, **changes) -> WorldConfig:
        self.params(skill)  # unknown names fail loudly
        rows = tuple(
            (name, replace(p, **changes) if name == skill else p) for name, p in self.skills
        )
        return WorldConfig(skills=rows)

    def degraded(self, skill: str, success: float) -> WorldConfig:
        """The same world with one skill made (un)reliable; knock-over shrinks to fit."""
        params = self.params(skill)
        return self.with_params(
            skill, success=success, knock_over=min(params.knock_over, 1.0 - success)
        )


def right_drawer_grasps_unreliable(
    config: WorldConfig | None = None, success: float = 0.2
) -> WorldConfig:
    """The paper's online-adaptation setting: grasping blocks in the right drawer degrades."""
    return (config or WorldConfig()).degraded("pick_up_object_in_object_on_right", success)


# ---------------------------------------------------------------------------------------
# The catalogue


@dataclass(frozen=True, slots=True)
class SkillSpec:
    name: str
    kind: str  # "manipulation" or "observe"
    arg_kinds: tuple[frozenset[str], ...]  # allowed categories per argument
    template: str  # "{0}", "{1}" are object mentions; sides are literal
    sides: tuple[tuple[int, str], ...]  # (argument index, side it must be on)
    precondition: Callable[[WorldState, tuple[str, ...]], str | None]
    effect: Callable[[WorldState, tuple[str, ...]], WorldState]
    handles_cup: bool = False  # may knock over a cup holding liquid (argument 0)


CUP = frozenset({"cup"})
BLOCK = frozenset({"block"})
DRAWER = frozenset({"drawer"})
GRASPABLE = frozenset({"cup", "block"})
BOXES = frozenset({"box"})


def _gripper_free(s: WorldState) -> str | None:
    held = s.held()
    return None if held is None else f"the gripper is holding the {spoken(held)}"


def _upright(s: WorldState, cup: str) -> str | None:
    if cup in s.knocked_over:
        return f"the {spoken(cup)} has been knocked over"
    return None


def _first(*reasons: str | None) -> str | None:
    for reason in reasons:
        if reason is not None:
            return reason
    return None


def _pre_open(s, a):
    (drawer,) = a
    blocking = s.objects_at(place_front(drawer))
    return _first(
        _gripper_free(s),
        f"the {spoken(drawer)} is already open" if s.is_open(drawer) else None,
        f"the {spoken(blocking[0])} in front of the {spoken(drawer)} blocks it from opening"
        if blocking
        else None,
    )


def _pre_close(s, a):
    (drawer,) = a
    return _first(
        _gripper_free(s),
        None if s.is_open(drawer) else f"the {spoken(drawer)} is already closed",
    )


def _pre_pick_at(place_of: Callable[[str], str]):
    def pre(s, a):
        obj, drawer = a
        where = place_of(drawer)
        return _first(
            _gripper_free(s),
            None if s.place(obj) == where else f"the {spoken(obj)} is not {_where(where)}",
            _upright(s, obj) if category(obj) == "cup" else None,
        )

    return pre


def _pre_pick_in(s, a):
    block, drawer = a
    return _first(
        _gripper_free(s),
        None if s.is_open(drawer) else f"the {spoken(drawer)} is closed",
        None if s.place(block) == place_in(drawer) else f"the {spoken(block)} is not in the {spoken(drawer)}",
    )


def _holding(s, obj):
    return None if s.held() == obj else f"the gripper is not holding the {spoken(obj)}"


def _pre_place_front(s, a):
    cup, drawer = a
    taken = s.objects_at(place_front(drawer))
    return _first(
        _holding(s, cup),
        f"the {spoken(taken[0])} already stands in front of the {spoken(drawer)}" if taken else None,
        f"the open {spoken(drawer)} takes the space in front of it" if s.is_open(drawer) else None,
    )


def _pre_place_top(s, a):
    obj, drawer = a
    box_there = BOX in s.objects_at(place_top(drawer))
    return _first(
        _holding(s, obj),
        f"the black box occupies the top of the {spoken(drawer)}" if box_there else None,
    )


def _pre_place_into(s, a):
    block, drawer = a
    return _first(
        _holding(s, block),
        None if s.is_open(drawer) else f"the {spoken(drawer)} is closed",
    )


def _pre_push(s, a):
    box, source, target = a
    cups_on_target = [o for o in s.objects_at(place_top(target)) if category(o) == "cup"]
    return _first(
        _gripper_free(s),
        None if s.place(box) == place_top(source) else f"the {spoken(box)} is not on the {spoken(source)}",
        f"the {spoken(cups_on_target[0])} stands on the {spoken(target)}" if cups_on_target else None,
    )


def _pre_look_cup(s, a):
    cup, drawer = a
    return _first(
        _gripper_free(s),
        None if s.place(cup) == place_front(drawer) else f"the {spoken(cup)} is not in front of the {spoken(drawer)}",
        _upright(s, cup),
    )


def _pre_look_drawer(s, a):
    (drawer,) = a
    return _first(
        _gripper_free(s),
        None if s.is_open(drawer) else f"the {spoken(drawer)} is closed",
    )


def _where(place: str) -> str:
    kind, _, drawer = place.partition(":")
    return {
        "in": f"in the {spoken(drawer)}",
        "top": f"on the top of the {spoken(drawer)}",
        "front": f"in front of the {spoken(drawer)}",
    }.get(kind, "in the gripper")


def _specs() -> tuple[SkillSpec, ...]:
    specs: list[SkillSpec] = []
    for side in ("left", "right"):
        s_ = ((0, side),)
        s1 = ((1, side),)
        specs += [
            SkillSpec(f"open_object_on_{side}", "manipulation", (DRAWER,),
                      f"open the {{0}} on the {side}", s_, _pre_open,
                      lambda s, a: s.with_open(a[0], True)),
            SkillSpec(f"close_object_on_{side}", "manipulation", (DRAWER,),
                      f"close the {{0}} on the {side}", s_, _pre_close,
                      lambda s, a: s.with_open(a[0], False)),
            SkillSpec(f"pick_up_object_in_front_of_object_on_{side}", "manipulation", (CUP, DRAWER),
                      f"pick up the {{0}} in front of the {{1}} on the {side}", s1,
                      _pre_pick_at(place_front), lambda s, a: s.moved(a[0], GRIPPER), True),
            SkillSpec(f"place_object_in_front_of_object_on_{side}", "manipulation", (CUP, DRAWER),
                      f"place the {{0}} in front of the {{1}} on the {side}", s1,
                      _pre_place_front, lambda s, a: s.moved(a[0], place_front(a[1])), True),
            SkillSpec(f"pick_up_object_on_top_of_object_on_{side}", "manipulation", (GRASPABLE, DRAWER),
                      f"pick up the {{0}} on the top of the {{1}} on the {side}", s1,
                      _pre_pick_at(place_top), lambda s, a: s.moved(a[0], GRIPPER), True),
            SkillSpec(f"place_object_on_top_of_object_on_{side}", "manipulation", (GRASPABLE, DRAWER),
                      f"place the {{0}} on the top of the {{1}} on the {side}", s1,
                      _pre_place_top, lambda s, a: s.moved(a[0], place_top(a[1])), True),
            SkillSpec(f"pick_up_object_in_object_on_{side}", "manipulation", (BLOCK, DRAWER),
                      f"pick up the {{0}} in the {{1}} on the {side}", s1,
                      _pre_pick_in, lambda s, a: s.moved(a[0], GRIPPER)),
            SkillSpec(f"place_object_into_object_on_{side}", "manipulation", (BLOCK, DRAWER),
                      f"place the {{0}} into the {{1}} on the {side}", s1,
                      _pre_place_into, lambda s, a: s.moved(a[0], place_in(a[1]))),
            SkillSpec(f"look_into_object_in_front_of_object_on_{side}", "observe", (CUP, DRAWER),
                      f"look into the {{0}} in front of the {{1}} on the {side}", s1,
                      _pre_look_cup, lambda s, a: s),
            SkillSpec(f"look_into_object_on_{side}", "observe", (DRAWER,),
                      f"look into the {{0}} on the {side}", s_, _pre_look_drawer, lambda s, a: s),
        ]
    for source, target in (("right", "left"), ("left", "right")):
        specs.append(
            SkillSpec(f"push_object_on_object_on_{source}_to_object_on_{target}", "manipulation",
                      (BOXES, DRAWER, DRAWER),
                      f"push the {{0}} on the {{1}} on the {source} to the {{2}} on the {target}",
                      ((1, source), (2, target)), _pre_push,
                      lambda s, a: s.moved(a[0], place_top(a[2])))
        )
    return tuple(specs)


SKILLS: dict[str, SkillSpec] = {spec.name: spec for spec in _specs()}


def trained(skill: str, args: tuple[str, ...]) -> bool:
    """Whether the instruction is one of the paper's 45 (41 manipulation + 4 looking)."""
    if skill not in SKILLS:
        return False
    kinds = [category(a) for a in args]
    if skill.startswith("push_"):
        return skill == "push_object_on_object_on_right_to_object_on_left"
    if skill in ("pick_up_object_on_top_of_object_on_right",):
        return kinds[0] == "cup"  # cups only; no block-from-top skill was trained
    if skill == "pick_up_object_on_top_of_object_on_left":
        return False
    if skill == "place_object_on_top_of_object_on_left":
        return kinds[0] == "block"  # cups go on the green drawer only
    return True


def trained_skills(state: WorldState) -> list[tuple[str, tuple[str, ...]]]:
    """Every trained ground instruction over the objects of ``state``, in a fixed order."""
    out = []
    for spec in SKILLS.values():
        for args in _ground_args(spec, state):
            if trained(spec.name, args):
                out.append((spec.name, args))
    return out


def _ground_args(spec: SkillSpec, state: WorldState):
    pools = []
    for i, kinds in enumerate(spec.arg_kinds):
        if kinds == DRAWER:
            pool = list(DRAWERS)
        else:
            pool = [o for o in state.objects if category(o) in kinds]
        side = dict(spec.sides).get(i)
        if side is not None:
            pool = [o for o in pool if SIDE.get(o) == side]
        pools.append(pool)

    def rec(i, acc):
        if i == len(pools):
            yield tuple(acc)
            return
        for o in pools[i]:
            yield from rec(i + 1, [*acc, o])

    yield from rec(0, [])


# ---------------------------------------------------------------------------------------
# Text: instruction <-> (skill, args)


def action_text(skill: str, args: tuple[str, ...] | list[str]) -> str:
    """The instruction for a ground skill, phrased as the authors' annotations phrase it."""
    spec = SKILLS.get(skill)
    if spec is None:
        raise PopddlError(Diagnostic("error", "R401", f"unknown skill {skill!r}",
                                     expected="one of " + ", ".join(sorted(SKILLS)), found=skill))
    _check_args(spec, tuple(args), text=None)
    return spec.template.format(*(spoken(a) for a in args))


def _name_of(mention: str) -> str | None:
    name = mention.strip().replace(" ", "_")
    try:
        category(name)
    except KeyError:
        return None
    return name


def _compile(spec: SkillSpec) -> re.Pattern:
    pattern = re.escape(spec.template)
    for i in range(len(spec.arg_kinds)):
        pattern = pattern.replace(re.escape(f"{{{i}}}"), f"(?P<a{i}>[a-z]+(?: [a-z]+)*?)")
    return re.compile(pattern + r"$")


_PATTERNS = [(spec, _compile(spec)) for spec in SKILLS.values()]

# The paper's short instruction list (TASK_LIST) says sides differently; accept it too.
_SHORT = [
    (re.compile(r"(open|close) the ([a-z]+ drawer)$"),
     lambda m: (f"{m[1]}_object_on_{{side1}}", (m[2],))),
    (re.compile(r"pick up the ([a-z]+ cup) on the (left|right) of the table$"),
     lambda m: (f"pick_up_object_in_front_of_object_on_{m[2]}", (m[1], spoken(DRAWER_ON[m[2]])))),
    (re.compile(r"place the ([a-z]+ cup) on the (left|right) of the table$"),
     lambda m: (f"place_object_in_front_of_object_on_{m[2]}", (m[1], spoken(DRAWER_ON[m[2]])))),
    (re.compile(r"pick up the ([a-z]+ (?:cup|block)) on the top of the ([a-z]+ drawer)$"),
     lambda m: ("pick_up_object_on_top_of_object_on_{side2}", (m[1], m[2]))),
    (re.compile(r"place the ([a-z]+ (?:cup|block)) on the top of the ([a-z]+ drawer)$"),
     lambda m: ("place_object_on_top_of_object_on_{side2}", (m[1], m[2]))),
    (re.compile(r"pick up the ([a-z]+ block) in the ([a-z]+ drawer)$"),
     lambda m: ("pick_up_object_in_object_on_{side2}", (m[1], m[2]))),
    (re.compile(r"place the ([a-z]+ block) into the ([a-z]+ drawer)$"),
     lambda m: ("place_object_into_object_on_{side2}", (m[1], m[2]))),
    (re.compile(r"push the (black box) on the ([a-z]+ drawer) to the ([a-z]+ drawer)$"),
     lambda m: ("push_object_on_object_on_{side2}_to_object_on_{side3}", (m[1], m[2], m[3]))),
    (re.compile(r"look into the ([a-z]+ drawer)$"),
     lambda m: ("look_into_object_on_{side1}", (m[1],))),
]
_LOOK_CUP_SHORT = re.compile(r"look into the cup on the (left|right)$")


def _normalize(text: str) -> str:
    return re.sub(r"\s+", " ", text.strip().lower()).rstrip(".")


def parse_action_text(
    text: str, state: WorldState | None = None, *, where: dict | None = None
) -> tuple[str, tuple[str, ...]]:
    """Instruction text -> ``(skill, args)``; the inverse of :func:`action_text`.

    Accepts the annotation phrasing ("... in front of the yellow drawer on the left") and the
    paper's short list ("pick up the pink cup on the left of the table"). "look into the cup
    on the left" names no cup, so it needs ``state`` to say which cup stands there.
    ``where`` (file, breadcrumb, ...) locates errors.
    """
    where = where or {}
    norm = _normalize(text)
    for spec, pattern in _PATTERNS:
        m = pattern.match(norm)
        if m is None:
            continue
        names = tuple(_name_of(m[f"a{i}"]) for i in range(len(spec.arg_kinds)))
        if any(n is None for n in names):
            continue
        if not all(category(n) in k for n, k in zip(names, spec.arg_kinds, strict=False)):
            continue
        _check_args(spec, names, text=text, where=where)
        return spec.name, names
    for pattern, build in _SHORT:
        m = pattern.match(norm)
        if m is None:
            continue
        skill, mentions = build(m)
        names = tuple(_name_of(x) for x in mentions)
        if any(n is None for n in names):
            break
        sides = {f"side{i + 1}": SIDE.get(n, "") for i, n in enumerate(names)}
        skill = skill.format(**sides)
        if skill in SKILLS:
            _check_args(SKILLS[skill], names, text=text, where=where)
            return skill, names
    m = _LOOK_CUP_SHORT.match(norm)
    if m is not None:
        drawer = DRAWER_ON[m[1]]
        if state is None:
            raise _text_error(text, "this instruction names no cup; a scene state is needed",
                              f"a world state to resolve 'the cup on the {m[1]}'", where)
        cups = [c for c in state.objects_at(place_front(drawer))]
        if not cups:
            raise _text_error(text, f"no cup stands on the {m[1]} of the table",
                              "a cup in front of the " + spoken(drawer), where)
        return f"look_into_object_in_front_of_object_on_{m[1]}", (cups[0], drawer)
    raise _text_error(text, "not an instruction of the robot's skill list",
                      "e.g. 'pick up the pink cup in front of the yellow drawer on the left'",
                      where)


def _text_error(text: str, message: str, expected: str, where: dict) -> PopddlError:
    return PopddlError(Diagnostic("error", "R402", f"cannot read action text: {message}",
                                  expected=expected, found=repr(text), **where))


def _check_args(spec: SkillSpec, args: tuple[str, ...], text: str | None, where: dict | None = None):
    where = where or {}
    if len(args) != len(spec.arg_kinds):
        raise PopddlError(Diagnostic("error", "R403", f"{spec.name} takes {len(spec.arg_kinds)} arguments",
                                     found=repr(args), **where))
    for arg, kinds in zip(args, spec.arg_kinds, strict=False):
        try:
            kind = category(arg)
        except KeyError:
            kind = None
        if kind not in kinds:
            raise PopddlError(Diagnostic("error", "R403", f"{spec.name}: {arg!r} is not a {'/'.join(sorted(kinds))}",
                                         found=repr(arg), **where))
    for index, side in spec.sides:
        actual = SIDE[args[index]]
        if actual != side:
            raise PopddlError(Diagnostic(
                "error", "R404",
                f"the {spoken(args[index])} is on the {actual}, not on the {side}",
                expected=f"a drawer on the {side}", found=repr(text or args), **where))


# ---------------------------------------------------------------------------------------
# Execution


@dataclass(frozen=True, slots=True)
class SkillOutcome:
    """What happened when a skill ran. ``status`` is one of ``success``, ``failure`` (the
    stochastic failure mode: state unchanged), ``precondition`` (the physical preconditions
    did not hold: state unchanged, ``reason`` says why), ``untrained`` (no such skill on the
    robot), ``irreversible`` (a cup holding liquid was knocked over)."""

    skill: str
    args: tuple[str, ...]
    status: str
    duration: float
    reason: str | None = None

    @property
    def success(self) -> bool:
        return self.status == "success"

    @property
    def label(self) -> str:
        """The perception's outcome label Y: ``success`` or ``failure``."""
        return "success" if self.success else "failure"

    @property
    def irreversible(self) -> bool:
        return self.status == "irreversible"


def sample_duration(params: SkillParameters, z: float) -> float:
    mean = params.duration_mean
    value = min(max(mean + params.duration_sd * z, 0.6 * mean), 1.4 * mean)
    return round(value, 1)


def execute(
    state: WorldState,
    skill: str,
    args: tuple[str, ...],
    config: WorldConfig,
    rng: np.random.Generator,
) -> tuple[WorldState, SkillOutcome]:
    """Run one skill. Always draws exactly two numbers from ``rng`` (outcome, duration), so
    a replay stays aligned with the original run whatever happens."""
    args = tuple(args)
    u = float(rng.random())
    z = float(rng.standard_normal())
    spec = SKILLS.get(skill)
    if skill == REPORT:
        return state, SkillOutcome(skill, args, "success", 0.0)
    if spec is None:
        raise PopddlError(Diagnostic("error", "R401", f"unknown skill {skill!r}", found=skill))
    _check_args(spec, args, text=None)
    params = config.params(skill)
    duration = sample_duration(params, z)
    for arg in args:
        if category(arg) != "drawer" and not state.has(arg):
            return state, SkillOutcome(skill, args, "precondition", duration,
                                       f"there is no {spoken(arg)} in the scene")
    if not trained(skill, args):
        return state, SkillOutcome(skill, args, "untrained", duration,
                                   f"the robot has no skill for '{action_text(skill, args)}'")
    reason = spec.precondition(state, args)
    if reason is not None:
        return state, SkillOutcome(skill, args, "precondition", duration, reason)
    if u < params.success:
        return spec.effect(state, args), SkillOutcome(skill, args, "success", duration)
    cup = args[0]
    knockable = spec.handles_cup and category(cup) == "cup" and cup in state.liquid
    if knockable and u < params.success + params.knock_over:
        # A grasp knocks the cup over where it stands; a placement drops it where it was
        # being put. Either way its liquid is lost for good.
        moved = state if skill.startswith("pick_up") else spec.effect(state, args)
        after = moved.spilled(cup)
        return after, SkillOutcome(skill, args, "irreversible", duration,
                                   f"the {spoken(cup)} was knocked over and its liquid spilled")
    return state, SkillOutcome(skill, args, "failure", duration, "the skill did not succeed")
