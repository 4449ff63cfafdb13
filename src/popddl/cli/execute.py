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
@click.option("--time-per-move", default=1.0, show_default=True, type=float)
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
    planner = make_despot(model, K=K, D=D, time_per_move=time_per_move, step_limit=max_steps)
    log = run(
        model, belief, planner, source, rng, max_steps=max_steps, log_path=log_path, say=click.echo
    )
    click.echo(f"{len(log.records)} steps" + (f", log: {Path(log_path)}" if log_path else ""))
