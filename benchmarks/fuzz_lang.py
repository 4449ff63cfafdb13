"""Fuzz the language front end far beyond the test suite's budget and print the counts.

    python benchmarks/fuzz_lang.py [--inputs 20000] [--seed 0] [--differential]

Each input is a reference or example file with 1-3 random mutations (deleted, duplicated,
swapped or replaced tokens, truncation, odd bytes), drawn from a seeded numpy Generator so
a run is reproducible. Every outcome must be a successful parse (then a check) or a
PopddlError whose diagnostics carry a line and a column; anything else is printed with the
seed and operations that produced it, and the script exits 1. ``--differential`` also
parses each input with the fast reader off (lark only) and counts any difference in the
AST, its spans, the warnings or the diagnostics as a failure.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.lang.conftest import EXAMPLE_PDDL, REFERENCE_PDDL, dialect_of  # noqa: E402
from tests.lang.mutations import KINDS, mutate, outcome  # noqa: E402
from tests.lang.test_spans import spans  # noqa: E402


def both_paths(data: bytes, dialect: str) -> bool:
    """True when the fast reader and lark agree on ``data`` (or it is not UTF-8)."""
    from popddl.diagnostics import PopddlError
    from popddl.lang import parser as P

    try:
        text = P._decode(data, "fuzz.pddl")
    except PopddlError:
        return True
    results = []
    for fast in (True, False):
        P.FAST_READER = fast
        try:
            pf = P.parse_text(text, file="fuzz.pddl", dialect=dialect)
            results.append(("ok", pf.definitions, spans(pf.definitions, []), pf.diagnostics))
        except PopddlError as exc:
            results.append(("error", exc.diagnostics))
        finally:
            P.FAST_READER = True
    return results[0] == results[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--differential", action="store_true",
                    help="also compare the fast reader with lark on every input")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    paths = REFERENCE_PDDL + EXAMPLE_PDDL
    sources = [(p, p.read_bytes(), dialect_of(p)) for p in paths]
    counts = {"ok": 0, "diagnostic": 0, "failure": 0}
    start = time.perf_counter()
    for n in range(args.inputs):
        path, data, dialect = sources[int(rng.integers(len(sources)))]
        ops = [
            (KINDS[int(rng.integers(len(KINDS)))], float(rng.random()), float(rng.random()),
             int(rng.integers(50)))
            for _ in range(int(rng.integers(1, 4)))
        ]
        try:
            mutant = mutate(data, ops)
            counts[outcome(mutant, dialect)] += 1
            if args.differential and not both_paths(mutant, dialect):
                raise AssertionError("the fast reader and lark disagree")
        except Exception:  # the failures we are looking for
            counts["failure"] += 1
            print(f"FAILURE on input {n}: {path.name} ops={ops}")
            traceback.print_exc()
    elapsed = time.perf_counter() - start
    print(
        f"fuzz_lang: {args.inputs} inputs from {len(sources)} files (seed {args.seed}): "
        f"{counts['ok']} parsed, {counts['diagnostic']} located diagnostics, "
        f"{counts['failure']} failures; {elapsed:.1f} s ({args.inputs / elapsed:.0f} inputs/s)"
    )
    return 1 if counts["failure"] else 0


if __name__ == "__main__":
    sys.exit(main())
