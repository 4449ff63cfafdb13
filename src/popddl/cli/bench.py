"""``popddl bench``: reproduce the paper's section 6 in simulation."""

from __future__ import annotations

import json
import time

import click

from popddl.cli.options import DISCOUNT, MAX_SCENARIOS, MAX_WORKERS, count, seed_option
from popddl.diagnostics import PopddlError


def _split(values: tuple[str, ...]) -> list[str] | None:
    out = [v.strip() for item in values for v in item.split(",") if v.strip()]
    return out or None


@click.command()
@click.option(
    "--tasks", multiple=True, help="task ids (comma-separated or repeated); default: all five"
)
@click.option("--methods", multiple=True, help="method ids; default: every offline method")
@click.option("--trials", default=10, show_default=True, type=count(1, 1_000_000),
              help="episodes per task and method (each on its own seeded scene)")
@seed_option("Seed of the demonstrations, learning and trials (a non-negative integer).")
@click.option("--out", "out_dir", default="bench-results", show_default=True,
              type=click.Path(), help="Results folder (created if missing).")
@click.option("--json", "as_json", is_flag=True, help="print the results as JSON")
@click.option(
    "--budget",
    default=None,
    help="search budget per decision: trials:N (DESPOT trials / UCT simulations), time:S "
    "(wall seconds), cpu:S (CPU seconds) or trials:auto, the calibrated work that takes "
    "about 0.15 s per decision on an idle 2-core machine (the default; reproducible)",
)
@click.option(
    "--profile",
    default="default",
    show_default=True,
    type=click.Choice(["default", "paper"]),
    help="paper: the authors' settings (discount 0.95, time:2.0 per move, K 500, depth 50, "
    "rollout depth 20); explicit options override it",
)
@click.option("--time-per-move", type=float, default=None, hidden=True)  # deprecated: time:S
@click.option(
    "--scenes",
    default="need-work",
    show_default=True,
    type=click.Choice(["need-work", "any"]),
    help="need-work: redraw scenes where the goal already holds (as in the paper); any: "
    "keep them (the earlier bench)",
)
@click.option("-K", "--scenarios", "K", default=500, show_default=True,
              type=count(1, MAX_SCENARIOS), help="DESPOT: sampled scenarios K.")
@click.option(
    "--discount",
    "gamma",
    default=None,
    type=DISCOUNT,
    help="the planner's discount (results are scored undiscounted) [default: 0.99; "
    "0.95 with --profile paper]",
)
@click.option(
    "--rollout",
    default="belief",
    show_default=True,
    type=click.Choice(["belief", "mdp-exploit", "random"]),
    help="DESPOT's default policy: belief (acts on what the agent knows), mdp-exploit "
    "(the earlier policy that reads the scenario's hidden state), random",
)
@click.option("--workers", default=None, type=count(1, MAX_WORKERS),
              help="processes, at least 1 (default: min(2, cores))")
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
    is_flag=False,
    flag_value="only",
    default=None,
    type=click.Choice(["only", "both"]),
    help="run the online-adaptation experiment (degraded right-drawer grasps) instead of the "
    "table; '--adaptation both' runs the table too",
)
@click.option(
    "--adaptation-task",
    default="block_in_drawer",
    show_default=True,
    type=click.Choice(["block_in_drawer", "cups_then_blocks"]),
    help="the adaptation experiment's task (block_in_drawer: the paper's)",
)
def bench(
    tasks,
    methods,
    trials,
    seed,
    out_dir,
    as_json,
    budget,
    profile,
    time_per_move,
    scenes,
    K,
    gamma,
    rollout,
    workers,
    executor,
    scheduler,
    no_figure,
    no_adapt,
    adaptation_run,
    adaptation_task,
) -> None:
    """Generate demonstrations, learn, evaluate every method on every task, write results."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from popddl.bench.figure import figure_caption, matplotlib_available, write_figure
    from popddl.bench.methods import METHODS
    from popddl.bench.results import json_rows, render_table, summarize, write_results
    from popddl.bench.runner import (
        PROFILES,
        BenchConfig,
        check_out_dir,
        config_json,
        plan_jobs,
        run_jobs,
        search_budget,
    )

    if time_per_move is not None:
        if budget is not None:
            raise click.UsageError("give --budget or the deprecated --time-per-move, not both")
        click.echo(f"--time-per-move is deprecated: use --budget time:{time_per_move:g}", err=True)
        budget = f"time:{time_per_move!r}"
    if seed < 0:
        raise click.BadParameter("must be a non-negative integer", param_hint="--seed")
    if workers is not None and workers < 1:
        raise click.BadParameter("must be at least 1", param_hint="--workers")
    chosen_profile = PROFILES[profile]
    config = BenchConfig(
        tasks=_split(tasks),
        methods=_split(methods),
        trials=trials,
        seed=seed,
        out=out_dir,
        budget=budget if budget is not None else chosen_profile["budget"],
        K=K,
        gamma=gamma if gamma is not None else chosen_profile["gamma"],
        profile=profile,
        extra={"adapt": not no_adapt, "rollout": rollout, "scenes": scenes},
    )
    if workers is not None:
        config.workers = workers
    try:
        search_budget(config)
    except PopddlError as exc:
        d = exc.diagnostics[0]
        raise click.BadParameter(
            f"{d.message}; expected {d.expected}", param_hint="--budget"
        ) from None
    table = adaptation_run != "only"
    chosen, task_list, jobs = plan_jobs(config)  # unknown ids fail here, before any work
    from popddl.bench.executors import make_executor

    pool = make_executor(executor, config.workers, scheduler)
    out = check_out_dir(out_dir)
    err = Console(stderr=True)
    from popddl.bench.episode import prepare, run_trial
    from popddl.bench.provenance import finish, provenance

    started = provenance()  # the machine and its load before any work
    started["execution"] = {"workers": config.workers, "out": str(out), "executor": executor}
    t_start = time.perf_counter()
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
        needed = list(chosen) if table else []
        if adaptation_run and not any(m.domain_variant == "full" for m in needed):
            needed.append(METHODS["po-pddl"])
        if any(m.id == "pomdp-coder" for m in needed):  # the one method running model code
            from popddl.sandbox import notice

            err.print(notice(), markup=False, highlight=False, soft_wrap=True)
        artifacts = prepare(config, out, needed)
        progress.update(prep, completed=1)
        episodes = []
        if table:
            with pool:
                where = f"{config.workers} workers" if executor == "local" else pool.describe()
                bar = progress.add_task(f"trials ({where})", total=len(jobs))
                episodes = run_jobs(
                    jobs, run_trial, artifacts, config.workers,
                    on_done=lambda _r: progress.advance(bar), executor=pool,
                )
    written = []
    rows: list = []
    labels: dict = {}
    if table:
        method_ids = [m.id for m in chosen]
        task_ids = [t.id for t in task_list]
        rows = summarize(episodes, method_ids, task_ids)
        labels = {m: METHODS[m].label for m in method_ids}
        info = config_json(config)
        done = finish(started, time.perf_counter() - t_start)
        written += write_results(out, rows, episodes, info, done)
        if not no_figure:
            if matplotlib_available():
                caption = figure_caption(info)
                written.append(
                    write_figure(out / "figure.png", rows, method_ids, task_ids, labels, caption)
                )
            else:
                click.echo(
                    "matplotlib is not installed (pip install 'popddl[bench]'): no figure written"
                )
    if adaptation_run:
        from popddl.bench.adaptation import run_adaptation

        result = run_adaptation(
            artifacts,
            out,
            seed=seed,
            budget=config.budget if budget is not None else None,
            gamma=config.gamma,
            task_id=adaptation_task,
            provenance_info=started,
        )
        written.append(out / "adaptation.json")
        if (out / "adaptation.png").exists():
            written.append(out / "adaptation.png")
        for r in result["runs"]:
            first = r["first_left_grasp_step"]
            switch = (
                f"first left-drawer grasp at step {first}"
                if first is not None
                else "never grasped in the left drawer"
            )
            click.echo(
                f"adaptation run {r['trial']}: {r['right_grasp_failures']} failed right-drawer "
                f"grasps, {switch}, success {r['success']}",
                err=True,
            )
    if not table:
        for p in written:
            click.echo(f"wrote {p}")
        return
    if as_json:
        click.echo(json.dumps({"results": json_rows(rows)}, indent=2))
    else:
        console = Console()
        if not console.is_terminal:
            console = Console(width=150)  # a piped table should not wrap
        console.print(render_table(rows, labels))
        click.echo(scenes_note(rows, scenes))
        for p in written:
            click.echo(f"wrote {p}")


def scenes_note(rows, scenes: str) -> str:
    """Per task, how many first-drawn scenes already satisfied the goal."""
    seen: dict = {}
    for r in rows:
        seen.setdefault(r["task"], (r["goal_at_start"], r["trials"]))
    parts = ", ".join(f"{t} {n}/{k}" for t, (n, k) in seen.items())
    what = "redrawn so every scene needs work" if scenes == "need-work" else "kept (--scenes any)"
    return f"scenes whose first draw already satisfied the goal ({what}): {parts}"
