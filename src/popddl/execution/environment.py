"""The environment protocol: what the closed loop asks of a world (simulated or real).

The agent proposes an action by name; the world executes it and reports a
:class:`StepFeedback`: the reward it paid (action cost, -300 for an irreversible failure),
whether the episode is over, the facts it sees **for certain** after the step (fully
observable predicates: object locations, drawers open or closed, the gripper), and the
realized outcome when it knows one (the skill succeeded or not, or the model's effect-mode
index). The observation module (the simulated VLM, or an operator typing literals) is a
separate call, :meth:`Environment.observe`, so the loop can consult it only when the model
says the action is informative, and count those calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from popddl.model.random import draw_seeds


@dataclass
class StepFeedback:
    reward: float = 0.0
    terminal: bool = False
    success: bool | None = None  # the paper's outcome label Y, when reported
    outcome: int | None = None  # model effect-mode index, when the world knows it
    facts_true: tuple[str, ...] = ()  # atoms seen true for certain (model atom names)
    facts_false: tuple[str, ...] = ()  # atoms seen false for certain
    duration: float = 0.0  # seconds the skill took (already part of ``reward``)
    irreversible: bool = False
    info: dict = field(default_factory=dict)


@runtime_checkable
class Environment(Protocol):
    def execute(self, action: str) -> StepFeedback: ...

    def observe(self, action: str) -> int | list[str]:
        """Consult the observation module after ``action``: an observation id of the
        agent's model, or observed literals such as ``["obs_in(blue_block,green_drawer)",
        "(not obs_has_dark_liquid(pink_cup))"]`` for the agent to encode."""
        ...


class ModelEnvironment:
    """A world simulated by a model on the protocol (the oracle's world, tests, toys).

    The true state is one packed row; ``certain_atoms`` are the bit indices the world
    reports for certain after every step (none by default: the language alone).
    """

    def __init__(
        self,
        model,
        state: np.ndarray,
        rng: np.random.Generator,
        certain_bits: np.ndarray | None = None,
        atom_name=None,
    ):
        self.model = model
        self.state = np.asarray(state, dtype=np.uint64).reshape(1, -1)
        self.rng = rng
        self.certain_bits = np.asarray([] if certain_bits is None else certain_bits, dtype=np.int64)
        self.atom_name = atom_name
        self.last_action: int | None = None
        self.observation_calls = 0
        self._names = {model.action_name(a): a for a in range(model.num_actions)}

    def _certain(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        if not len(self.certain_bits) or self.atom_name is None:
            return (), ()
        words = self.state[0]
        true, false = [], []
        for b in self.certain_bits:
            bit = (int(words[b // 64]) >> (b % 64)) & 1
            (true if bit else false).append(self.atom_name(int(b)))
        return tuple(true), tuple(false)

    def execute(self, action: str) -> StepFeedback:
        a = self._names[action]
        batch = self.model.step(self.state, a, draw_seeds(self.rng, 1))
        self.state = batch.next_states
        self.last_action = a
        self._pending_obs = int(batch.observations[0])
        true, false = self._certain()
        outcome = int(batch.outcomes[0])
        return StepFeedback(
            reward=float(batch.rewards[0]),
            terminal=bool(batch.terminal[0]),
            success=outcome >= 0,
            outcome=outcome,
            facts_true=true,
            facts_false=false,
        )

    def observe(self, action: str) -> int:
        # The observation drawn with the step: one sample of Z(o | s', a).
        self.observation_calls += 1
        return self._pending_obs
