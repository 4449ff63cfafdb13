"""The ground-truth tabletop simulator: the environment the closed loop acts in.

It is its own code, not a PO-PDDL model: :mod:`popddl.tabletop.state` holds the scene,
:mod:`popddl.tabletop.skills` the skills' physics and numbers, and
:mod:`popddl.tabletop.perception` the simulated VLM. :class:`World` ties them to one seeded
Generator so the same seed gives the same trace.
"""

from __future__ import annotations

import copy

import numpy as np

from popddl.tabletop.perception import Observation, Perception, PerceptionConfig, SceneObservation
from popddl.tabletop.skills import (
    REPORT,
    SkillOutcome,
    WorldConfig,
    execute,
    parse_action_text,
)
from popddl.tabletop.state import WorldState

__all__ = ["World", "WorldConfig", "WorldState"]


class World:
    """A running scene. ``execute`` returns the skill's outcome and what the VLM then sees."""

    def __init__(
        self,
        state: WorldState,
        rng: np.random.Generator,
        config: WorldConfig | None = None,
        perception: PerceptionConfig | None = None,
    ):
        if not isinstance(rng, np.random.Generator):
            raise TypeError("World needs an explicit numpy.random.Generator")
        self.state = state
        self.rng = rng
        self.config = config or WorldConfig()
        self.perception = Perception(perception or PerceptionConfig())
        self.elapsed = 0.0
        self.irreversible = False

    def copy(self) -> World:
        """An independent copy (state, Generator position and VLM memory included)."""
        return copy.deepcopy(self)

    def observe_initial(self) -> SceneObservation:
        return self.perception.initial(self.state, self.rng)

    def execute(self, skill: str, args: tuple[str, ...] = ()) -> tuple[SkillOutcome, Observation]:
        after, outcome = execute(self.state, skill, tuple(args), self.config, self.rng)
        self.state = after
        self.elapsed += outcome.duration
        self.irreversible = self.irreversible or outcome.irreversible
        if skill == REPORT:
            return outcome, Observation({}, "", outcome.label)
        return outcome, self.perception.observe(after, outcome, self.rng)

    def execute_text(self, text: str) -> tuple[SkillOutcome, Observation]:
        skill, args = parse_action_text(text, self.state)
        return self.execute(skill, args)
