"""What the sandbox costs: the pomdp_coder* coverage check, in-process vs sandboxed.

Run: python benchmarks/bench_sandbox.py [SEEDS]   (default: 20)

The records are those of the bench (the tabletop demonstrations, seed 0, learned offline);
the programs are the two of the coder tests (``tests/llm/programs.py``): a naive one that
covers little and an informed one that covers most records. For every seed the coverage
check runs twice: in-process, as it did before the sandbox (the program exec'd in a
restricted namespace, one call at a time under a line-budget tracer), and through
:func:`popddl.llm.coder.coverage` (a fresh child interpreter, batched calls), start of the
child included. Prints the median and the spread (min-max) of each time and their ratio,
and the coverage both reach (their draws differ, so the figures are close, not equal).
The timings depend on the machine and on its load: the script prints ``os.getloadavg()``.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "llm"))

from programs import informed_program, naive_program

from popddl.learn import pipeline
from popddl.llm import coder


class InProcess:
    """The pre-sandbox program runner: exec in a namespace with the same builtins, each
    call traced with a line budget, randomness from a wrapped Generator."""

    FILENAME = "<pomdp-program>"

    def __init__(self, code: str, line_budget: int = 20_000):
        import builtins

        self.budget = line_budget
        self.ns = {"__builtins__": {n: getattr(builtins, n) for n in coder.BUILTINS}}
        self._call(lambda: exec(compile(code, self.FILENAME, "exec"), self.ns))

    def _call(self, fn):
        left = [self.budget]

        def local(frame, event, arg):
            if event == "line":
                left[0] -= 1
                if left[0] < 0:
                    raise RuntimeError("line budget")
            return local

        def tracer(frame, event, arg):
            return local if frame.f_code.co_filename == self.FILENAME else None

        sys.settrace(tracer)
        try:
            return fn()
        finally:
            sys.settrace(None)

    def coverage(self, records, rng: np.random.Generator, samples: int = 20) -> float:
        class Rng:
            def random(self):
                return float(rng.random())

            def integers(self, low, high=None):
                return int(rng.integers(low, high))

            def choice(self, items):
                items = list(items)
                return items[int(rng.integers(len(items)))]

        box, f, covered, total = Rng(), self.ns, 0, 0

        def best(draws, want, produce):
            for _ in range(draws):
                try:
                    got = produce()
                except Exception:
                    return False
                if not coder._diff(want, got):
                    return True
            return False

        def state(v):
            return {str(k): bool(x) for k, x in v.items()}

        for rec in records.initial:
            covered += best(samples * 2, rec["state"],
                            lambda: state(self._call(lambda: f["sample_initial_state"](box))))
        for rec in records.transitions:
            covered += best(samples, rec["next_state"], lambda rec=rec: state(self._call(
                lambda: f["sample_next_state"](dict(rec["state"]), dict(rec["action"]), box))))
            value = float(self._call(lambda rec=rec: f["reward"](
                dict(rec["state"]), dict(rec["action"]), dict(rec["next_state"]))))
            covered += abs(value - rec["reward"]) <= 1e-3 * max(1.0, abs(rec["reward"]))
        for rec in records.observations:
            covered += best(samples, coder._literals(rec["observation"]),
                            lambda rec=rec: coder._literals(self._call(
                                lambda: f["sample_observation"](dict(rec["next_state"]),
                                                                dict(rec["action"]), box))))
        total = records.total
        return covered / total


def main(seeds: int) -> None:
    from popddl.tabletop.demos import generate_dataset

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        generate_dataset(root / "demos", seed=0, workers=1)
        run = pipeline.learn(root / "demos", root / "learn")
    records = coder.records_from_run(run.artifacts)
    programs = {
        "naive": naive_program(),
        "informed": informed_program(records, run.artifacts["review"].operators,
                                     run.artifacts["observability"].observables),
    }
    print(f"records: {records.total} ({len(records.initial)} initial, "
          f"{len(records.transitions)} transitions + rewards, {len(records.observations)} "
          f"observations); {seeds} seeds; load average {os.getloadavg()[0]:.2f}")
    print("times in s, median (min-max); ratio = sandboxed / in-process; the child's start is "
          "paid once per program (learn_program's check step starts it)")
    print(f"{'program':>9} {'in-process':>22} {'sandboxed':>22} {'child start':>22} "
          f"{'ratio':>16} {'ratio with start':>17} {'coverage in/box':>16}")
    for name, code in programs.items():
        t_in, t_box, t_start, c_in, c_box, ratios, ratios_start = [], [], [], [], [], [], []
        for seed in range(seeds):
            t0 = time.perf_counter()
            c_in.append(InProcess(code).coverage(records, np.random.default_rng(seed)))
            t1 = time.perf_counter()
            program = coder.Program(code)
            t_started = time.perf_counter()
            cov = coder.coverage(program, records, np.random.default_rng(seed))
            t2 = time.perf_counter()
            program.close()
            c_box.append(cov.fraction)
            t_in.append(t1 - t0)
            t_box.append(t2 - t_started)
            t_start.append(t_started - t1)
            ratios.append((t2 - t_started) / (t1 - t0))
            ratios_start.append((t2 - t1) / (t1 - t0))

        def spread(xs, fmt="{:.3f}"):
            return (f"{fmt.format(statistics.median(xs))} ({fmt.format(min(xs))}-"
                    f"{fmt.format(max(xs))})")

        print(f"{name:>9} {spread(t_in):>22} {spread(t_box):>22} {spread(t_start):>22} "
              f"{spread(ratios, '{:.2f}'):>16} {spread(ratios_start, '{:.2f}'):>17} "
              f"{statistics.mean(c_in):>10.3f}/{statistics.mean(c_box):.3f}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
