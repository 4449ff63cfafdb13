"""``popddl learn`` and ``popddl analyze``.

``popddl learn DATASET_DIR --out RUN_DIR`` runs the staged learner and writes
``RUN_DIR/domain.pddl``, ``RUN_DIR/report.json``, ``RUN_DIR/initial_state_prior.json`` and
every stage's JSON under ``RUN_DIR/stages/``. ``popddl analyze LEARNED --reference REF``
compares two domains operator by operator.
"""

from __future__ import annotations

import json

import click

from popddl.learn.artifacts import STAGES


def _fraction(ctx, param, value):
    # click's FloatRange lets NaN through (every comparison with it is false)
    if value is not None and not 0.0 <= value <= 1.0:
        raise click.BadParameter(f"{value} is not a number from 0 to 1", ctx=ctx, param=param)
    return value


@click.command("learn")
@click.argument("dataset_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="Run directory to write.")
@click.option("--backend", type=click.Choice(["offline", "llm"]), default="offline",
              show_default=True,
              help="Learning backend: offline (deterministic, no LLM) or llm (an OpenAI-compatible endpoint, see docs/llm.md).")
@click.option("--from-stage", "from_stage", type=click.Choice(STAGES), default=None,
              help="Resume: reload the saved outputs of the earlier stages from --out.")
@click.option("--extend", "extend", type=click.Path(exists=True, file_okay=False), default=None,
              help="An earlier run to extend with DATASET_DIR (it is only read).")
@click.option("--observation-encoding", "encoding", type=click.Choice(["last-action", "marker"]),
              default="last-action", show_default=True,
              help="How observation rules name the last action.")
@click.option("--open-pass", is_flag=True, help="Ablation: observables from raw readings, one stage.")
@click.option("--no-active-obs", is_flag=True, help="Ablation: perception operators as passive.")
@click.option("--deterministic", is_flag=True,
              help="Baseline: most frequent effect only, no observation model.")
@click.option("--threshold", type=float, default=None, callback=_fraction, metavar="0..1",
              help="Contradiction rate (0 to 1) that makes a predicate partially observable.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def learn(dataset_dir, out, backend, from_stage, extend, encoding, open_pass, no_active_obs,
          deterministic, threshold, as_json) -> None:
    """Learn a PO-PDDL domain from the demonstrations in DATASET_DIR."""
    from popddl.learn import LearnOptions
    from popddl.learn import learn as run_learn

    # the ablations and the baseline are separate methods of the paper: combining them
    # has no meaning (e.g. --deterministic learns no observation model at all)
    chosen = [flag for flag, on in (("--open-pass", open_pass), ("--no-active-obs", no_active_obs),
                                    ("--deterministic", deterministic)) if on]
    if len(chosen) > 1:
        raise click.UsageError(f"{' and '.join(chosen)} are alternative methods; give at most one")
    if extend is not None and from_stage is not None:
        raise click.UsageError("--extend starts a fresh run over both datasets and --from-stage "
                               "resumes one; give at most one")
    kw = {}
    if threshold is not None:
        kw["observability_threshold"] = threshold
    options = LearnOptions(
        backend=backend,
        observation_encoding=encoding,
        open_pass=open_pass,
        no_active_obs=no_active_obs,
        deterministic=deterministic,
        **kw,
    )
    from popddl.cli import seen

    hashes = (seen.check_extend(dataset_dir, extend, lambda t: click.echo(t, err=True))
              if extend is not None else None)
    result = run_learn(dataset_dir, out, options, from_stage=from_stage, extend=extend)
    seen.record(result.run_dir, hashes or seen.episode_hashes(dataset_dir), extend)
    report = result.report
    if as_json:
        click.echo(json.dumps(report, indent=2))
        return
    c = report["counts"]
    click.echo(
        f"learned {c['operators']} operators ({c['perception_operators']} perception), "
        f"{c['predicates']} predicates, {c['observables']} observables, "
        f"{c['observation_rules']} observation rules from {c['episodes']} episodes "
        f"({c['steps']} steps) in {report['total_sec']:.3f} s"
    )
    for name in report["stages_reloaded"]:
        click.echo(f"  {name:<15} reloaded")
    for name in report["stages_run"]:
        click.echo(f"  {name:<15} {report['timings_sec'][name]:.4f} s")
    for name, why in report["stages_not_run"].items():
        click.echo(f"  {name:<15} not run: {why}")
    if report["observables"]:
        click.echo("partially observable: " + ", ".join(report["observables"]))
    _print_support(report.get("support"))
    click.echo(f"revisions: {c['revisions']}, unresolved: {c['unresolved']} (see report.json)")
    warnings = [d for d in report["check"] if d["severity"] == "warning"]
    click.echo(f"popddl check: no errors, {len(warnings)} warning(s)")
    click.echo(f"wrote {result.run_dir / 'domain.pddl'} and {result.run_dir / 'report.json'}")


def _print_support(support) -> None:
    """Per operator and observation rule: the steps it rests on and what stays uncertain."""
    if not support or not support["operators"]:
        return
    click.echo("support (steps; P(success) with 90% interval; uncertain parts):")
    for o in support["operators"]:
        succ = sum(m["probability"] for m in o["modes"] if m["label"].startswith("success"))
        lo = sum(m["interval90"][0] for m in o["modes"] if m["label"].startswith("success"))
        hi = min(1.0, sum(m["interval90"][1] for m in o["modes"] if m["label"].startswith("success")))
        flag = "; ".join(o["uncertain"]) or "-"
        click.echo(f"  {o['name']:<50} {o['steps']:>4} steps  P(success) {succ:.2f} "
                   f"[{lo:.2f}, {hi:.2f}]  {flag}")
    for r in support["observation_rules"]:
        flag = "; ".join(r["uncertain"]) or "-"
        click.echo(f"  {r['name']:<50} {r['samples']:>4} samples  Z(obs+) {r['p_positive']:.2f} "
                   f"[{r['interval90'][0]:.2f}, {r['interval90'][1]:.2f}]  {flag}")
    click.echo(f"uncertain parts: {support['uncertain_count']}; rules not learned: "
               f"{len(support['rules_not_learned'])} (see report.json 'support')")


@click.command("analyze")
@click.argument("learned", type=click.Path(exists=True, dir_okay=False))
@click.option("--reference", required=True, type=click.Path(exists=True, dir_okay=False),
              help="The reference domain (e.g. the simulated world's true model).")
@click.option("--json", "as_json", is_flag=True, help="Print the comparison as JSON.")
def analyze(learned, reference, as_json) -> None:
    """Compare LEARNED with a reference domain operator by operator."""
    from rich.console import Console

    from popddl.diagnostics import PopddlError
    from popddl.lang import check, parse_file
    from popddl.learn.analyze import compare, render
    from popddl.learn.data import learn_error

    domains = []
    for path in (learned, reference):
        defs = parse_file(path).domains
        if not defs:
            raise learn_error("L800", "no domain in file", file=path, expected="(define (domain ...))")
        # a comparison with a domain that popddl check rejects would be meaningless
        errors = [d for d in check(defs[0]) if d.is_error]
        if errors:
            raise PopddlError(errors)
        domains.append(defs[0])
    result = compare(domains[0], domains[1])
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    console = Console()
    if not console.is_terminal:  # piped: one long line per row, nothing wrapped or cut
        console = Console(width=1000)
    render(result, console)
