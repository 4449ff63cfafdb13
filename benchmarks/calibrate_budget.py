"""Calibrate the bench's default work budget and its charged-latency cost model.

Runs every offline method on every task under several budgets per decision (by default
``cpu:0.15``, ``trials:1`` and ``trials:3``; one worker, in this process), measures each
decision in CPU seconds, and prints per (method, task):

* the mean search trials (rounded, at least 1) a 0.15 s CPU decision ran (DESPOT trials,
  UCT simulations): the default ``--budget trials:auto`` table
  (:data:`popddl.bench.latency.AUTO_TRIALS`);
* a least-squares fit of the CPU seconds per decision, ``a + b * trials``, over the
  decisions of all budgets: the charged-latency constants (``DECISION_SECONDS``,
  ``TRIAL_SECONDS``).

CPU seconds stand in for an idle machine's wall seconds (a single-threaded search on an idle
core spends its wall time on the CPU); on a shared machine they are far steadier than wall
time, though contention for caches still slows them somewhat. Quote ``uptime`` beside them.

    python benchmarks/calibrate_budget.py [--trials 4] [--seed 0] [--save raw.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from popddl.bench.episode import prepare, run_trial
from popddl.bench.methods import resolve_methods
from popddl.bench.runner import BenchConfig, plan_jobs, run_jobs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="")
    ap.add_argument("--tasks", default="")
    ap.add_argument("--budgets", default="cpu:0.15,trials:1,trials:3")
    ap.add_argument("--save", default="", help="also write the raw decisions (JSON)")
    args = ap.parse_args()
    import popddl.execution.agent as agent_module

    class _CpuClock:  # the agent times its decisions with this module's perf_counter
        perf_counter = staticmethod(__import__("time").process_time)

    agent_module.time = _CpuClock
    methods = [m for m in args.methods.split(",") if m] or None
    tasks = [t for t in args.tasks.split(",") if t] or None
    budgets = args.budgets.split(",")
    print(f"load average at start: {os.getloadavg()}")
    data: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        chosen = resolve_methods(methods)
        artifacts = prepare(BenchConfig(seed=args.seed), Path(tmp), chosen)
        for b in budgets:
            config = BenchConfig(
                tasks=tasks, methods=methods, trials=args.trials, seed=args.seed,
                budget=b, workers=1,
            )
            _, _, jobs = plan_jobs(config)
            for r in run_jobs(jobs, run_trial, artifacts, 1):
                d = data.setdefault((r.method, r.task), {"budget": [], "work": [], "sec": []})
                d["budget"] += [b] * len(r.work)
                d["work"] += r.work
                d["sec"] += r.planning_times[: len(r.work)]
    if args.save:
        Path(args.save).write_text(json.dumps({f"{m} {t}": d for (m, t), d in data.items()}))
    top = budgets[0]
    auto: dict = {}
    fixed: dict = {}
    per_trial: dict = {}
    print(f"{'method':<14} {'task':<17} {'trials@' + top:>14} {'a (s)':>8} {'b (ms/trial)':>13}"
          f" {'decisions':>9}")
    for (m, t), d in sorted(data.items()):
        w = np.asarray(d["work"], float)
        s = np.asarray(d["sec"], float)
        at_top = w[np.asarray(d["budget"]) == top]
        n = round(float(np.mean(at_top))) if len(at_top) else 1
        n = int(float(f"{n:.2g}")) if n >= 10 else max(n, 1)
        if len(np.unique(w)) >= 2:
            b_, a_ = np.polyfit(w, s, 1)
        else:
            a_, b_ = 0.0, float(np.median(s / np.maximum(w, 1)))
        a_, b_ = max(float(a_), 0.0), max(float(b_), 0.0)
        auto.setdefault(m, {})[t] = n
        fixed.setdefault(m, {})[t] = round(a_, 4)
        per_trial.setdefault(m, {})[t] = float(f"{b_:.3g}")
        print(f"{m:<14} {t:<17} {n:>14} {a_:>8.4f} {1000 * b_:>13.3f} {len(w):>9}")
    print(json.dumps({"AUTO_TRIALS": auto, "DECISION_SECONDS": fixed,
                      "TRIAL_SECONDS": per_trial}, indent=1))
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
