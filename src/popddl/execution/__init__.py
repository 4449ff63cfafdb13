"""The closed loop: environment protocol, agent, online adaptation, execution with feedback."""

from popddl.execution.adaptation import DirichletAdaptation
from popddl.execution.agent import Agent, StepRecord, as_planner
from popddl.execution.environment import Environment, ModelEnvironment, StepFeedback
from popddl.execution.loop import EpisodeTrace, run_episode

__all__ = [
    "Agent",
    "DirichletAdaptation",
    "Environment",
    "EpisodeTrace",
    "ModelEnvironment",
    "StepFeedback",
    "StepRecord",
    "as_planner",
    "run_episode",
]
