"""How long the offline learner takes as the dataset grows (paper: 291 s for 29 demos).

Run: python benchmarks/bench_learn.py [SCALE ...]   (default: 1 10 100 1000)

Each scale's dataset is written by ``popddl demos generate --scale`` (the simulated world,
in a subprocess, so the learner's process never imports it); if that command is missing the
learner's own scripted fixture (:mod:`popddl.learn.synthetic`) writes 29 x SCALE episodes.
Prints the learning time per scale, the time per episode (flat when growth is linear), and
each stage's share. Figures depend on the machine and on what else runs on it.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from popddl.learn import learn


def _dataset(out: Path, scale: float) -> str:
    cmd = [sys.executable, "-c", "import sys; from popddl.cli import main; sys.exit(main(sys.argv[1:]))",
           "demos", "generate", "--out", str(out), "--seed", "0", "--scale", str(scale)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode == 0:
        return "popddl demos generate"
    from popddl.learn.synthetic import generate

    shutil.rmtree(out, ignore_errors=True)
    generate(out, episodes=round(29 * scale), seed=0)
    return "popddl.learn.synthetic"


def main(scales: list[float]) -> None:
    stages = ("load", "concepts", "grounding", "reconstruction", "operators", "review",
              "observability", "observation", "output")
    print(f"{'scale':>6} {'episodes':>9} {'steps':>8} {'learn s':>9} {'ms/episode':>11}  "
          + " ".join(f"{s[:6]:>6}" for s in stages) + "  source")
    base = None
    for scale in scales:
        root = Path(tempfile.mkdtemp(prefix="popddl-learn-bench-"))
        try:
            source = _dataset(root / "demos", scale)
            t0 = time.perf_counter()
            res = learn(root / "demos", root / "run")
            elapsed = time.perf_counter() - t0
            c = res.report["counts"]
            per = 1000 * elapsed / c["episodes"]
            base = base or per
            t = res.report["timings_sec"]
            share = " ".join(f"{100 * t.get(s, 0) / elapsed:5.1f}%" for s in stages)
            print(f"{scale:>6g} {c['episodes']:>9} {c['steps']:>8} {elapsed:>9.3f} {per:>11.3f}  "
                  f"{share}  {source}", flush=True)
        finally:
            shutil.rmtree(root, ignore_errors=True)
    print("ms/episode roughly constant across scales = linear growth; stage columns are "
          "shares of the learning time")


if __name__ == "__main__":
    main([float(a) for a in sys.argv[1:]] or [1, 10, 100, 1000])
