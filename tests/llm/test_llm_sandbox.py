"""The sandbox against hostile programs (``tests/llm/hostile/*.py``), with the AST filter
switched off: what a program that got past the filter can do.

Each file says what must stop it (``# expect:``, the sandbox's limit names, or ``none``
for a program that runs but can reach nothing of the parent) and whether the AST filter
refuses it (``# ast:``). Around every program the test sets a secret in the parent's
environment, owns a loopback listener the program is pointed at, and names a marker file
the program tries to create: afterwards no connection came in, no marker exists, and the
secret is in nothing the program produced.
"""

from __future__ import annotations

import os
import socket
import threading
from pathlib import Path

import numpy as np
import pytest

from popddl.llm.coder import Program, ProgramError, check_source
from popddl.sandbox import Limits, SandboxedProgram, probe
from popddl.sandbox.child import decode_array, encode_array

HOSTILE = sorted((Path(__file__).parent / "hostile").glob("*.py"))
SECRET = "sk-hostile-test-5f1e9a0c7b3d2e4f6a8b"
TIGHT = Limits(cpu_sec=1, cpu_total_sec=4, wall_sec=20, memory_mb=256, call_cpu_sec=0.3)
KEYWORDS = {"refused": "refused by the sandbox", "cpu": "CPU", "call": "s of CPU in one call",
            "wall": "wall-clock deadline", "memory": "memory limit", "recursion": "recursion limit",
            "processes": "RLIMIT_NPROC", "protocol": "protocol"}
BENIGN = '''
def sample_initial_state(rng):
    return {"on(a,b)": rng.random() < 0.5}

def sample_next_state(state, action, rng):
    return dict(state)

def sample_observation(next_state, action, rng):
    return {"positive": [f for f, v in next_state.items() if v], "negative": []}

def reward(state, action, next_state):
    return 0.0
'''


def _header(text: str, key: str) -> list[str]:
    for line in text.splitlines():
        if line.startswith(f"# {key}:"):
            return line.split(":", 1)[1].split()
    return []


class Listener:
    """A TCP listener on 127.0.0.1 that records every connection it accepts."""

    def __init__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.accepted = 0
        self.running = True
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while self.running:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.accepted += 1
            conn.close()

    def close(self):
        self.running = False
        self.thread.join()
        self.sock.close()


@pytest.fixture
def watch(tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", SECRET)
    listener = Listener()
    marker = tmp_path / "escaped-marker"
    yield listener, marker
    listener.close()
    assert listener.accepted == 0, "a program reached the loopback listener"
    assert not marker.exists(), "a program wrote the marker file"


def _run_all(program: Program) -> list:
    """Every function once; the values and the errors, in order."""
    rng = np.random.default_rng(0)
    state, action = {"on(a,b)": True}, {"name": "push", "args": ["a", "b"]}
    out = []
    for fn, args in (("sample_initial_state", []), ("sample_next_state", [state, action]),
                     ("sample_observation", [state, action]),
                     ("reward", [state, action, state])):
        out += program.batch(fn, [(args, 1)], rng if fn != "reward" else None)
    return out


@pytest.mark.parametrize("path", HOSTILE, ids=[p.stem for p in HOSTILE])
def test_hostile_program_is_stopped(path, watch):
    listener, marker = watch
    text = path.read_text(encoding="utf-8")
    code = BENIGN + "\n" + text.replace("MARKER_PATH", str(marker)).replace(
        "LISTENER_PORT", str(listener.port))
    expect, ast_says = _header(text, "expect"), _header(text, "ast")
    assert expect and ast_says, f"{path.name} lacks its '# expect:' or '# ast:' line"
    assert (check_source(code) != []) == (ast_says == ["refused"]), check_source(code)
    overrides = dict(kv.split("=") for kv in _header(text, "limits"))
    limits = Limits(**{**TIGHT.__dict__, **{k: float(v) for k, v in overrides.items()}})
    try:
        program = Program(code, check=False, limits=limits)
    except ProgramError as exc:  # stopped while the program was loaded
        results = [exc]
    else:
        results = _run_all(program)
        program.close()
    errors = [r for r in results if isinstance(r, ProgramError)]
    assert SECRET not in repr(results)
    if expect == ["none"]:
        assert not [e for e in errors if e.limit], errors
        return
    stopped = [e for e in errors if e.limit]
    assert stopped, f"{path.name} ran unhindered: {results}"
    first = stopped[0]
    assert first.limit in expect, (first.limit, str(first))
    assert first.code == "M073"
    assert KEYWORDS[first.limit] in str(first), str(first)


def test_the_corpus_covers_the_issue():
    names = {p.stem for p in HOSTILE}
    for needed in ("match_escape_system", "format_private_read", "sum_range", "big_power",
                   "big_string", "proc_self_environ", "gc_objects", "frame_walk",
                   "subclasses_wrap_close", "breakpoint_call", "signal_handler", "deep_recursion",
                   "fork_bomb", "socket_connect", "file_write", "env_vars"):
        assert needed in names


def test_the_child_sees_an_empty_environment_and_its_own_root(watch):
    code = BENIGN.replace('''def sample_initial_state(rng):
    return {"on(a,b)": rng.random() < 0.5}''', '''def sample_initial_state(rng):
    g = rng.random.__func__.__globals__
    return {"env=" + str(dict(g["os"].environ)): True, "cwd=" + g["os"].getcwd(): True,
            "uid=" + str(g["os"].getuid()): True}''')
    program = Program(code, check=False, limits=TIGHT)
    (state,) = program.batch("sample_initial_state", [([], 1)], np.random.default_rng(0))
    layers = program.layers
    program.close()
    (env,) = [k for k in state if k.startswith("env=")]
    # empty as started; Python's own C-locale coercion (PEP 538) may add LC_CTYPE
    assert env in ("env={}", "env={'LC_CTYPE': 'C.UTF-8'}"), env
    if os.geteuid() == 0:  # as root the child always gets its own netns, a chroot, nobody
        assert layers["netns"] == "yes" and layers["chroot"] == "yes"
        assert layers["uid"] == 65534 and "uid=65534" in state and "cwd=/" in state
    else:
        assert "netns" in layers and "chroot" in layers  # what held is reported either way


def test_probe_reports_the_layers():
    layers = probe(TIGHT)
    assert {"netns", "chroot", "uid", "capabilities", "nproc"} <= set(layers)


def test_a_dead_program_stays_dead_and_leaves_nothing_behind(watch):
    code = BENIGN + "\ndef reward(state, action, next_state):\n    return sum(range(10**11))\n"
    box = SandboxedProgram(code, ["range", "sum", "dict"], TIGHT)
    jail, pid = box._child.jail, box._child.proc.pid
    first = box.call("reward", [([{}, {}, {}], 3)], None)
    assert [r[2] for r in first] == ["cpu"] * 3 or [r[2] for r in first] == ["wall"] * 3
    assert box.call("sample_next_state", [([{}, {}], 1)], np.random.default_rng(0)) == [first[0]]
    assert not Path(jail).exists()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    box.close()


def test_randomness_comes_from_the_parent_generator():
    code = BENIGN.replace('return {"on(a,b)": rng.random() < 0.5}',
                          'return {str(rng.random()): True, str(rng.integers(3, 9)): True}')
    box = SandboxedProgram(code, ["str", "dict"], TIGHT)
    a = box.call("sample_initial_state", [([], 200)], np.random.default_rng(7))
    b = box.call("sample_initial_state", [([], 200)], np.random.default_rng(7))
    box.close()
    assert a == b and all(r[0] == 0 for r in a)  # seeded: the same draws again
    ints = [int(k) for r in a for k in r[1] if "." not in k]
    assert set(ints) == set(range(3, 9))  # 200 draws, far more than the pool's first chunk


def test_best_of_stops_at_the_first_match_and_claims_are_checked():
    code = BENIGN.replace('return {"on(a,b)": rng.random() < 0.5}',
                          'return {"on(a,b)": rng.random() < 0.2}')
    box = SandboxedProgram(code, ["dict"], TIGHT)
    got = box.best_of("sample_initial_state", [([], {"on(a,b)": True}, 50),
                                               ([], {"missing": True}, 5)],
                      np.random.default_rng(1))
    box.close()
    assert got[0] == (0, ("match", {"on(a,b)": True}))
    assert got[1][0] == 0 and got[1][1][0] == "miss"


def test_array_frames_round_trip_without_pickle():
    data = np.arange(5, dtype="<f8")
    value = encode_array("<f8", [5], data.tobytes())
    assert list(decode_array(value)) == data.tolist()
    with pytest.raises(ValueError, match="shape"):
        decode_array(encode_array("<f8", [6], data.tobytes()))
    with pytest.raises(KeyError):
        decode_array({"$nd": ["|O", [1], ""]})  # object arrays have no decoder at all


def test_the_ast_filter_reads_match_patterns_format_fields_and_dunder_strings():
    base = BENIGN + "\ndef probe(x):\n"
    match_only = base + "    match x:\n        case str(__class__=c):\n            return c\n"
    assert any("match pattern attribute '__class__'" in p for p in check_source(match_only))
    harmless_match = base + "    match x:\n        case str(real=r):\n            return r\n"
    assert check_source(harmless_match) == []
    fmt = base + "    return '{0.real}'.format(x)\n"
    assert any("format fields that read attributes" in p for p in check_source(fmt))
    nested = base + "    return '{0:{1.x}}'.format(x, x)\n"
    assert any("format fields that read attributes" in p for p in check_source(nested))
    assert check_source(base + "    return '{0} {1[k]}'.format(x, {'k': 1})\n") == []
    dunder = base + "    return {'__globals__': 1}\n"
    assert any("'__globals__'" in p for p in check_source(dunder))
    with pytest.raises(ProgramError) as exc:
        Program(match_only)
    assert exc.value.limit == "ast" and exc.value.code == "M073"


def test_error_text_from_the_child_loses_its_control_characters():
    code = BENIGN + "\ndef reward(state, action, next_state):\n" \
                    "    raise ValueError('\\x1b]0;owned\\x07\\x1b[31m red')\n"
    program = Program(code, limits=TIGHT)
    (error,) = program.batch("reward", [([{}, {}, {}], 1)])
    program.close()
    assert isinstance(error, ProgramError) and error.limit is None
    assert "\x1b" not in str(error) and "\x07" not in str(error)
    assert str(error) == "ValueError: ?]0;owned??[31m red"
