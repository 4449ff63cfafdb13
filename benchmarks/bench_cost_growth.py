"""Cost growth with the model: load time, time per planning step and peak memory against the
number of fluent atoms, for RockSample(N, K) and a tabletop with more and more objects,
factored engine against tabular engine (where the states can be enumerated) against the
C++ DESPOT built from source (RockSample only).

    nice -n 5 python benchmarks/bench_cost_growth.py [--budget 0.1] [--steps 8]
        [--rocksample "7,8;11,11;15,15;25,25"] [--run-timeout 180] [--tabletop "2,1,2;2,3,5;..."]
        [--cpp-dir /work/ext/despot-src/build] [--cpp-bound APPROX]
        [--out docs/figures/cost-growth.png] [--table FILE.md] [--json FILE.json]

Every point runs in processes of its own (peak memory is the child's ``ru_maxrss``):

- ``load``: ``popddl.ground.load_model`` alone (parse, check, ground, compile) in a fresh
  interpreter: wall and CPU seconds, fluent atoms, ground actions, observation rules, and
  the reachable states counted up to ``--tabular-cap`` (the cap of ``--engine auto``, with
  20 s instead of its 1 s clock, which a loaded machine misses on RockSample(7,8));
- ``factored`` / ``tabular``: ``popddl run DOMAIN PROBLEM --engine E --budget cpu:S
  --episodes 1 --max-steps M --true-state init --json``: the median planning time per
  step (wall), the command's wall time and its peak memory. ``cpu:`` because the C++
  DESPOT's ``-t`` counts ``clock()`` (CPU) seconds, so both sides get the same search on a
  loaded machine (``--clock time`` for wall budgets). The tabular engine runs only where
  the count finished under the cap;
- ``C++``: ``despot_rock_sample --size N --number K -t S -s M --runs 1 -u BOUND``: time per
  step from its step markers, start-up (start to the first step) and peak memory. Its
  rocks are placed by its own seeded layout for sizes other than (7,8) and (11,11), so
  the two sides solve the same-sized, not the same, instance there.

A warm-up run first fills numba's on-disk cache, so no point pays for JIT compilation. A
run still going after ``--run-timeout`` seconds is killed and reported as timed out.
The tabletop is the world's true domain (``popddl.tabletop.domain.reference_domain``)
with D drawers (alternately on the left and the right), C cups and B blocks; each block is
hidden in one of the drawers (uniform ``oneof``), each cup holds liquid with probability
1/2, and the goal is ``cups_then_blocks``-style: every block in one drawer, every drawer
closed. Nothing is asserted; figures depend on the machine's load (printed).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "examples" / "rocksample" / "generate.py"
ENTRY = "import sys; from popddl.cli import entry; sys.exit(entry())"

LOAD_CHILD = """
import json, resource, sys, time
t0, c0 = time.perf_counter(), time.process_time()
from popddl.ground import load_model
m = load_model(sys.argv[1], sys.argv[2])
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
from popddl.solvers.factored import bounded_reachable_count
t1 = time.perf_counter()
states = bounded_reachable_count(m, {cap}, 20.0)
print(json.dumps({"atoms": len(m.atom_names), "actions": m.num_actions,
                  "rules": len(m.rule_names), "words": m.state_words, "load_wall": wall,
                  "load_cpu": cpu, "timings": m.timings, "states": states,
                  "count_seconds": time.perf_counter() - t1}))
"""


# ------------------------------------------------------------------------------- models


def rocksample(n: int, k: int, tmp: Path) -> tuple[str, str]:
    out = tmp / f"rs{n}_{k}"
    if not (out / "problem.pddl").exists():
        subprocess.run([sys.executable, str(GEN), str(n), str(k), "--out", str(out)],
                       check=True, capture_output=True)
    return str(out / "domain.pddl"), str(out / "problem.pddl")


def tabletop_problem(drawers: int, cups: int, blocks: int, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    ds = [f"d{i}" for i in range(drawers)]
    cs = [f"c{i}" for i in range(cups)]
    bs = [f"b{i}" for i in range(blocks)]
    certain = ["(gripper_empty)"]
    certain += [f"({'on_left' if i % 2 == 0 else 'on_right'} {d})" for i, d in enumerate(ds)]
    for i, c in enumerate(cs):
        # one cup in front of each drawer, the others on the drawers' tops
        where = "in_front_of" if i < drawers else "on_top_of"
        certain.append(f"({where} {c} {ds[i % drawers]})")
    # the true drawers of the blocks: spread over the drawers, so the goal does not hold
    hidden = rng.permutation(np.arange(blocks) % drawers)
    liquid = rng.random(cups) < 0.5
    init = [*certain, *(f"(in {b} {ds[h]})" for b, h in zip(bs, hidden, strict=True)),
            *(f"(has_dark_liquid {c})" for c, x in zip(cs, liquid, strict=True) if x),
            "(= (total-reward) 0)"]
    belief = list(certain)
    for b in bs:
        belief.append("(oneof " + " ".join(f"(in {b} {d})" for d in ds) + ")")
    belief += [f"(prob (has_dark_liquid {c}) 0.5)" for c in cs]
    same = " ".join("(and " + " ".join(f"(in {b} {d})" for b in bs) + ")" for d in ds)
    closed = " ".join(f"(not (open {d}))" for d in ds)
    return "\n".join([
        f"(define (problem tabletop_{drawers}_{cups}_{blocks})",
        "  (:domain tabletop_reference)",
        f"  (:objects {' '.join(bs)} - block {' '.join(cs)} - cup {' '.join(ds)} - drawer)",
        "  (:init " + " ".join(init) + ")",
        "  (:init-belief " + " ".join(belief) + ")",
        f"  (:goal (and (or {same}) {closed}))",
        "  (:metric maximize (total-reward)))",
    ]) + "\n"


def tabletop(drawers: int, cups: int, blocks: int, tmp: Path) -> tuple[str, str]:
    from popddl.tabletop.domain import reference_domain
    from popddl.util.io import atomic_write_text

    dom = tmp / "tabletop_domain.pddl"
    if not dom.exists():
        atomic_write_text(dom, reference_domain())
    prob = tmp / f"tabletop_{drawers}_{cups}_{blocks}.pddl"
    atomic_write_text(prob, tabletop_problem(drawers, cups, blocks))
    return str(dom), str(prob)


# ---------------------------------------------------------------------------- processes


def timed_process(cmd: list[str], markers: str | None = None, timeout: float = 900) -> dict:
    """Run ``cmd``: wall, CPU, peak RSS (MB), output, and the times of lines matching
    ``markers`` (a regular expression). Killed after ``timeout`` seconds (``timed_out``)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killer = threading.Timer(timeout, proc.kill)
    killer.start()
    marks: list[float] = []
    lines: list[str] = []
    pattern = re.compile(markers) if markers else None
    try:
        for line in proc.stdout:
            if pattern is not None and pattern.search(line):
                marks.append(time.perf_counter() - t0)
            lines.append(line)
        _, status, usage = os.wait4(proc.pid, 0)
    finally:
        killer.cancel()
    wall = time.perf_counter() - t0
    out = "".join(lines)
    if wall >= timeout:
        out += f"\ntimed out after {timeout:g} s"
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "rss_mb": usage.ru_maxrss / 1024, "out": out, "marks": marks,
            "code": os.waitstatus_to_exitcode(status), "timed_out": wall >= timeout}


def last_json(text: str):
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return None
    return None


def measure_load(dom: str, prob: str, cap: int) -> dict:
    r = timed_process([sys.executable, "-c", LOAD_CHILD.replace("{cap}", str(cap)), dom, prob])
    info = last_json(r["out"])
    if info is None or r["code"] != 0:
        return {"error": r["out"][-400:].strip()}
    info["load_rss_mb"] = r["rss_mb"]
    return info


def measure_run(dom: str, prob: str, engine: str, args) -> dict:
    cmd = [sys.executable, "-c", ENTRY, "run", dom, prob, "--engine", engine,
           "--budget", f"{args.clock}:{args.budget:g}", "--episodes", "1", "--max-steps",
           str(args.steps), "--seed", str(args.seed), "--true-state", "init", "--json",
           "--no-progress"]
    r = timed_process(cmd, timeout=args.run_timeout)
    if r["timed_out"]:
        return {"error": f"timed out after {args.run_timeout:g} s ({r['rss_mb']:.0f} MB)"}
    out = last_json(r["out"])
    if out is None or r["code"] != 0:
        return {"error": r["out"][-400:].strip().replace("\n", " | ")}
    t = out["planning_time_per_step"]
    return {"step_median": t["median"], "step_max": t["max"], "steps": out["mean_steps"],
            "wall": r["wall"], "cpu": r["cpu"], "rss_mb": r["rss_mb"]}


def measure_cpp(n: int, k: int, args) -> dict:
    exe = Path(args.cpp_dir) / "examples" / "cpp_models" / "rock_sample" / "despot_rock_sample"
    if not exe.exists():
        return {"error": f"{exe} missing"}
    cmd = [str(exe), "--size", str(n), "--number", str(k), "-t", f"{args.budget:g}",
           "-s", str(args.steps), "--runs", "1", "-r", str(args.seed + 1), "-u",
           args.cpp_bound, "--silence"]
    r = timed_process(cmd, markers=r"Round 0 Step \d+|Completed \d+ run",
                      timeout=args.run_timeout)
    if r["timed_out"]:
        return {"error": f"timed out after {args.run_timeout:g} s ({r['rss_mb']:.0f} MB)"}
    if r["code"] != 0 or len(r["marks"]) < 2:
        return {"error": r["out"][-300:].strip().replace("\n", " | ")}
    marks = r["marks"]
    # a step runs from its marker to the next one (the last one to "Completed")
    steps = [b - a for a, b in itertools.pairwise(marks)]
    return {"step_median": float(np.median(steps)), "step_max": float(max(steps)),
            "steps": len(steps), "startup": marks[0], "wall": r["wall"], "cpu": r["cpu"],
            "rss_mb": r["rss_mb"]}


# ------------------------------------------------------------------------------ output


def fmt(x, spec=".2f", missing="-"):
    return missing if x is None else format(x, spec)


def table(rows: list[dict], args) -> str:
    out = [f"Budget `{args.clock}:{args.budget:g}` per step, {args.steps} steps at most, 1 episode, "
           f"seed {args.seed}; C++ with `-u {args.cpp_bound}`. Load average "
           f"{args.load_start:.1f} at the start, {args.load_end:.1f} at the end.", "",
           "| model | fluent atoms | reachable states | ground actions | rules | "
           "load, wall / CPU (s) | engine | step, median (s) | step, max (s) | "
           "command wall (s) | peak RSS (MB) |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        ld = row["load"]
        if "error" in ld:
            out.append(f"| {row['label']} | | | | | failed: {ld['error'][:80]!r} | | | | | |")
            continue
        states = f"{ld['states']:,}" if ld["states"] is not None else f"> {args.tabular_cap:,}"
        head = (f"| {row['label']} | {ld['atoms']:,} | {states} | {ld['actions']:,} | "
                f"{ld['rules']:,} | {ld['load_wall']:.2f} / {ld['load_cpu']:.2f} |")
        for engine, r in row["runs"].items():
            if r is None:
                out.append(f"{head} {engine} | not run: over {args.tabular_cap:,} states | | | | |")
            elif "error" in r:
                what = r["error"] if r["error"].startswith("timed out") else \
                    f"failed: {r['error'][-80:]!r}"
                out.append(f"{head} {engine} | {what} | | | | |")
            else:
                wall = fmt(r.get("wall"), ".1f")
                if engine == "C++":
                    wall += f" (start-up {r['startup']:.1f})"
                out.append(f"{head} {engine} | {r['step_median']:.3f} | {r['step_max']:.3f} | "
                           f"{wall} | {r['rss_mb']:.0f} |")
            head = "| | | | | | |"
    return "\n".join(out) + "\n"


def plot(rows: list[dict], path: Path, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from popddl.util.io import atomic_write_bytes

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    styles = {("rocksample", "factored"): ("tab:blue", "o", "-"),
              ("rocksample", "tabular"): ("tab:orange", "s", "-"),
              ("rocksample", "C++"): ("tab:green", "^", "-"),
              ("tabletop", "factored"): ("tab:blue", "o", "--"),
              ("tabletop", "tabular"): ("tab:orange", "s", "--")}
    for (family, engine), (color, marker, line) in styles.items():
        pts = [(row["load"]["atoms"], row["load"]["load_wall"], row["runs"].get(engine))
               for row in rows if row["family"] == family and "error" not in row["load"]]
        ok = [(a, ld, r) for a, ld, r in pts if r is not None and "error" not in r]
        if not ok:
            continue
        label = f"{family}, {engine}"
        x = [a for a, _, _ in ok]
        axes[1].plot(x, [r["step_median"] for _, _, r in ok], marker=marker, ls=line,
                     color=color, label=label)
        axes[2].plot(x, [r["rss_mb"] for _, _, r in ok], marker=marker, ls=line, color=color,
                     label=label)
    for family, line in (("rocksample", "-"), ("tabletop", "--")):
        pts = [(row["load"]["atoms"], row["load"]["load_wall"], row["load"]["load_cpu"])
               for row in rows if row["family"] == family and "error" not in row["load"]]
        if pts:
            x = [p[0] for p in pts]
            axes[0].plot(x, [p[1] for p in pts], marker="o", ls=line, color="black",
                         label=f"{family}, wall")
            axes[0].plot(x, [p[2] for p in pts], marker="x", ls=line, color="grey",
                         label=f"{family}, CPU")
    titles = ("popddl load: parse, check, ground, compile (s)",
              f"planning time per step, median (s), budget {args.clock}:{args.budget:g}",
              "peak memory of the run (MB)")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for k, (ax, title) in enumerate(zip(axes, titles, strict=True)):
        ax.set_xscale("log")
        if k == 0:
            ax.set_yscale("log")
        else:
            ax.set_ylim(bottom=0)
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(ScalarFormatter())
            axis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("fluent atoms")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Cost growth (one process per point; load average {args.load_start:.1f}-"
                 f"{args.load_end:.1f})", fontsize=11)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


# -------------------------------------------------------------------------------- main


def parse_grid(text: str) -> list[tuple[int, ...]]:
    return [tuple(int(x) for x in part.split(",")) for part in text.split(";") if part.strip()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=0.1, help="seconds per planning step")
    ap.add_argument("--clock", choices=["cpu", "time"], default="cpu",
                    help="our budget's clock: cpu (as the C++ DESPOT, which counts clock() "
                         "seconds) or time (wall)")
    ap.add_argument("--steps", type=int, default=8, help="steps per run at most")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rocksample", default="7,8;11,11;15,15;25,25", help="N,K;...")
    ap.add_argument("--tabletop", default="2,1,2;2,2,4;3,4,8;4,8,16;5,15,30;6,30,70",
                    help="drawers,cups,blocks;...")
    ap.add_argument("--tabular-cap", type=int, default=100_000,
                    help="run the tabular engine where at most this many states are reachable "
                         "(the cap of --engine auto; counted without its 1 s clock)")
    ap.add_argument("--run-timeout", type=float, default=180,
                    help="seconds before a planning run is killed (reported as timed out)")
    ap.add_argument("--cpp-dir", default="/work/ext/despot-src/build")
    ap.add_argument("--cpp-bound", default="APPROX")
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "cost-growth.png"))
    ap.add_argument("--table", default=None, help="also write the markdown table here")
    ap.add_argument("--json", default=None, help="also write every figure here")
    ap.add_argument("--from-json", default=None,
                    help="print the table and draw the plot of an earlier --json file")
    args = ap.parse_args(argv)
    if args.from_json:
        data = json.loads(Path(args.from_json).read_text(encoding="utf-8"))
        args.budget, args.steps = data["budget"], data["steps"]
        args.load_start, args.load_end = data["load"]
        args.clock, args.seed = data.get("clock", "cpu"), data.get("seed", 0)
        args.cpp_bound = data.get("cpp_bound", "APPROX")
        args.tabular_cap = data.get("tabular_cap", 100_000)
        rows = data["rows"]
        print(table(rows, args))
        if args.out:
            plot(rows, Path(args.out), args)
            print(f"plot: {args.out}")
        return 0
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    args.load_start = os.getloadavg()[0]
    rows: list[dict] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        warm = rocksample(3, 2, tmp)
        for engine in ("factored", "tabular"):  # fill numba's cache; not reported
            measure_run(*warm, engine, args)
        points = [("rocksample", f"RockSample({n},{k})", (n, k))
                  for n, k in parse_grid(args.rocksample)]
        points += [("tabletop", f"tabletop {dr}d {c}c {b}b ({dr + c + b} objects)", (dr, c, b))
                   for dr, c, b in parse_grid(args.tabletop)]
        for family, label, size in points:
            dom, prob = rocksample(*size, tmp) if family == "rocksample" else tabletop(*size, tmp)
            load = measure_load(dom, prob, args.tabular_cap)
            runs: dict[str, dict | None] = {}
            if "error" not in load:
                runs["factored"] = measure_run(dom, prob, "factored", args)
                runs["tabular"] = (measure_run(dom, prob, "tabular", args)
                                   if load["states"] is not None else None)
            if family == "rocksample":
                runs["C++"] = measure_cpp(*size, args)
            rows.append({"family": family, "label": label, "size": size, "load": load,
                         "runs": runs})
            print(f"[{time.perf_counter() - started:6.0f} s] {label}: "
                  + json.dumps({"load": {k: v for k, v in load.items() if k != "timings"},
                                "runs": runs}), flush=True)
    args.load_end = os.getloadavg()[0]
    text = table(rows, args)
    print()
    print(text)
    from popddl.util.io import atomic_write_text

    if args.table:
        atomic_write_text(args.table, text)
    if args.json:
        atomic_write_text(args.json, json.dumps({
            "rows": rows, "budget": args.budget, "steps": args.steps, "clock": args.clock,
            "seed": args.seed, "cpp_bound": args.cpp_bound, "tabular_cap": args.tabular_cap,
            "load": [args.load_start, args.load_end]}, indent=1))
    if args.out:
        plot(rows, Path(args.out), args)
        print(f"plot: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
