"""The five evaluation tasks as the bench sees them: ids, numbers, step limits.

Known without importing the world, so an unknown id is rejected before any work. The
tasks themselves (scenes, goal conditions, progress subtasks, rewards) are the world's:
:mod:`popddl.tabletop.tasks`.
"""

from __future__ import annotations

from dataclasses import dataclass

from popddl.diagnostics import Diagnostic, PopddlError


@dataclass(frozen=True)
class BenchTask:
    id: str
    number: int
    max_steps: int


TASKS: dict[str, BenchTask] = {
    t.id: t
    for t in (
        BenchTask("push_box", 1, 5),
        BenchTask("block_in_drawer", 2, 10),
        BenchTask("cup_with_water", 3, 10),
        BenchTask("cups_then_blocks", 4, 15),
        BenchTask("box_cups_blocks", 5, 15),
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
