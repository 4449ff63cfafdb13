"""``popddl sweep CONFIG.toml --out DIR``: a resumable product of bench trials (docs/scale.md)."""

from __future__ import annotations

import time

import click


class _Progress:
    """A rich progress bar with the live trials per second of this run."""

    def __init__(self, console):
        self.console = console
        self.bar = None
        self.task = None

    def start(self, total: int, already: int, where: str) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=self.console,
        )
        self.bar.start()
        self.t0 = time.perf_counter()
        self.ran = 0
        self.task = self.bar.add_task(f"trials ({where})", total=total, completed=already,
                                      rate="- trials/s")

    def advance(self) -> None:
        self.ran += 1
        rate = self.ran / max(time.perf_counter() - self.t0, 1e-9)
        self.bar.update(self.task, advance=1, rate=f"{rate:.2f} trials/s")

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


@click.command(help="Run the product of tasks, methods, seeds, budgets and planner settings "
                    "named in CONFIG.toml; resumable (a rerun runs only the missing trials).")
@click.argument("config", type=click.Path(exists=True, dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(),
              help="output folder: trials.jsonl (every finished trial), results.json/.csv, "
                   "episodes.csv, figure.png")
@click.option("--executor", type=click.Choice(["local", "dask"]), default=None,
              help="local: this host's process pool; dask: a Dask cluster (default: the "
                   "config's executor, else local)")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="the Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a LocalCluster)")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="processes of the local pool or of the LocalCluster (default: the "
                   "config's, else min(2, cores))")
@click.option("--retry-errors", is_flag=True, help="run the trials stored as errors again")
@click.option("--no-figure", is_flag=True, help="skip the figure")
@click.option("--json", "as_json", is_flag=True, help="print the results rows as JSON")
def sweep(config, out_dir, executor, scheduler, workers, retry_errors, no_figure, as_json):
    import json
    from pathlib import Path

    from rich.console import Console

    from popddl.bench.sweep import load_spec, run_sweep

    spec = load_spec(config)
    err = Console(stderr=True)
    report = run_sweep(spec, Path(out_dir), executor_kind=executor, workers=workers,
                       scheduler=scheduler, retry_errors=retry_errors, figure=not no_figure,
                       progress=_Progress(err), log=lambda s: click.echo(s, err=True))
    rate = report.ran / report.seconds if report.seconds > 0 and report.ran else 0.0
    click.echo(f"{report.total} trials: {report.already} already stored, {report.ran} run "
               f"now ({rate:.2f} trials/s on {report.executor}), {report.errors} error rows"
               + (f", {report.stale} stored trials of other settings left out"
                  if report.stale else ""), err=True)
    if as_json:
        data = json.loads((Path(out_dir) / "results.json").read_text(encoding="utf-8"))
        click.echo(json.dumps({"varied": data["varied"], "rows": data["rows"]}, indent=2))
    else:
        for p in report.written:
            click.echo(f"wrote {p}")
