"""``popddl bench``: reproduce the paper's section 6 in simulation."""

from __future__ import annotations

import json

import click


def _split(values: tuple[str, ...]) -> list[str] | None:
    out = [v.strip() for item in values for v in item.split(",") if v.strip()]
    return out or None


@click.command()
@click.option(
    "--tasks", multiple=True, help="task ids (comma-separated or repeated); default: all five"
)
@click.option("--methods", multiple=True, help="method ids; default: every offline method")
@click.option("--trials", default=10, show_default=True, type=int)
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--out", "out_dir", default="bench-results", show_default=True, type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="print the results as JSON")
@click.option(
    "--time-per-move",
    default=0.15,
    show_default=True,
    type=float,
    help="DESPOT seconds per decision (the search checks the clock between trials, so a "
    "decision takes a little longer)",
)
@click.option("-K", "K", default=500, show_default=True, help="DESPOT scenarios")
@click.option(
    "--discount",
    "gamma",
    default=0.99,
    show_default=True,
    type=click.FloatRange(0.0, 1.0, min_open=True),
    help="the planner's discount (results are scored undiscounted)",
)
@click.option(
    "--rollout",
    default="belief",
    show_default=True,
    type=click.Choice(["belief", "mdp-exploit", "random"]),
    help="DESPOT's default policy: belief (acts on what the agent knows), mdp-exploit "
    "(the earlier policy that reads the scenario's hidden state), random",
)
@click.option("--workers", default=None, type=int, help="processes (default: min(2, cores))")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="local: this host's process pool; dask: a Dask cluster "
              "(docs/scale.md)")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="the Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a LocalCluster "
              "of --workers processes)")
@click.option("--no-figure", is_flag=True, help="skip the figure")
@click.option(
    "--no-adapt", is_flag=True, help="plan without online adaptation of effect probabilities"
)
@click.option(
    "--adaptation",
    "adaptation_run",
    is_flag=True,
    help="also run the online-adaptation experiment (degraded right-drawer grasps)",
)
def bench(
    tasks,
    methods,
    trials,
    seed,
    out_dir,
    as_json,
    time_per_move,
    K,
    gamma,
    rollout,
    workers,
    executor,
    scheduler,
    no_figure,
    no_adapt,
    adaptation_run,
) -> None:
    """Generate demonstrations, learn, evaluate every method on every task, write results."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from popddl.bench.figure import matplotlib_available, write_figure
    from popddl.bench.methods import METHODS
    from popddl.bench.results import json_rows, render_table, summarize, write_results
    from popddl.bench.runner import BenchConfig, check_out_dir, config_json, plan_jobs, run_jobs

    config = BenchConfig(
        tasks=_split(tasks),
        methods=_split(methods),
        trials=trials,
        seed=seed,
        out=out_dir,
        time_per_move=time_per_move,
        K=K,
        gamma=gamma,
        extra={"adapt": not no_adapt, "rollout": rollout},
    )
    if workers is not None:
        config.workers = max(1, workers)
    chosen, task_list, jobs = plan_jobs(config)  # unknown ids fail here, before any work
    from popddl.bench.executors import make_executor

    pool = make_executor(executor, config.workers, scheduler)
    out = check_out_dir(out_dir)
    err = Console(stderr=True)
    from popddl.bench.episode import prepare, run_trial

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
        disable=False,
    ) as progress:
        prep = progress.add_task("demonstrations + learning", total=1)
        needed = list(chosen)
        if adaptation_run and not any(m.domain_variant == "full" for m in needed):
            from popddl.bench.methods import METHODS as _all

            needed.append(_all["po-pddl"])
        artifacts = prepare(config, out, needed)
        progress.update(prep, completed=1)
        with pool:
            where = f"{config.workers} workers" if executor == "local" else pool.describe()
            bar = progress.add_task(f"trials ({where})", total=len(jobs))
            episodes = run_jobs(
                jobs, run_trial, artifacts, config.workers,
                on_done=lambda _r: progress.advance(bar), executor=pool,
            )
    method_ids = [m.id for m in chosen]
    task_ids = [t.id for t in task_list]
    rows = summarize(episodes, method_ids, task_ids)
    labels = {m: METHODS[m].label for m in method_ids}
    written = write_results(out, rows, episodes, config_json(config))
    if not no_figure:
        if matplotlib_available():
            written.append(write_figure(out / "figure.png", rows, method_ids, task_ids, labels))
        else:
            click.echo(
                "matplotlib is not installed (pip install 'popddl[bench]'): no figure written"
            )
    if adaptation_run:
        from popddl.bench.adaptation import run_adaptation

        result = run_adaptation(artifacts, out, seed=seed, time_per_move=time_per_move, gamma=gamma)
        written.append(out / "adaptation.json")
        if (out / "adaptation.png").exists():
            written.append(out / "adaptation.png")
        for r in result["runs"]:
            click.echo(
                f"adaptation run {r['trial']}: {r['right_grasp_failures']} failed right-drawer grasps, "
                f"first left-drawer grasp at step {r['first_left_grasp_step']}, success {r['success']}",
                err=True,
            )
    if as_json:
        click.echo(json.dumps({"results": json_rows(rows)}, indent=2))
    else:
        console = Console()
        if not console.is_terminal:
            console = Console(width=150)  # a piped table should not wrap
        console.print(render_table(rows, labels))
        for p in written:
            click.echo(f"wrote {p}")
