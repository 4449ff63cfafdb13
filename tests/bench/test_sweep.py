"""``popddl sweep``: config errors, resuming, lost workers, error rows, the results table.

The trials are the Tiger stand-in (``toy_trials``), whose results depend only on the job's
seeds. Every Dask cluster listens on 127.0.0.1 and is closed by its fixture.
"""

import csv
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import sweep_trials
import toy_trials
from distributed import LocalCluster

from popddl.bench import episode
from popddl.bench.sweep import STORE, TrialStore, load_spec, plan_trials
from popddl.cli import main
from popddl.diagnostics import PopddlError

HERE = Path(__file__).resolve().parent
SRC = HERE.parents[1] / "src"

CONFIG = """\
[sweep]
tasks = ["push_box", "block_in_drawer"]
methods = ["po-pddl", "oracle"]
seeds = [3, 4]
trials = 2
budgets = ["trials:30"]

[planner]
K = [50, 80]
D = 10
"""
TOTAL = 2 * 2 * 2 * 2 * 2  # tasks x methods x seeds x trials x K


@pytest.fixture(scope="module")
def scheduler():
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.ERROR)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(CONFIG)
    return path


@pytest.fixture
def toy(monkeypatch, tmp_path):
    log = tmp_path / "runs.log"
    monkeypatch.setenv(sweep_trials.RUNLOG, str(log))
    monkeypatch.setattr(episode, "prepare", sweep_trials.marker_prepare(tmp_path))
    monkeypatch.setattr(episode, "run_trial", sweep_trials.logged_trial)
    return log


def _store(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / STORE).read_text().splitlines()]


def _runs(log: Path) -> list[str]:
    return log.read_text().splitlines() if log.exists() else []


def _ident(record) -> str:
    e, p = record["result"], record["params"]
    return f"{e['task']} {e['method']} {e['trial']} {e['seed']} {p['K']}"


def _strip(records):
    """Trial results keyed by trial, timing fields aside."""
    out = {}
    for r in records:
        e = {k: v for k, v in r["result"].items() if k != "planning_times"}
        out[r["key"]] = (r["status"], e)
    return out


def test_sweep_writes_one_row_per_cell_with_a_column_per_varied_setting(config, toy, tmp_path,
                                                                       capsys):
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["varied"] == ["task", "method", "K"]  # D and the budget are fixed
    assert len(data["rows"]) == 8 and all(r["trials"] == 4 and r["seeds"] == 2
                                          for r in data["rows"])
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert {(r["task"], r["method"], r["K"]) for r in rows} == {
        (t, m, k) for t in ("push_box", "block_in_drawer") for m in ("po-pddl", "oracle")
        for k in ("50", "80")}
    saved = json.loads((out / "results.json").read_text())
    assert saved["fixed"] == {"budget": "trials:30", "D": 10}
    assert len(saved["episodes"]) == TOTAL == len(_runs(toy))
    assert (out / "figure.png").read_bytes()[:4] == b"\x89PNG"
    with open(out / "episodes.csv") as f:
        episodes = list(csv.DictReader(f))
    assert len(episodes) == TOTAL and {e["seed"] for e in episodes} == {"3", "4"}
    # a sweep trial is the bench's trial at that seed: same world seed, same result
    from popddl.bench.runner import BenchConfig, plan_jobs

    job = plan_jobs(BenchConfig(tasks=["push_box"], methods=["oracle"], trials=2, seed=4,
                                budget="trials:30", K=80, D=10))[2][1]
    mine = [e for e in saved["episodes"] if e["params"] == {
        "task": "push_box", "method": "oracle", "seed": 4, "trial": 1, "budget": "trials:30",
        "K": 80, "D": 10, "rollout_depth": 20, "gamma": 0.99, "adapt": True,
        "rollout": "belief"}]
    assert len(mine) == 1 and mine[0]["seed"] == job.world_seed
    assert mine[0]["actions"] == toy_trials.tiger_trial(job, {}).actions


def test_rerun_of_a_finished_sweep_runs_nothing(config, toy, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    first = (out / "results.json").read_text()
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    assert f"{TOTAL} trials: {TOTAL} already stored, 0 run now" in capsys.readouterr().err
    assert len(_runs(toy)) == TOTAL and len(_store(out)) == TOTAL
    assert (out / "results.json").read_text() == first


def _sweep_process(config, out, env):
    code = "\n".join([
        f"import sys; sys.path[:0] = [{str(SRC)!r}, {str(HERE)!r}]",
        "import sweep_trials",
        "from popddl.bench import episode",
        f"episode.prepare = sweep_trials.marker_prepare({str(out)!r})",
        "episode.run_trial = sweep_trials.logged_trial",
        "from popddl.cli import main",
        f"sys.exit(main(['sweep', {str(config)!r}, '--out', {str(out)!r}, '--workers', '1']))",
    ])
    return subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)


def test_interrupted_sweep_reruns_only_the_missing_trials(config, toy, tmp_path, capsys):
    out = tmp_path / "out"
    env = {**os.environ, sweep_trials.SLOW: "0.05"}
    proc = _sweep_process(config, out, env)
    try:
        deadline = time.monotonic() + 60
        while len(_runs(toy)) < 5 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err.decode()
    assert "run the same command again to run only the rest" in err.decode()
    stored = _store(out)
    first_runs = _runs(toy)
    assert 5 <= len(stored) < TOTAL
    assert not (out / "results.json").exists()  # the tables wait for a complete sweep
    # every stored trial ran; a trial running at the interrupt may have run without being
    # stored (it runs again), never the other way round
    assert len(first_runs) - len(stored) in (0, 1)

    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    assert (f"{TOTAL} trials: {len(stored)} already stored, {TOTAL - len(stored)} run now"
            in capsys.readouterr().err)
    rerun = _runs(toy)[len(first_runs):]
    assert len(rerun) == TOTAL - len(stored)
    done = {_ident(r) for r in stored}
    assert len(done) == len(stored) and not set(rerun) & done
    assert set(rerun) | done == {_ident(r) for r in _store(out)}
    final = _store(out)
    assert len(final) == TOTAL and len({r["key"] for r in final}) == TOTAL
    assert len(json.loads((out / "results.json").read_text())["episodes"]) == TOTAL


def test_a_torn_last_line_is_dropped_and_its_trial_run_again(config, toy, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    lines = (out / STORE).read_text().splitlines(keepends=True)
    (out / STORE).write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    before = len(_runs(toy))
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "dropped 1 unreadable or incomplete line(s)" in err
    assert f"{TOTAL - 1} already stored, 1 run now" in err
    assert len(_runs(toy)) == before + 1
    final = _store(out)
    assert len(final) == TOTAL and len({r["key"] for r in final}) == TOTAL


@pytest.mark.parametrize("executor", ["local", "dask"])
def test_a_worker_killed_mid_trial_costs_a_retry_not_a_row(executor, config, toy, tmp_path,
                                                           monkeypatch, request):
    reference = tmp_path / "reference"
    assert main(["sweep", str(config), "--out", str(reference), "--workers", "1"]) == 0
    monkeypatch.setattr(episode, "run_trial", sweep_trials.killer_trial)
    out = tmp_path / "out"
    args = ["sweep", str(config), "--out", str(out), "--no-figure"]
    if executor == "dask":
        args += ["--executor", "dask", "--scheduler", request.getfixturevalue("scheduler")]
    else:
        args += ["--workers", "2"]
    assert main(args) == 0
    killed = list(tmp_path.glob("*-*-1-*-*"))
    assert len(killed) == 2  # one per seed, each killed its worker once
    records = _store(out)
    assert len(records) == TOTAL and len({r["key"] for r in records}) == TOTAL
    assert all(r["status"] == "ok" for r in records)
    assert _strip(records) == _strip(_store(reference))


def test_a_trial_that_raises_is_an_error_row_and_the_sweep_goes_on(config, toy, tmp_path,
                                                                   monkeypatch, capsys):
    monkeypatch.setattr(episode, "run_trial", sweep_trials.raising_trial)
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--workers", "2"]) == 0
    records = _store(out)
    errors = [r for r in records if r["status"] == "error"]
    assert len(records) == TOTAL and len(errors) == 8  # push_box trial 0: 2 methods 2 seeds 2 K
    assert all(r["params"]["task"] == "push_box" and r["params"]["trial"] == 0 for r in errors)
    assert all(r["result"]["outcome"] == "error" and r["result"]["explanation"]
               == "RuntimeError: the gripper driver fell over" for r in errors)
    assert "8 error rows" in capsys.readouterr().err
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert sum(r["errors"] for r in rows) == 8
    # a rerun keeps the error rows; --retry-errors runs exactly those again
    ran = len(_runs(toy))
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    assert len(_runs(toy)) == ran
    monkeypatch.setattr(episode, "run_trial", sweep_trials.logged_trial)
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1",
                 "--retry-errors"]) == 0
    assert len(_runs(toy)) == ran + 8
    store = TrialStore(out / STORE).load()
    assert len(store.records) == TOTAL and all(r["status"] == "ok"
                                                for r in store.records.values())
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert sum(r["errors"] for r in rows) == 0 and sum(r["trials"] for r in rows) == TOTAL


def test_changing_a_fixed_setting_gives_new_trials(config, toy, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    config.write_text(CONFIG.replace("D = 10", "D = 12"))
    assert main(["sweep", str(config), "--out", str(out), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert f"0 already stored, {TOTAL} run now" in err
    assert f"{TOTAL} stored trials of other settings left out" in err
    assert len(json.loads((out / "results.json").read_text())["episodes"]) == TOTAL


def test_trial_keys_cover_every_setting(config):
    trials = plan_trials(load_spec(config))
    assert len(trials) == TOTAL == len({t.key for t in trials})
    assert all(set(t.params) >= {"task", "method", "seed", "trial", "budget", "K", "D"}
               for t in trials)


@pytest.mark.parametrize(
    "text, message, line",
    [
        ("[sweep]\ntasks = ['push_box']\nbogus = 1\n", "unknown [sweep] key 'bogus'", 3),
        ("[sweep]\n\n[planner]\nK = [10, 0]\n", "[planner] K must be an integer >= 1", 4),
        ("[planner]\nwidth = 3\n", "unknown [planner] setting 'width'", 2),
        ("[sweep]\nbudgets = ['trials:20', 'steps:3']\n", "bad budget 'steps:3'", 2),
        ("[sweep]\nseeds = [1, 1]\n", "seeds repeat a seed", 2),
        ("[sweep]\nmethods = ['po-pddl', 'magic']\n", "unknown method id: magic", 2),
        ("[sweep]\ntasks = [\n", "not valid TOML", 3),
        ("[sweep]\ntrials = 1 1\n", "not valid TOML", 2),
        ("[sweeps]\n", "unknown section [sweeps]", 1),
    ],
)
def test_config_errors_say_where(tmp_path, text, message, line, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(PopddlError) as info:
        load_spec(path)
    d = info.value.diagnostics[0]
    assert message in d.message and d.file == str(path) and d.line == line
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 1
    assert f"{path}:{line}" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
