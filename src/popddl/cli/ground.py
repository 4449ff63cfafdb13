"""``popddl ground DOMAIN PROBLEM --dump STAGE``: show one grounding stage and the timings."""

from __future__ import annotations

import json

import click

from popddl.cli.options import dialect_option
from popddl.ground.dump import STAGES


@click.command("ground")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False), required=False)
@click.option("--dump", "stage", type=click.Choice(STAGES), default="timings", show_default=True,
              help="Which intermediate stage to print.")
@dialect_option
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--format", "fmt", type=click.Choice(["auto", "pddl", "pomdp", "pomdpx"]),
              default="auto", show_default=True,
              help="Input format (auto: .pomdp / .pomdpx by extension, else PDDL).")
def ground(domain: str, problem: str | None, stage: str, dialect: str, as_json: bool,
           fmt: str) -> None:
    """Ground DOMAIN (and PROBLEM, or a problem in the domain file) and print STAGE."""
    from popddl.ground import compile_model
    from popddl.ground.dump import dump_stage, format_text
    from popddl.interop import load_task_any

    task = load_task_any(domain, problem, fmt, dialect)
    model = compile_model(task)
    data = dump_stage(task, stage, model)
    sizes = {
        "fluent_atoms": len(task.atoms),
        "static_atoms": len(task.static_atoms),
        "ground_actions": len(task.actions),
        "ground_observables": len(task.observables),
        "ground_observation_rules": len(task.rules),
        "mutex_groups": len(task.mutex_groups),
    }
    timings = {k: round(v, 6) for k, v in task.timings.items()}
    warnings = [d.to_json() for d in task.diagnostics]
    if as_json:
        click.echo(json.dumps({"stage": stage, "data": data, "sizes": sizes, "timings_s": timings,
                               "diagnostics": warnings}, indent=2))
        return
    for d in task.diagnostics:
        click.echo(d.format(), err=True)
    click.echo(f"== {stage} ==")
    click.echo(format_text(stage, data))
    click.echo("== sizes ==")
    click.echo(format_text("sizes", sizes))
    click.echo("== timings (ms) ==")
    for k, v in task.timings.items():
        click.echo(f"{k}: {v * 1000:.2f}")
