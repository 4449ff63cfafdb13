"""The closed loop: plan, act, perceive, update until the agent reports or the step limit.

The episode ends when the world reports ``terminal`` (the agent's report-completion action
ends every generated task; a terminal irreversible failure also ends it) or after
``max_steps`` actions. **Planning latency is charged in the reward**: each step pays
``latency_cost`` per second the planner thought (default 1.0, the unit of the learned action
costs, which are durations in seconds). Both the undiscounted and the discounted return
(``discount``, default 0.95 like the authors' runtime) are reported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from popddl.execution.agent import Agent, StepRecord
from popddl.execution.environment import Environment


@dataclass
class EpisodeTrace:
    steps: list[StepRecord] = field(default_factory=list)
    total_reward: float = 0.0
    discounted_reward: float = 0.0
    observation_calls: int = 0
    ended_by: str = "step_limit"  # "terminal" or "step_limit"
    initial_conditioned: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def planning_times(self) -> list[float]:
        return [s.planning_time for s in self.steps]


def run_episode(
    agent: Agent,
    env: Environment,
    max_steps: int,
    *,
    latency_cost: float = 1.0,
    discount: float = 0.95,
    on_step: Callable[[StepRecord], None] | None = None,
) -> EpisodeTrace:
    trace = EpisodeTrace()
    gamma = 1.0
    initial = getattr(env, "initial_observation", None)
    if initial is not None:
        # The scene perceived before acting; the model's ``init`` rules say what it is worth.
        trace.initial_conditioned = agent.initial_update(initial())
    for t in range(max_steps):
        action, elapsed = agent.plan()
        name = agent.model.action_name(action)
        feedback = env.execute(name)
        consulted, observation = agent.act_update(
            action, feedback, lambda n=name: env.observe(n), f"step {t + 1}"
        )
        reward = feedback.reward - latency_cost * elapsed
        trace.total_reward += reward
        trace.discounted_reward += gamma * reward
        gamma *= discount
        record = StepRecord(
            t + 1,
            name,
            elapsed,
            reward,
            feedback,
            consulted,
            None if observation is None else agent.model.observation_name(observation),
            agent.describe(),
        )
        trace.steps.append(record)
        if on_step is not None:
            on_step(record)
        if feedback.terminal:
            trace.ended_by = "terminal"
            break
    trace.observation_calls = agent.observation_calls
    trace.warnings = list(agent.warnings)
    return trace
