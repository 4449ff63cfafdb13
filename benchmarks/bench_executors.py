"""Throughput of bench trials on the local process pool and on Dask, and the cost per trial.

    nice -n 5 python benchmarks/bench_executors.py [--trials 20] [--budget trials:20] [-K 60]
                                                   [--noop 200]

Two measurements, each on the local pool and on a Dask LocalCluster (127.0.0.1) of 1 and 2
worker processes:

* **trials/s** on real tabletop trials (the oracle method on push_box and block_in_drawer,
  a trial budget so every run does the same work). The results of every run are checked
  to be identical (``results.comparable``): a mismatch is printed and the exit code is 1.
* **cost per trial**: wall time per trial of a trial that does nothing (sleeps 0), i.e. what
  the executor itself adds: pickling, queueing, the scheduler's bookkeeping, result transfer.

Cluster start-up is reported separately and kept out of the rates. The machine's load
average is printed beside the figures; compare figures within one run.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def _noop(job, artifacts):
    from popddl.bench.executors import error_result

    return error_result(job, "noop")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=20, help="trials per (task, method)")
    ap.add_argument("--budget", default="trials:20")
    ap.add_argument("-K", type=int, default=60)
    ap.add_argument("--noop", type=int, default=200, help="empty trials for the cost per trial")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=2,
                    help="rounds; even rounds run the configurations in reverse order, so a "
                         "load that rises or falls during the run biases none of them")
    args = ap.parse_args(argv)

    from popddl.bench.episode import prepare, run_trial
    from popddl.bench.executors import make_executor
    from popddl.bench.methods import resolve_methods
    from popddl.bench.metrics import EpisodeResult
    from popddl.bench.runner import BenchConfig, plan_jobs, run_jobs

    config = BenchConfig(tasks=["push_box", "block_in_drawer"], methods=["oracle"],
                         trials=args.trials, seed=args.seed, budget=args.budget, K=args.K)
    _, _, jobs = plan_jobs(config)
    noop_jobs = plan_jobs(BenchConfig(tasks=["push_box"], methods=["oracle"],
                                      trials=args.noop))[2]
    out = Path(tempfile.mkdtemp(prefix="bench-executors-"))
    artifacts = prepare(config, out, resolve_methods(["oracle"]))
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}, "
          f"{os.cpu_count()} cores")
    print(f"{len(jobs)} tabletop trials (oracle, push_box + block_in_drawer, {args.budget}, "
          f"K {args.K}); {len(noop_jobs)} empty trials")
    print()
    print(f"{'executor':<10} {'workers':>7} {'start s':>8} {'trials/s':>9} "
          f"{'cost/trial ms':>14}")

    def strip(results: list[EpisodeResult]):
        return [{k: v for k, v in r.to_json().items() if not k.startswith("planning_time")}
                for r in results]

    reference = None
    ok = True
    runs: dict = {}
    order = [(kind, workers) for kind in ("local", "dask") for workers in (1, 2)]
    for rnd in range(args.repeat):
        for kind, workers in order if rnd % 2 == 0 else order[::-1]:
            t0 = time.perf_counter()
            ex = make_executor(kind, workers)
            with ex:
                if kind == "dask":
                    ex.start()
                    ex.client.wait_for_workers(workers)
                    ex.client.submit(int, 0, pure=False).result()  # the first round trip
                start = time.perf_counter() - t0
                t = time.perf_counter()
                results = run_jobs(jobs, run_trial, artifacts, workers, executor=ex)
                rate = len(jobs) / (time.perf_counter() - t)
                t = time.perf_counter()
                run_jobs(noop_jobs, _noop, artifacts, workers, executor=ex)
                cost = (time.perf_counter() - t) / len(noop_jobs)
            runs.setdefault((kind, workers), []).append((rate, cost))
            load = os.getloadavg()[0]
            print(f"{kind:<10} {workers:>7} {start:>8.2f} {rate:>9.2f} {cost * 1000:>14.2f}"
                  f"   (round {rnd + 1}, load {load:.1f})", flush=True)
            got = strip(results)
            if reference is None:
                reference = got
            elif got != reference:
                ok = False
                print(f"  MISMATCH: {kind} with {workers} workers differs from the first run",
                      flush=True)
    rates = {k: (sum(r for r, _ in v) / len(v), sum(c for _, c in v) / len(v))
             for k, v in runs.items()}
    print()
    print("means over rounds:")
    for (kind, workers), (rate, cost) in rates.items():
        print(f"{kind:<10} {workers:>7} {'':>8} {rate:>9.2f} {cost * 1000:>14.2f}")
    print()
    for kind in ("local", "dask"):
        r1, r2 = rates[(kind, 1)][0], rates[(kind, 2)][0]
        print(f"{kind}: 2 workers / 1 worker = {r2 / r1:.2f}x")
    for w in (1, 2):
        extra = rates[("dask", w)][1] - rates[("local", w)][1]
        print(f"dask cost per trial minus the local pool's, {w} worker(s): "
              f"{extra * 1000:+.2f} ms")
    print(f"results identical across executors and worker counts: {ok}")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
