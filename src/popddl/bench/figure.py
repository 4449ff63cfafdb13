"""The bench figure: the paper's panels (task progress, cumulative reward, planning time per
step) with success beside progress and the charged latency beside the measured time.

Bars are means with standard-error whiskers, grouped by task (named on the axis), one colour
per method; a caption gives trials, seed and search budget.
matplotlib comes with the ``bench`` extra; without it the bench says so and writes the
tables only.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.util.io import atomic_write_bytes


def matplotlib_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def figure_caption(config: dict) -> str:
    """The figure's caption: trials, seed and search budget (and the planner settings)."""
    search = config.get("search", {})
    budget = search.get("budget", config.get("budget", "?"))
    if budget == "trials:auto":
        budget = "trials:auto (calibrated work per decision, about 0.15 s idle; docs/bench.md)"
        if config.get("profile") == "paper":
            budget = "trials:auto (calibrated work of 2.0 s per decision)"
    return (
        f"{config.get('trials')} trials per method and task, seed {config.get('seed')}, "
        f"budget {budget}, profile {config.get('profile', 'default')}; DESPOT K "
        f"{config.get('K')}, depth {config.get('D')}, rollout depth "
        f"{config.get('rollout_depth')}, discount {config.get('gamma')}. Mean ± SE; "
        "reward charges the work-derived latency; (e) is measured wall time."
    )


def write_figure(
    path: Path,
    rows: Sequence[dict],
    methods: Sequence[str],
    tasks: Sequence[str],
    labels: dict[str, str],
    caption: str = "",
) -> Path:
    """Five panels: success, task progress, cumulative reward, charged latency and measured
    planning time per step. A zero bar gets a visible mark (a bar of height 0 draws
    nothing), and every panel names the tasks."""
    if not matplotlib_available():
        raise PopddlError(
            Diagnostic(
                "error",
                "B020",
                "the figure needs matplotlib",
                expected="pip install 'popddl[bench]'",
                found="matplotlib not installed",
            )
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = (
        ("success_rate", "se_success_rate", "(a) Success (%) ↑", 100.0),
        ("task_progress", "se_task_progress", "(b) Task Progress (%) ↑", 100.0),
        ("cumulative_reward", "se_cumulative_reward", "(c) Cumulative Reward ↑", 1.0),
        (
            "charged_latency_per_step",
            "se_charged_latency_per_step",
            "(d) Charged Latency per Step (s) ↓",
            1.0,
        ),
        (
            "planning_time_per_step",
            "se_planning_time_per_step",
            "(e) Measured Planning Time per Step (s)",
            1.0,
        ),
    )
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 4.6))
    x = np.arange(len(tasks))
    width = 0.8 / max(1, len(methods))
    index = {(r["method"], r["task"]): r for r in rows}
    names = [f"{i + 1}. {t}" if len(tasks) == 5 else t for i, t in enumerate(tasks)]
    for ax, (key, se, title, scale) in zip(axes, panels, strict=True):
        for j, m in enumerate(methods):
            vals = np.array(
                [scale * index[(m, t)].get(key, np.nan) if (m, t) in index else np.nan
                 for t in tasks], dtype=float,
            )
            errs = [scale * _se(index[(m, t)], key, se) if (m, t) in index else 0.0
                    for t in tasks]
            pos = x + (j - (len(methods) - 1) / 2) * width
            bars = ax.bar(pos, vals, width, yerr=errs, capsize=2, label=labels.get(m, m))
            zero = np.isclose(np.nan_to_num(vals, nan=1.0), 0.0)
            if zero.any():  # a zero bar draws nothing: mark it so it is not read as missing
                ax.plot(pos[zero], np.zeros(zero.sum()), marker="v", linestyle="none",
                        markersize=5, color=bars.patches[0].get_facecolor(),
                        markeredgecolor="black", markeredgewidth=0.5, clip_on=False,
                        zorder=5)
        ax.axhline(0, color="black", linewidth=0.6)
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    # one legend for the panels, in a row under them, so it hides no bar
    handles, legend = axes[0].get_legend_handles_labels()
    fig.legend(handles, legend, loc="lower center", ncol=len(legend), fontsize=9,
               frameon=False, bbox_to_anchor=(0.5, 0.05))
    if caption:
        import textwrap

        fig.text(0.5, 0.005, "\n".join(textwrap.wrap(caption + " ▼ marks a zero bar.", 190)),
                 ha="center", va="bottom", fontsize=8)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _se(row: dict, key: str, se_key: str) -> float:
    if se_key in row:
        return float(row[se_key])
    if key == "success_rate":  # binomial standard error of a rate
        p, n = float(row["success_rate"]), max(1, int(row.get("trials", 1)))
        return (p * (1 - p) / n) ** 0.5
    return 0.0


def write_adaptation_plot(
    path: Path, steps: Sequence[int], values: dict[str, Sequence[float]], title: str
) -> Path:
    """Estimated success probability of each operator over the adaptation updates."""
    if not matplotlib_available():
        raise PopddlError(
            Diagnostic(
                "error",
                "B020",
                "the plot needs matplotlib",
                expected="pip install 'popddl[bench]'",
                found="matplotlib not installed",
            )
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, series in values.items():
        ys = [float("nan") if v is None else v for v in series]  # gaps before the first try
        ax.plot(list(steps)[: len(ys)], ys, marker="o", label=name)
    ax.set_xlabel("execution step")
    ax.set_ylabel("estimated success probability")
    ax.set_ylim(0, 1.05)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
