"""Results: aggregation, the rich table, JSON and CSV files (written atomically)."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

from popddl.bench.metrics import EpisodeResult, aggregate
from popddl.util.io import atomic_write_json, atomic_write_text

JSON_FIELDS = (
    "method",
    "task",
    "trials",
    "success_rate",
    "task_progress",
    "cumulative_reward",
    "se_cumulative_reward",
    "planning_time_per_step",
    "observation_calls",
)
CSV_FIELDS = (
    *JSON_FIELDS,
    "se_task_progress",
    "se_planning_time_per_step",
    "median_planning_time",
    "se_observation_calls",
    "mean_steps",
    "charged_latency_per_step",
    "goal_at_start",
    "failures",
)


def summarize(
    episodes: Sequence[EpisodeResult], methods: Sequence[str], tasks: Sequence[str]
) -> list[dict]:
    """One row per (method, task), in the order given."""
    rows = []
    for m in methods:
        for t in tasks:
            group = [e for e in episodes if e.method == m and e.task == t]
            if group:
                rows.append(aggregate(sorted(group, key=lambda e: e.trial)))
    return rows


def json_rows(rows: Sequence[dict]) -> list[dict]:
    return [{k: r[k] for k in JSON_FIELDS} for r in rows]


# Fields measured on the clock: they differ between runs of the same seed (machine, load,
# workers); everything else in results.json is a function of the configuration and seed.
MEASURED_FIELDS = frozenset(
    {
        "planning_time_per_step",
        "se_planning_time_per_step",
        "median_planning_time",
        "planning_time_median",
        "planning_times",
    }
)


def comparable(data: dict) -> dict:
    """``results.json`` content without the provenance block and the measured-time fields:
    what two runs with the same configuration and seed must agree on exactly."""

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in MEASURED_FIELDS}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    return strip({k: v for k, v in data.items() if k != "provenance"})


def write_results(
    out: Path,
    rows: Sequence[dict],
    episodes: Sequence[EpisodeResult],
    config: dict,
    provenance: dict | None = None,
) -> list[Path]:
    """``results.json`` (config, provenance, rows, every episode with its failure
    explanation) and ``results.csv``; each appears complete or not at all."""
    data = {
        "config": config,
        "provenance": provenance or {},
        "results": list(rows),
        "episodes": [e.to_json() for e in episodes],
    }
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        row = {k: r[k] for k in CSV_FIELDS}
        row["failures"] = ";".join(f"{k}={v}" for k, v in sorted(r["failures"].items()))
        writer.writerow(row)
    return [
        atomic_write_json(out / "results.json", data),
        atomic_write_text(out / "results.csv", buf.getvalue()),
    ]


def render_table(rows: Sequence[dict], labels: dict[str, str]):
    from rich.table import Table

    table = Table(title="popddl bench: simulated tabletop (mean ± SE over trials)")
    for col in (
        "method",
        "task",
        "trials",
        "success",
        "progress",
        "reward",
        "plan s/step",
        "obs calls",
        "failures",
    ):
        table.add_column(col, justify="left" if col in ("method", "task", "failures") else "right")
    for r in rows:
        fails = ", ".join(f"{k}: {v}" for k, v in sorted(r["failures"].items())) or "-"
        table.add_row(
            labels.get(r["method"], r["method"]),
            r["task"],
            str(r["trials"]),
            f"{100 * r['success_rate']:.0f}%",
            f"{100 * r['task_progress']:.0f}% ± {100 * r['se_task_progress']:.0f}",
            f"{r['cumulative_reward']:.1f} ± {r['se_cumulative_reward']:.1f}",
            f"{r['planning_time_per_step']:.3f}",
            f"{r['observation_calls']:.1f}",
            fails,
        )
    return table
