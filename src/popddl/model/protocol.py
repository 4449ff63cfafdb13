"""The model protocol: everything a solver or belief updater may ask of a POMDP.

Solvers depend on this module only, never on the parser or the grounder, so a hand-written
30-line Tiger satisfies it as well as a compiled PO-PDDL problem does.

Conventions
-----------
* A **state** is a row of ``state_words`` unsigned 64-bit words (a bit set of ground
  atoms for compiled models); a batch of states is a ``uint64`` array ``(n, state_words)``.
* **Actions** are integers ``0 .. num_actions-1``. ``INIT`` (-1) stands for "no action yet"
  and is only used to ask for the initial observation.
* **Observations** are non-negative ``int64`` ids; equal ids mean equal observations.
  ``observation_name`` renders one for people.
* **Randomness** comes in as one ``uint64`` seed per state (``seeds``, shape ``(n,)``); a
  model turns a seed into as many uniforms as it needs with
  :func:`popddl.model.random.uniforms`. The same (state, action, seed) always gives the same
  result, which is what DESPOT's fixed scenario streams need.
* **Inapplicable actions.** ``step`` on a state where the action's precondition is false
  leaves the state unchanged, pays ``inapplicable_reward``, reports outcome ``-1`` and
  samples the observation in the unchanged state. Solvers should prefer actions that
  ``applicable`` allows; this rule only keeps a batch well defined.
* **Optional batch of actions.** A model may also offer ``step_many(states, actions,
  seeds)`` (one action per state); rollouts use it when present.
* **Termination.** ``step`` reports ``terminal`` when the successor satisfies the goal
  (the goal reward, if any, is already in ``rewards``). Terminal states are absorbing;
  solvers do not step them.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

INIT = -1
"""Pseudo-action for the initial observation (``:last-action init``)."""


class StepBatch(NamedTuple):
    next_states: np.ndarray  # uint64 (n, state_words)
    rewards: np.ndarray  # float64 (n,)
    observations: np.ndarray  # int64 (n,)
    terminal: np.ndarray  # bool (n,)
    outcomes: np.ndarray  # int32 (n,): index of the realized outcome, -1 if inapplicable


@runtime_checkable
class InitialBelief(Protocol):
    """The initial belief b0."""

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` states drawn from b0, ``uint64 (n, state_words)``."""
        ...

    def enumerate(self, limit: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
        """The support of b0 and its probabilities (summing to 1).

        Raises :class:`popddl.diagnostics.PopddlError` if the support exceeds ``limit``.
        """
        ...


@runtime_checkable
class POMDPModel(Protocol):
    num_actions: int
    state_words: int
    inapplicable_reward: float

    def action_name(self, action: int) -> str: ...

    def observation_name(self, observation: int) -> str: ...

    def initial_belief(self) -> InitialBelief: ...

    def applicable(self, states: np.ndarray) -> np.ndarray:
        """``bool (n, num_actions)``: which actions each state allows."""
        ...

    def step(self, states: np.ndarray, action: int, seeds: np.ndarray) -> StepBatch:
        """Sample a successor, reward, observation and terminal flag for every state."""
        ...

    def observe(self, states: np.ndarray, action: int, seeds: np.ndarray) -> np.ndarray:
        """Sample an observation in each (successor) state after ``action`` (or ``INIT``)."""
        ...

    def observation_likelihood(
        self, states: np.ndarray, action: int, observation: int
    ) -> np.ndarray:
        """``Z(o | s', a)`` for each successor state, ``float64 (n,)``; agrees with ``observe``."""
        ...

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        """``bool (n,)``: the state satisfies the goal."""
        ...


@runtime_checkable
class EnumerableModel(POMDPModel, Protocol):
    """Exact transition and observation distributions, for exact beliefs and solvers."""

    def successors(
        self, states: np.ndarray, action: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All outcomes of ``action`` in each state.

        Returns ``next_states uint64 (n, k, state_words)``, ``probs float64 (n, k)`` and
        ``rewards float64 (n, k)``; rows are padded with probability-0 entries. Column ``j``
        is outcome ``j`` of ``step`` (what ``StepBatch.outcomes`` reports), so a belief can
        condition on the realized outcome. The reward includes the goal reward when the
        successor satisfies the goal.
        """
        ...

    def observation_distribution(
        self, state: np.ndarray, action: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """All observations after ``action`` (or ``INIT``) in one successor state:
        ``ids int64 (m,)`` and ``probs float64 (m,)`` summing to 1."""
        ...
