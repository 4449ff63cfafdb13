"""``popddl problem generate``: build a PO-PDDL problem from a scene, a goal and a prior."""

from __future__ import annotations

import click

from popddl.cli.options import PROBABILITY, seed_option
from popddl.diagnostics import Diagnostic, PopddlError


@click.group()
def problem() -> None:
    """Generate PO-PDDL problems (paper, section 5.1)."""


def _tabletop_inputs(task_id: str, seed: int):
    """The initial scene as the simulated VLM perceives it, and the task's goal condition."""
    import numpy as np

    from popddl.problems import Scene
    from popddl.tabletop.tasks import get_task
    from popddl.tabletop.world import World

    task = get_task(task_id)
    rng = np.random.default_rng(seed)
    state = task.sample_initial(rng)
    obs = World(state, rng).observe_initial()
    scene = Scene.from_dict(
        {"objects": dict(obs.objects), "visual_state": dict(obs.visual_state)},
        f"task {task_id} seed {seed}",
    )
    return scene, task.goal_pddl(state)


@problem.command("generate")
@click.option(
    "--domain",
    "domain_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False),
    help="learned domain.pddl",
)
@click.option(
    "--scene",
    "scene_path",
    type=click.Path(dir_okay=False),
    help="initial scene observation (JSON)",
)
@click.option("--goal", "goal_text", help="goal condition, PDDL text")
@click.option("--task", "task_id", help="a tabletop task id instead of --scene/--goal")
@seed_option("scene seed with --task (a non-negative integer)")
@click.option(
    "--prior",
    "prior_path",
    type=click.Path(dir_okay=False),
    help="empirical prior (JSON) from popddl learn",
)
@click.option(
    "--prior-weight",
    "lam",
    default=None,
    type=PROBABILITY,
    help="weight of the empirical prior against the uniform one, 0 to 1  [default: 0.5]",
)
@click.option("--lambda", "old_lambda", type=PROBABILITY, default=None, hidden=True,
              help="deprecated name of --prior-weight")
@click.option("--name", default="task", show_default=True, help="problem name")
@click.option(
    "--out", "out_path", required=True, type=click.Path(dir_okay=False), help="output .pddl"
)
def generate(
    domain_path, scene_path, goal_text, task_id, seed, prior_path, lam, old_lambda, name, out_path
) -> None:
    """Write the task domain (domain + report-completion action) and the problem to OUT."""
    from popddl.lang import parse_file, parse_text
    from popddl.problems import EmpiricalPrior, generate_problem, load_prior, load_scene
    from popddl.util.io import atomic_write_text

    if old_lambda is not None:
        if lam is not None:
            raise click.UsageError("--lambda is the old name of --prior-weight; give one")
        click.echo("warning: --lambda is deprecated here; use --prior-weight "
                   "(--lambda is DESPOT's regularization on run)", err=True)
        lam = old_lambda
    if lam is None:
        lam = 0.5
    if task_id is None and (scene_path is None or goal_text is None):
        raise click.UsageError("give --scene and --goal, or --task")
    if task_id is not None and (scene_path is not None or goal_text is not None):
        raise click.UsageError("--task replaces --scene and --goal; give one or the other")
    pf = parse_file(domain_path)
    if not pf.domains:
        raise PopddlError(
            Diagnostic(
                "error",
                "R041",
                "no domain in the file",
                file=domain_path,
                expected="(define (domain ...) ...)",
                found="no domain definition",
            )
        )
    if task_id is not None:
        scene, goal_text = _tabletop_inputs(task_id, seed)
    else:
        scene = load_scene(scene_path)
    prior = load_prior(prior_path) if prior_path else EmpiricalPrior.empty()
    gen = generate_problem(pf.domains[0], scene, goal_text, prior, lam=lam, name=name)
    for w in gen.warnings:
        click.echo(w.format(), err=True)
    text = gen.text()
    parse_text(text, out_path)  # what we write must read back
    try:
        from popddl.lang import check  # type: ignore[attr-defined]
    except ImportError:
        check = None
    if check is not None:
        parsed = parse_text(text, out_path)
        diags = check(parsed.domains[0], parsed.problems[0])
        errors = [d for d in diags if d.is_error]
        if errors:
            raise PopddlError(errors)
    atomic_write_text(out_path, text)
    hidden = sum(len(f.facts) for f in gen.factors)
    click.echo(
        f"wrote {out_path}: {len(gen.certain)} certain facts, {hidden} hidden facts in "
        f"{len(gen.factors)} factors, prior weight {lam}"
    )
