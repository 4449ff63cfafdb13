"""The ``popddl`` command line.

Each command lives in its own module under ``popddl.cli`` and is imported only when used,
so ``popddl check`` does not pay for numpy-heavy solvers or matplotlib. Input errors arrive
as :class:`popddl.diagnostics.PopddlError` and leave with exit code 1 and located messages,
never a traceback; usage errors exit 2 (click's convention).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

import click

# command name -> (module, attribute, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "check": ("popddl.cli.check", "check", "Parse and check a domain (and problem)."),
    "ground": ("popddl.cli.ground", "ground", "Ground a problem and show a stage."),
    "run": ("popddl.cli.run", "run", "Simulate episodes with a planner on a model."),
    "solve": ("popddl.cli.run", "solve", "Solve a small model exactly."),
    "demos": ("popddl.cli.demos", "demos", "Generate or inspect demonstration datasets."),
    "learn": ("popddl.cli.learn", "learn", "Learn a PO-PDDL domain from demonstrations."),
    "analyze": ("popddl.cli.learn", "analyze", "Compare a learned domain with a reference."),
    "problem": ("popddl.cli.problem", "problem", "Generate PO-PDDL problems."),
    "execute": ("popddl.cli.execute", "execute", "Plan and act with feedback from a robot."),
    "bench": ("popddl.cli.bench", "bench", "Reproduce the paper's experiment in simulation."),
    "sweep": ("popddl.cli.sweep", "sweep", "Run a resumable sweep of bench trials (TOML config)."),
    "convert": ("popddl.cli.convert", "convert", "Convert between PO-PDDL, .pomdp and POMDPX."),
    "llm": ("popddl.llm.cli", "llm", "Check the LLM endpoint, read a cache's cost, sample video frames."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return [name for name in COMMANDS if self._available(name)]

    def _available(self, name: str) -> bool:
        module, _, _ = COMMANDS[name]
        return importlib.util.find_spec(module) is not None

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS or not self._available(name):
            return None
        module, attr, _ = COMMANDS[name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="popddl")
def app() -> None:
    """popddl: PO-PDDL models, learned from demonstrations, planned with online DESPOT.

    Exit codes: 0 ok, 1 input error (located messages), 2 usage error. See docs/cli.md.
    """


def main(argv: list[str] | None = None) -> int:
    from popddl.diagnostics import PopddlError

    try:
        # Without standalone mode click returns the code of ``ctx.exit(code)``.
        rc = app.main(args=argv, prog_name="popddl", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("Aborted.", err=True)
        return 130
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except PopddlError as exc:
        for diagnostic in exc.diagnostics:
            click.echo(diagnostic.format(), err=True)
        return 1
    except OSError as exc:
        # A file the user named cannot be read or written: say which, without a traceback.
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"{where}error: {exc.strerror or exc}", err=True)
        return 1
    except KeyboardInterrupt:
        click.echo("Interrupted.", err=True)
        return 130
    return rc if isinstance(rc, int) else 0


def entry() -> None:
    sys.exit(main())
