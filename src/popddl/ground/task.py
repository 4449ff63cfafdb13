"""The ground task: integer ids for atoms, actions, observables and rules (no masks yet).

A ground atom is a tuple ``(predicate, arg1, ...)``; its id is its index in
``GroundTask.atoms`` (the fluent atoms, i.e. the state bits). Static atoms (known and never
changed) are folded away and only listed for reporting.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from popddl.diagnostics import Diagnostic
from popddl.lang import ast

GAtom = tuple  # (predicate, *args)

# A clause is (positive ids, negative ids), both sorted tuples; a DNF is a tuple of clauses.
GClause = tuple
GDNF = tuple


def atom_text(atom: GAtom) -> str:
    return "(" + " ".join(atom) + ")"


@dataclass(frozen=True, slots=True)
class GPart:
    cond: GDNF  # over atom ids, evaluated in the pre-state
    adds: tuple[int, ...]
    dels: tuple[int, ...]
    reward: float


@dataclass(frozen=True, slots=True)
class GOutcome:
    prob: float
    adds: tuple[int, ...]
    dels: tuple[int, ...]
    reward: float
    conditional: tuple[GPart, ...] = ()
    label: tuple = ()


@dataclass(frozen=True, slots=True)
class GAction:
    schema: str
    args: tuple[str, ...]
    pre: GDNF
    outcomes: tuple[GOutcome, ...]
    span: ast.Span | None = None

    @property
    def name(self) -> str:
        return "(" + " ".join((self.schema, *self.args)) + ")"


@dataclass(frozen=True, slots=True)
class GBranch:
    prob: float
    true: tuple[int, ...]  # observable ids reported true
    false: tuple[int, ...]  # observable ids reported false


@dataclass(frozen=True, slots=True)
class GRule:
    schema: str
    args: tuple[str, ...]
    last_action: str | None  # None: any (and the initial observation); "init"; a schema
    cond: GDNF
    branches: tuple[GBranch, ...]
    span: ast.Span | None = None

    @property
    def name(self) -> str:
        return "(" + " ".join((self.schema, *self.args)) + ")"


@dataclass(frozen=True, slots=True)
class BeliefFactor:
    """Independent factor of b0: rows of (probability, fluent atom ids true) over ``scope``."""

    scope: tuple[int, ...]
    rows: tuple[tuple[float, tuple[int, ...]], ...]
    kind: str  # "prob", "joint", "oneof", "ppddl"
    span: ast.Span | None = None


@dataclass(frozen=True, slots=True)
class FactoredBelief:
    certain: tuple[int, ...]  # fluent atom ids certainly true
    factors: tuple[BeliefFactor, ...]


@dataclass(frozen=True, slots=True)
class MutexGroup:
    """At most one of ``atoms`` is true: in every reachable state (``invariant``), or in
    every state of the initial belief's support only (``source == "belief"``)."""

    atoms: tuple[int, ...]
    source: str  # "invariant" or "belief"
    invariant: bool


@dataclass(slots=True)
class GroundTask:
    name: str
    domain_name: str
    dialect: str
    atoms: tuple[GAtom, ...]
    static_atoms: tuple[GAtom, ...]  # known true and never changed (folded away)
    actions: tuple[GAction, ...]
    observables: tuple[GAtom, ...]
    rules: tuple[GRule, ...]
    belief: FactoredBelief
    init: FactoredBelief | None  # the true initial state's distribution from :init
    goal: GDNF | None
    goal_reward: float
    action_schemas: tuple[str, ...]
    mutex_found: tuple[MutexGroup, ...] | None = None  # None: not synthesised yet
    timings: dict[str, float] = field(default_factory=dict)
    diagnostics: list[Diagnostic] = field(default_factory=list)
    summary_static_count: int = 0
    norm: object = None  # the NormTask, for dumps
    config: object = None

    @property
    def mutex_groups(self) -> tuple[MutexGroup, ...]:
        """The mutex groups (``ground/mutex.py``), synthesised on first read: planning never
        reads them (only the dumps and the POMDPX/PDDL writers do), and on a 100,000-action
        task they cost a seventh of the load. ``GroundConfig(find_mutex_groups=False)``
        gives none."""
        if self.mutex_found is None:
            if self.config is not None and not getattr(self.config, "find_mutex_groups", True):
                self.mutex_found = ()
            else:
                from popddl.ground.mutex import find_mutex_groups  # mutex imports this module

                t0 = time.perf_counter()
                self.mutex_found = tuple(find_mutex_groups(self))
                self.timings["mutex"] = time.perf_counter() - t0
        return self.mutex_found

    @mutex_groups.setter
    def mutex_groups(self, groups) -> None:
        self.mutex_found = tuple(groups)
