"""The simulated VLM: a structured visual state, a scene description and the outcome label.

Vocabulary (the learner's only source of predicate schemas; see ``docs/data-format.md``)::

    gripper_empty()          gripper_holding(cup|block)
    in(block, drawer)        in_front_of(cup, drawer)      on_top_of(cup|block|box, drawer)
    open(drawer)             has_dark_liquid(cup)          on_left(drawer)   on_right(drawer)

Each ground fact is reported ``1``, ``0`` or ``None`` (unknown). What the camera can and
cannot see (the occlusions of ``tabletop.md``):

* A block inside a **closed** drawer is not seen. The VLM, like a real one, mostly says it
  is not there: ``in(b, d)`` is reported ``0`` with probability ``hidden_reported_absent``
  and unknown otherwise, whatever the truth. That is what lets the learner find ``in``
  partially observable (reported 0 while the reconstructed state says 1) -- and since the
  report does not depend on the truth it carries no information.
* An **open** drawer shows its content, but a block at the back is missed with probability
  ``open_drawer_miss`` (independently each step); ``look into the drawer`` sees it for sure.
* Cup content from a passive view: a cup with dark liquid is judged to hold it with
  probability ``passive_liquid_detect``; an empty cup is never judged full. When the VLM
  makes that judgement is ``liquid_judgement``: ``"initial"`` (default) only on the initial
  overview of the scene, unknown afterwards; ``"persistent"`` drawn once per cup and repeated
  every step (a real VLM repeats its mistake on the same scene); ``"independent"`` drawn
  afresh every step. ``look into the cup`` reveals the content at that step; a failed look
  gives an unknown reading for that cup.
* Everything else (places, drawer state, gripper, sides) is seen, wrong with probability
  ``visible_error`` (default 0).

Every step draws the same number of uniforms from the Generator, so a replay is aligned.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from popddl.tabletop.skills import SkillOutcome
from popddl.tabletop.state import (
    BOX,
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

FactValue = int | None

PREDICATES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("gripper_empty", ()),
    ("gripper_holding", ("cup|block",)),
    ("in", ("block", "drawer")),
    ("in_front_of", ("cup", "drawer")),
    ("on_top_of", ("cup|block|box", "drawer")),
    ("open", ("drawer",)),
    ("has_dark_liquid", ("cup",)),
    ("on_left", ("drawer",)),
    ("on_right", ("drawer",)),
)
"""The fixed vocabulary: predicate name and the categories of its arguments."""

HIDDEN_PREDICATES = ("in", "has_dark_liquid")
LIQUID_JUDGEMENTS = ("initial", "persistent", "independent")


def fact_key(predicate: str, *args: str) -> str:
    return f"{predicate}({','.join(args)})"


@dataclass(frozen=True, slots=True)
class PerceptionConfig:
    passive_liquid_detect: float = 0.86
    hidden_reported_absent: float = 0.7
    open_drawer_miss: float = 0.1
    visible_error: float = 0.0
    liquid_judgement: str = "initial"

    def __post_init__(self) -> None:
        if self.liquid_judgement not in LIQUID_JUDGEMENTS:
            raise ValueError(f"liquid_judgement must be one of {LIQUID_JUDGEMENTS}")
        for name in ("passive_liquid_detect", "hidden_reported_absent", "open_drawer_miss",
                     "visible_error"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}={value} is not a probability")


@dataclass(frozen=True, slots=True)
class Observation:
    """What the VLM returns after a step (``outcome`` is None for the initial scene)."""

    visual_state: dict[str, FactValue]
    description: str
    outcome: str | None = None


@dataclass(frozen=True, slots=True)
class SceneObservation:
    """The initial scene, for problem generation: objects with categories, facts, text."""

    objects: dict[str, str]
    visual_state: dict[str, FactValue]
    description: str


def ground_facts(state: WorldState) -> list[tuple[str, str, tuple[str, ...]]]:
    """Every ground fact of the vocabulary over the scene: ``(key, predicate, args)``."""
    return list(_facts_over(state.objects))


@lru_cache(maxsize=64)
def _facts_over(objects: tuple[str, ...]) -> tuple[tuple[str, str, tuple[str, ...]], ...]:
    # The facts depend only on which objects are in the scene; scenes repeat, so cache.
    cups = tuple(o for o in objects if category(o) == "cup")
    blocks = tuple(o for o in objects if category(o) == "block")
    boxes = tuple(o for o in objects if category(o) == "box")
    facts = [(fact_key("gripper_empty"), "gripper_empty", ())]
    for x in cups + blocks:
        facts.append((fact_key("gripper_holding", x), "gripper_holding", (x,)))
    for b in blocks:
        for d in DRAWERS:
            facts.append((fact_key("in", b, d), "in", (b, d)))
    for c in cups:
        for d in DRAWERS:
            facts.append((fact_key("in_front_of", c, d), "in_front_of", (c, d)))
    for x in cups + blocks + boxes:
        for d in DRAWERS:
            facts.append((fact_key("on_top_of", x, d), "on_top_of", (x, d)))
    for d in DRAWERS:
        facts.append((fact_key("open", d), "open", (d,)))
    for c in cups:
        facts.append((fact_key("has_dark_liquid", c), "has_dark_liquid", (c,)))
    for d in DRAWERS:
        facts.append((fact_key("on_left", d), "on_left", (d,)))
    for d in DRAWERS:
        facts.append((fact_key("on_right", d), "on_right", (d,)))
    return tuple(facts)


def true_value(state: WorldState, predicate: str, args: tuple[str, ...]) -> int:
    """The ground truth of a vocabulary fact in ``state``."""
    if predicate == "gripper_empty":
        return int(state.held() is None)
    if predicate == "gripper_holding":
        return int(state.place(args[0]) == GRIPPER)
    if predicate == "in":
        return int(state.place(args[0]) == place_in(args[1]))
    if predicate == "in_front_of":
        return int(state.place(args[0]) == place_front(args[1]))
    if predicate == "on_top_of":
        return int(state.place(args[0]) == place_top(args[1]))
    if predicate == "open":
        return int(state.is_open(args[0]))
    if predicate == "has_dark_liquid":
        return int(args[0] in state.liquid)
    if predicate == "on_left":
        return int(SIDE[args[0]] == "left")
    if predicate == "on_right":
        return int(SIDE[args[0]] == "right")
    raise KeyError(predicate)


def true_facts(state: WorldState) -> dict[str, int]:
    return {key: true_value(state, p, a) for key, p, a in ground_facts(state)}


@dataclass
class Perception:
    """One episode's VLM. Holds the per-cup passive judgements, so make one per episode."""

    config: PerceptionConfig = field(default_factory=PerceptionConfig)
    _judged_full: dict[str, bool] = field(default_factory=dict)

    def reset(self) -> None:
        self._judged_full.clear()

    def initial(self, state: WorldState, rng: np.random.Generator) -> SceneObservation:
        visual = self._visual_state(state, None, rng)
        objects = {o: category(o) for o in state.objects}
        for name, _ in state.distractors:
            objects[name] = "distractor"
        objects.update({d: "drawer" for d in DRAWERS})
        objects = dict(sorted(objects.items(), key=lambda kv: (_ORDER[kv[1]], kv[0])))
        return SceneObservation(objects, visual, describe(state, visual))

    def observe(
        self, state: WorldState, outcome: SkillOutcome, rng: np.random.Generator
    ) -> Observation:
        visual = self._visual_state(state, outcome, rng)
        return Observation(visual, describe(state, visual), outcome.label)

    def _visual_state(
        self, state: WorldState, outcome: SkillOutcome | None, rng: np.random.Generator
    ) -> dict[str, FactValue]:
        facts = _facts_over(state.objects)
        # Two uniforms per fact, always: one for the report, one for visible errors.
        u = rng.random((len(facts), 2))
        looked_cup = looked_drawer = None
        look_failed = False
        # A look that ran and failed gives an unknown reading; one that could not run at all
        # (preconditions) leaves the passive view.
        if outcome is not None and outcome.skill.startswith("look_into_") and (
            outcome.status in ("success", "failure")
        ):
            look_failed = not outcome.success
            if len(outcome.args) == 2:
                looked_cup = outcome.args[0]
            else:
                looked_drawer = outcome.args[0]
        cfg = self.config
        visual: dict[str, FactValue] = {}
        for i, (key, predicate, args) in enumerate(facts):
            truth = true_value(state, predicate, args)
            if predicate == "has_dark_liquid":
                cup = args[0]
                if cup == looked_cup:
                    visual[key] = None if look_failed else truth
                    continue
                mode = cfg.liquid_judgement
                if mode == "initial" and outcome is not None:
                    visual[key] = None  # judged on the initial overview only
                    continue
                if mode == "independent" or cup not in self._judged_full:
                    self._judged_full[cup] = bool(u[i, 0] < cfg.passive_liquid_detect)
                visual[key] = int(truth == 1 and self._judged_full[cup])
                continue
            if predicate == "in":
                block, drawer = args
                place = state.place(block)
                inside_some_drawer = place.startswith("in:")
                if not inside_some_drawer:
                    value: FactValue = 0  # the block is seen elsewhere
                elif state.is_open(drawer):
                    if drawer == looked_drawer and not look_failed:
                        value = truth
                    elif truth == 1:
                        value = 0 if u[i, 0] < cfg.open_drawer_miss else 1
                    else:
                        value = 0
                else:
                    value = 0 if u[i, 0] < cfg.hidden_reported_absent else None
                visual[key] = value
                continue
            value = truth
            if u[i, 1] < cfg.visible_error:
                value = 1 - value
            visual[key] = value
        return visual


_ORDER = {"drawer": 0, "cup": 1, "block": 2, "box": 3, "distractor": 4}


def describe(state: WorldState, visual: dict[str, FactValue]) -> str:
    """A short scene description written from what was perceived (errors included)."""
    sentences = []
    drawer_words = []
    for d in DRAWERS:
        status = "open" if visual.get(fact_key("open", d)) == 1 else "closed"
        drawer_words.append(f"the {spoken(d)} on the {SIDE[d]} is {status}")
    sentences.append(_cap("; ".join(drawer_words)) + ".")
    for obj in state.of("cup") + state.of("box") + state.of("block"):
        where = _perceived_place(obj, visual)
        name = spoken(obj)
        if where is None:
            sentences.append(f"The {name} is not visible.")
            continue
        verb = "lies knocked over" if obj in state.knocked_over else (
            "is" if where.startswith("in the gripper") or where.startswith("inside") else "stands")
        text = f"The {name} {verb} {where}"
        if category(obj) == "cup":
            liquid = visual.get(fact_key("has_dark_liquid", obj))
            if liquid == 1:
                text += " and holds dark liquid"
            elif liquid is None:
                text += "; what it holds cannot be seen"
            else:
                text += " with no dark liquid to be seen"
        sentences.append(text + ".")
    holding = [x for x in state.of("cup") + state.of("block")
               if visual.get(fact_key("gripper_holding", x)) == 1]
    if visual.get(fact_key("gripper_empty")) == 1 and not holding:
        sentences.append("The gripper is empty.")
    elif holding:
        sentences.append(f"The gripper holds the {spoken(holding[0])}.")
    for name, spot in state.distractors:
        sentences.append(f"A {spoken(name)} lies on the table ({spot}).")
    return " ".join(sentences)


def _perceived_place(obj: str, visual: dict[str, FactValue]) -> str | None:
    if visual.get(fact_key("gripper_holding", obj)) == 1:
        return "in the gripper"
    for d in DRAWERS:
        if visual.get(fact_key("in_front_of", obj, d)) == 1:
            return f"in front of the {spoken(d)}"
        if visual.get(fact_key("on_top_of", obj, d)) == 1:
            return f"on the top of the {spoken(d)}"
        if visual.get(fact_key("in", obj, d)) == 1:
            return f"inside the {spoken(d)}"
    return None


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


__all__ = [
    "BOX",
    "HIDDEN_PREDICATES",
    "PREDICATES",
    "Observation",
    "Perception",
    "PerceptionConfig",
    "SceneObservation",
    "describe",
    "fact_key",
    "ground_facts",
    "true_facts",
    "true_value",
]
