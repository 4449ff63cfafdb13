"""Is learning right on any demonstration set? One row per demonstration seed.

Run: python benchmarks/bench_learn_robustness.py [--seeds 0-19] [--trials 10] [--workers 2]
         [--episodes 29] [--no-plan] [--out DIR] [--json FILE]

For each seed S of the list (default 0..19, fixed in advance; nothing is tuned on one):
``popddl demos generate --seed S`` (29 episodes, or ``--episodes N``: the 29 templates
scaled to N), ``popddl learn``, ``popddl analyze`` against the world's true domain
(:func:`popddl.tabletop.reference_domain`), then the bench's PO-PDDL method and the Oracle
(the true model, same DESPOT) with ``--trials`` trials per task, on the bench's own seeds
for S. Prints one row per seed: missing / spurious preconditions (quantified constraints
included), the largest effect-probability and observation-likelihood errors over matched
modes and rules, PO-PDDL success per task and the Oracle's; then the mean and standard
deviation over seeds, and the mean PO-PDDL - Oracle gap. ``--no-plan`` skips the planning
(model errors only, seconds per seed); ``--episodes 10,15,29,58,116`` runs the
data-efficiency study (PO-PDDL only, the Oracle does not depend on the demonstrations).

The planner runs on the bench's default budget (``--budget trials:auto``: a fixed amount
of search work per decision), so the success figures do not depend on the machine's load;
``--budget time:S`` gives a wall-clock budget instead (then say the load beside them).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def model_errors(domain_path: Path, reference_path: Path) -> dict:
    from popddl.lang import parse_file
    from popddl.learn.analyze import compare

    res = compare(parse_file(domain_path).domains[0], parse_file(reference_path).domains[0])
    missing, spurious = [], []
    for row in res["operators"]:
        pre = row.get("preconditions")
        if pre:
            missing += [f"{row['operator']}: {x}" for x in pre["missing"]]
            spurious += [f"{row['operator']}: {x}" for x in pre["spurious"]]
    return {
        "missing": missing,
        "spurious": spurious,
        "max_probability_error": res["max_probability_error"],
        "max_observation_error": res["max_observation_error"],
    }


def plan(seed: int, methods: list[str], trials: int, workers: int, artifacts: dict,
         budget: str) -> dict[str, dict[str, float]]:
    from popddl.bench.episode import run_trial
    from popddl.bench.results import summarize
    from popddl.bench.runner import BenchConfig, plan_jobs, run_jobs

    config = BenchConfig(methods=methods, trials=trials, seed=seed, workers=workers,
                         budget=budget)
    chosen, tasks, jobs = plan_jobs(config)
    episodes = run_jobs(jobs, run_trial, artifacts, workers)
    rows = summarize(episodes, [m.id for m in chosen], [t.id for t in tasks])
    out: dict[str, dict[str, float]] = {}
    for r in rows:
        out.setdefault(r["method"], {})[r["task"]] = r["success_rate"]
    failures: dict[str, dict[str, int]] = {}
    for e in episodes:
        if not e.success:
            f = failures.setdefault(e.method, {})
            f[e.outcome] = f.get(e.outcome, 0) + 1
    out["failures"] = failures
    return out


def run_seed(seed: int, episodes: int, work: Path, reference: Path, args) -> dict:
    from popddl.learn import learn
    from popddl.tabletop.demos import generate_dataset

    demos = work / f"demos-{seed}-{episodes}"
    run = work / f"learn-{seed}-{episodes}"
    generate_dataset(demos, seed=seed, scale=episodes / 29, workers=1)
    t0 = time.perf_counter()
    res = learn(demos, run)
    row = {"seed": seed, "episodes": episodes, "learn_s": round(time.perf_counter() - t0, 3),
           **model_errors(res.domain_path, reference)}
    if not args.no_plan:
        prior = run / "initial_state_prior.json"
        artifacts = {
            "work": str(work),
            "full": {"domain": str(res.domain_path), "prior": str(prior) if prior.exists() else None},
            "reference": {"domain": str(reference), "prior": None},
        }
        methods = ["po-pddl"] + ([] if args.no_oracle else ["oracle"])
        row["success"] = plan(seed, methods, args.trials, args.workers, artifacts,
                              args.budget)
    return row


def _fmt_row(row: dict, tasks: list[str]) -> str:
    pe, oe = row["max_probability_error"], row["max_observation_error"]
    text = (f"{row['seed']:>4} {row['episodes']:>4} {len(row['missing']):>4} "
            f"{len(row['spurious']):>4} {pe if pe is not None else float('nan'):>6.3f} "
            f"{oe if oe is not None else float('nan'):>6.3f}")
    succ = row.get("success")
    if succ:
        po = succ.get("po-pddl", {})
        text += "  " + " ".join(f"{100 * po.get(t, float('nan')):>4.0f}" for t in tasks)
        if "oracle" in succ:
            text += "  |" + " ".join(f"{100 * succ['oracle'].get(t, float('nan')):>4.0f}"
                                     for t in tasks)
    return text


def _mean_sd(xs: list[float]) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{statistics.fmean(xs):.3f} ± {sd:.3f}"


def summary(rows: list[dict], tasks: list[str]) -> list[str]:
    lines = [
        f"seeds: {len(rows)}",
        "missing preconditions per seed: " + _mean_sd([len(r["missing"]) for r in rows]),
        "spurious preconditions per seed: " + _mean_sd([len(r["spurious"]) for r in rows]),
        "max effect-probability error: " + _mean_sd([r["max_probability_error"] for r in rows])
        + f" (worst {max((r['max_probability_error'] or 0) for r in rows):.3f})",
        "max observation-likelihood error: " + _mean_sd([r["max_observation_error"] for r in rows])
        + f" (worst {max((r['max_observation_error'] or 0) for r in rows):.3f})",
    ]
    planned = [r for r in rows if r.get("success")]
    if planned:
        for method in ("po-pddl", "oracle"):
            if not all(method in r["success"] for r in planned):
                continue
            per_task = [
                f"{t} {100 * statistics.fmean(r['success'][method][t] for r in planned):.1f}% "
                f"(sd {100 * (statistics.stdev([r['success'][method][t] for r in planned]) if len(planned) > 1 else 0):.1f}, "
                f"min {100 * min(r['success'][method][t] for r in planned):.0f}%)"
                for t in tasks
            ]
            lines.append(f"{method} success: " + "; ".join(per_task))
        if all("oracle" in r["success"] for r in planned):
            gaps = [statistics.fmean(r["success"]["oracle"][t] - r["success"]["po-pddl"][t]
                                     for t in tasks) for r in planned]
            lines.append(f"oracle - po-pddl, mean over tasks: {100 * statistics.fmean(gaps):.1f} "
                         f"points (sd over seeds {100 * (statistics.stdev(gaps) if len(gaps) > 1 else 0):.1f})")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-19", help="demonstration seeds, e.g. 0-19 or 3,5,11")
    ap.add_argument("--episodes", default="29", help="episode counts (comma list)")
    ap.add_argument("--trials", type=int, default=10, help="trials per task and method")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget", default="trials:auto",
                    help="search budget per decision (the bench's default: trials:auto)")
    ap.add_argument("--no-plan", action="store_true", help="model errors only")
    ap.add_argument("--no-oracle", action="store_true", help="PO-PDDL only")
    ap.add_argument("--out", default=None, help="work folder (default: a temporary one)")
    ap.add_argument("--json", default=None, help="write every row as JSON here")
    ap.add_argument("--figure", default=None,
                    help="PNG: model errors (and success) against the number of episodes")
    ap.add_argument("--from-json", default=None,
                    help="only redraw the table and figure from an earlier --json file")
    args = ap.parse_args(argv)
    from popddl.bench.tasks import resolve_tasks
    from popddl.tabletop import reference_domain
    from popddl.util.io import atomic_write_json, atomic_write_text

    tasks = [t.id for t in resolve_tasks(None)]
    if args.from_json:
        data = json.loads(Path(args.from_json).read_text(encoding="utf-8"))
        report(data["rows"], data["tasks"], args)
        return 0
    work = Path(args.out or tempfile.mkdtemp(prefix="popddl-robust-"))
    work.mkdir(parents=True, exist_ok=True)
    reference = work / "reference-domain.pddl"
    atomic_write_text(reference, reference_domain())
    counts = [int(x) for x in args.episodes.split(",")]
    seeds = _seeds(args.seeds)
    print("seed  eps miss spur  max|dp| max|dz|" + ("" if args.no_plan else
          "  PO-PDDL success % per task (" + ", ".join(tasks) + ")"
          + ("" if args.no_oracle else "  | Oracle")))
    rows = []
    for n in counts:
        for seed in seeds:
            row = run_seed(seed, n, work, reference, args)
            rows.append(row)
            print(_fmt_row(row, tasks), flush=True)
            if args.json:
                atomic_write_json(Path(args.json), {"tasks": tasks, "rows": rows})
    if args.json:
        atomic_write_json(Path(args.json), {"tasks": tasks, "rows": rows})
        print(f"wrote {args.json}")
    report(rows, tasks, args)
    return 0


def report(rows: list[dict], tasks: list[str], args) -> None:
    counts = sorted({r["episodes"] for r in rows})
    for n in counts:
        sel = [r for r in rows if r["episodes"] == n]
        print(f"-- {n} episodes --")
        for line in summary(sel, tasks):
            print(line)
    spur: dict[str, list[str]] = {}
    for r in rows:
        for x in r["spurious"]:
            spur.setdefault(x, []).append(f"{r['seed']}/{r['episodes']}")
    for x, where in spur.items():
        print(f"spurious on {len(where)} of {len(rows)} runs (seed/episodes): {x}")
    if args.figure:
        figure(rows, tasks, Path(args.figure))
        print(f"wrote {args.figure}")


def figure(rows: list[dict], tasks: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = sorted({r["episodes"] for r in rows})
    planned = any(r.get("success") for r in rows)
    fig, axes = plt.subplots(1, 2 if planned else 1, figsize=(10 if planned else 5.5, 4))
    axes = list(axes) if planned else [axes]
    for key, label in (("max_probability_error", "max effect-probability error"),
                       ("max_observation_error", "max observation-likelihood error")):
        means, sds = [], []
        for n in counts:
            xs = [r[key] for r in rows if r["episodes"] == n and r[key] is not None]
            means.append(statistics.fmean(xs))
            sds.append(statistics.stdev(xs) if len(xs) > 1 else 0.0)
        axes[0].errorbar(counts, means, yerr=sds, marker="o", capsize=3, label=label)
    axes[0].axhline(0.15, color="grey", ls="--", lw=1, label="target 0.15")
    axes[0].set_xscale("log")
    axes[0].set_xticks(counts, [str(n) for n in counts])
    axes[0].set_xlabel("demonstration episodes")
    n_err = len({r["seed"] for r in rows if r.get("max_probability_error") is not None})
    axes[0].set_ylabel(f"error (mean ± sd over {n_err} seeds)")
    axes[0].legend(fontsize=8)
    if planned:
        for t in tasks:
            ys = []
            for n in counts:
                xs = [r["success"]["po-pddl"][t] for r in rows
                      if r["episodes"] == n and r.get("success")]
                ys.append(100 * statistics.fmean(xs) if xs else float("nan"))
            axes[1].plot(counts, ys, marker="o", label=t)
        axes[1].set_xscale("log")
        axes[1].set_xticks(counts, [str(n) for n in counts])
        axes[1].set_ylim(0, 105)
        axes[1].set_xlabel("demonstration episodes")
        n_seeds = len({r["seed"] for r in rows if r.get("success")})
        axes[1].set_ylabel(f"PO-PDDL success % (mean over {n_seeds} seeds)")
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
