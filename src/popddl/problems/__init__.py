"""Problem generation: initial belief from a scene and a prior, the goal, the report action."""

from popddl.problems.generate import (
    DEFAULT_LAMBDA,
    REPORT_ACTION,
    REPORTED,
    GeneratedProblem,
    HiddenFactor,
    generate_problem,
)
from popddl.problems.goal import parse_goal
from popddl.problems.prior import EmpiricalPrior, load_prior
from popddl.problems.scene import Scene, fact_key, load_scene, parse_fact

__all__ = [
    "DEFAULT_LAMBDA",
    "REPORTED",
    "REPORT_ACTION",
    "EmpiricalPrior",
    "GeneratedProblem",
    "HiddenFactor",
    "Scene",
    "fact_key",
    "generate_problem",
    "load_prior",
    "load_scene",
    "parse_fact",
    "parse_goal",
]
