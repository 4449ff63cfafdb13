"""Grounding: PO-PDDL AST -> ground task -> compiled model.

A chain of pure stages, each timed (``task.timings``) and dumpable (``popddl ground
--dump``): ``normalize`` (objects by type, quantifiers expanded, conditions in DNF, effects
flattened to outcome tables), ``ground`` (relaxed reachability, instantiation, static
folding), ``mutex`` (invariant synthesis), ``compile`` (integer ids and ``uint64`` masks).
All limits come from a frozen :class:`GroundConfig`.
"""

from __future__ import annotations

import time

from popddl.ground.compile import compile_task
from popddl.ground.config import DEFAULT_CONFIG, GroundConfig
from popddl.ground.normalize import NormTask, normalize
from popddl.ground.reachability import ground_task
from popddl.ground.task import GroundTask
from popddl.lang import ast
from popddl.model.compiled import CompiledModel, check_model
from popddl.util.gcpause import gc_paused


def normalize_task(domain: ast.Domain, problem: ast.Problem | None, config: GroundConfig | None = None) -> NormTask:
    return normalize(domain, problem, config or DEFAULT_CONFIG)


def _run(domain, problem, config, naive: bool) -> GroundTask:
    config = config or DEFAULT_CONFIG
    with gc_paused():  # many small objects, no cycles: see popddl.util.gcpause
        t0 = time.perf_counter()
        norm = normalize(domain, problem, config)
        t1 = time.perf_counter()
        task = ground_task(norm, config, naive=naive)
        t2 = time.perf_counter()
    # the mutex groups are synthesised when first read (GroundTask.mutex_groups), and their
    # time is added to the timings then
    task.timings.update({"normalize": t1 - t0, "ground": t2 - t1})
    task.config = config
    return task


def ground(domain: ast.Domain, problem: ast.Problem | None, config: GroundConfig | None = None) -> GroundTask:
    """Normalize and ground by reachability (static facts folded away); the mutex groups
    are found when ``task.mutex_groups`` is first read."""
    return _run(domain, problem, config, naive=False)


def ground_naive(domain: ast.Domain, problem: ast.Problem | None, config: GroundConfig | None = None) -> GroundTask:
    """The test oracle: every parameter tuple over every atom, no pruning, no folding."""
    return _run(domain, problem, config, naive=True)


def compile_model(task: GroundTask, config: GroundConfig | None = None) -> CompiledModel:
    config = config or getattr(task, "config", None) or DEFAULT_CONFIG
    t0 = time.perf_counter()
    with gc_paused():
        model = compile_task(task, config)
    task.timings["compile"] = time.perf_counter() - t0
    model.timings = dict(task.timings)  # type: ignore[attr-defined]
    model.task = task  # type: ignore[attr-defined]
    return model


def load_task(domain_path, problem_path=None, dialect: str = "auto", config: GroundConfig | None = None):
    """Parse and check the files (``PopddlError`` on errors), then ground."""
    from popddl.lang import load

    with gc_paused():  # many small objects, no cycles: see popddl.util.gcpause
        t0 = time.perf_counter()
        domain, problem, diags = load(domain_path, problem_path, dialect=dialect)
        parse_time = time.perf_counter() - t0
        task = ground(domain, problem, config)
    task.timings = {"parse+check": parse_time, **task.timings}
    task.diagnostics = list(diags) + task.diagnostics
    return task


def load_model(domain_path, problem_path=None, dialect: str = "auto", config: GroundConfig | None = None) -> CompiledModel:
    """Parse, check, ground and compile; raises ``PopddlError`` on any error."""
    return compile_model(load_task(domain_path, problem_path, dialect, config), config)


def ground_summary(domain: ast.Domain, problem: ast.Problem | None) -> dict:
    """Sizes for ``popddl check``: fluent and static ground atoms, actions, observables,
    observation rules and the initial belief's support."""
    task = ground(domain, problem, GroundConfig(find_mutex_groups=False))
    support = 1
    for f in task.belief.factors:
        support *= len(f.rows)
    return {
        "ground_atoms_fluent": len(task.atoms),
        "ground_atoms_static": len(task.static_atoms),
        "ground_actions": len(task.actions),
        "ground_observables": len(task.observables),
        "ground_observation_rules": len(task.rules),
        "initial_belief_support": support,
    }


__all__ = [
    "CompiledModel",
    "GroundConfig",
    "GroundTask",
    "check_model",
    "compile_model",
    "ground",
    "ground_naive",
    "ground_summary",
    "load_model",
    "load_task",
    "normalize_task",
]
