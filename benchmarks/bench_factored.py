"""Factored DESPOT (``popddl run --engine factored``) beside the tabular kernel and the C++
DESPOT built from source (``--cpp-dir``, default /work/ext/despot-src/build; skipped with a
notice when its binaries are missing).

Sections (``--only`` to pick some; every figure is printed, nothing is asserted):

- ``rocksample``: RockSample(N, K) (``--size``, ``--number``) at ``--time-per-move`` over
  ``--episodes`` episodes: ours through the command line (true states drawn from the
  initial belief, as the C++ does) and the C++ ``despot_rock_sample`` with each
  ``--cpp-bounds`` setting, in the same run. Mean discounted return +- s.e., the first
  action's latency from the command's start (loading included) and the peak resident
  memory of each process. The two sides place the rocks differently for sizes other than
  (7, 8) and (11, 11) (each its own seeded layout).
- ``small``: Tiger and RockSample(7, 8): factored against tabular DESPOT returns at a trial
  budget (same settings, same seeds).
- ``throughput``: one search from b0, DESPOT expansions per CPU-second, factored against
  tabular, and the fixed cost of a one-trial ``plan()``.
- ``growth``: per RockSample size, fluent atoms, load time, the time of one ``plan()`` at a
  trial budget and the process's peak memory, factored against tabular (tabular only where
  ``--engine auto`` would pick it).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GEN = ROOT / "examples" / "rocksample" / "generate.py"


def generate(n: int, k: int, out: Path) -> tuple[str, str]:
    if not (out / "problem.pddl").exists():
        subprocess.run([sys.executable, str(GEN), str(n), str(k), "--out", str(out)], check=True,
                       capture_output=True)
    return str(out / "domain.pddl"), str(out / "problem.pddl")


def timed_process(cmd: list[str], marker: str | None = None) -> dict:
    """Run ``cmd``; wall time, the time until a stdout line contains ``marker``, peak RSS."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first = None
    lines = []
    for line in proc.stdout:
        if marker and first is None and marker in line:
            first = time.perf_counter() - t0
        lines.append(line)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {"wall": time.perf_counter() - t0, "first": first, "rss_mb": usage.ru_maxrss / 1024,
            "cpu": usage.ru_utime + usage.ru_stime, "out": "".join(lines), "code": proc.returncode}


def _spawn(cmd: list[str], log: Path):
    """Start ``cmd`` with its output into ``log``; (process, start time, log)."""
    fh = open(log, "w")  # noqa: SIM115 - closed in _reap
    return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, text=True), \
        time.perf_counter(), fh


def _reap(proc, t0, fh, deadline: float | None, marker: str | None = None) -> dict:
    """Wait for ``proc`` until ``deadline`` (perf_counter; then it is stopped, and what it
    finished is reported); wall time, peak RSS, CPU time, exit code, and when ``marker``
    first showed in the output (within 0.5 s; None when the process had already ended)."""
    first = None
    while True:  # os.wait4, not poll(): poll would reap the child and lose its rusage
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            stopped = False
            break
        if deadline is not None and time.perf_counter() >= deadline:
            proc.terminate()
            _, status, usage = os.wait4(proc.pid, 0)
            stopped = True
            break
        if marker and first is None and marker in Path(fh.name).read_text(errors="replace"):
            first = time.perf_counter() - t0
        time.sleep(0.5)
    proc.returncode = os.waitstatus_to_exitcode(status)
    fh.close()
    return {"wall": time.perf_counter() - t0, "rss_mb": usage.ru_maxrss / 1024,
            "cpu": usage.ru_utime + usage.ru_stime, "code": os.waitstatus_to_exitcode(status),
            "stopped": stopped, "out": Path(fh.name).read_text(errors="replace"), "first": first}


def ours_cmd(args, dom, prob) -> list[str]:
    cmd = [sys.executable, "-c", "import sys; from popddl.cli import entry; sys.exit(entry())",
           "run", dom, prob, "--engine", "factored",
           "--budget", f"{args.ours_clock}:{args.time_per_move}", "--episodes",
           str(args.episodes), "--seed", str(args.seed), "--depth", "90", "--max-steps", "90",
           "--true-state", "belief", "--verbose", "--upper", args.ours_upper, "--no-progress",
           "--rollout", args.ours_rollout]
    if args.ours_upper == "trivial":
        cmd += ["--r-max", "10"]
    return cmd


def ours_parse(r: dict, gamma: float = 0.95) -> dict:
    """Per-episode discounted returns from the step lines (so a stopped run still counts
    its finished episodes), the first action's latency is not known here (see ``first``)."""
    eps: dict[int, list[float]] = {}
    for m in re.finditer(r"episode (\d+) step (\d+): .* reward ([-\d.]+), plan", r["out"]):
        eps.setdefault(int(m.group(1)), []).append(float(m.group(3)))
    done = sorted(eps)
    if r.get("stopped") and done:
        done = done[:-1]  # the episode under way when it was stopped
    rets = [sum(rw * gamma ** i for i, rw in enumerate(eps[e])) for e in done]
    t = re.search(r"planning time per step: median ([\d.]+) ms, max ([\d.]+) ms", r["out"])
    r.update(returns=rets, plan_ms=(float(t.group(1)), float(t.group(2))) if t else None)
    return r


def cpp_cmd(args, bound: str) -> list[str] | None:
    exe = Path(args.cpp_dir) / "examples" / "cpp_models" / "rock_sample" / "despot_rock_sample"
    if not exe.exists():
        return None
    return [str(exe), "--size", str(args.size), "--number", str(args.number), "-t",
            str(args.time_per_move), "--runs", str(args.episodes), "-r", str(args.seed), "-u",
            bound]


def cpp_parse(r: dict) -> dict:
    rets = [float(x) for x in re.findall(r"Total discounted reward = ([-\d.e+]+)", r["out"])]
    r.update(returns=rets)
    return r


def _mean_se(xs: list[float]) -> str:
    import numpy as np

    if not xs:
        return "(no episode finished)"
    se = np.std(xs, ddof=1) / np.sqrt(len(xs)) if len(xs) > 1 else float("nan")
    return f"{np.mean(xs):.2f} +- {se:.2f} ({len(xs)} episodes)"


def section_rocksample(args, tmp: Path) -> None:
    dom, prob = generate(args.size, args.number, tmp / f"rs{args.size}_{args.number}")
    print(f"## RockSample({args.size},{args.number}), {args.time_per_move} s/move (ours "
          f"--budget {args.ours_clock}:{args.time_per_move}; the C++ counts the CPU time of "
          f"its search), {args.episodes} episodes asked, seed {args.seed}; all processes "
          f"run at once; load {os.getloadavg()[0]:.1f}", flush=True)
    logs = Path(args.log_dir) if args.log_dir else tmp
    logs.mkdir(parents=True, exist_ok=True)
    jobs = [(f"popddl factored, upper {args.ours_upper}, rollout {args.ours_rollout}",
             ours_cmd(args, dom, prob), ours_parse,
             "episode 0 step 1:")]
    for b in args.cpp_bounds.split(","):
        jobs.append((f"C++ DESPOT -u {b}", cpp_cmd(args, b), cpp_parse, "Round 0 Step 0"))
    running = []
    for i, (name, cmd, parse, marker) in enumerate(jobs):
        if cmd is None:
            running.append((name, None, parse, marker))
            continue
        running.append((name, _spawn(cmd, logs / f"rocksample_{i}.log"), parse, marker))
    deadline = None if args.minutes is None else time.perf_counter() + 60 * args.minutes
    print("| planner | mean discounted return +- s.e. | first action (s) | wall (s) | CPU (s) "
          "| peak RSS (MB) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, job, parse, marker in running:
        if job is None:
            print(f"| {name} | not run: the C++ binary is missing under {args.cpp_dir} | | | "
                  "| |")
            continue
        r = parse(_reap(*job, deadline, marker))
        note = " (stopped at the time limit)" if r["stopped"] else ""
        first = f"{r['first']:.1f}" if r["first"] is not None else "-"
        print(f"| {name} | {_mean_se(r['returns'])}{note} | {first} | {r['wall']:.1f} | "
              f"{r['cpu']:.1f} | {r['rss_mb']:.0f} |")
        if r.get("plan_ms"):
            print(f"  (planning time per step: median {r['plan_ms'][0]} ms, max "
                  f"{r['plan_ms'][1]} ms)")
        if not r["returns"]:
            print("  output tail:", r["out"][-600:].replace("\n", " | "))
    print(f"(load average after: {os.getloadavg()[0]:.1f})\n", flush=True)


def _models(tmp: Path):
    from popddl.ground import load_model

    return {"tiger": (load_model(str(ROOT / "examples/tiger/domain.pddl"),
                                 str(ROOT / "examples/tiger/problem.pddl")), "listen"),
            "rs78": (load_model(*generate(7, 8, tmp / "rs7_8")), "east")}


def section_small(args, tmp: Path) -> None:
    from popddl.solvers.bounds import MDPUpperBound
    from popddl.solvers.despot import DespotConfig
    from popddl.solvers.factored import FactoredDespot
    from popddl.solvers.policies import BlindPolicy, RelaxedPolicy
    from popddl.solvers.simulate import run_episodes
    from popddl.solvers.tabular import TabularDespot, TabularModel

    print(f"## Returns: factored against tabular DESPOT ({args.small_episodes} episodes, "
          f"{args.trials} trials/move, K 500, D 90, rollout 20; load "
          f"{os.getloadavg()[0]:.1f})")
    columns = {"tabular": "tabular (MDP bound)", "relaxed": "factored (relaxed bound)",
               "trivial": "factored (trivial)",
               "relaxed-rollout": "factored (relaxed bound, relaxed rollouts)"}
    chosen = [c for c in args.small_planners.split(",") if c in columns]
    print("| problem | " + " | ".join(columns[c] for c in chosen) + " |")
    print("| --- " * (len(chosen) + 1) + "|")
    for name, (m, act) in _models(tmp).items():
        if name not in args.problems.split(","):
            continue
        cfg = DespotConfig(K=500, D=90, rollout_depth=20, time_per_move=None, trials=args.trials)
        pol = BlindPolicy(m.action_index(act))
        cells = []
        r_max = 10.0 if name == "rs78" else None

        def make(c, m=m, cfg=cfg, pol=pol, r_max=r_max):
            if c == "tabular":
                tab = TabularModel.build(m)
                ub = MDPUpperBound(m, cfg.gamma, cfg.D).values(tab.index.states, cfg.D)
                return TabularDespot(m, cfg, tab, ub, pol)
            if c == "relaxed-rollout":
                return FactoredDespot(m, cfg, RelaxedPolicy(pol.action), upper="relaxed")
            return FactoredDespot(m, cfg, pol, upper=c, r_max=r_max if c == "trivial" else None)

        for planner in (make(c) for c in chosen):
            s, _ = run_episodes(m, lambda p=planner: p, episodes=args.small_episodes,
                                seed=args.seed, gamma=0.95, max_steps=90)
            cells.append(f"{s.mean_discounted_return:.2f} +- {s.se_discounted_return:.2f} "
                         f"({s.planning_time_per_step['median'] * 1e3:.1f} ms/step)")
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()


def cpp_search_rate(args, size: int, number: int, bound: str) -> tuple[int, float] | None:
    """One C++ DESPOT search from b0 of ``--search-seconds`` (its verbose statistics):
    (expanded nodes, CPU seconds of the search), or None without the binary."""
    exe = Path(args.cpp_dir) / "examples" / "cpp_models" / "rock_sample" / "despot_rock_sample"
    if not exe.exists():
        return None
    cmd = [str(exe), "--size", str(size), "--number", str(number), "-t",
           str(args.search_seconds), "--runs", "1", "-s", "1", "-r", str(args.seed), "-v", "3"]
    if bound:
        cmd += ["-u", bound]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    out = done.stdout + done.stderr  # its statistics go to stderr
    e = re.search(r"# nodes: expanded / total / policy = (\d+)", out)
    c = re.search(r"Time \(CPU s\): path / expansion / backup / total = [\d.e-]+ / [\d.e-]+ / "
                  r"[\d.e-]+ / ([\d.e-]+)", out)
    return (int(e.group(1)), float(c.group(1))) if e and c else None


def section_throughput(args, tmp: Path) -> None:
    import numpy as np

    from popddl.belief import ExactBelief
    from popddl.solvers.bounds import MDPUpperBound
    from popddl.solvers.despot import DespotConfig
    from popddl.solvers.factored import FactoredDespot
    from popddl.solvers.policies import BlindPolicy, RelaxedPolicy
    from popddl.solvers.tabular import TabularDespot, TabularModel

    print(f"## Throughput, one {args.search_seconds} s search from b0 (K 500, D 90, rollout "
          f"depth 20, blind rollouts), DESPOT expansions per CPU-second of the search; the C++ "
          f"DESPOT beside it (its own statistics: expanded nodes over the CPU time of the "
          f"search); load {os.getloadavg()[0]:.1f}", flush=True)
    print("| problem | factored, relaxed bound | factored, trivial bound | tabular, MDP bound | "
          "factored, relaxed bound, relaxed rollouts | "
          "C++ default bounds (MDP, east) | C++ -u APPROX | factored plan() fixed cost "
          "(outside the kernels, median of 20) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, (m, act) in _models(tmp).items():
        pol = BlindPolicy(m.action_index(act))
        cfg = DespotConfig(K=500, D=90, rollout_depth=20, time_per_move=args.search_seconds,
                           trials=None, clock="cpu")
        b0 = ExactBelief.initial(m)
        tab = TabularModel.build(m)
        td = TabularDespot(m, cfg, tab, MDPUpperBound(m, 0.95, 90).values(tab.index.states, 90),
                           pol)
        planners = [FactoredDespot(m, cfg, pol, upper="relaxed"),
                    FactoredDespot(m, cfg, pol, upper="trivial",
                                   r_max=10.0 if name == "rs78" else None), td,
                    FactoredDespot(m, cfg, RelaxedPolicy(pol.action), upper="relaxed")]
        cells = []
        for p in planners:
            p.warmup()
            c0 = time.process_time()
            p.plan(b0, np.random.default_rng(args.seed))
            cpu = time.process_time() - c0
            cells.append(f"{p.stats.expansions / max(cpu, 1e-9):,.0f} ({p.stats.expansions:,} "
                         f"in {cpu:.2f} s)")
        for bound in ("", "APPROX"):
            got = cpp_search_rate(args, 7, 8, bound) if name == "rs78" else None
            cells.append(f"{got[0] / max(got[1], 1e-9):,.0f} ({got[0]:,} in {got[1]:.2f} s)"
                         if got else "-")
        one = DespotConfig(K=500, D=90, rollout_depth=0, time_per_move=None, trials=1)
        f1 = FactoredDespot(m, one, pol)
        f1.warmup()
        costs = []
        for i in range(20):
            t0 = time.perf_counter()
            f1.plan(b0, np.random.default_rng(i))
            costs.append(time.perf_counter() - t0 - f1.kernel_seconds)
        print(f"| {name} | " + " | ".join(cells) + f" | {np.median(costs) * 1e3:.2f} ms |",
              flush=True)
    print()


def section_growth(args, tmp: Path) -> None:
    print(f"## Cost growth with the model ({args.trials} trials from b0, K 500, D 90; one "
          f"process per cell; load {os.getloadavg()[0]:.1f})")
    print("| problem | fluent atoms | engine | load (s) | plan() (s) | peak RSS (MB) |")
    print("| --- | --- | --- | --- | --- | --- |")
    sizes = [tuple(int(x) for x in s.split(",")) for s in args.growth.split(";")]
    for n, k in sizes:
        dom, prob = generate(n, k, tmp / f"rs{n}_{k}")
        for engine in ("factored", "tabular"):
            code = GROWTH_CHILD.format(dom=dom, prob=prob, engine=engine, trials=args.trials)
            r = timed_process([sys.executable, "-c", code])
            m = re.search(r"ATOMS (\d+) LOAD ([\d.]+) PLAN ([\d.]+|skipped)", r["out"])
            if not m:
                print(f"| RS({n},{k}) | | {engine} | failed: "
                      f"{r['out'][-300:].strip()!r} | | |")
                continue
            print(f"| RS({n},{k}) | {m.group(1)} | {engine} | {float(m.group(2)):.1f} | "
                  f"{m.group(3)} | {r['rss_mb']:.0f} |")
    print()


GROWTH_CHILD = """
import time, numpy as np
t0 = time.perf_counter()
from popddl.ground import load_model
m = load_model({dom!r}, {prob!r})
load = time.perf_counter() - t0
from popddl.solvers.despot import DespotConfig
from popddl.solvers.policies import BlindPolicy
from popddl.solvers.factored import choose_engine
from popddl.belief import ParticleBelief
cfg = DespotConfig(K=500, D=90, rollout_depth=20, time_per_move=None, trials={trials})
pol = BlindPolicy(m.action_index("east"))
b = ParticleBelief.initial(m, 2000, np.random.default_rng(0))
if {engine!r} == "tabular":
    if choose_engine(m) != "tabular":
        print("ATOMS", len(m.atom_names), "LOAD", round(load, 2), "PLAN skipped")
        raise SystemExit(0)
    from popddl.solvers.tabular import TabularDespot, TabularModel
    from popddl.solvers.bounds import MDPUpperBound
    tab = TabularModel.build(m)
    p = TabularDespot(m, cfg, tab, MDPUpperBound(m, 0.95, 90).values(tab.index.states, 90), pol)
else:
    from popddl.solvers.factored import FactoredDespot
    p = FactoredDespot(m, cfg, pol)
p.warmup()
t1 = time.perf_counter()
p.plan(b, np.random.default_rng(1))
print("ATOMS", len(m.atom_names), "LOAD", round(load, 2), "PLAN", round(time.perf_counter() - t1, 3))
"""

SECTIONS = {"rocksample": section_rocksample, "small": section_small,
            "throughput": section_throughput, "growth": section_growth}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="small,throughput,growth,rocksample")
    ap.add_argument("--size", type=int, default=15)
    ap.add_argument("--number", type=int, default=15)
    ap.add_argument("--time-per-move", type=float, default=1.0)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--small-episodes", type=int, default=20)
    ap.add_argument("--problems", default="tiger,rs78", help="of the small section")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--small-planners", default="tabular,relaxed,trivial,relaxed-rollout",
                    help="columns of the small section")
    ap.add_argument("--search-seconds", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--ours-upper", choices=["relaxed", "trivial"], default="relaxed")
    ap.add_argument("--ours-rollout", choices=["blind", "relaxed"], default="relaxed",
                    help="rocksample: our default policy")
    ap.add_argument("--cpp-dir", default="/work/ext/despot-src/build")
    ap.add_argument("--cpp-bounds", default="APPROX,MDP")
    ap.add_argument("--ours-clock", choices=["time", "cpu"], default="cpu",
                    help="ours: --budget time:S (wall) or cpu:S (as the C++ counts)")
    ap.add_argument("--minutes", type=float, default=None,
                    help="rocksample: stop every process after this long and report the "
                         "episodes each finished")
    ap.add_argument("--log-dir", default=None, help="rocksample: keep the processes' output")
    ap.add_argument("--growth", default="7,8;11,11;15,15")
    args = ap.parse_args()
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    with tempfile.TemporaryDirectory() as d:
        for name in args.only.split(","):
            SECTIONS[name](args, Path(d))


if __name__ == "__main__":
    main()
