"""``popddl execute``: plan on a model and act through a robot's (or a script's) feedback."""

from __future__ import annotations

import click


@click.command()
@click.argument("domain", type=click.Path(dir_okay=False))
@click.argument("problem", type=click.Path(dir_okay=False), required=False)
@click.option("--feedback", type=click.Choice(["console"]), default=None, help="ask the operator")
@click.option(
    "--feedback-script",
    type=click.Path(dir_okay=False),
    help="feedback.json: [{success, observations}]",
)
@click.option("--log", "log_dir", type=click.Path(file_okay=False), help="write DIR/steps.jsonl")
@click.option("--seed", default=0, show_default=True)
@click.option("--max-steps", default=30, show_default=True)
@click.option("--particles", default=2000, show_default=True)
@click.option(
    "--budget",
    default=None,
    help="search budget per decision: trials:N, time:S (wall seconds) or cpu:S "
    "[default: time:1.0]",
)
@click.option("--time-per-move", default=None, type=float, hidden=True)  # deprecated: time:S
@click.option("-K", "K", default=500, show_default=True, help="DESPOT scenarios")
@click.option("-D", "D", default=50, show_default=True, help="DESPOT search depth")
def execute(
    domain,
    problem,
    feedback,
    feedback_script,
    log_dir,
    seed,
    max_steps,
    particles,
    budget,
    time_per_move,
    K,
    D,
):
    """Propose actions with DESPOT; take the outcome and observed literals as feedback."""
    from pathlib import Path

    import numpy as np

    from popddl.belief import ParticleBelief
    from popddl.bench.planners import make_despot
    from popddl.bench.runner import check_out_dir
    from popddl.execution.execute import execute as run
    from popddl.execution.feedback import ConsoleFeedback, ScriptFeedback

    chosen = _budget(budget, time_per_move)
    if feedback and feedback_script:
        raise click.UsageError("give --feedback console or --feedback-script, not both")
    source = ScriptFeedback(feedback_script) if feedback_script else ConsoleFeedback()
    log_path = None
    if log_dir:
        log_path = check_out_dir(log_dir) / "steps.jsonl"
    from popddl.ground import load_model  # type: ignore[attr-defined]

    model = load_model(domain, problem or domain)
    rng = np.random.default_rng(seed)
    belief = ParticleBelief.initial(model, particles, rng)
    planner = make_despot(model, K=K, D=D, **chosen.solver_fields(), step_limit=max_steps)
    log = run(
        model, belief, planner, source, rng, max_steps=max_steps, log_path=log_path, say=click.echo
    )
    click.echo(f"{len(log.records)} steps" + (f", log: {Path(log_path)}" if log_path else ""))


def _budget(text, time_per_move):
    """``--budget`` (or the deprecated ``--time-per-move``) as a Budget; bad text: exit 2."""
    from popddl.diagnostics import PopddlError
    from popddl.solvers.budget import Budget, parse_budget

    if time_per_move is not None:
        if text is not None:
            raise click.UsageError("give --budget or the deprecated --time-per-move, not both")
        if not time_per_move > 0 or time_per_move == float("inf"):
            raise click.BadParameter("must be a positive number of seconds",
                                     param_hint="--time-per-move")
        click.echo(f"--time-per-move is deprecated: use --budget time:{time_per_move:g}", err=True)
        return Budget("time", float(time_per_move))
    if text is None:
        return Budget("time", 1.0)
    try:
        return parse_budget(text)
    except PopddlError as exc:
        d = exc.diagnostics[0]
        raise click.BadParameter(f"{d.message}; expected {d.expected}",
                                 param_hint="--budget") from None
