"""Calibrate the bench's default work budget and its charged-latency cost model.

Runs every offline method on every task under several budgets per decision (by default
``cpu:0.15``, ``trials:1`` and ``trials:3``; one worker, in this process), measures each
decision in CPU seconds, and prints per (method, task):

* a cost model of a decision, ``a + b * trials`` CPU seconds, with ``a + b`` the mean
  one-trial decision and ``a + b * mean trials`` the mean 0.15 s decision (so the charge
  equals the measured CPU time on average over the calibration run): the charged-latency
  constants (``DECISION_SECONDS``, ``TRIAL_SECONDS``);
* the default ``--budget trials:auto`` (:data:`popddl.bench.latency.AUTO_TRIALS`): the
  median trials of the decisions the 0.15 s budget stopped (most stop earlier, when the
  bounds meet), or, where fewer than two did, the trials the cost model fits in 0.15 s.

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
    ap.add_argument("--from-raw", default="", help="summarize decisions saved by --save")
    args = ap.parse_args()
    import popddl.execution.agent as agent_module

    class _CpuClock:  # the agent times its decisions with this module's perf_counter
        perf_counter = staticmethod(__import__("time").process_time)

    agent_module.time = _CpuClock
    methods = [m for m in args.methods.split(",") if m] or None
    tasks = [t for t in args.tasks.split(",") if t] or None
    budgets = args.budgets.split(",")
    if args.from_raw:
        raw = json.loads(Path(args.from_raw).read_text())
        summarize({tuple(k.split(" ")): v for k, v in raw.items()}, budgets[0])
        return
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
    summarize(data, budgets[0])
    print(f"load average at end: {os.getloadavg()}")


def summarize(data: dict, top: str) -> None:
    """The default trials and the cost model from the measured decisions (see the doc)."""
    auto: dict = {}
    fixed: dict = {}
    per_trial: dict = {}
    print(f"{'method':<14} {'task':<17} {'bound':>5} {'auto':>5} {'a (s)':>7} "
          f"{'b (ms/trial)':>12} {'decisions':>9}")
    for (m, t), d in sorted(data.items()):
        b = np.asarray(d["budget"])
        w = np.asarray(d["work"], float)
        s = np.asarray(d["sec"], float)
        top_ = b == top
        seconds = float(top.split(":")[1])
        bound = top_ & (s >= seconds)  # decisions the budget stopped (not the bounds' gap)
        one = b == "trials:1"
        s1 = float(s[one].mean()) if one.any() else float(s[top_].mean() / max(w[top_].mean(), 1))
        wt, st = float(w[top_].mean()), float(s[top_].mean())
        # a + b = the mean one-trial decision; a + b * mean trials = the mean 0.15 s decision
        b_ = (st - s1) / (wt - 1) if wt > 1.05 else s1
        b_ = max(b_, 0.0)
        a_ = max(s1 - b_, 0.0)
        if bound.sum() >= 2:
            n = int(np.median(w[bound]))
        else:  # (almost) every decision converged first: the trials the cost model fits
            n = int(max((seconds - a_) / max(b_, 1e-9), w[top_].max() if top_.any() else 1))
        n = int(float(f"{n:.2g}")) if n >= 10 else max(n, 1)
        auto.setdefault(m, {})[t] = n
        fixed.setdefault(m, {})[t] = round(a_, 4)
        per_trial.setdefault(m, {})[t] = float(f"{b_:.3g}")
        print(f"{m:<14} {t:<17} {int(bound.sum()):>5} {n:>5} {a_:>7.4f} {1000 * b_:>12.3f} "
              f"{len(w):>9}")
    print(json.dumps({"AUTO_TRIALS": auto, "DECISION_SECONDS": fixed,
                      "TRIAL_SECONDS": per_trial}))


if __name__ == "__main__":
    main()
