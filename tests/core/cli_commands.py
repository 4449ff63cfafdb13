"""Every leaf command of ``popddl``, for the tests that try each one."""

from __future__ import annotations

import click

from popddl.cli import app


def all_commands() -> list[tuple[str, click.Command]]:
    """``("demos generate", <command>)`` for every leaf command, groups walked."""
    ctx = click.Context(app)

    def walk(cmd, path):
        if isinstance(cmd, click.Group):
            for name in cmd.list_commands(ctx):
                yield from walk(cmd.get_command(ctx, name), [*path, name])
        else:
            yield " ".join(path), cmd

    return list(walk(app, []))
