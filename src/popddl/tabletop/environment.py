"""The tabletop world behind the execution layer's environment protocol.

:class:`TabletopEnvironment` runs model actions on a :class:`popddl.tabletop.world.World`
and answers with :class:`popddl.execution.StepFeedback` and observed literals, so any agent
of :mod:`popddl.execution` (the bench's planners, the LLM methods) can act in the world.
:func:`sample_scene` draws a trial's initial scene.
"""

from __future__ import annotations

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.execution import StepFeedback
from popddl.problems import REPORT_ACTION
from popddl.problems.scene import fact_key, parse_fact


class TabletopEnvironment:
    """The tabletop world behind the environment protocol.

    Model action names ``skill(arg1,arg2)`` (or ``(skill arg1 arg2)``) are the world's skill
    names; ``report_completion`` is the world's report pseudo-skill. After each step the
    VLM's visual state gives the facts seen for certain (every predicate but the hidden ones)
    and, when consulted, the observed literals ``obs_<pred>(args)`` for hidden predicates it
    reported (the learner's observable naming).
    """

    def __init__(self, world, task, rewards, hidden_predicates, initial_scene=None):
        self.world = world
        self.initial_scene = initial_scene
        self.task = task
        self.rewards = rewards
        self.hidden = set(hidden_predicates)
        self.steps = []  # ExecutedStep records, for the world's progress metric
        self.last_visual: dict = {}
        self.irreversible = False
        self.reported = False

    def _skill(self, action: str):
        skill, args = parse_fact(action)
        if skill == REPORT_ACTION:
            from popddl.tabletop.skills import REPORT

            return REPORT, ()
        return skill, args

    def execute(self, action: str) -> StepFeedback:
        from popddl.tabletop.tasks import ExecutedStep

        skill, args = self._skill(action)
        before = self.world.state
        outcome, obs = self.world.execute(skill, args)
        step = ExecutedStep.of(outcome, before, self.world.state)
        self.steps.append(step)
        goal = self.task.goal_holds(self.world.state)
        reward = self.rewards.step_reward(step, goal)
        self.last_visual = dict(obs.visual_state)
        true = tuple(
            k for k, v in obs.visual_state.items() if v == 1 and parse_fact(k)[0] not in self.hidden
        )
        false = tuple(
            k for k, v in obs.visual_state.items() if v == 0 and parse_fact(k)[0] not in self.hidden
        )
        self.irreversible = self.irreversible or outcome.irreversible
        self.reported = self.reported or parse_fact(action)[0] == REPORT_ACTION
        return StepFeedback(
            reward=reward,
            terminal=self.reported or outcome.irreversible,
            success=outcome.success,
            facts_true=true,
            facts_false=false,
            duration=outcome.duration,
            irreversible=outcome.irreversible,
            info={"status": outcome.status},
        )

    def initial_observation(self) -> list[str]:
        return (
            self._literals(self.initial_scene.visual_state)
            if self.initial_scene is not None
            else []
        )

    def observe(self, action: str) -> list[str]:
        return self._literals(self.last_visual)

    def _literals(self, visual) -> list[str]:
        out = []
        for key, value in visual.items():
            pred, args = parse_fact(key)
            if pred in self.hidden and value is not None:
                lit = fact_key("obs_" + pred, args)
                out.append(lit if value == 1 else f"not {lit}")
        return out


SCENE_REDRAWS = 1000


def sample_scene(task, rng: np.random.Generator, settings: dict | None = None,
                 info: dict | None = None):
    """The trial's initial scene: ``task.sample_initial`` redrawn (from the same world
    stream) while the goal already holds, so every scene needs work, as the paper's do.
    Without this, 23% of ``cup_with_water`` scenes (no cup holds liquid) and 47% of
    ``cups_then_blocks`` scenes (both blocks in one drawer) are solved by reporting at once.
    ``settings["scenes"] = "any"`` keeps the first draw (the earlier behaviour). ``info``
    receives ``goal_at_start`` (the first draw satisfied the goal) and ``draws``."""
    info = {} if info is None else info
    state = task.sample_initial(rng)
    info["goal_at_start"] = bool(task.goal_holds(state))
    info["draws"] = 1
    if (settings or {}).get("scenes", "need-work") == "any":
        return state
    for _ in range(SCENE_REDRAWS):
        if not task.goal_holds(state):
            return state
        state = task.sample_initial(rng)
        info["draws"] += 1
    raise PopddlError(
        Diagnostic(
            "error",
            "B031",
            f"task {task.id!r}: no scene out of {SCENE_REDRAWS} draws needs work",
            expected="a scene where the goal does not hold at the start",
            found="the goal holds in every draw",
        )
    )
