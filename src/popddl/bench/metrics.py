"""The paper's metrics: task progress, cumulative reward, success, planning time, VLM calls.

**Task progress** (paper, appendix "Evaluation Tasks and Progress Metrics") is the fraction
of a task's key progress subtasks achieved in an episode. Subtasks are checked in order: a
later one counts only once every earlier one has been achieved. A *group* (braces in the
paper) is a set of subtasks achievable in any order; the next subtask after a group counts
only once the whole group is done.

Subtasks are judged on the **world's true state**, not on the agent's belief or its claims:
each step of an episode is a :class:`StepEvent` holding the facts true before and after it.
A subtask is a small matcher; "pick one of the cups; place the *same* cup on the green
drawer" is written with pattern variables (``?c - cup``) whose binding carries over from one
subtask to the next.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from popddl.execution.outcome import EpisodeResult, median

Fact = tuple[str, tuple[str, ...]]


@dataclass(frozen=True)
class StepEvent:
    """One executed step as the world saw it."""

    action: str  # the skill text or the model action name
    success: bool
    before: frozenset[Fact]
    after: frozenset[Fact]
    reported: bool = False  # this step was the report-completion action
    goal_holds: bool = False  # the task goal held in the world when this step ended
    irreversible: bool = False


def _unify(
    pattern: tuple[str, ...], args: tuple[str, ...], bindings: dict, types: dict, categories: dict
):
    if len(pattern) != len(args):
        return None
    out = dict(bindings)
    for p, a in zip(pattern, args, strict=True):
        if p.startswith("?"):
            if p in out:
                if out[p] != a:
                    return None
            else:
                want = types.get(p)
                if want is not None and categories.get(a) != want:
                    return None
                out[p] = a
        elif p != a:
            return None
    return out


@dataclass(frozen=True)
class Subtask:
    """A key progress subtask.

    ``kind``: ``"becomes_true"`` / ``"becomes_false"`` (a fact matching ``predicate(args)``
    changes in the world at this step), ``"action"`` (an executed action whose text contains
    every word of ``predicate``, e.g. "look into cup") or ``"report"`` (the agent reported
    completion while the goal held). ``types`` gives pattern variables a category.
    """

    name: str
    kind: str
    predicate: str = ""
    args: tuple[str, ...] = ()
    types: tuple[tuple[str, str], ...] = ()

    def match(self, event: StepEvent, bindings: dict, categories: dict) -> dict | None:
        types = dict(self.types)
        if self.kind == "report":
            return bindings if event.reported and event.goal_holds else None
        if self.kind == "action":
            words = self.predicate.lower().split()
            text = event.action.lower().replace("_", " ")
            return bindings if event.success and all(w in text for w in words) else None
        if self.kind in ("becomes_true", "becomes_false"):
            new, old = (
                (event.after, event.before)
                if self.kind == "becomes_true"
                else (event.before, event.after)
            )
            for pred, args in new - old:
                if pred != self.predicate:
                    continue
                got = _unify(self.args, args, bindings, types, categories)
                if got is not None:
                    return got
            return None
        raise ValueError(f"unknown subtask kind {self.kind!r}")


ProgressSpec = Sequence[Subtask | tuple[Subtask, ...]]


def task_progress(
    spec: ProgressSpec, events: Iterable[StepEvent], categories: dict[str, str]
) -> tuple[float, list[str]]:
    """Fraction of key subtasks achieved in order, and the names of those achieved."""
    stages: list[tuple[Subtask, ...]] = [s if isinstance(s, tuple) else (s,) for s in spec]
    total = sum(len(s) for s in stages)
    achieved: list[str] = []
    bindings: dict = {}
    stage = 0
    pending = set(range(len(stages[0]))) if stages else set()
    for event in events:
        if stage >= len(stages):
            break
        # One step may complete several subtasks (e.g. a push that also finishes a group).
        progressed = True
        while progressed and stage < len(stages):
            progressed = False
            for i in sorted(pending):
                got = stages[stage][i].match(event, bindings, categories)
                if got is not None:
                    bindings = got
                    achieved.append(stages[stage][i].name)
                    pending.discard(i)
                    progressed = True
                    break
            if not pending:
                stage += 1
                pending = set(range(len(stages[stage]))) if stage < len(stages) else set()
                # a step completes at most one ordered subtask beyond a finished group
                progressed = False
    return (len(achieved) / total if total else 0.0), achieved


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (sample sd / sqrt(n)); SE is 0 for one value."""
    values = [float(v) for v in values]
    n = len(values)
    if n == 0:
        return math.nan, math.nan
    mean = sum(values) / n
    if n == 1:
        return mean, 0.0
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var / n)


def aggregate(results: Sequence[EpisodeResult]) -> dict:
    """One results row (the ``--json`` fields plus SEs, medians and failure counts)."""
    first = results[0]
    prog, prog_se = mean_se([r.task_progress for r in results])
    rew, rew_se = mean_se([r.cumulative_reward for r in results])
    pt, pt_se = mean_se([r.planning_time_per_step for r in results])
    lat, lat_se = mean_se([r.charged_latency_per_step for r in results])
    obs, obs_se = mean_se([r.observation_calls for r in results])
    all_times = [t for r in results for t in r.planning_times]
    failures: dict[str, int] = {}
    for r in results:
        if not r.success:
            failures[r.outcome] = failures.get(r.outcome, 0) + 1
    return {
        "method": first.method,
        "task": first.task,
        "trials": len(results),
        "success_rate": sum(r.success for r in results) / len(results),
        "task_progress": prog,
        "se_task_progress": prog_se,
        "cumulative_reward": rew,
        "se_cumulative_reward": rew_se,
        "planning_time_per_step": pt,
        "se_planning_time_per_step": pt_se,
        "median_planning_time": median(all_times),
        "charged_latency_per_step": lat,
        "se_charged_latency_per_step": lat_se,
        "work_per_step": mean_se([sum(r.work) / max(1, len(r.work)) for r in results])[0],
        "observation_calls": obs,
        "se_observation_calls": obs_se,
        "mean_steps": sum(r.steps for r in results) / len(results),
        "goal_at_start": sum(bool(r.goal_at_start) for r in results),
        "failures": failures,
    }
