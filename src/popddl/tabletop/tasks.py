"""The paper's five evaluation tasks: initial scenes, goals, progress, rewards, plan lengths.

Each :class:`Task` gives its instruction, step limit, a seeded sampler of initial scenes
(the randomization the paper describes: which drawer holds each block, swapped cup
positions, liquid in the cups, distractor placement), a goal check on the true world state,
the goal as a PDDL condition over the perception vocabulary, and the key progress subtasks
of the paper's appendix as a progress function over an executed episode.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.tabletop.skills import (
    REPORT,
    SKILLS,
    SkillOutcome,
    trained_skills,
)
from popddl.tabletop.state import (
    BOX,
    CUPS,
    DISTRACTOR_SPOTS,
    DISTRACTORS,
    DRAWERS,
    WorldState,
    category,
    place_front,
    place_in,
    place_top,
)

TASK_BLOCKS = ("blue_block", "red_block")


# ---------------------------------------------------------------------------------------
# Executed episodes, as the progress metric and the rewards see them


@dataclass(frozen=True, slots=True)
class ExecutedStep:
    """One executed step: the skill, its outcome and the true states around it."""

    skill: str
    args: tuple[str, ...]
    status: str  # SkillOutcome.status
    before: WorldState
    after: WorldState
    duration: float = 0.0

    @property
    def success(self) -> bool:
        return self.status == "success"

    @staticmethod
    def of(outcome: SkillOutcome, before: WorldState, after: WorldState) -> ExecutedStep:
        return ExecutedStep(outcome.skill, outcome.args, outcome.status, before, after,
                            outcome.duration)


@dataclass(frozen=True, slots=True)
class RewardScheme:
    """The paper's reward: +500 for a true completion report, -100 for a false one, -300
    for an irreversible failure, minus time (action duration plus planning latency, in
    seconds, times ``per_second``)."""

    goal: float = 500.0
    false_report: float = -100.0
    irreversible: float = -300.0
    per_second: float = 1.0

    def step_reward(self, step: ExecutedStep, goal_holds: bool, planning_seconds: float = 0.0) -> float:
        reward = -self.per_second * (step.duration + planning_seconds)
        if step.skill == REPORT:
            reward += self.goal if goal_holds else self.false_report
        if step.status == "irreversible":
            reward += self.irreversible
        return reward


# ---------------------------------------------------------------------------------------
# Progress subtasks

Bindings = tuple[tuple[str, str], ...]


@dataclass(frozen=True, slots=True)
class Subtask:
    """A key progress subtask: ``match(step, goal_holds, bindings)`` returns the new
    bindings (e.g. which cup was picked) when the step achieves it, else None."""

    name: str
    match: Callable[[ExecutedStep, bool, dict], dict | None]


def _succeeded(prefix: str, test=None, bind: str | None = None, same: str | None = None):
    def match(step: ExecutedStep, goal_holds: bool, bindings: dict):
        if not step.success or not step.skill.startswith(prefix):
            return None
        if test is not None and not test(step):
            return None
        if same is not None and bindings.get(same) != step.args[0]:
            return None
        if bind is not None:
            return {**bindings, bind: step.args[0]}
        return bindings

    return match


def _is(kind: str):
    return lambda step: category(step.args[0]) == kind


def _report(step: ExecutedStep, goal_holds: bool, bindings: dict):
    return bindings if step.skill == REPORT and goal_holds else None


PUSH_BOX = Subtask("push the black box to the yellow drawer",
                   _succeeded("push_object_", lambda s: s.args[2] == "yellow_drawer"))
REPORT_GOAL = Subtask("report goal completion", _report)
OPEN = Subtask("open one of the drawers", _succeeded("open_object_"))
CLOSE = Subtask("close one of the drawers", _succeeded("close_object_"))
PICK_BLOCK = Subtask("pick one of the blocks", _succeeded("pick_up_", _is("block"), bind="block"))
PLACE_BLOCK_TOP = Subtask("place the same block on top of one of the drawers",
                          _succeeded("place_object_on_top_of_", same="block"))
PLACE_BLOCK_IN = Subtask("place the same block in one of the drawers",
                         _succeeded("place_object_into_", same="block"))
LOOK_CUP = Subtask("look into one of the cups", _succeeded("look_into_object_in_front_of_"))
PICK_CUP = Subtask("pick one of the cups", _succeeded("pick_up_", _is("cup"), bind="cup"))
PLACE_CUP_DRAWER = Subtask("place the same cup on one of the drawers",
                           _succeeded("place_object_on_top_of_", same="cup"))
PLACE_CUP_GREEN = Subtask("place the same cup on the green drawer",
                          _succeeded("place_object_on_top_of_", lambda s: s.args[1] == "green_drawer",
                                     same="cup"))


def progress_count(groups: Sequence[Sequence[Subtask]], steps: Sequence[ExecutedStep],
                   goal_holds: Callable[[WorldState], bool]) -> int:
    """How many subtasks the episode achieved, groups in order, each group's members in any
    order; a subtask counts only once everything before its group is achieved. The best
    assignment of steps to subtasks is found by a small search (an agent that picks a cup,
    puts it back and picks the other still gets credit for the second)."""
    flags = tuple(goal_holds(s.after) for s in steps)
    n = len(steps)

    @cache
    def best(i: int, group: int, done: frozenset, bindings: Bindings) -> int:
        if group == len(groups) or i == n:
            return 0
        result = best(i + 1, group, done, bindings)  # this step achieves nothing new
        for k, subtask in enumerate(groups[group]):
            if k in done:
                continue
            new = subtask.match(steps[i], flags[i], dict(bindings))
            if new is None:
                continue
            now = done | {k}
            nb = tuple(sorted(new.items()))
            if len(now) == len(groups[group]):
                result = max(result, 1 + best(i + 1, group + 1, frozenset(), nb))
            else:
                result = max(result, 1 + best(i + 1, group, now, nb))
        return result

    return best(0, 0, frozenset(), ())


# ---------------------------------------------------------------------------------------
# Tasks


@dataclass(frozen=True)
class Task:
    id: str
    number: int
    instruction: str
    step_limit: int
    subtasks: tuple[tuple[Subtask, ...], ...]
    layout: SceneLayout
    _goal: Callable[[WorldState], bool]
    _goal_pddl: Callable[[WorldState], str]

    def sample_initial(self, rng: np.random.Generator, distractors: int = 0) -> WorldState:
        """A randomized initial scene (drawers closed), with ``distractors`` distractors."""
        spec = self.layout.sample(rng)
        placed = {}
        if distractors:
            if distractors > min(len(DISTRACTORS), len(DISTRACTOR_SPOTS)):
                raise ValueError(f"at most {len(DISTRACTORS)} distractors")
            names = rng.choice(len(DISTRACTORS), size=distractors, replace=False)
            spots = rng.choice(len(DISTRACTOR_SPOTS), size=distractors, replace=False)
            placed = {DISTRACTORS[i]: DISTRACTOR_SPOTS[j] for i, j in zip(names, spots, strict=False)}
        return WorldState.build(spec["places"], liquid=spec["liquid"], distractors=placed)

    def goal_holds(self, state: WorldState) -> bool:
        return self._goal(state)

    def goal_pddl(self, state: WorldState) -> str:
        """The goal as a PDDL condition over the perception vocabulary (ground)."""
        return self._goal_pddl(state)

    def progress(self, steps: Sequence[ExecutedStep]) -> float:
        """Fraction of the key progress subtasks achieved by the episode."""
        total = sum(len(g) for g in self.subtasks)
        return progress_count(self.subtasks, steps, self.goal_holds) / total

    @property
    def subtask_names(self) -> list[str]:
        return [s.name for g in self.subtasks for s in g]


@dataclass(frozen=True, slots=True)
class SceneLayout:
    """Where a task puts things; the randomized parts are block drawers, cup swap, liquid."""

    box_on: str
    cups: str  # "front": one cup in front of each drawer; "top": both on the green drawer

    def build(self, block_drawers: Sequence[str], swapped: bool, liquid: Sequence[str]) -> dict:
        places = {b: place_in(d) for b, d in zip(TASK_BLOCKS, block_drawers, strict=False)}
        if self.cups == "front":
            order = CUPS[::-1] if swapped else CUPS
            places[order[0]] = place_front("yellow_drawer")
            places[order[1]] = place_front("green_drawer")
        else:
            places.update({c: place_top("green_drawer") for c in CUPS})
        places[BOX] = place_top(self.box_on)
        return {"places": places, "liquid": list(liquid)}

    def sample(self, rng: np.random.Generator) -> dict:
        # A fixed number of draws per scene, whatever the layout.
        drawers = [DRAWERS[int(i)] for i in rng.integers(0, 2, size=len(TASK_BLOCKS))]
        swapped = bool(rng.random() < 0.5)
        liquid = [c for c, u in zip(CUPS, rng.random(len(CUPS)), strict=False) if u < 0.5]
        return self.build(drawers, swapped, liquid)

    def all_scenes(self) -> list[WorldState]:
        """Every scene the randomization can produce (without distractors), each once; all
        are equally likely."""
        scenes = []
        liquids = [(), ("pink_cup",), ("green_cup",), ("pink_cup", "green_cup")]
        for drawers in _product(DRAWERS, len(TASK_BLOCKS)):
            for swapped in (False, True) if self.cups == "front" else (False,):
                for liquid in liquids:
                    spec = self.build(drawers, swapped, liquid)
                    scenes.append(WorldState.build(spec["places"], liquid=spec["liquid"]))
        return scenes


def _spec(box_on: str, cups: str) -> SceneLayout:
    return SceneLayout(box_on, cups)


def _all_closed(s: WorldState) -> bool:
    return not s.open


def _blocks_together(s: WorldState) -> bool:
    where = {s.place(b) for b in s.of("block")}
    return len(where) == 1 and next(iter(where)).startswith("in:")


def _cups_ok_for_liquid(s: WorldState) -> bool:
    for cup in s.of("cup"):
        if cup in s.knocked_over:
            return False
        place = s.place(cup)
        if cup in s.liquid:
            if place != place_top("green_drawer"):
                return False
        elif not place.startswith("front:"):
            return False
    return True


def _closed_pddl() -> list[str]:
    return [f"(not (open {d}))" for d in DRAWERS]


def _and(parts: list[str]) -> str:
    return "(and " + " ".join(parts) + ")" if len(parts) != 1 else parts[0]


def _or(parts: list[str]) -> str:
    return "(or " + " ".join(parts) + ")" if len(parts) != 1 else parts[0]


def _goal_push(s):
    return s.place(BOX) == place_top("yellow_drawer")


def _pddl_push(s):
    return f"(on_top_of {BOX} yellow_drawer)"


def _goal_block_on_top(s):
    on_top = any(s.place(b).startswith("top:") for b in s.of("block"))
    return on_top and _all_closed(s)


def _pddl_block_on_top(s):
    tops = [f"(on_top_of {b} {d})" for b in s.of("block") for d in DRAWERS]
    return _and([_or(tops), *_closed_pddl()])


def _goal_cups(s):
    return _cups_ok_for_liquid(s)


def _pddl_cups(s):
    parts = []
    for c in s.of("cup"):
        parts.append(f"(imply (has_dark_liquid {c}) (on_top_of {c} green_drawer))")
        table = _or([f"(in_front_of {c} {d})" for d in DRAWERS])
        parts.append(f"(imply (not (has_dark_liquid {c})) {table})")
    return _and(parts)


def _goal_blocks(s):
    return _blocks_together(s) and _all_closed(s)


def _pddl_blocks(s):
    same = _or([_and([f"(in {b} {d})" for b in s.of("block")]) for d in DRAWERS])
    return _and([same, *_closed_pddl()])


def _goal_blocks_cups(s):
    cups_up = all(s.place(c) == place_top("green_drawer") for c in s.of("cup"))
    return _goal_blocks(s) and cups_up


def _pddl_blocks_cups(s):
    same = _or([_and([f"(in {b} {d})" for b in s.of("block")]) for d in DRAWERS])
    cups = [f"(on_top_of {c} green_drawer)" for c in s.of("cup")]
    return _and([same, *cups, *_closed_pddl()])


TASKS: dict[str, Task] = {
    t.id: t
    for t in (
        Task("push_box", 1, "push the black box to the top of the yellow drawer", 5,
             ((PUSH_BOX,), (REPORT_GOAL,)),
             _spec("green_drawer", "front"), _goal_push, _pddl_push),
        Task("block_in_drawer", 2,
             "put one block on top of one drawer, and close all the drawers", 10,
             ((OPEN,), (PICK_BLOCK,), (PLACE_BLOCK_TOP,), (CLOSE,), (REPORT_GOAL,)),
             # The box and both cups share the green top, leaving the yellow top free: the
             # demonstrations place blocks only on the yellow top (as the paper's do).
             _spec("green_drawer", "top"), _goal_block_on_top, _pddl_block_on_top),
        Task("cup_with_water", 3,
             "place all cups with dark liquid on the top of the green drawer, and keep all "
             "cups without dark liquid on the table", 10,
             ((LOOK_CUP, PUSH_BOX), (PICK_CUP,), (PLACE_CUP_GREEN,), (REPORT_GOAL,)),
             _spec("green_drawer", "front"), _goal_cups, _pddl_cups),
        Task("cups_then_blocks", 4, "put all blocks in the same drawer, and close all drawers", 15,
             ((PICK_CUP,), (PLACE_CUP_DRAWER,), (OPEN,), (PICK_BLOCK,), (PLACE_BLOCK_IN,),
              (CLOSE,), (REPORT_GOAL,)),
             _spec("yellow_drawer", "front"), _goal_blocks, _pddl_blocks),
        Task("box_cups_blocks", 5,
             "put all blocks in the same drawer, place all cups on the top of the green "
             "drawer, and close all drawers", 15,
             ((PUSH_BOX,), (PICK_CUP,), (PLACE_CUP_DRAWER,), (OPEN,), (PICK_BLOCK,),
              (PLACE_BLOCK_IN,), (CLOSE,), (REPORT_GOAL,)),
             _spec("green_drawer", "front"), _goal_blocks_cups, _pddl_blocks_cups),
    )
}


def get_task(task_id: str) -> Task:
    try:
        return TASKS[task_id]
    except KeyError:
        raise PopddlError(Diagnostic("error", "B401", f"unknown task {task_id!r}",
                                     expected=", ".join(TASKS), found=task_id)) from None


def initial_states(task: Task) -> list[WorldState]:
    """Every initial scene of the task's randomization (without distractors or liquid)."""
    return task.layout.all_scenes()


def _product(items, repeat):
    if repeat == 0:
        yield ()
        return
    for head in items:
        for tail in _product(items, repeat - 1):
            yield (head, *tail)


def optimal_plan_length(task: Task, start: WorldState, limit: int = 30) -> int:
    """Fewest skills from ``start`` to the goal when every skill succeeds and the true state
    is known (breadth-first search over world states; the report action is not counted)."""
    if task.goal_holds(start):
        return 0
    ground = [(k, a) for k, a in trained_skills(start) if SKILLS[k].kind == "manipulation"]
    frontier = deque([(start, 0)])
    seen = {start}
    while frontier:
        state, depth = frontier.popleft()
        if depth >= limit:
            break
        for skill, args in ground:
            spec = SKILLS[skill]
            if spec.precondition(state, args) is not None:
                continue
            nxt = spec.effect(state, args)
            if nxt in seen:
                continue
            if task.goal_holds(nxt):
                return depth + 1
            seen.add(nxt)
            frontier.append((nxt, depth + 1))
    raise PopddlError(Diagnostic("error", "B402", f"{task.id}: no plan within {limit} skills",
                                 found=start.describe()))


def _masked(state: WorldState, skill: str | None = None, args: tuple[str, ...] = ()) -> tuple:
    """What perfect perception reports after a skill: every block's place unless it is in a
    closed drawer, and a cup's content only right after looking into it."""
    out = []
    for block in state.of("block"):
        place = state.place(block)
        hidden = place.startswith("in:") and not state.is_open(place[3:])
        out.append("?" if hidden else place)
    if skill is not None and skill.startswith("look_into_object_in_front_of_"):
        out.append(args[0] in state.liquid)
    return tuple(out)


def expected_plan_length_hidden(task: Task, layout_scenes: Sequence[WorldState] | None = None,
                                max_depth: int = 16) -> float:
    """Mean optimal plan length when what the paper hides stays hidden until perceived.

    Execution and perception are perfect, but the blocks' drawers are unknown until a
    drawer is opened, cup contents are unknown until looked into, and the agent must *know*
    the goal holds before it stops. The belief starts uniform over the scenes that look the
    same; the value is the expected number of skills of the optimal contingent plan (report
    not counted), averaged over all scenes. Solved exactly by value iteration over the
    reachable belief states (sets of scenes).
    """
    scenes = list(layout_scenes or initial_states(task))
    groups: dict[tuple, list[WorldState]] = {}
    for s in scenes:
        known = tuple((o, p) for o, p in s.places if category(o) != "block")
        groups.setdefault(known + _masked(s), []).append(s)
    total = 0.0
    for members in groups.values():
        total += _belief_value(task, frozenset(members), max_depth) * len(members)
    return total / len(scenes)


def _belief_value(task: Task, root: frozenset, max_depth: int) -> float:
    ground = trained_skills(next(iter(root)))
    transitions: dict[frozenset, list[list[tuple[float, frozenset]]]] = {}
    frontier = [root]
    depth = 0
    while frontier and depth < max_depth:
        nxt_frontier = []
        for belief in frontier:
            if belief in transitions:
                continue
            moves = []
            if not all(task.goal_holds(s) for s in belief):
                for skill, args in ground:
                    spec = SKILLS[skill]
                    if any(spec.precondition(s, args) is not None for s in belief):
                        continue  # the agent only acts when sure the skill can run
                    children: dict[tuple, set] = {}
                    for s in belief:
                        after = spec.effect(s, args)
                        children.setdefault(_masked(after, skill, args), set()).add(after)
                    split = [(len(c) / len(belief), frozenset(c)) for c in children.values()]
                    if all(child == belief for _, child in split):
                        continue
                    moves.append(split)
                    nxt_frontier.extend(child for _, child in split)
            transitions[belief] = moves
        frontier = nxt_frontier
        depth += 1
    value = {b: (0.0 if all(task.goal_holds(s) for s in b) else float("inf")) for b in transitions}
    for _ in range(max_depth + 2):  # costs are positive: converges within the depth bound
        changed = False
        for belief, moves in transitions.items():
            if value[belief] == 0.0:
                continue
            best = value[belief]
            for split in moves:
                cost = 1.0 + sum(p * value.get(child, float("inf")) for p, child in split)
                if cost < best - 1e-12:
                    best = cost
            if best < value[belief]:
                value[belief] = best
                changed = True
        if not changed:
            break
    return value[root]
