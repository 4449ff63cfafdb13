"""The paper's three-panel figure: task progress, cumulative reward, planning time per step.

Bars are means with standard-error whiskers, grouped by task (1-5), one colour per method.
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


def write_figure(
    path: Path,
    rows: Sequence[dict],
    methods: Sequence[str],
    tasks: Sequence[str],
    labels: dict[str, str],
) -> Path:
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
        ("task_progress", "se_task_progress", "(a) Task Progress (%) ↑", 100.0),
        ("cumulative_reward", "se_cumulative_reward", "(b) Cumulative Reward ↑", 1.0),
        (
            "planning_time_per_step",
            "se_planning_time_per_step",
            "(c) Planning Time per Step (s) ↓",
            1.0,
        ),
    )
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    x = np.arange(len(tasks))
    width = 0.8 / max(1, len(methods))
    index = {(r["method"], r["task"]): r for r in rows}
    for ax, (key, se, title, scale) in zip(axes, panels, strict=True):
        for j, m in enumerate(methods):
            vals = [scale * index[(m, t)][key] if (m, t) in index else np.nan for t in tasks]
            errs = [scale * index[(m, t)][se] if (m, t) in index else 0.0 for t in tasks]
            ax.bar(
                x + (j - (len(methods) - 1) / 2) * width,
                vals,
                width,
                yerr=errs,
                capsize=2,
                label=labels.get(m, m),
            )
        ax.set_xticks(
            x,
            [f"Task {i + 1}" for i in range(len(tasks))] if len(tasks) == 5 else list(tasks),
            rotation=0 if len(tasks) == 5 else 20,
        )
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    # one legend for the three panels, in a row under them, so it hides no bar
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=len(names), fontsize=9,
               frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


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
        ax.plot(range(len(ys)), ys, marker="o", label=name)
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
