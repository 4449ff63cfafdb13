"""Data efficiency: PO-PDDL success and model error against the number of demonstrations.

Run: python benchmarks/bench_learn_data_efficiency.py [--episodes 10,15,29,58,116]
         [--seeds 0-4] [--trials 5] [--workers 2] [--budget trials:auto]
         [--table docs/figures/learn-data-efficiency.md]
         [--figure docs/figures/learn-data-efficiency.png] [--json FILE] [--from-json FILE]

For every episode count N and demonstration seed S: ``popddl demos generate --seed S``
with the 29 templates scaled to N episodes, ``popddl learn``, ``popddl analyze`` against the
world's true domain, and the bench's PO-PDDL method with ``--trials`` trials per task on the
bench's own scenes for S (the same scenes for every N, so the rows differ only by what was
learned). The Oracle does not depend on the demonstrations and is not run here (its
figures are in ``bench_learn_robustness.py``'s table). Writes a markdown table (one row per
N: mean ± sd over seeds of each task's success, the success over all tasks, the worst
seed-task cell, the model errors and the number of operators learned) and a two-panel
figure, both atomically; ``--from-json`` redraws them from an earlier ``--json`` file.

The planner's budget is work (``trials:auto``), so the figures do not depend on the load.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import tempfile
from pathlib import Path

_HERE = Path(__file__).resolve().parent


def _robustness():
    spec = importlib.util.spec_from_file_location("bench_learn_robustness",
                                                  _HERE / "bench_learn_robustness.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ms(xs: list[float], scale: float = 1.0, digits: int = 1) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{scale * statistics.fmean(xs):.{digits}f} ± {scale * sd:.{digits}f}"


def table(rows: list[dict], tasks: list[str]) -> str:
    counts = sorted({r["episodes"] for r in rows})
    columns = (["episodes", "seeds", "operators learned"] + [f"{t} %" for t in tasks]
               + ["all tasks %", "worst cell %", "max \\|Δp\\|", "max \\|Δz\\|", "missing",
                  "spurious"])
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for n in counts:
        sel = [r for r in rows if r["episodes"] == n]
        planned = [r for r in sel if r.get("success")]
        cells = []
        for t in tasks:
            cells.append(_ms([r["success"]["po-pddl"][t] for r in planned], 100))
        overall = [statistics.fmean(r["success"]["po-pddl"][t] for t in tasks) for r in planned]
        worst = min((r["success"]["po-pddl"][t] for r in planned for t in tasks), default=None)
        lines.append(
            f"| {n} | {len(sel)} | {_ms([r.get('operators') for r in sel])} | "
            + " | ".join(cells)
            + f" | {_ms(overall, 100)} | {'-' if worst is None else f'{100 * worst:.0f}'} | "
            f"{_ms([r['max_probability_error'] for r in sel], digits=3)} | "
            f"{_ms([r['max_observation_error'] for r in sel], digits=3)} | "
            f"{_ms([len(r['missing']) for r in sel], digits=2)} | "
            f"{_ms([len(r['spurious']) for r in sel], digits=2)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", default="10,15,29,58,116", help="episode counts (comma list)")
    ap.add_argument("--seeds", default="0-4", help="demonstration seeds, e.g. 0-4 or 3,5,11")
    ap.add_argument("--trials", type=int, default=5, help="trials per task")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget", default="trials:auto")
    ap.add_argument("--out", default=None, help="work folder (default: a temporary one)")
    ap.add_argument("--json", default=None, help="write every row as JSON here (after each)")
    ap.add_argument("--table", default=None, help="write the markdown table here")
    ap.add_argument("--figure", default=None, help="write the PNG figure here")
    ap.add_argument("--from-json", default=None, help="only redraw from an earlier --json file")
    args = ap.parse_args(argv)
    rb = _robustness()
    from popddl.util.io import atomic_write_json, atomic_write_text

    if args.from_json:
        data = json.loads(Path(args.from_json).read_text(encoding="utf-8"))
        rows, tasks = data["rows"], data["tasks"]
    else:
        from popddl.bench.tasks import resolve_tasks
        from popddl.tabletop import reference_domain

        tasks = [t.id for t in resolve_tasks(None)]
        work = Path(args.out or tempfile.mkdtemp(prefix="popddl-data-eff-"))
        work.mkdir(parents=True, exist_ok=True)
        reference = work / "reference-domain.pddl"
        atomic_write_text(reference, reference_domain())
        seeds = rb._seeds(args.seeds)
        counts = [int(x) for x in args.episodes.split(",")]
        # the robustness benchmark's run_seed reads these attributes
        args.no_plan, args.no_oracle = False, True
        print("seed  eps miss spur  max|dp| max|dz|  PO-PDDL success % per task ("
              + ", ".join(tasks) + ")")
        rows = []
        for n in counts:
            for seed in seeds:
                row = rb.run_seed(seed, n, work, reference, args)
                report = json.loads((work / f"learn-{seed}-{n}" / "report.json")
                                    .read_text(encoding="utf-8"))
                row["operators"] = len(report["support"]["operators"])
                rows.append(row)
                print(rb._fmt_row(row, tasks), flush=True)
                if args.json:
                    atomic_write_json(Path(args.json), {"tasks": tasks, "rows": rows})
    text = table(rows, tasks)
    print(text, end="")
    if args.table:
        atomic_write_text(Path(args.table), text)
        print(f"wrote {args.table}")
    if args.figure:
        rb.figure(rows, tasks, Path(args.figure))
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
