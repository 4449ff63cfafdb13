"""Objects of the tabletop scene and the ground-truth world state.

The scene is the paper's: the yellow drawer on the left, the green drawer on the right, the
pink and green cups, blocks (blue and red; yellow and green also exist in the skill list),
the black box, one gripper, and optional task-irrelevant distractors.

Every movable object is in exactly one *place*, written as a short string:

* ``"in:<drawer>"``     a block inside a drawer,
* ``"top:<drawer>"``    a cup, block or the box standing on a drawer's top,
* ``"front:<drawer>"``  a cup on the table in front of a drawer (the table position on
  that drawer's side),
* ``"gripper"``         held by the gripper.

Holding one place per object makes "an object is in one place" true by construction. The
state is a frozen, hashable value: copying is free and two states compare by value, which
the plan-length search and the demonstration replay rely on.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

DRAWERS: tuple[str, ...] = ("yellow_drawer", "green_drawer")
SIDE: dict[str, str] = {"yellow_drawer": "left", "green_drawer": "right"}
DRAWER_ON: dict[str, str] = {"left": "yellow_drawer", "right": "green_drawer"}
CUPS: tuple[str, ...] = ("pink_cup", "green_cup")
BLOCKS: tuple[str, ...] = ("blue_block", "red_block", "yellow_block", "green_block")
BOX = "black_box"
DISTRACTORS: tuple[str, ...] = ("banana", "toy_car", "tennis_ball", "sponge")
# Free table spots for distractors; they never block a skill (they are task-irrelevant).
DISTRACTOR_SPOTS: tuple[str, ...] = ("far left", "back left", "centre", "back right", "far right")

GRIPPER = "gripper"


def category(name: str) -> str:
    """The perception category of an object name (``drawer``, ``cup``, ``block``, ...)."""
    if name in DRAWERS:
        return "drawer"
    if name in CUPS:
        return "cup"
    if name in BLOCKS:
        return "block"
    if name == BOX:
        return "box"
    if name in DISTRACTORS:
        return "distractor"
    raise KeyError(name)


def spoken(name: str) -> str:
    """``pink_cup`` -> ``pink cup``: how instructions and descriptions mention an object."""
    return name.replace("_", " ")


def place_in(drawer: str) -> str:
    return f"in:{drawer}"


def place_top(drawer: str) -> str:
    return f"top:{drawer}"


def place_front(drawer: str) -> str:
    return f"front:{drawer}"


@dataclass(frozen=True, slots=True)
class WorldState:
    """The true scene. ``places`` is sorted by object name; sets are frozensets."""

    places: tuple[tuple[str, str], ...]
    open: frozenset[str] = frozenset()
    liquid: frozenset[str] = frozenset()
    knocked_over: frozenset[str] = frozenset()
    distractors: tuple[tuple[str, str], ...] = ()
    _index: dict = field(default=None, init=False, compare=False, hash=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", dict(self.places))

    # -- construction ------------------------------------------------------------------
    @staticmethod
    def build(
        places: dict[str, str],
        open_drawers=(),
        liquid=(),
        knocked_over=(),
        distractors: dict[str, str] | None = None,
    ) -> WorldState:
        state = WorldState(
            places=tuple(sorted(places.items())),
            open=frozenset(open_drawers),
            liquid=frozenset(liquid),
            knocked_over=frozenset(knocked_over),
            distractors=tuple(sorted((distractors or {}).items())),
        )
        state.validate()
        return state

    def validate(self) -> None:
        """Raise ValueError if the state breaks the scene's physical invariants."""
        held = [o for o, p in self.places if p == GRIPPER]
        if len(held) > 1:
            raise ValueError(f"the gripper holds more than one object: {held}")
        for obj, place in self.places:
            kind = category(obj)
            if kind in ("drawer", "distractor"):
                raise ValueError(f"{obj} cannot have a place")
            where, _, drawer = place.partition(":")
            if place != GRIPPER and drawer not in DRAWERS:
                raise ValueError(f"unknown place {place!r} for {obj}")
            allowed = {"cup": {"front", "top", GRIPPER}, "block": {"in", "top", GRIPPER},
                       "box": {"top"}}[kind]
            if where not in allowed:
                raise ValueError(f"{obj} ({kind}) cannot be at {place!r}")
        for drawer in DRAWERS:
            cups_in_front = self.objects_at(place_front(drawer))
            if len(cups_in_front) > 1:
                raise ValueError(f"two cups in front of {drawer}: {cups_in_front}")
        for name in self.open:
            if name not in DRAWERS:
                raise ValueError(f"{name} is not a drawer")
        for name in self.liquid | self.knocked_over:
            if name not in self._index or category(name) != "cup":
                raise ValueError(f"{name} is not a cup of the scene")

    # -- queries -----------------------------------------------------------------------
    @property
    def objects(self) -> tuple[str, ...]:
        return tuple(o for o, _ in self.places)

    def of(self, kind: str) -> tuple[str, ...]:
        return tuple(o for o, _ in self.places if category(o) == kind)

    def place(self, obj: str) -> str:
        return self._index[obj]

    def has(self, obj: str) -> bool:
        return obj in self._index

    def objects_at(self, place: str) -> tuple[str, ...]:
        return tuple(o for o, p in self.places if p == place)

    def held(self) -> str | None:
        for obj, place in self.places:
            if place == GRIPPER:
                return obj
        return None

    def is_open(self, drawer: str) -> bool:
        return drawer in self.open

    # -- updates (each returns a new state) ----------------------------------------------
    def moved(self, obj: str, place: str) -> WorldState:
        places = dict(self.places)
        places[obj] = place
        return replace(self, places=tuple(sorted(places.items())))

    def with_open(self, drawer: str, is_open: bool) -> WorldState:
        opened = self.open | {drawer} if is_open else self.open - {drawer}
        return replace(self, open=frozenset(opened))

    def spilled(self, cup: str) -> WorldState:
        return replace(
            self, liquid=self.liquid - {cup}, knocked_over=self.knocked_over | {cup}
        )

    def key(self) -> tuple:
        """A compact hashable summary (for searches and tests)."""
        return (self.places, self.open, self.liquid, self.knocked_over)

    def describe(self) -> str:
        """A one-line dump for error messages and debugging (not perception)."""
        parts = [f"{o}@{p}" for o, p in self.places]
        parts.append("open=" + ",".join(sorted(self.open)) if self.open else "all closed")
        if self.liquid:
            parts.append("liquid=" + ",".join(sorted(self.liquid)))
        if self.knocked_over:
            parts.append("knocked_over=" + ",".join(sorted(self.knocked_over)))
        return " ".join(parts)
