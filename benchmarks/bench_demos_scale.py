"""How fast the demonstration dataset is written and read back, at several scales.

Run: python benchmarks/bench_demos_scale.py [SCALE ...]   (default: 1 10 100; 1000 works too,
about half a minute to write on a 2-core machine)
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

from popddl.dataset import load_dataset
from popddl.tabletop.demos import generate_dataset


def main(scales: list[float]) -> None:
    print(f"{'scale':>6} {'episodes':>9} {'steps':>8} {'MB':>8} {'write s':>8} {'ep/s':>8} "
          f"{'load s':>7}")
    for scale in scales:
        root = Path(tempfile.mkdtemp(prefix="popddl-demos-"))
        try:
            out = root / "data"
            t0 = time.perf_counter()
            count = generate_dataset(out, seed=0, scale=scale)
            write = time.perf_counter() - t0
            size = sum(f.stat().st_size for f in out.rglob("annotations.json")) / 1e6
            t0 = time.perf_counter()
            data = load_dataset(out)
            load = time.perf_counter() - t0
            print(f"{scale:>6g} {count:>9} {data.num_steps:>8} {size:>8.1f} {write:>8.2f} "
                  f"{count / write:>8.0f} {load:>7.2f}")
        finally:
            shutil.rmtree(root, ignore_errors=True)
    print("(figures from a shared, loaded machine)")


if __name__ == "__main__":
    main([float(x) for x in sys.argv[1:]] or [1, 10, 100])
