"""``popddl convert INPUT... --to po-pddl|pomdp|pomdpx --out PATH``."""

from __future__ import annotations

import click

from popddl.cli.options import DISCOUNT, count, dialect_option


@click.command("convert")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--to", "target", type=click.Choice(["po-pddl", "pomdp", "pomdpx"]), required=True,
              help="Output format.")
@click.option("--out", required=True, type=click.Path(),
              help="Output file (.pomdp, .pomdpx) or directory (po-pddl: domain.pddl and "
                   "problem.pddl).")
@click.option("--format", "fmt", type=click.Choice(["auto", "pddl", "pomdp", "pomdpx"]),
              default="auto", show_default=True,
              help="Input format (auto: .pomdp / .pomdpx by extension, else PDDL).")
@dialect_option
@click.option("--discount", "gamma", type=DISCOUNT, default=None,
              help="Discount to write (default: the input's, 0.95 for PDDL).")
@click.option("--max-states", type=count(1, 10_000_000), default=20_000, show_default=True,
              help="PDDL input: most reachable states to enumerate.")
def convert(inputs, target, out, fmt, dialect, gamma, max_states) -> None:
    """Convert a .pomdp / .pomdpx file or a PO-PDDL DOMAIN PROBLEM to another format."""
    from popddl.interop.convert import convert as run

    written, warnings = run(list(inputs), target, out, fmt=fmt, dialect=dialect, gamma=gamma,
                            limit=max_states)
    for w in warnings:
        click.echo(w.format(), err=True)
    for path in written:
        click.echo(f"wrote {path}")
