"""``popddl sweep``: the product of tasks, methods, seeds, budgets and planner settings.

**Config** (TOML; every list is an axis of the product, a scalar is fixed)::

    [sweep]
    tasks = ["push_box", "block_in_drawer"]   # default: all five
    methods = ["po-pddl", "oracle"]           # default: every offline method
    seeds = 20                                # an int n means seeds 0..n-1, or a list
    trials = 1                                # trials per seed (the bench's trial index)
    budgets = ["trials:auto", "trials:200"]   # search budget per move (docs/bench.md)
    learn_seed = 0                            # demonstrations and learning, once
    executor = "local"                        # or "dask"; --executor overrides
    workers = 2                               # --workers overrides

    [planner]
    K = [100, 500]
    D = 50
    rollout_depth = 20
    gamma = 0.99
    rollout = "belief"
    adapt = true

**Trials.** Sweep trial (task, method, seed s, trial i, budget, settings) is exactly bench
trial i of ``popddl bench --seed s`` with that budget and those settings: the same world and
planner seeds (:func:`popddl.bench.runner.world_seed`, ``planner_seed``).

**Resuming.** Each finished trial is one line of ``OUT/trials.jsonl``, appended and
``fsync``-ed as it arrives, under a key that hashes every setting of the trial. A rerun
reads the file, skips every key it holds and runs only the rest; a line cut short by a
crash is dropped (and its trial run again). A key is never counted twice: when a key has
several lines (``--retry-errors`` reruns error rows), the last one is the trial's result.
Trials of another config (a changed fixed setting gives new keys) stay in the file and
are left out of the tables.

**Faults.** A trial that raises is an error row (outcome ``error``, the message in
``explanation``) and the sweep goes on; a worker that dies costs its trial a retry
(:mod:`popddl.bench.executors`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import os
import re
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from popddl.bench.metrics import EpisodeResult, aggregate
from popddl.diagnostics import Diagnostic, PopddlError
from popddl.util.io import atomic_write_json, atomic_write_text

STORE = "trials.jsonl"
SWEEP_KEYS = {"tasks", "methods", "seeds", "trials", "budgets", "learn_seed", "executor",
              "workers"}
# planner setting -> (python types, check, expected)
PLANNER_KEYS: dict[str, tuple[tuple[type, ...], Callable, str]] = {
    "K": ((int,), lambda v: v >= 1, "an integer >= 1"),
    "D": ((int,), lambda v: v >= 1, "an integer >= 1"),
    "rollout_depth": ((int,), lambda v: v >= 0, "an integer >= 0"),
    "gamma": ((int, float), lambda v: 0 < v <= 1, "a number in (0, 1]"),
    "rollout": ((str,), lambda v: v in ("belief", "mdp-exploit", "random"),
                "belief, mdp-exploit or random"),
    "adapt": ((bool,), lambda v: True, "true or false"),
    "particles": ((int,), lambda v: v >= 1, "an integer >= 1"),
    "exploit": ((int, float), lambda v: 0 <= v <= 1, "a number in [0, 1]"),
    "useful_only": ((bool,), lambda v: True, "true or false"),
    "defer_report": ((bool,), lambda v: True, "true or false"),
}


def _load_toml(text: str):
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10 only
        import tomli as tomllib
    return tomllib.loads(text), tomllib.TOMLDecodeError


def _line_of(text: str, key: str) -> int | None:
    """The first line that assigns ``key`` (TOML parsers keep no positions)."""
    pattern = re.compile(rf"^\s*{re.escape(key)}\s*=", re.MULTILINE)
    m = pattern.search(text)
    return text.count("\n", 0, m.start()) + 1 if m else None


@dataclass
class SweepSpec:
    path: str
    tasks: list[str] | None
    methods: list[str] | None
    seeds: list[int]
    trials: int
    budgets: list[str]
    learn_seed: int
    planner: dict[str, list]  # setting -> its values (one value: fixed)
    executor: str | None = None
    workers: int | None = None
    raw: dict = field(default_factory=dict)

    def varied(self) -> list[str]:
        """The results table's setting columns: task, method, and every other setting
        with more than one value. Seeds and trials are replicates, aggregated over."""
        out = ["task", "method"]
        if len(self.budgets) > 1:
            out.append("budget")
        return out + [k for k, v in self.planner.items() if len(v) > 1]


def load_spec(path: str | Path) -> SweepSpec:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PopddlError(Diagnostic("error", "S001", f"cannot read the sweep config: "
                                     f"{exc.strerror or exc}", file=str(path))) from None
    data, decode_error = None, None
    try:
        data, decode_error = _load_toml(text)
    except Exception as exc:  # tomllib.TOMLDecodeError: "... (at line L, column C)"
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        line, column = (int(m.group(1)), int(m.group(2))) if m else (None, None)
        if m is None and "end of document" in str(exc):
            line = text.count("\n") + 1
        raise PopddlError(Diagnostic(
            "error", "S002", "the sweep config is not valid TOML: "
            + re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", str(exc)),
            file=str(path), line=line, column=column, expected="TOML")) from None
    del decode_error

    def bad(key, message, expected, found):
        raise PopddlError(Diagnostic("error", "S003", message, file=str(path),
                                     line=_line_of(text, key), expected=expected,
                                     found=repr(found)))

    for top in data:
        if top not in ("sweep", "planner"):
            raise PopddlError(Diagnostic(
                "error", "S003", f"unknown section [{top}]", file=str(path),
                line=_line_of(text, top) or _find_section(text, top),
                expected="[sweep] and [planner]", found=top))
    sw = data.get("sweep", {})
    pl = data.get("planner", {})
    for k in sw:
        if k not in SWEEP_KEYS:
            bad(k, f"unknown [sweep] key {k!r}", ", ".join(sorted(SWEEP_KEYS)), k)
    for k in pl:
        if k not in PLANNER_KEYS:
            bad(k, f"unknown [planner] setting {k!r}", ", ".join(PLANNER_KEYS), k)

    def str_list(key):
        v = sw.get(key)
        if v is None:
            return None
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
            bad(key, f"[sweep] {key} must be a non-empty list of ids", "a list of strings", v)
        return list(dict.fromkeys(v))

    tasks, methods = str_list("tasks"), str_list("methods")
    seeds = sw.get("seeds", [0])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if seeds < 1:
            bad("seeds", "[sweep] seeds as a count must be at least 1", ">= 1", seeds)
        seeds = list(range(seeds))
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        bad("seeds", "[sweep] seeds must be a count or a list of non-negative integers",
            "e.g. seeds = 20 or seeds = [0, 1, 2]", seeds)
    if len(set(seeds)) != len(seeds):
        bad("seeds", "[sweep] seeds repeat a seed", "distinct seeds", seeds)
    trials = sw.get("trials", 1)
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        bad("trials", "[sweep] trials must be an integer >= 1", ">= 1", trials)
    budgets = sw.get("budgets", [default_budget()])
    if isinstance(budgets, str):
        budgets = [budgets]
    if not isinstance(budgets, list) or not budgets:
        bad("budgets", "[sweep] budgets must be a list", 'e.g. ["trials:200"]', budgets)
    normal = []
    for b in budgets:
        canonical = normal_budget(b)
        if canonical is None:
            bad("budgets", f"bad budget {b!r}", "trials:auto, trials:N, time:S or cpu:S", b)
        normal.append(canonical)
    if len(set(normal)) != len(normal):
        bad("budgets", "[sweep] budgets repeat a budget", "distinct budgets", budgets)
    budgets = normal
    learn_seed = sw.get("learn_seed", 0)
    if not isinstance(learn_seed, int) or isinstance(learn_seed, bool) or learn_seed < 0:
        bad("learn_seed", "[sweep] learn_seed must be a non-negative integer", ">= 0",
            learn_seed)
    executor = sw.get("executor")
    if executor is not None and executor not in ("local", "dask"):
        bad("executor", f"unknown executor {executor!r}", "local or dask", executor)
    workers = sw.get("workers")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        bad("workers", "[sweep] workers must be an integer >= 1", ">= 1", workers)
    planner: dict[str, list] = {}
    for k, v in pl.items():
        values = v if isinstance(v, list) else [v]
        types, ok, expected = PLANNER_KEYS[k]
        if not values:
            bad(k, f"[planner] {k} has no values", expected, v)
        for x in values:
            if (not isinstance(x, types) or (isinstance(x, bool) and bool not in types)
                    or not ok(x)):
                bad(k, f"[planner] {k} must be {expected}", expected, x)
        planner[k] = list(dict.fromkeys(values))
    # unknown ids fail here, before any work
    from popddl.bench.methods import resolve_methods
    from popddl.bench.tasks import resolve_tasks

    for key, resolve, ids in (("tasks", resolve_tasks, tasks), ("methods", resolve_methods,
                                                                   methods)):
        try:
            resolve(ids)
        except PopddlError as exc:
            d = exc.diagnostics[0]
            raise PopddlError(Diagnostic("error", d.code, d.message, file=str(path),
                                         line=_line_of(text, key), expected=d.expected,
                                         found=d.found)) from None
    return SweepSpec(str(path), tasks, methods, seeds, trials, [str(b) for b in budgets],
                     learn_seed, planner, executor, workers, data)


def _find_section(text: str, name: str) -> int | None:
    m = re.search(rf"^\s*\[{re.escape(name)}\]", text, re.MULTILINE)
    return text.count("\n", 0, m.start()) + 1 if m else None


def default_budget() -> str:
    """The bench's default budget (``trials:auto``, the calibrated work per move)."""
    from popddl.bench.runner import BenchConfig

    return BenchConfig().budget


def normal_budget(text) -> str | None:
    """A budget in its canonical text (``trials:200``, ``time:0.15``), or None if bad."""
    from popddl.solvers.budget import parse_budget

    if not isinstance(text, str):
        return None
    if text.strip().lower() == "trials:auto":
        return "trials:auto"
    try:
        return str(parse_budget(text, "budgets"))
    except PopddlError:
        return None


# --- trials ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepTrial:
    key: str
    params: dict  # task, method, seed, trial, budget and every planner setting
    job: object  # popddl.bench.runner.TrialJob


def trial_key(params: dict) -> str:
    canonical = json.dumps(params, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()[:20]


def plan_trials(spec: SweepSpec) -> list[SweepTrial]:
    from popddl.bench.runner import BenchConfig, plan_jobs

    base = BenchConfig()
    defaults = {"K": base.K, "D": base.D, "rollout_depth": base.rollout_depth,
                "gamma": base.gamma, "adapt": True, "rollout": "belief"}
    names = list(spec.planner)
    out: list[SweepTrial] = []
    for budget in spec.budgets:
        for combo in itertools.product(*(spec.planner[k] for k in names)):
            chosen = {**defaults, **dict(zip(names, combo, strict=True))}
            extra = {k: v for k, v in chosen.items() if k not in ("K", "D", "rollout_depth",
                                                                 "gamma")}
            for seed in spec.seeds:
                config = BenchConfig(tasks=spec.tasks, methods=spec.methods, trials=spec.trials,
                                     seed=seed, budget=budget, K=chosen["K"], D=chosen["D"],
                                     rollout_depth=chosen["rollout_depth"],
                                     gamma=chosen["gamma"], extra=extra)
                for job in plan_jobs(config)[2]:
                    params = {"task": job.task.id, "method": job.method.id, "seed": seed,
                              "trial": job.trial, "budget": budget, **chosen}
                    out.append(SweepTrial(trial_key(params), params, job))
    return out


def _sweep_item(item, artifacts):
    """One trial on a worker: a record for the store, whatever the trial does."""
    fn, key, params, job = item
    start = time.perf_counter()
    try:
        result = fn(job, artifacts)
        status = "error" if result.outcome == "error" else "ok"
    except PopddlError as exc:
        result = _error_result(job, "; ".join(d.message for d in exc.diagnostics))
        status = "error"
    except Exception as exc:  # any failure of one trial is its error row; the sweep goes on
        result = _error_result(job, f"{type(exc).__name__}: {exc}")
        status = "error"
    return {"key": key, "params": params, "status": status, "result": asdict(result),
            "elapsed": time.perf_counter() - start}


def _error_result(job, message: str) -> EpisodeResult:
    from popddl.bench.executors import error_result

    return error_result(job, message)


# --- the store --------------------------------------------------------------------------------


class TrialStore:
    """``trials.jsonl``: one record a line, appended and fsync-ed, the last line per key wins."""

    def __init__(self, path: Path):
        self.path = path
        self.records: dict[str, dict] = {}
        self.dropped = 0
        self._handle = None

    def load(self) -> TrialStore:
        if not self.path.exists():
            return self
        data = self.path.read_bytes()
        good = 0  # bytes up to the end of the last complete, readable line
        pos = 0
        while pos < len(data):
            end = data.find(b"\n", pos)
            if end < 0:  # a line cut short by a crash: dropped, its trial runs again
                self.dropped += 1
                break
            line = data[pos:end]
            pos = end + 1
            try:
                rec = json.loads(line)
                key = rec["key"]
            except (ValueError, KeyError, TypeError):
                self.dropped += 1
                good = pos
                continue
            self.records[key] = rec
            good = pos
        if good < len(data):
            with open(self.path, "r+b") as f:  # cut the torn tail so appends start clean
                f.truncate(good)
        return self

    def open(self) -> None:
        self._handle = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - kept open
        try:
            import fcntl

            fcntl.flock(self._handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX
            pass
        except OSError:
            self._handle.close()
            self._handle = None
            raise PopddlError(Diagnostic(
                "error", "S010", "another sweep is writing to this folder",
                file=str(self.path), expected="one sweep per output folder")) from None

    def append(self, record: dict) -> None:
        self._handle.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())
        self.records[record["key"]] = record

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


# --- the run ----------------------------------------------------------------------------------


@dataclass
class SweepReport:
    total: int
    already: int
    ran: int
    errors: int
    dropped_lines: int
    stale: int
    seconds: float
    written: list[Path]
    executor: str


def run_sweep(spec: SweepSpec, out: Path, *, executor_kind: str | None = None,
              workers: int | None = None, scheduler: str | None = None,
              retry_errors: bool = False, figure: bool = True, progress=None,
              log: Callable[[str], None] = lambda _s: None) -> SweepReport:
    from popddl.bench import episode
    from popddl.bench.executors import WorkerLost, make_executor, ship_artifacts
    from popddl.bench.runner import BenchConfig, check_out_dir

    trials = plan_trials(spec)
    out = check_out_dir(out)
    store = TrialStore(out / STORE).load()
    if store.dropped:
        log(f"dropped {store.dropped} unreadable or incomplete line(s) of {store.path}")
    keys = {t.key for t in trials}
    stale = sum(1 for k in store.records if k not in keys)

    def finished(t):
        rec = store.records.get(t.key)
        return rec is not None and not (retry_errors and rec["status"] == "error")

    todo = [t for t in trials if not finished(t)]
    already = len(trials) - len(todo)
    kind = executor_kind or spec.executor or "local"
    pool = make_executor(kind, workers or spec.workers, scheduler)
    ran = 0
    start = time.perf_counter()
    store.open()
    try:
        if todo:
            needed = list({t.job.method.id: t.job.method for t in todo}.values())
            artifacts = episode.prepare(BenchConfig(seed=spec.learn_seed), out, needed)
            if kind == "dask":
                artifacts = ship_artifacts(artifacts)
            fn = episode.run_trial
            items = [(fn, t.key, t.params, t.job) for t in todo]
            with pool:
                if progress is not None:
                    progress.start(len(trials), already, pool.describe())
                for i, rec in pool.imap_unordered(_sweep_item, items, artifacts):
                    if isinstance(rec, WorkerLost):
                        t = todo[i]
                        rec = {"key": t.key, "params": t.params, "status": "error",
                               "result": asdict(_error_result(t.job, rec.message)),
                               "elapsed": 0.0}
                    store.append(rec)
                    ran += 1
                    if progress is not None:
                        progress.advance()
    except KeyboardInterrupt:
        if progress is not None:
            progress.stop()
        log(f"interrupted: {already + ran} of {len(trials)} trials are stored in {store.path}; "
            "run the same command again to run only the rest")
        raise
    finally:
        store.close()
        if progress is not None:
            progress.stop()
    seconds = time.perf_counter() - start
    records = [store.records[t.key] for t in trials]
    written = write_tables(spec, out, trials, records, figure=figure)
    return SweepReport(len(trials), already, ran, sum(r["status"] == "error" for r in records),
                       store.dropped, stale, seconds, written, kind)


# --- tables and figure ------------------------------------------------------------------------

ROW_METRICS = ("trials", "success_rate", "task_progress", "se_task_progress",
               "cumulative_reward", "se_cumulative_reward", "planning_time_per_step",
               "charged_latency_per_step", "work_per_step", "observation_calls",
               "mean_steps", "goal_at_start", "errors", "failures")


def _episode(rec: dict) -> EpisodeResult:
    return EpisodeResult(**rec["result"])


def _cell(params: dict, columns: list[str]) -> tuple:
    return tuple(params[c] for c in columns)


def write_tables(spec: SweepSpec, out: Path, trials: list[SweepTrial], records: list[dict],
                 figure: bool = True) -> list[Path]:
    setting_names = ["task", "method", "budget", *spec.planner]
    columns = spec.varied()
    cells: dict[tuple, list[dict]] = {}
    for rec in records:
        cells.setdefault(_cell(rec["params"], columns), []).append(rec)
    rows = []
    for cell, recs in cells.items():
        recs = sorted(recs, key=lambda r: (r["params"]["seed"], r["params"]["trial"]))
        agg = aggregate([_episode(r) for r in recs])
        row = dict(zip(columns, cell, strict=True))
        row.update({k: agg[k] for k in ROW_METRICS if k in agg})
        row["errors"] = sum(r["status"] == "error" for r in recs)
        row["seeds"] = len({r["params"]["seed"] for r in recs})
        rows.append(row)
    fixed = {k: trials[0].params[k] for k in setting_names if k not in columns and trials}
    data = {
        "config": {"file": spec.path, "sweep": spec.raw.get("sweep", {}),
                   "planner": spec.raw.get("planner", {})},
        "varied": columns,
        "fixed": fixed,
        "seeds": spec.seeds,
        "rows": rows,
        "episodes": [{"key": r["key"], "params": r["params"], "status": r["status"],
                      **_episode(r).to_json()} for r in records],
    }
    written = [atomic_write_json(out / "results.json", data)]
    buf = io.StringIO()
    head = [*columns, "seeds", *ROW_METRICS]
    w = csv.DictWriter(buf, fieldnames=head, lineterminator="\n")
    w.writeheader()
    for r in rows:
        r2 = dict(r)
        r2["failures"] = ";".join(f"{k}={v}" for k, v in sorted(r["failures"].items()))
        w.writerow({k: r2.get(k) for k in head})
    written.append(atomic_write_text(out / "results.csv", buf.getvalue()))
    buf = io.StringIO()
    ep_head = [*setting_names, "seed", "trial", "status", "outcome", "success", "steps",
               "task_progress", "cumulative_reward", "planning_time_per_step",
               "charged_latency_per_step", "observation_calls", "explanation"]
    w = csv.DictWriter(buf, fieldnames=ep_head, lineterminator="\n")
    w.writeheader()
    for r in records:
        flat = {**_episode(r).to_json(), **r["params"], "status": r["status"]}
        w.writerow({k: flat.get(k) for k in ep_head})
    written.append(atomic_write_text(out / "episodes.csv", buf.getvalue()))
    if figure:
        from popddl.bench.figure import matplotlib_available

        if matplotlib_available():
            written.append(write_sweep_figure(out / "figure.png", rows, columns))
    return written


def write_sweep_figure(path: Path, rows: list[dict], columns: list[str]) -> Path:
    """Success rate and cumulative reward (mean ± SE) per cell, one panel row per metric,
    one colour per method, cells (task and the other varied settings) along the x axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from popddl.util.io import atomic_write_bytes

    others = [c for c in columns if c != "method"]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    labels = list(dict.fromkeys("\n".join(f"{c}={r[c]}" if c != "task" else str(r[c])
                                          for c in others) for r in rows))
    index = {("\n".join(f"{c}={r[c]}" if c != "task" else str(r[c]) for c in others),
              r["method"]): r for r in rows}
    fig, axes = plt.subplots(2, 1, figsize=(max(6.0, 1.1 * len(labels) * max(1, len(methods))
                                                / 2 + 3), 7), sharex=True)
    x = np.arange(len(labels))
    width = 0.8 / max(1, len(methods))
    for ax, (metric, se, title, scale) in zip(axes, (
            ("success_rate", None, "success rate (%)", 100.0),
            ("cumulative_reward", "se_cumulative_reward", "cumulative reward", 1.0)),
            strict=True):
        for j, m in enumerate(methods):
            vals = [index.get((lab, m), {}).get(metric, np.nan) * scale for lab in labels]
            errs = ([index.get((lab, m), {}).get(se, 0.0) * scale for lab in labels]
                    if se else None)
            ax.bar(x + (j - (len(methods) - 1) / 2) * width, vals, width, yerr=errs,
                   capsize=2, label=m)
        ax.set_ylabel(title)
        ax.axhline(0, color="black", linewidth=0.6)
    axes[0].legend(loc="best", fontsize=8)
    axes[1].set_xticks(x, labels, fontsize=7)
    n = sum(r["trials"] for r in rows)
    fig.suptitle(f"popddl sweep: {len(rows)} cells, {n} trials (mean ± SE over seeds)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())

