"""DESPOT on an imported RockSample(7,8) POMDPX, side by side with the C++ ``despot_pomdpx``.

    python benchmarks/bench_pomdpx_despot.py [--episodes 20] [--time-per-move 0.1]
        [--despot /path/to/despot_pomdpx] [--out build/bench-pomdpx]

Both planners read the same file: RockSample(7,8) written as PO-PDDL by
``examples/rocksample/generate.py 7 8``, converted to POMDPX with ``popddl convert`` (one
state variable per mutex group: the robot's cell, eight rocks, "exited"), then

* ours: ``popddl run FILE.pomdpx --solver despot --time-per-move T`` (the file read by
  ``popddl.interop.pomdpx``, flattened to a tabular model, DESPOT on the compiled kernel),
  episodes seeded 0 .. N-1 through ``--seed``;
* ours again in this process with the budget counted in CPU seconds (``time.process_time``),
  which is how the C++ DESPOT counts ``-t`` (``clock()``): on a loaded machine the
  wall-clock budget of ``popddl run`` buys a fraction of that CPU time;
* C++: ``despot_pomdpx -m FILE.pomdpx -t T --runs N -r SEED`` (DESPOT's own POMDPX reader,
  its default bounds for POMDPX models), K = 500 and depth 90 on both sides.

Returns are discounted (0.95) and undiscounted, mean and standard error over the episodes;
an episode ends when the robot exits (absorbing, reward 0) or after 90 steps. The machine
is shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POPDDL = [sys.executable, "-c", "from popddl.cli import entry; entry()"]
DEFAULT_DESPOT = "/work/ext/despot-src/build/examples/pomdpx_models/despot_pomdpx"


def sh(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=True, **kw)


def make_file(out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    pddl = out / "rs78-pddl"
    sh([sys.executable, str(ROOT / "examples/rocksample/generate.py"), "7", "8", "--out",
        str(pddl)])
    target = out / "rocksample-7-8.pomdpx"
    sh([*POPDDL, "convert", str(pddl / "domain.pddl"),
        str(pddl / "problem.pddl"), "--to", "pomdpx", "--out", str(target), "--discount",
        "0.95"], env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    return target


def ours(path: Path, episodes: int, tpm: float) -> dict:
    t0 = time.perf_counter()
    res = sh([*POPDDL, "run", str(path), "--solver", "despot", "--time-per-move", str(tpm),
              "--episodes", str(episodes), "--max-steps", "90", "--depth", "90",
              "--scenarios", "500", "--seed", "0", "--json"], env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["wall_s"] = time.perf_counter() - t0
    return out


def ours_cpu(path: Path, episodes: int, tpm: float) -> dict:
    """Our DESPOT in this process with the per-move budget counted in CPU seconds, as the
    C++ DESPOT counts its ``-t`` (``clock()``): on a loaded machine a wall-clock budget
    gives ours a fraction of the CPU the C++ side gets."""
    import types

    sys.path.insert(0, str(ROOT / "src"))
    from popddl.cli.run import make_planner
    from popddl.interop import load_any
    from popddl.solvers import tabular
    from popddl.solvers.simulate import run_episodes

    t0 = time.perf_counter()
    model = load_any(str(path))
    factory = make_planner(model, "despot", gamma=0.95, time_per_move=tpm, trials=None,
                           depth=90, scenarios=500, rollout_depth=20, lambda_=0.0, xi=0.95,
                           upper="mdp", rollout="blind", r_max=None, c=10.0, horizon=90,
                           seed=0)
    saved = tabular.time
    tabular.time = types.SimpleNamespace(perf_counter=time.process_time)  # CPU-s budget
    try:
        summary, _ = run_episodes(model, factory, episodes=episodes, seed=0, gamma=0.95,
                                  max_steps=90)
    finally:
        tabular.time = saved
    out = summary.to_json()
    out["wall_s"] = time.perf_counter() - t0
    return out


def cpp(binary: str, path: Path, episodes: int, tpm: float, seed: int = 1) -> dict:
    t0 = time.perf_counter()
    res = sh([binary, "-m", str(path), "-t", str(tpm), "--runs", str(episodes), "-r",
              str(seed), "-n", "500", "-d", "90", "-s", "90", "--silence"])
    text = res.stdout + res.stderr
    disc = re.search(r"Average total discounted reward \(stderr\) = ([-\d.e+]+) \(([-\d.e+]+)\)",
                     text)
    und = re.search(r"Average total undiscounted reward \(stderr\) = ([-\d.e+]+) \(([-\d.e+]+)\)",
                    text)
    if not disc or not und:
        raise SystemExit(f"could not read despot_pomdpx's summary:\n{text[-2000:]}")
    return {"mean_discounted_return": float(disc.group(1)),
            "se_discounted_return": float(disc.group(2)), "mean_return": float(und.group(1)),
            "se_return": float(und.group(2)), "wall_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--time-per-move", type=float, default=0.1)
    ap.add_argument("--despot", default=DEFAULT_DESPOT)
    ap.add_argument("--out", default=str(ROOT / "build" / "bench-pomdpx"))
    args = ap.parse_args(argv)
    path = make_file(Path(args.out))
    print(f"file: {path} ({path.stat().st_size / 1e6:.2f} MB)")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    rows = [("popddl run (wall-clock budget)", ours(path, args.episodes, args.time_per_move)),
            ("popddl DESPOT (CPU-s budget)", ours_cpu(path, args.episodes, args.time_per_move))]
    if Path(args.despot).exists():
        rows.append(("C++ despot_pomdpx", cpp(args.despot, path, args.episodes,
                                              args.time_per_move)))
    else:
        print(f"C++ despot_pomdpx not found at {args.despot}: only our side is measured")
    print(f"RockSample(7,8) POMDPX, {args.episodes} episodes, {args.time_per_move} s/move, "
          "K=500, depth 90, discount 0.95")
    print(f"{'planner':32} {'discounted':>18} {'undiscounted':>18} {'wall s':>8}")
    for name, r in rows:
        print(f"{name:32} {r['mean_discounted_return']:8.3f} +- {r['se_discounted_return']:6.3f}"
              f" {r['mean_return']:8.3f} +- {r['se_return']:6.3f} {r['wall_s']:8.1f}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
