"""Where independent trials run: this host's process pool, or a Dask cluster.

Every bench trial, sweep trial and ``popddl run`` episode depends only on its own seeds,
so they can run anywhere, in any order. An executor takes a function ``fn(item, shared)``,
a list of items and one ``shared`` object (the learned artefacts, the compiled model) and
yields ``(index, value)`` pairs as items finish, in completion order. Callers sort.

* ``local``: in this process when ``workers`` is 1, else a ``fork`` process pool of
  ``workers`` processes (the bench's pool as it always was). ``shared`` travels with each
  item (a fork pool pickles its arguments per task; the bench's artefacts are a few paths).
* ``dask``: a ``dask.distributed`` client. The scheduler is ``scheduler`` (``--scheduler``),
  else ``$DASK_SCHEDULER_ADDRESS``, else a ``LocalCluster`` of ``workers`` single-threaded
  worker processes on 127.0.0.1 that the executor starts and stops. ``shared`` reaches each
  worker once (:meth:`DaskExecutor.share`); each task carries only a reference to it.

**Lost workers.** A worker process that dies mid-trial costs that trial a retry, never a
wrong or missing result. Dask's scheduler reschedules the tasks of a lost worker by itself
(``distributed.scheduler.allowed-failures`` times, 3 by default; a task that kills that many
workers ends as :class:`WorkerLost`). The local pool does the same by hand: after a
``BrokenProcessPool`` the items that had started run again one at a time, each in a pool of
its own, so the item that kills its worker is known (``max_attempts`` deaths of its own make
it :class:`WorkerLost`) and the others simply finish; then the rest go on in a new pool.

A trial that raises is the caller's business: the bench and the sweep wrap their trial
functions so that a failure is an error row, and an exception reaching the executor is
re-raised in the caller.
"""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from popddl.diagnostics import Diagnostic, PopddlError

EXECUTORS = ("local", "dask")
ENV_SCHEDULER = "DASK_SCHEDULER_ADDRESS"


@dataclass(frozen=True)
class WorkerLost:
    """An item whose worker died every time it was tried."""

    attempts: int
    message: str


def default_workers() -> int:
    return min(2, os.cpu_count() or 1)


def _call(fn, item, shared):
    return fn(item, shared)


def _identity(x):
    return x


class LocalExecutor:
    name = "local"

    def __init__(self, workers: int | None = None, max_attempts: int = 3):
        self.workers = max(1, workers or default_workers())
        self.max_attempts = max_attempts

    def describe(self) -> str:
        return f"local, {self.workers} worker{'s' if self.workers != 1 else ''}"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        pass

    def imap_unordered(
        self, fn: Callable[[Any, Any], Any], items: Iterable, shared: Any = None
    ) -> Iterator[tuple[int, Any]]:
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                yield i, fn(item, shared)
            return
        pending = dict(enumerate(items))
        attempts = dict.fromkeys(pending, 0)
        suspects: list[int] = []
        while pending:
            if suspects:
                # Items that were running when a worker died, one at a time in a pool of
                # their own: only the item that kills its worker is charged the attempt.
                i = suspects.pop(0)
                yield from self._round({i: pending[i]}, fn, shared, 1, pending, attempts,
                                       suspects)
            else:
                yield from self._round(dict(pending), fn, shared, self.workers, pending,
                                       attempts, suspects)

    def _round(self, batch, fn, shared, workers, pending, attempts, suspects):
        """Run ``batch`` in one pool; on a dead worker, the items that had started become
        ``suspects`` (all items in flight with one worker: then that one is charged)."""
        ctx = get_context("fork")
        started = ctx.Array("b", max(batch) + 1, lock=False)
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                   initializer=_track, initargs=(started, os.getpid()))
        try:
            futures = {pool.submit(_tracked_call, i, fn, item, shared): i
                       for i, item in batch.items()}
            broken = False
            while futures and not broken:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = futures.pop(fut)
                    try:
                        value = fut.result()
                    except BrokenProcessPool:
                        futures[fut] = i
                        broken = True
                        continue
                    del pending[i]
                    yield i, value
            if not broken:
                return
            lost = []
            for fut, i in futures.items():
                if fut.done() and not fut.cancelled() and fut.exception() is None:
                    del pending[i]  # finished before the pool broke
                    yield i, fut.result()
                elif started[i]:
                    lost.append(i)
            if len(batch) == 1:  # alone in its pool: this item killed its worker
                for i in lost:
                    attempts[i] += 1
                    if attempts[i] >= self.max_attempts:
                        del pending[i]
                        yield i, WorkerLost(attempts[i], "the worker process died "
                                            f"{attempts[i]} times running this trial")
                    else:
                        suspects.append(i)
            else:
                suspects.extend(lost)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


_STARTED = None


def _track(started, parent: int) -> None:
    from popddl.bench.hygiene import worker_initializer

    global _STARTED
    _STARTED = started
    worker_initializer(parent)  # the worker dies with the sweep, even on SIGKILL


def _tracked_call(i, fn, item, shared):
    _STARTED[i] = 1
    return fn(item, shared)


def _need_distributed():
    try:
        import distributed
    except ImportError:
        raise PopddlError(
            Diagnostic(
                "error",
                "X001",
                "--executor dask needs dask.distributed, which is not installed",
                expected="pip install 'popddl[dist]'",
                found="no module named distributed",
            )
        ) from None
    return distributed


class DaskExecutor:
    """A ``dask.distributed`` client, on a given scheduler or on a LocalCluster of our own."""

    name = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        self.requested_workers = max(1, workers or default_workers())
        self.address = scheduler or os.environ.get(ENV_SCHEDULER) or None
        self.client = None
        self.cluster = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.close()

    def start(self) -> None:
        if self.client is not None:
            return
        distributed = _need_distributed()
        if self.address:
            try:
                # waits distributed.comm.timeouts.connect (dask config, 30 s by default)
                self.client = distributed.Client(self.address)
            except (OSError, TimeoutError) as exc:
                raise PopddlError(
                    Diagnostic(
                        "error",
                        "X002",
                        f"cannot reach the Dask scheduler at {self.address}",
                        expected="a running dask scheduler (dask scheduler / dask-jobqueue)",
                        found=str(exc) or type(exc).__name__,
                    )
                ) from None
            return
        self.cluster = distributed.LocalCluster(
            n_workers=self.requested_workers,
            threads_per_worker=1,  # one trial at a time per worker process, as the pool does
            processes=True,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        self.client = distributed.Client(self.cluster)
        self.address = self.cluster.scheduler_address

    @property
    def workers(self) -> int:
        if self.client is None:
            return self.requested_workers
        return len(self.client.scheduler_info(n_workers=-1)["workers"]) or self.requested_workers

    def describe(self) -> str:
        where = "LocalCluster" if self.cluster is not None else "scheduler"
        return f"dask {where} {self.address}, {self.workers} workers"

    def close(self) -> None:
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def share(self, shared: Any):
        """``shared`` as one task result that every trial depends on.

        Each worker gets it once (computed on one worker, copied from peer to peer) and keeps
        it while the trials run. Unlike ``client.scatter`` data, a task result can be made
        again: the scheduler keeps the task, so losing every worker that held the object
        (workers dying one after another) costs a recomputation, not the sweep.
        """
        self.start()
        return self.client.submit(_identity, shared, key=f"popddl-shared-{uuid.uuid4().hex[:8]}",
                                  pure=False)

    def imap_unordered(
        self, fn: Callable[[Any, Any], Any], items: Iterable, shared: Any = None
    ) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        self.start()
        shared_ref = self.share(shared)
        run = uuid.uuid4().hex[:8]
        futures = {}
        for i, item in enumerate(items):
            fut = self.client.submit(_call, fn, item, shared_ref, key=f"popddl-{run}-{i}",
                                     pure=False)
            futures[fut] = i
        try:
            for fut in as_completed(futures):
                i = futures.pop(fut)
                if fut.status == "error":
                    exc = fut.exception()
                    if isinstance(exc, KilledWorker):
                        yield i, WorkerLost(0, f"the trial's worker died every time: {exc}")
                        continue
                    if "deserialization of the task graph" in str(exc):
                        raise PopddlError(Diagnostic(
                            "error", "X006", "the Dask scheduler cannot load popddl's trials",
                            expected="the scheduler and every worker in the client's Python "
                            "environment, with popddl installed (docs/scale.md)",
                            found=str(exc.__cause__ or exc).splitlines()[0])) from None
                    fut.result()  # re-raises the trial's own exception here
                try:
                    value = fut.result()
                except (CancelledError, OSError, TimeoutError) as exc:  # the cluster went away
                    raise PopddlError(Diagnostic(
                        "error", "X005", f"lost the Dask cluster at {self.address}",
                        breadcrumb=(f"item {i}",), expected="a scheduler that stays up",
                        found=f"{type(exc).__name__}: {exc}")) from None
                fut.release()
                yield i, value
        finally:
            if futures and self.client is not None:
                self.client.cancel(list(futures))
            del shared_ref


def make_executor(kind: str, workers: int | None = None, scheduler: str | None = None):
    if kind == "local":
        if scheduler:
            raise PopddlError(
                Diagnostic(
                    "error",
                    "X003",
                    "--scheduler needs --executor dask",
                    expected="--executor dask --scheduler ADDRESS",
                    found=f"--executor local --scheduler {scheduler}",
                )
            )
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(workers, scheduler)
    raise PopddlError(
        Diagnostic(
            "error", "X000", f"unknown executor {kind!r}", expected=" or ".join(EXECUTORS),
            found=kind,
        )
    )


# --- the bench on an executor -------------------------------------------------------------


def ship_artifacts(artifacts: dict) -> dict:
    """The bench's artefacts with every learned domain and prior parsed, ready to scatter.

    ``prepare`` leaves paths under the output folder, which a worker on another machine
    cannot read; the parsed objects travel to every worker once instead, and each trial
    skips re-parsing the domain. (LLM methods' artefacts stay as they are: their workers
    need the output folder on a shared file system.)
    """
    from popddl.lang import parse_file
    from popddl.problems import load_prior

    shipped: dict = {}
    for key, art in artifacts.items():
        if isinstance(art, dict) and isinstance(art.get("domain"), str):
            art = dict(art)
            art["parsed_domain"] = parse_file(art["domain"]).domains[0]
            art["parsed_prior"] = load_prior(art["prior"]) if art.get("prior") else None
        shipped[key] = art
    return shipped


def error_result(job, message: str):
    from popddl.bench.metrics import EpisodeResult

    return EpisodeResult(job.method.id, job.task.id, job.trial, job.world_seed, "error", False,
                         0, 0.0, 0.0, 0.0, [], 0, explanation=message)


def _bench_item(item, artifacts):
    from popddl.bench.runner import _run_job

    fn, job = item
    return _run_job((fn, job, artifacts))[0]


def run_bench_jobs(executor, jobs: list, episode_fn, artifacts: dict, on_done=None) -> list:
    """The bench's trials on ``executor``; the same results as the local pool's, sorted."""
    shared = ship_artifacts(artifacts) if executor.name == "dask" else artifacts
    results = []
    for i, r in executor.imap_unordered(_bench_item, [(episode_fn, j) for j in jobs], shared):
        if isinstance(r, WorkerLost):
            r = error_result(jobs[i], r.message)
        results.append(r)
        if on_done:
            on_done(r)
    return sorted(results, key=lambda r: (r.method, r.task, r.trial))


# --- popddl run's episodes on an executor -------------------------------------------------


class EpisodeHost:
    """The compiled model and the planner factory, scattered to each worker once.

    A worker builds its planner (and compiles its kernels) on its first episode and keeps
    it for the rest, as :func:`popddl.solvers.simulate.run_episodes` keeps one planner for
    all its episodes. A planner's choices depend only on the belief and the Generator it is
    given, so which worker plays an episode does not change the episode.
    """

    def __init__(self, model, make_planner, settings: dict):
        self.model = model
        self.make_planner = make_planner
        self.settings = settings
        self._planner = None

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_planner"] = None  # built where it is used
        return state

    def planner(self):
        if self._planner is None:
            planner = self.make_planner()
            warmup = getattr(planner, "warmup", None)
            if warmup is not None:
                warmup()
            self._planner = planner
        return self._planner


def _play_episode(item, host: EpisodeHost):
    import numpy as np

    from popddl.solvers.simulate import initial_belief, run_episode

    i, child = item
    s = host.settings
    env_rng, plan_rng, belief_rng = (np.random.default_rng(c) for c in child.spawn(3))
    b0 = initial_belief(host.model, s["belief"], s["particles"], belief_rng)
    steps: list = []
    result = run_episode(host.model, host.planner(), b0, gamma=s["gamma"],
                         max_steps=s["max_steps"], env_rng=env_rng, plan_rng=plan_rng,
                         belief_rng=belief_rng, episode=i,
                         on_step=steps.append if s["trace"] else None,
                         true_state=s.get("true_state", "belief"))
    return result, steps


def run_model_episodes(executor, model, make_planner, *, episodes: int, seed: int, gamma: float,
                       max_steps: int, belief: str = "auto", particles: int = 2000,
                       on_step=None, on_warning=None, true_state: str = "belief"):
    """:func:`popddl.solvers.simulate.run_episodes` with the episodes spread over ``executor``.

    Episode ``i`` gets the same ``SeedSequence(seed).spawn(episodes)[i]`` children as there,
    so the episodes are those of the in-process run. Step traces (``on_step``) are collected
    on the workers and replayed here in episode order.
    """
    import numpy as np

    from popddl.solvers.simulate import summarize

    settings = {"belief": belief, "particles": particles, "gamma": gamma,
                "max_steps": max_steps, "trace": on_step is not None, "true_state": true_state}
    host = EpisodeHost(model, make_planner, settings)
    items = list(enumerate(np.random.SeedSequence(seed).spawn(episodes)))
    done: dict[int, tuple] = {}
    for i, value in executor.imap_unordered(_play_episode, items, host):
        if isinstance(value, WorkerLost):
            raise PopddlError(Diagnostic("error", "X004", value.message,
                                         breadcrumb=(f"episode {i}",)))
        done[i] = value
    results = []
    for i in range(episodes):
        result, steps = done[i]
        for tr in steps:
            on_step(tr)
        if on_warning is not None:
            for w in result.warnings:
                on_warning(f"episode {i}: warning[R101]: {w}")
        results.append(result)
    return summarize(results), results
