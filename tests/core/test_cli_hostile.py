"""Every subcommand, hostile values for every option: exit 1 or 2, a located message, fast.

Numeric options are found by walking the click commands (so an option added later is
covered without editing this file); each gets nan, inf, -inf, a huge value, a value beyond
a C integer, an empty string, a word, and -1 / 0 where they are not meaningful. File and
folder arguments get a missing path, a folder (or a file where a folder is expected), an
empty file, non-UTF-8 bytes and 100,000-deep nesting. Every case runs in-process through
``popddl.cli.main`` under a SIGALRM timeout; a hang, a traceback or exit 0 fails it.
"""

from __future__ import annotations

import json
import signal
import time

import click
import pytest

from popddl.cli import main

from .cli_commands import all_commands

TIMEOUT_S = 20  # generous under a loaded CI machine; the slowest case is reported

# Options another issue owns (the budget options of issue 14 replace these): not checked here.
OWNED_ELSEWHERE = {
    ("run", "--time-per-move"), ("run", "--trials"),
    ("execute", "--time-per-move"),
    ("bench", "--time-per-move"), ("bench", "--trials"),
    # llm/cli.py is issue 19's: its IntRange has no upper bound and 0 is allowed there
    ("llm learn", "--contradiction-limit"),
}
# llm ping and llm learn talk to an endpoint; their numeric options are still checked
# (parse errors come first), their file arguments are not.
NEGATIVE_OK = {("run", "--r-max"), ("run", "--v-init")}
ZERO_OK = {
    ("run", "--rollout-depth"), ("run", "--lambda"), ("run", "--c"), ("run", "--n-init"),
    ("run", "--r-max"), ("run", "--v-init"), ("run", "--show-states"),
    ("execute", "--show-states"), ("learn", "--threshold"),
    ("problem generate", "--prior-weight"), ("problem generate", "--lambda"),
    ("run", "--seed"), ("execute", "--seed"), ("bench", "--seed"),
    ("demos generate", "--seed"), ("demos replay", "--seed"), ("problem generate", "--seed"),
}
HOSTILE_NUMBERS = ["nan", "inf", "-inf", "1e400", str(10**30), "", "abc"]


_commands = all_commands


def _numeric(param) -> bool:
    t = param.type
    return isinstance(t, (click.types.IntParamType, click.types.FloatParamType)) or (
        type(t).__name__ == "FiniteFloat")


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    from popddl.tabletop.domain import reference_domain

    tmp = tmp_path_factory.mktemp("hostile")
    domain = tmp / "domain.pddl"
    domain.write_text(reference_domain())
    combined = tmp / "task.pddl"
    assert main(["problem", "generate", "--domain", str(domain), "--task", "block_in_drawer",
                 "--out", str(combined)]) == 0
    data = tmp / "data"
    assert main(["demos", "generate", "--out", str(data)]) == 0
    script = tmp / "feedback.json"
    script.write_text(json.dumps([{"success": True, "observations": []}]))
    files = {
        "missing": tmp / "no-such-file.pddl",
        "folder": tmp / "a-folder",
        "empty": tmp / "empty.pddl",
        "latin1": tmp / "latin1.pddl",
        "deep": tmp / "deep.pddl",
        "deepjson": tmp / "deep.json",
        "latin1json": tmp / "latin1.json",
        "afile": tmp / "a-file",
    }
    files["folder"].mkdir()
    files["empty"].write_bytes(b"")
    files["latin1"].write_bytes(b"(define (domain caf\xe9)\n")
    files["deep"].write_text("(" * 100_000)
    files["deepjson"].write_text("[" * 100_000)
    files["latin1json"].write_bytes(b'[{"success": true, "observations": ["caf\xe9"]}]')
    files["afile"].write_text("not a folder\n")
    # datasets that are broken in the hostile ways
    bad_sets = {}
    for kind, body in (("latin1set", b'{"episode_name": "caf\xe9"}'),
                       ("deepset", b"[" * 100_000),
                       ("hugeset", None)):
        root = tmp / kind
        (root / "episode0").mkdir(parents=True)
        if body is None:
            src = json.loads((data / "episode0" / "annotations.json").read_text())
            src["total_frames"] = 10**400
            body = json.dumps(src).encode()
        (root / "episode0" / "annotations.json").write_bytes(body)
        bad_sets[kind] = root
    (tmp / "emptyset").mkdir()
    bad_sets["emptyset"] = tmp / "emptyset"
    return {"tmp": tmp, "domain": str(domain), "combined": str(combined), "data": str(data),
            "script": str(script), **{k: str(v) for k, v in files.items()},
            **{k: str(v) for k, v in bad_sets.items()}}


def _base(name: str, e) -> list[str] | None:
    """Arguments with which each command would run (the hostile value is added to them)."""
    out = str(e["tmp"] / "out")
    return {
        "check": [e["domain"]],
        "ground": [e["domain"]],
        "run": [e["combined"]],
        "solve": [e["combined"]],
        "demos generate": ["--out", out + "-demos"],
        "demos validate": [e["data"]],
        "demos replay": [e["data"]],
        "learn": [e["data"], "--out", out + "-learn"],
        "analyze": [e["domain"], "--reference", e["domain"]],
        "problem generate": ["--domain", e["domain"], "--task", "block_in_drawer",
                             "--out", out + "-problem.pddl"],
        "execute": [e["combined"], "--feedback-script", e["script"]],
        "bench": [],
        "llm config": [],
        "llm frames": [str(e["tmp"] / "data" / "episode0")],
        "llm usage": [e["folder"]],
        "llm learn": [e["data"], "--out", out + "-llm"],
        "llm ping": [],
    }.get(name)


def _file_cases(e) -> list[tuple[str, list[str], str]]:
    """(label, argv, what the message must name)."""
    pddl = ["missing", "folder", "empty", "latin1", "deep"]
    cases = []
    for cmd in ("check", "ground", "run", "solve"):
        for k in pddl:
            cases.append((f"{cmd} {k}", [cmd, e[k]], e[k]))
    for k in pddl:
        cases.append((f"check problem {k}", ["check", e["domain"], e[k]], e[k]))
        cases.append((f"run problem {k}", ["run", e["domain"], e[k]], e[k]))
        cases.append((f"analyze {k}", ["analyze", e[k], "--reference", e["domain"]], e[k]))
        cases.append((f"analyze --reference {k}",
                      ["analyze", e["domain"], "--reference", e[k]], e[k]))
        cases.append((f"problem generate --domain {k}",
                      ["problem", "generate", "--domain", e[k], "--task", "block_in_drawer",
                       "--out", str(e["tmp"] / "p.pddl")], e[k]))
        cases.append((f"execute {k}", ["execute", e[k], "--feedback-script", e["script"]], e[k]))
    for k in ("missing", "folder", "empty", "deepjson", "latin1json"):
        cases.append((f"execute --feedback-script {k}",
                      ["execute", e["combined"], "--feedback-script", e[k]], e[k]))
        cases.append((f"execute --feedback {k}",
                      ["execute", e["combined"], "--feedback", e[k]], e[k]))
        cases.append((f"problem generate --scene {k}",
                      ["problem", "generate", "--domain", e["domain"], "--scene", e[k],
                       "--goal", "(open yellow_drawer)", "--out", str(e["tmp"] / "p.pddl")],
                      e[k]))
        cases.append((f"problem generate --prior {k}",
                      ["problem", "generate", "--domain", e["domain"], "--task",
                       "block_in_drawer", "--prior", e[k], "--out", str(e["tmp"] / "p.pddl")],
                      e[k]))
    for k in ("missing", "afile", "emptyset", "latin1set", "deepset", "hugeset"):
        for cmd in (["demos", "validate"], ["demos", "replay"]):
            cases.append((f"{' '.join(cmd)} {k}", [*cmd, e[k]], e[k]))
        cases.append((f"learn {k}", ["learn", e[k], "--out", str(e["tmp"] / "r")], e[k]))
        cases.append((f"learn --extend {k}",
                      ["learn", e["data"], "--out", str(e["tmp"] / "r2"), "--extend", e[k]],
                      e[k]))
    for k in ("afile",):  # an output folder that is a file
        cases.append(("demos generate --out file", ["demos", "generate", "--out", e[k]], e[k]))
        cases.append(("learn --out file", ["learn", e["data"], "--out", e[k]], e[k]))
        cases.append(("bench --out file", ["bench", "--out", e[k]], e[k]))
        cases.append(("execute --log file",
                      ["execute", e["combined"], "--feedback-script", e["script"], "--log",
                       e[k]], e[k]))
        cases.append(("problem generate --out under a file",
                      ["problem", "generate", "--domain", e["domain"], "--task",
                       "block_in_drawer", "--out", e[k] + "/p.pddl"], e[k]))
    cases.append(("problem generate --task unknown",
                  ["problem", "generate", "--domain", e["domain"], "--task", "no_such_task",
                   "--out", str(e["tmp"] / "p.pddl")], "no_such_task"))
    cases.append(("problem generate --goal empty",
                  ["problem", "generate", "--domain", e["domain"], "--scene", e["script"],
                   "--goal", "", "--out", str(e["tmp"] / "p.pddl")], "scene"))
    cases.append(("run --dialect bogus", ["run", e["combined"], "--dialect", "bogus"],
                  "--dialect"))
    cases.append(("bench --tasks unknown", ["bench", "--tasks", "no_such_task"], "no_such_task"))
    cases.append(("bench --methods unknown", ["bench", "--methods", "no_such"], "no_such"))
    for k in ("missing", "afile"):
        cases.append((f"llm usage {k}", ["llm", "usage", e[k]], e[k]))
        cases.append((f"llm frames {k}", ["llm", "frames", e[k]], e[k]))
    return cases


def _numeric_cases(e) -> list[tuple[str, list[str], str]]:
    cases = []
    for name, cmd in _commands():
        base = _base(name, e)
        if base is None:
            continue
        for param in cmd.params:
            if not isinstance(param, click.Option) or not _numeric(param):
                continue
            flag = max(param.opts, key=len)
            if (name, flag) in OWNED_ELSEWHERE:
                continue
            values = list(HOSTILE_NUMBERS)
            if (name, flag) not in NEGATIVE_OK:
                values.append("-1")
            if (name, flag) not in ZERO_OK:
                values.append("0")
            for v in values:
                cases.append((f"{name} {flag} {v!r}", [*name.split(), *base, flag, v], flag))
    return cases


class _Timeout(Exception):
    pass


def _run_case(argv, capsys):
    def alarm(signum, frame):
        raise _Timeout()

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(TIMEOUT_S)
    started = time.perf_counter()
    try:
        code = main(argv)
    except _Timeout:
        code = "timeout"
    except BaseException as exc:  # the point is that nothing escapes main
        code = f"raised {type(exc).__name__}: {exc}"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    out = capsys.readouterr()
    return code, out.out + out.err, time.perf_counter() - started


def test_every_subcommand_refuses_hostile_values(env, capsys, monkeypatch):
    monkeypatch.setenv("POPDDL_LLM_CONFIG", env["missing"])  # never reach an endpoint
    cases = _numeric_cases(env) + _file_cases(env)
    failures, slowest = [], (0.0, "")
    for label, argv, named in cases:
        code, text, elapsed = _run_case(argv, capsys)
        slowest = max(slowest, (elapsed, label))
        if code not in (1, 2):
            failures.append(f"{label}: exit {code}\n{text[-600:]}")
        elif "Traceback" in text:
            failures.append(f"{label}: traceback\n{text[-600:]}")
        elif named not in text:
            failures.append(f"{label}: message does not name {named!r}\n{text[-400:]}")
    print(f"{len(cases)} hostile cases, slowest {slowest[0]:.2f} s ({slowest[1]})")
    assert len(cases) > 300
    assert not failures, f"{len(failures)} of {len(cases)} cases failed:\n" + "\n".join(
        failures[:30])
