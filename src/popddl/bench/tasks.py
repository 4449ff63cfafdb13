"""The five evaluation tasks as the bench sees them: ids, step limits, progress subtasks.

Progress subtasks are the paper's (appendix "Evaluation Tasks and Progress Metrics"),
judged on the world's true facts (see :mod:`popddl.bench.metrics`). The world's own task
definitions (goal conditions, scenes, rewards) come from :mod:`popddl.tabletop`.
"""

from __future__ import annotations

from dataclasses import dataclass

from popddl.bench.metrics import ProgressSpec, Subtask
from popddl.diagnostics import Diagnostic, PopddlError

C = (("?c", "cup"),)
B = (("?b", "block"),)
D = (("?d", "drawer"),)

PUSH = Subtask(
    "push the black box to the yellow drawer",
    "becomes_true",
    "on_top_of",
    ("black_box", "yellow_drawer"),
)
REPORT = Subtask("report goal completion", "report")
OPEN = Subtask("open one of the drawers", "becomes_true", "open", ("?d",), D)
CLOSE = Subtask("close one of the drawers", "becomes_false", "open", ("?e",), (("?e", "drawer"),))
PICK_CUP = Subtask("pick one of the cups", "becomes_true", "gripper_holding", ("?c",), C)
PLACE_CUP_TOP = Subtask(
    "place the same cup on one of the drawers",
    "becomes_true",
    "on_top_of",
    ("?c", "?t"),
    (("?t", "drawer"),),
)
PLACE_CUP_GREEN = Subtask(
    "place the same cup on the green drawer", "becomes_true", "on_top_of", ("?c", "green_drawer")
)
PICK_BLOCK = Subtask("pick one of the blocks", "becomes_true", "gripper_holding", ("?b",), B)
PLACE_BLOCK_TOP = Subtask(
    "place the same block on top of one of the drawers",
    "becomes_true",
    "on_top_of",
    ("?b", "?t"),
    (("?t", "drawer"),),
)
PLACE_BLOCK_IN = Subtask(
    "place the same block in one of the drawers",
    "becomes_true",
    "in",
    ("?b", "?i"),
    (("?i", "drawer"),),
)
LOOK_CUP = Subtask("look into one of the cups", "action", "look into cup")


@dataclass(frozen=True)
class BenchTask:
    id: str
    number: int
    max_steps: int
    progress: ProgressSpec


TASKS: dict[str, BenchTask] = {
    t.id: t
    for t in (
        BenchTask("push_box", 1, 5, (PUSH, REPORT)),
        BenchTask("block_in_drawer", 2, 10, (OPEN, PICK_BLOCK, PLACE_BLOCK_TOP, CLOSE, REPORT)),
        BenchTask("cup_with_water", 3, 10, ((LOOK_CUP, PUSH), PICK_CUP, PLACE_CUP_GREEN, REPORT)),
        BenchTask(
            "cups_then_blocks",
            4,
            15,
            (PICK_CUP, PLACE_CUP_TOP, OPEN, PICK_BLOCK, PLACE_BLOCK_IN, CLOSE, REPORT),
        ),
        BenchTask(
            "box_cups_blocks",
            5,
            15,
            (PUSH, PICK_CUP, PLACE_CUP_TOP, OPEN, PICK_BLOCK, PLACE_BLOCK_IN, CLOSE, REPORT),
        ),
    )
}


def resolve_tasks(ids: list[str] | None) -> list[BenchTask]:
    if not ids:
        return list(TASKS.values())
    unknown = [i for i in ids if i not in TASKS]
    if unknown:
        raise PopddlError(
            Diagnostic(
                "error",
                "B004",
                f"unknown task id{'s' if len(unknown) > 1 else ''}: {', '.join(unknown)}",
                expected="one of " + ", ".join(TASKS),
                found=", ".join(unknown),
            )
        )
    return [TASKS[i] for i in dict.fromkeys(ids)]
