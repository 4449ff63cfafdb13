"""Grounding limits and model options, in one frozen object (no module-level settings)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class GroundConfig:
    """Every knob of the grounding chain.

    ``dnf_limit`` bounds the clauses of one condition in disjunctive normal form;
    ``max_outcomes`` the flattened outcomes of one action (products of independent
    ``probabilistic`` effects multiply); ``max_ground_actions`` and ``max_atoms`` stop a
    runaway grounding with a located error instead of exhausting memory.
    ``inapplicable_reward`` is what ``step`` pays for an action whose precondition is false
    (see ``popddl.model.protocol``). ``probability_tolerance`` is how far a PPDDL branch sum
    may exceed 1 before it is an error. ``max_observation_support`` bounds the exact
    observation distribution enumerated for one pattern of enabled rules.
    """

    dnf_limit: int = 4096
    max_outcomes: int = 4096
    max_ground_actions: int = 2_000_000
    max_atoms: int = 2_000_000
    inapplicable_reward: float = -100.0
    probability_tolerance: float = 1e-6
    max_observation_support: int = 1 << 16
    find_mutex_groups: bool = True


DEFAULT_CONFIG = GroundConfig()
