"""The Dask executor gives the local pool's results: bench trials and ``popddl run`` episodes.

Every cluster listens on 127.0.0.1 and is closed by its test or fixture.
"""

import json
import logging
import os
from pathlib import Path

import pytest
import toy_trials
from distributed import LocalCluster

from popddl.bench import episode
from popddl.bench.executors import DaskExecutor, LocalExecutor, run_bench_jobs
from popddl.bench.runner import BenchConfig, plan_jobs
from popddl.cli import main

TIGER = Path(__file__).resolve().parents[2] / "examples" / "tiger"
TIMING = ("planning_time_per_step", "planning_time_median")


@pytest.fixture(scope="module")
def scheduler():
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.ERROR)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


@pytest.fixture
def toy_bench(monkeypatch):
    monkeypatch.setattr(episode, "prepare", toy_trials.no_prepare)
    monkeypatch.setattr(episode, "run_trial", toy_trials.tiger_trial)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)


def _children() -> set[int]:
    me = str(os.getpid())
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me:
            cmd = (stat.parent / "cmdline").read_bytes()
            if b"resource_tracker" not in cmd:  # multiprocessing's helper lives with us
                out.add(int(stat.parent.name))
    return out


def _episodes(out: Path) -> list[dict]:
    data = json.loads((out / "results.json").read_text())
    return [{k: v for k, v in e.items() if k not in TIMING} for e in data["episodes"]]


def _bench(out, *extra):
    args = ["bench", "--tasks", "push_box,block_in_drawer", "--methods", "po-pddl,oracle",
            "--trials", "3", "--seed", "7", "--out", str(out), "--no-figure", *extra]
    assert main(args) == 0


def test_bench_on_own_local_cluster_matches_the_local_pool(toy_bench, tmp_path, capsys):
    before = _children()
    _bench(tmp_path / "pool", "--workers", "2")
    _bench(tmp_path / "dask", "--workers", "2", "--executor", "dask")
    local, dask = _episodes(tmp_path / "pool"), _episodes(tmp_path / "dask")
    assert len(local) == 12 and local == dask
    assert len({json.dumps(e["actions"]) for e in local}) > 1  # the trials do differ
    # popddl stopped the LocalCluster it started: no worker or nanny outlives the command
    assert _children() <= before


def test_bench_on_a_given_scheduler_matches(toy_bench, tmp_path, scheduler):
    _bench(tmp_path / "pool", "--workers", "2")
    _bench(tmp_path / "dask", "--executor", "dask", "--scheduler", scheduler)
    assert _episodes(tmp_path / "pool") == _episodes(tmp_path / "dask")


def test_scheduler_from_the_environment(toy_bench, tmp_path, scheduler, monkeypatch):
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", scheduler)
    ex = DaskExecutor(workers=5)
    with ex:
        assert ex.cluster is None and ex.address == scheduler and ex.workers == 2


class CountedArtifacts:
    """Artefacts that record, in a file, every time they are unpickled."""

    def __init__(self, log: str):
        self.log = log

    def __setstate__(self, state):
        self.__dict__.update(state)
        with open(self.log, "a") as f:
            f.write(f"{os.getpid()}\n")


def _count_trial(job, artifacts):
    assert isinstance(artifacts["counter"], CountedArtifacts)
    return toy_trials.tiger_trial(job, {})


def test_artifacts_reach_each_worker_once(tmp_path, scheduler):
    log = tmp_path / "unpickled"
    log.write_text("")
    _, _, jobs = plan_jobs(BenchConfig(tasks=["push_box"], methods=["po-pddl"], trials=8))
    with DaskExecutor(scheduler=scheduler) as ex:
        results = run_bench_jobs(ex, jobs, _count_trial, {"counter": CountedArtifacts(str(log))})
        workers = set(ex.client.run(os.getpid).values())
    assert [r.trial for r in results] == list(range(8))
    loads = [int(p) for p in log.read_text().split() if int(p) in workers]
    # one copy per worker, not one per trial (the local pool would unpickle 8 times)
    assert 1 <= len(loads) <= 2 and len(set(loads)) == len(loads)


def test_local_executor_runs_in_process_with_one_worker():
    seen = []
    out = list(LocalExecutor(1).imap_unordered(lambda x, s: seen.append(x) or x * s, [1, 2], 3))
    assert out == [(0, 3), (1, 6)] and seen == [1, 2]


def _run(*extra):
    return ["run", str(TIGER / "domain.pddl"), str(TIGER / "problem.pddl"), "--budget",
            "trials:60", "--episodes", "6", "--seed", "11", "--json", *extra]


def test_run_on_dask_plays_the_same_episodes(tmp_path, scheduler, capsys):
    assert main(_run()) == 0
    local = json.loads(capsys.readouterr().out)
    assert main(_run("--executor", "dask", "--scheduler", scheduler)) == 0
    dask = json.loads(capsys.readouterr().out)
    # the recorded configuration names the executor; everything else is the same
    assert local["config"]["executor"] == "local" and dask["config"]["executor"] == "dask"
    for d in (local, dask):
        del d["planning_time_per_step"]
        for key in ("executor", "scheduler"):
            del d["config"][key]
    assert local == dask and local["episodes"] == 6


def test_run_verbose_on_dask_prints_the_same_steps_in_episode_order(scheduler, capsys):
    import re

    def steps(*extra):
        args = [a for a in _run("--verbose", *extra) if a != "--json"]
        assert main(args) == 0
        lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("episode ")]
        return [re.sub(r"plan [0-9.]+ ms", "plan - ms", ln) for ln in lines]

    local = steps()
    assert steps("--executor", "dask", "--scheduler", scheduler) == local
    episodes = [int(ln.split()[1]) for ln in local]
    assert episodes == sorted(episodes) and set(episodes) == set(range(6))


def test_scheduler_without_dask_executor_is_a_usage_error(tmp_path, capsys):
    args = _run("--scheduler", "tcp://127.0.0.1:1")
    assert main(args) == 1
    assert "--scheduler needs --executor dask" in capsys.readouterr().err


def test_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code = main(_run("--executor", "dask", "--scheduler", "tcp://127.0.0.1:9"))
    assert code == 1
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err


@pytest.mark.slow
def test_tabletop_bench_on_dask_gives_the_pools_results_json(tmp_path, scheduler, capsys,
                                                             monkeypatch):
    """The real trial (demonstrations, learning, world, perception, problem generation,
    DESPOT) with a trial budget: results.json agrees with the local pool's in everything but
    the measured fields."""
    from popddl.bench.results import comparable

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    args = ["bench", "--tasks", "push_box,cup_with_water", "--methods", "po-pddl,oracle",
            "--trials", "2", "--seed", "5", "-K", "60", "--budget", "trials:4", "--no-figure"]
    assert main([*args, "--workers", "2", "--out", str(tmp_path / "pool")]) == 0
    assert main([*args, "--executor", "dask", "--scheduler", scheduler,
                 "--out", str(tmp_path / "dask")]) == 0
    capsys.readouterr()
    pool, dask = (json.loads((tmp_path / d / "results.json").read_text())
                  for d in ("pool", "dask"))
    assert comparable(pool) == comparable(dask)
    # po-pddl plans with the learned domain and prior, shipped to the workers parsed
    assert len(pool["episodes"]) == 8 and all(e["outcome"] != "error" for e in pool["episodes"])
    assert {e["method"] for e in dask["episodes"]} == {"po-pddl", "oracle"}
    assert dask["provenance"]["execution"]["executor"] == "dask"
    assert "planning_time_per_step" in dask["episodes"][0]  # stripped above, but measured
