"""``popddl check DOMAIN [PROBLEM] [--json] [--dialect auto|po-pddl|ppddl]``.

Exit 0 when the input is valid (warnings and hints allowed), 1 when it has errors, 2 for
usage errors (click). Bad input never produces a traceback: every problem is a diagnostic.
"""

from __future__ import annotations

import json

import click

from popddl.cli.options import dialect_option
from popddl.diagnostics import Diagnostic, has_errors


def _summary(domain, problem, dialect: str) -> dict:
    if domain is None:
        return {}
    from popddl.lang.parser import detect_dialect

    if dialect != "auto":
        why = "--dialect"
    else:
        found, why = detect_dialect(domain)
        if found is None:
            why = f"default ({why})"
    out = {
        "domain": domain.name,
        "dialect": domain.dialect,
        "dialect_reason": why,
        "types": len(domain.types),
        "constants": len(domain.constants),
        "predicates": len(domain.predicates),
        "observables": len(domain.observables),
        "actions": len(domain.actions),
        "observation_rules": len(domain.observations),
    }
    if problem is not None:
        out["problem"] = problem.name
        out["objects"] = len(problem.objects)
    return out


def _ground(domain, problem, diags: list[Diagnostic]) -> dict:
    """The grounder's counts, or a diagnostic saying why there are none."""
    from popddl.diagnostics import PopddlError

    try:
        from popddl.ground import ground_summary
    except ImportError:
        diags.append(
            Diagnostic(
                "warning",
                "C080",
                "ground counts unavailable: popddl.ground.ground_summary is not installed yet",
                breadcrumb=(f"problem '{problem.name}'",),
            )
        )
        return {}
    try:
        result = ground_summary(domain, problem)
    except PopddlError as exc:
        diags.extend(exc.diagnostics)
        return {}
    except Exception as exc:  # a grounder bug must not become a traceback for the user
        diags.append(
            Diagnostic(
                "warning",
                "C081",
                f"the grounder failed ({type(exc).__name__}: {exc}); ground counts unavailable",
                breadcrumb=(f"problem '{problem.name}'",),
            )
        )
        return {}
    return dict(result)


_LABELS = {
    "dialect": "dialect",
    "types": "types",
    "constants": "constants",
    "predicates": "predicates",
    "observables": "observables",
    "actions": "actions",
    "observation_rules": "observation rules",
    "objects": "objects",
    "ground_atoms_fluent": "ground atoms (fluent)",
    "ground_atoms_static": "ground atoms (static)",
    "ground_actions": "ground actions",
    "ground_observables": "ground observables",
    "ground_observation_rules": "ground observation rules",
    "initial_belief_support": "initial belief support",
}


class _Invalid(click.ClickException):
    """Exit 1 after the diagnostics were printed (they are the message).

    ``ctx.exit(1)`` would be swallowed by ``popddl.cli.main`` (click returns the code from
    ``main(standalone_mode=False)`` and main ignores it), so leave through an exception.
    """

    exit_code = 1

    def __init__(self) -> None:
        super().__init__("input has errors")

    def show(self, file=None) -> None:
        pass


@click.command("check")
@click.argument("domain_path", metavar="DOMAIN", type=click.Path(exists=True, dir_okay=False))
@click.argument(
    "problem_path",
    metavar="[PROBLEM]",
    required=False,
    type=click.Path(exists=True, dir_okay=False),
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@dialect_option
@click.option("--format", "fmt", type=click.Choice(["auto", "pddl", "pomdp", "pomdpx"]),
              default="auto", show_default=True,
              help="Input format (auto: .pomdp / .pomdpx by extension, else PDDL).")
def check(domain_path, problem_path, as_json, dialect, fmt) -> None:
    """Parse and check a PO-PDDL (or PPDDL) domain, and a problem if given."""
    from popddl.interop import analyze_any

    domain, problem, diags = analyze_any(domain_path, problem_path, fmt, dialect)
    diags = list(diags)
    summary = _summary(domain, problem, dialect)
    if problem is not None and not has_errors(diags):
        summary.update(_ground(domain, problem, diags))
    ok = domain is not None and not has_errors(diags)
    if as_json:
        payload = {
            "ok": ok,
            "diagnostics": [
                {
                    "severity": d.severity,
                    "code": d.code,
                    "message": d.message,
                    "file": d.file,
                    "line": d.line,
                    "column": d.column,
                    "breadcrumb": list(d.breadcrumb),
                    "expected": d.expected,
                    "found": d.found,
                }
                for d in diags
            ],
            "summary": summary,
        }
        click.echo(json.dumps(payload, indent=2))
    else:
        for d in diags:
            click.echo(d.format())
        if summary:
            click.echo(
                f"domain '{summary['domain']}'"
                + (f", problem '{summary['problem']}'" if "problem" in summary else "")
            )
            for key, label in _LABELS.items():
                if key in summary:
                    value = summary[key]
                    if key == "dialect":
                        value = f"{value} ({summary['dialect_reason']})"
                    click.echo(f"  {label + ':':26} {value}")
        counts = {s: sum(d.severity == s for d in diags) for s in ("error", "warning", "hint")}
        verdict = "ok" if ok else "FAILED"
        click.echo(
            f"{verdict}: {counts['error']} error(s), {counts['warning']} warning(s), "
            f"{counts['hint']} hint(s)"
        )
    if not ok:
        raise _Invalid()
