"""How an episode of the closed loop ended, and the record one trial leaves.

:func:`episode_outcome` names the ending (success, a false report, an irreversible failure,
the step limit) and :class:`EpisodeResult` holds everything a trial contributes to a
results table. They sit below both the bench (:mod:`popddl.bench`), which aggregates them,
and the LLM methods (:mod:`popddl.llm.methods`), which produce them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field


def median(values: Sequence[float]) -> float:
    v = sorted(float(x) for x in values)
    if not v:
        return math.nan
    m = len(v) // 2
    return v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m])


# Why an episode ended, for the results' failure column.
OUTCOMES = ("success", "false_report", "irreversible_failure", "step_limit", "error")


def episode_outcome(reported: bool, goal_holds: bool, irreversible: bool,
                    step_limit: int) -> tuple[str, str]:
    """How an episode ended, and why, in the words every results row uses."""
    if reported and goal_holds:
        return "success", "reported completion with the goal achieved"
    if irreversible:
        return "irreversible_failure", "a cup holding liquid was knocked over"
    if reported:
        return "false_report", "reported completion but the goal did not hold"
    return "step_limit", f"no report within {step_limit} steps"


@dataclass
class EpisodeResult:
    """Everything one trial contributes to the results."""

    method: str
    task: str
    trial: int
    seed: int
    outcome: str  # one of OUTCOMES
    success: bool
    steps: int
    task_progress: float
    cumulative_reward: float
    discounted_reward: float
    planning_times: list[float]
    observation_calls: int
    explanation: str = ""
    achieved: list[str] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    work: list[int] = field(default_factory=list)  # search trials / simulations per step
    charged_latency: list[float] = field(default_factory=list)  # seconds charged per step
    goal_at_start: bool = False  # the scene first drawn already satisfied the goal

    @property
    def planning_time_per_step(self) -> float:
        return sum(self.planning_times) / len(self.planning_times) if self.planning_times else 0.0

    @property
    def charged_latency_per_step(self) -> float:
        c = self.charged_latency
        return sum(c) / len(c) if c else 0.0

    def to_json(self) -> dict:
        return {
            "method": self.method,
            "task": self.task,
            "trial": self.trial,
            "seed": self.seed,
            "outcome": self.outcome,
            "success": self.success,
            "steps": self.steps,
            "task_progress": self.task_progress,
            "cumulative_reward": self.cumulative_reward,
            "discounted_reward": self.discounted_reward,
            "goal_at_start": self.goal_at_start,
            "work_per_step": list(self.work),
            "charged_latency_per_step": self.charged_latency_per_step,
            "planning_time_per_step": self.planning_time_per_step,
            "planning_time_median": median(self.planning_times),
            "observation_calls": self.observation_calls,
            "explanation": self.explanation,
            "achieved": list(self.achieved),
            "actions": list(self.actions),
        }
