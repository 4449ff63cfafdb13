"""The experiment runner: every method on every task, trials in a process pool.

**Seeds.** Trial ``i`` of task ``t`` gets the world seed
``SeedSequence([seed, t, i])``: every method meets the same scenes and the same skill
outcomes' random stream (common random numbers, so differences between methods are not
luck of the draw). Its planner gets ``SeedSequence([seed, t, i, method index])``. A
trial's result depends only on these seeds, never on which worker ran it or in what
order, so ``--workers 1`` and ``--workers 2`` give the same numbers (planning times
aside, which are measured).

**Files.** Nothing is written until every trial is done; then ``results.json``,
``results.csv`` and ``figure.png`` are each written atomically. An interrupted bench leaves
no results file at all (or the previous run's complete one).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from popddl.bench.methods import Method, resolve_methods
from popddl.bench.metrics import EpisodeResult
from popddl.bench.tasks import BenchTask, resolve_tasks
from popddl.diagnostics import Diagnostic, PopddlError

DEFAULT_BUDGET = "trials:auto"


def search_budget(config) -> dict:
    """The planner settings of ``config``'s budget: ``budget`` (its text), ``trials``,
    ``time_per_move``, ``clock``. ``trials:auto`` is the calibrated default
    (:data:`AUTO_TRIALS`, per planner and task); a bad text is a located error."""
    from popddl.solvers.budget import Budget, parse_budget

    if config.time_per_move is not None:
        b = Budget("time", float(config.time_per_move))
    elif str(config.budget).strip().lower() == "trials:auto":
        return {"budget": "trials:auto", "trials": "auto", "time_per_move": None, "clock": "wall"}
    else:
        b = parse_budget(config.budget, "--budget")
    return {"budget": str(b), **b.solver_fields()}


@dataclass
class BenchConfig:
    tasks: list[str] | None = None
    methods: list[str] | None = None
    trials: int = 10
    seed: int = 0
    out: str = "bench-results"
    # Search budget per decision (popddl.solvers.budget): a fixed amount of work by default,
    # so a seed gives the same episodes on any machine (docs/bench.md, "Budgets").
    budget: str = DEFAULT_BUDGET
    time_per_move: float | None = None  # deprecated: the same as budget "time:S"
    K: int = 500
    D: int = 50
    rollout_depth: int = 20
    # The planner's discount. The bench scores undiscounted reward, so the planner discounts
    # only lightly: at 0.95 a +500 report a few steps away is worth so much less that
    # reporting on a 90%-sure belief beats looking first (see docs/bench.md).
    gamma: float = 0.99
    workers: int = field(default_factory=lambda: min(2, os.cpu_count() or 1))
    extra: dict = field(default_factory=dict)
    profile: str = "default"


# Named settings (``popddl bench --profile``). K, depth and rollout depth are the authors'
# in both; the paper's profile takes their discount and their 2.0 s wall budget per move
# (``--budget trials:auto`` with it: the calibrated work of 2.0 s, reproducible).
PROFILES: dict[str, dict] = {
    "default": {"budget": DEFAULT_BUDGET, "gamma": 0.99, "seconds": 0.15},
    "paper": {"budget": "time:2.0", "gamma": 0.95, "seconds": 2.0},
}


def world_seed(seed: int, task: BenchTask, trial: int) -> int:
    return int(np.random.SeedSequence([seed, task.number, trial]).generate_state(1, np.uint64)[0])


def planner_seed(seed: int, task: BenchTask, trial: int, method_index: int) -> int:
    return int(
        np.random.SeedSequence([seed, task.number, trial, 100 + method_index]).generate_state(
            1, np.uint64
        )[0]
    )


def check_out_dir(out: str | Path) -> Path:
    """The output folder must be a directory we can write (created if missing)."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise PopddlError(
            Diagnostic(
                "error",
                "B010",
                "the output folder is not a directory",
                file=str(path),
                expected="a directory (it is created if missing)",
                found="a file",
            )
        )
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PopddlError(
            Diagnostic(
                "error",
                "B010",
                f"cannot create the output folder: {exc.strerror}",
                file=str(path),
                expected="a writable location",
            )
        ) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise PopddlError(
            Diagnostic(
                "error",
                "B010",
                "the output folder is not writable",
                file=str(path),
                expected="a writable directory",
                found="no write permission",
            )
        )
    return path


@dataclass(frozen=True)
class TrialJob:
    method: Method
    method_index: int
    task: BenchTask
    trial: int
    world_seed: int
    planner_seed: int
    settings: dict


def _run_job(args):
    fn, job, artifacts = args
    start = time.perf_counter()
    try:
        result = fn(job, artifacts)
    except PopddlError as exc:
        # An input or model error in one trial is a failed trial with its reason, not a crash.
        result = EpisodeResult(
            job.method.id,
            job.task.id,
            job.trial,
            job.world_seed,
            "error",
            False,
            0,
            0.0,
            0.0,
            0.0,
            [],
            0,
            explanation="; ".join(d.message for d in exc.diagnostics),
        )
    return result, time.perf_counter() - start


EpisodeFn = Callable[[TrialJob, dict], EpisodeResult]


def plan_jobs(config: BenchConfig) -> tuple[list[Method], list[BenchTask], list[TrialJob]]:
    methods = resolve_methods(config.methods)
    tasks = resolve_tasks(config.tasks)
    if config.trials < 1:
        raise PopddlError(
            Diagnostic(
                "error",
                "B005",
                "trials must be at least 1",
                expected=">= 1",
                found=str(config.trials),
            )
        )
    settings = {
        **search_budget(config),
        "profile": config.profile,
        "K": config.K,
        "D": config.D,
        "rollout_depth": config.rollout_depth,
        "gamma": config.gamma,
        "scenes": "need-work",  # redraw scenes that satisfy the goal at the start
        **config.extra,
    }
    all_ids = list(resolve_methods(None)) + [m for m in methods if m.needs_llm]
    jobs = [
        TrialJob(
            m,
            all_ids.index(m),
            t,
            i,
            world_seed(config.seed, t, i),
            planner_seed(config.seed, t, i, all_ids.index(m)),
            settings,
        )
        for t in tasks
        for m in methods
        for i in range(config.trials)
    ]
    return methods, tasks, jobs


def run_jobs(
    jobs: list[TrialJob],
    episode_fn: EpisodeFn,
    artifacts: dict,
    workers: int,
    on_done: Callable[[EpisodeResult], None] | None = None,
    executor=None,
) -> list[EpisodeResult]:
    if executor is not None and executor.name != "local":  # bench.executors: Dask
        from popddl.bench.executors import run_bench_jobs

        return run_bench_jobs(executor, jobs, episode_fn, artifacts, on_done)
    results: list[EpisodeResult] = []
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            r, _ = _run_job((episode_fn, job, artifacts))
            results.append(r)
            if on_done:
                on_done(r)
    else:
        from popddl.bench.hygiene import worker_initializer

        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=get_context("fork"),
            initializer=worker_initializer,  # workers die with the bench, even on SIGKILL
            initargs=(os.getpid(),),
        ) as pool:
            for r, _ in pool.map(_run_job, [(episode_fn, j, artifacts) for j in jobs], chunksize=1):
                results.append(r)
                if on_done:
                    on_done(r)
    return sorted(results, key=lambda r: (r.method, r.task, r.trial))


def config_json(config: BenchConfig) -> dict:
    """The full configuration for ``results.json``: every setting that can change a result,
    the budget resolved per method and task, and the charged-latency cost model. Where the
    results were written and how many workers ran them cannot change a result; they are
    recorded under ``execution`` (compare runs with :func:`popddl.bench.results.comparable`,
    which drops it with the measured fields)."""
    from popddl.bench.latency import auto_trials, cost_model

    data = asdict(config)
    data.pop("out")
    data.pop("workers")
    search = search_budget(config)
    methods, tasks, jobs = plan_jobs(config)
    if search["trials"] == "auto":
        search["per_method_task"] = {
            m.id: {t.id: auto_trials(m.id, t.id, config.profile) for t in tasks} for m in methods
        }
    data["search"] = search
    data["cost_model"] = cost_model()
    data["settings"] = {k: v for k, v in (jobs[0].settings if jobs else {}).items()}
    return data
