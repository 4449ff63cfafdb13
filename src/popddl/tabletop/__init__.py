"""The simulated tabletop: world, skills, perception (simulated VLM), tasks, demonstrations,
and the world's true model as PO-PDDL text.

Nothing in :mod:`popddl.learn` may import this package: the learner sees only the dataset on
disk (``tests/dataset/test_separation.py`` enforces it).
"""

from popddl.tabletop.domain import reference_domain, reference_problem
from popddl.tabletop.perception import Perception, PerceptionConfig
from popddl.tabletop.skills import (
    REPORT,
    SkillOutcome,
    WorldConfig,
    action_text,
    parse_action_text,
    right_drawer_grasps_unreliable,
)
from popddl.tabletop.state import WorldState
from popddl.tabletop.tasks import TASKS, RewardScheme, Task, get_task
from popddl.tabletop.world import World

__all__ = [
    "REPORT",
    "TASKS",
    "Perception",
    "PerceptionConfig",
    "RewardScheme",
    "SkillOutcome",
    "Task",
    "World",
    "WorldConfig",
    "WorldState",
    "action_text",
    "get_task",
    "parse_action_text",
    "reference_domain",
    "reference_problem",
    "right_drawer_grasps_unreliable",
]
