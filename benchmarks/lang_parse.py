"""Parse, check and write times for the reference files and examples (min and median of N).

    python benchmarks/lang_parse.py [--repeat 20]

Prints one line per file; figures depend on machine load (take the minimum as the cost).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from popddl.lang import check, parse_text, write  # noqa: E402
from popddl.lang.parser import grammar  # noqa: E402
from tests.lang.conftest import EXAMPLE_PDDL, REFERENCE_PDDL, dialect_of  # noqa: E402


def timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times) * 1e3, statistics.median(times) * 1e3


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    t = time.perf_counter()
    grammar()
    print(f"grammar build (once per process): {(time.perf_counter() - t) * 1e3:.1f} ms")
    print(f"{'file':48} {'KB':>6} {'parse min/med ms':>18} {'check ms':>9} {'write ms':>9}")
    for path in REFERENCE_PDDL + EXAMPLE_PDDL:
        text = path.read_text()
        dialect = dialect_of(path)
        pmin, pmed = timed(lambda t=text, d=dialect: parse_text(t, dialect=d), args.repeat)
        pf = parse_text(text, dialect=dialect)
        doms, probs = pf.domains, pf.problems
        cmin = 0.0
        if doms:
            problem = probs[0] if probs else None
            cmin = timed(lambda d=doms[0], p=problem: check(d, p), args.repeat)[0]
        wmin = timed(lambda f=pf: write(f), args.repeat)[0]
        name = str(path.relative_to(path.parents[2]))[-48:]
        print(f"{name:48} {len(text) / 1024:6.1f} {pmin:8.2f} / {pmed:7.2f} {cmin:9.2f} {wmin:9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
