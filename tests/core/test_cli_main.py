import subprocess
import sys

from popddl.cli import COMMANDS, main


def test_help_lists_commands_and_unknown_command_is_usage_error(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "Usage: popddl" in out
    import importlib.util

    for name, (module, _, _) in COMMANDS.items():
        if importlib.util.find_spec(module) is not None:
            assert name in out
    assert main(["no-such-command"]) == 2


def test_every_registered_command_module_is_lazy():
    # Importing the CLI must not import any command module (they are loaded on use).
    code = (
        "import sys, popddl.cli; "
        f"mods = {sorted({m for m, _, _ in COMMANDS.values()})!r}; "
        "print(any(m in sys.modules for m in mods))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_exit_code_of_a_command_is_returned(monkeypatch):
    import click

    import popddl.cli as cli

    @click.command()
    @click.pass_context
    def failing(ctx):
        ctx.exit(1)

    monkeypatch.setitem(cli.COMMANDS, "failing", ("popddl.cli", "_failing", "test"))
    monkeypatch.setattr(cli, "_failing", failing, raising=False)
    assert cli.main(["failing"]) == 1


def test_os_errors_are_reported_without_a_traceback(monkeypatch, capsys):
    import click

    import popddl.cli as cli

    @click.command()
    def unreadable():
        open("/nonexistent-dir/x.pddl")  # noqa: SIM115

    monkeypatch.setitem(cli.COMMANDS, "unreadable", ("popddl.cli", "_unreadable", "test"))
    monkeypatch.setattr(cli, "_unreadable", unreadable, raising=False)
    assert cli.main(["unreadable"]) == 1
    err = capsys.readouterr().err
    assert "/nonexistent-dir/x.pddl: error: No such file or directory" in err
    assert "Traceback" not in err
