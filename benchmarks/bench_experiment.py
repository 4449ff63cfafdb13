"""The cost of thinking: PO-PDDL at several DESPOT time budgets per move.

Prints, per time budget and task, success rate, mean cumulative reward and the median
planning time per step (K = 500 scenarios, D = 50, rollout depth 20), plus the wall time of
each sweep. Figures depend on the machine and its load; say so when quoting them.

    python benchmarks/bench_experiment.py [--trials 20] [--methods po-pddl] [--budgets 0.05,0.2,1.0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from popddl.bench.episode import prepare, run_trial
from popddl.bench.methods import resolve_methods
from popddl.bench.results import summarize
from popddl.bench.runner import BenchConfig, plan_jobs, run_jobs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="po-pddl")
    ap.add_argument("--tasks", default="")
    ap.add_argument("--budgets", default="0.05,0.2,1.0")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    methods = args.methods.split(",")
    tasks = [t for t in args.tasks.split(",") if t] or None
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        artifacts = prepare(BenchConfig(seed=args.seed), Path(tmp), resolve_methods(methods))
        print(f"demonstrations + learning: {time.perf_counter() - t0:.1f} s")
        print(
            f"{'budget s':>8} {'method':<14} {'task':<17} {'success':>8} {'reward':>9} {'median plan s':>14}"
        )
        for budget in (float(b) for b in args.budgets.split(",")):
            config = BenchConfig(
                tasks=tasks,
                methods=methods,
                trials=args.trials,
                seed=args.seed,
                time_per_move=budget,
                workers=args.workers,
            )
            chosen, task_list, jobs = plan_jobs(config)
            t0 = time.perf_counter()
            episodes = run_jobs(jobs, run_trial, artifacts, config.workers)
            wall = time.perf_counter() - t0
            for row in summarize(episodes, [m.id for m in chosen], [t.id for t in task_list]):
                print(
                    f"{budget:>8.2f} {row['method']:<14} {row['task']:<17} {100 * row['success_rate']:>7.0f}% "
                    f"{row['cumulative_reward']:>9.1f} {row['median_planning_time']:>14.3f}"
                )
            print(f"{budget:>8.2f} wall time for {len(jobs)} trials: {wall:.1f} s")


if __name__ == "__main__":
    main()
