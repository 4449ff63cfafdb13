"""The sandbox's parent side: start a child interpreter, talk to it, kill it.

:class:`SandboxedProgram` runs one model-written program in a fresh child process (see
:mod:`popddl.sandbox.child` for what the child does to itself before it reads the program)
and answers batched calls of its functions. Everything the child sends is checked here:
frame sizes, JSON shapes, the type of every value. A child that breaks the protocol, runs
past its wall-clock deadline, or dies is killed with its whole process group and the
program is dead from then on: every later call fails with the same reason.
"""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from popddl.sandbox.child import encode_array, pack

CHILD = str(Path(__file__).with_name("child.py"))
LIMIT_NAMES = {"cpu", "call", "wall", "memory", "recursion", "processes", "refused", "crash",
               "protocol", "start"}


@dataclass(frozen=True)
class Limits:
    """What one child may use. CPU and wall-clock budgets are per request (one batch of
    calls); ``cpu_total_sec`` caps the child's whole life (the kernel's hard limit)."""

    cpu_sec: int = 20
    cpu_total_sec: int = 900
    wall_sec: float = 60.0
    memory_mb: int = 512
    call_cpu_sec: float = 1.0  # CPU per call of a program function (interrupts Python code)
    max_reply_mb: int = 64
    start_sec: float = 20.0

    def describe(self) -> str:
        return (f"{self.cpu_sec} s CPU and {self.wall_sec:g} s wall clock per batch, "
                f"{self.memory_mb} MiB address space, {self.call_cpu_sec:g} s CPU per call, no files, "
                "no new processes")


DEFAULT_LIMITS = Limits()


def default_limits() -> Limits:
    """The limits used when none are given (tests and the bench may change
    ``popddl.sandbox.process.DEFAULT_LIMITS``)."""
    return DEFAULT_LIMITS


class SandboxStartError(RuntimeError):
    """The child could not be started or set up (an environment problem, not the program's)."""


Result = tuple  # (0, value) | (1, message, limit or None)


def _kill(proc: subprocess.Popen, jail: str, owner: int) -> None:
    if os.getpid() != owner:  # a forked copy of the parent does not own the child
        return
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5)
    for stream in (proc.stdin, proc.stdout, proc.stderr):
        if stream is not None:
            with contextlib.suppress(OSError):
                stream.close()
    shutil.rmtree(jail, ignore_errors=True)


class _Child:
    """One child process: started, set up and loaded with the program."""

    def __init__(self, code: str, builtins: list[str], limits: Limits):
        self.limits = limits
        self.jail = tempfile.mkdtemp(prefix="popddl-sandbox-")
        os.chmod(self.jail, 0o500)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-I", "-S", "-B", CHILD],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                env={}, cwd=self.jail, start_new_session=True, close_fds=True,
            )
        except OSError as exc:
            shutil.rmtree(self.jail, ignore_errors=True)
            raise SandboxStartError(f"cannot start {sys.executable}: {exc}") from None
        self._finalizer = weakref.finalize(self, _kill, self.proc, self.jail, os.getpid())
        self.fd_in = self.proc.stdin.fileno()
        self.fd_out = self.proc.stdout.fileno()
        os.set_blocking(self.fd_in, False)
        os.set_blocking(self.fd_out, False)
        self.layers: dict = {}
        self.alive = True
        deadline = time.monotonic() + limits.start_sec
        try:
            self._write(pack({"limits": {
                "cpu": limits.cpu_sec, "cpu_total": max(limits.cpu_total_sec, limits.cpu_sec),
                "memory": limits.memory_mb << 20, "call_cpu": limits.call_cpu_sec,
            }, "jail": self.jail}), deadline)
            ready = self._read(deadline)
        except _Stop as stop:
            err = self._stderr()
            self.close()
            raise SandboxStartError(f"the sandbox child did not start: {stop.result[1]}"
                                    + (f"; it said: {err}" if err else "")) from None
        if not isinstance(ready, dict) or ready.get("ready") is not True:
            self.close()
            raise SandboxStartError("the sandbox child sent no ready message")
        self.layers = ready.get("layers", {}) if isinstance(ready.get("layers"), dict) else {}
        self.load_error: Result | None = None
        try:
            loaded = self.exchange({"code": code, "builtins": list(builtins)}, lambda n: None,
                                   time.monotonic() + limits.wall_sec)
        except _Stop as stop:
            self.load_error = stop.result
            return
        if not isinstance(loaded, dict) or loaded.get("loaded") is not True:
            error = loaded.get("error") if isinstance(loaded, dict) else None
            self.load_error = _result(error) or (1, "the program did not load", "protocol")
            self.close()

    # ---------------------------------------------------------------- I/O
    def _stderr(self) -> str:
        try:
            self.proc.wait(timeout=2)
            data = self.proc.stderr.read(8192) if self.proc.stderr else b""
        except (subprocess.TimeoutExpired, OSError, ValueError):
            return ""
        lines = data.decode("utf-8", "replace").strip().splitlines()
        return lines[-1][:300] if lines else ""

    def _wait(self, sel, events, deadline: float) -> None:
        left = deadline - time.monotonic()
        if left <= 0 or not sel.select(left):
            self._die(f"wall-clock deadline of {self.limits.wall_sec:g} s per batch reached "
                      "(the process group was killed)", "wall")

    def _write(self, data: bytes, deadline: float) -> None:
        view = memoryview(data)
        with selectors.DefaultSelector() as sel:
            sel.register(self.fd_in, selectors.EVENT_WRITE)
            while view:
                self._wait(sel, selectors.EVENT_WRITE, deadline)
                try:
                    view = view[os.write(self.fd_in, view):]
                except BlockingIOError:
                    continue
                except (BrokenPipeError, OSError):
                    self._died()

    def _read_exact(self, n: int, deadline: float) -> bytes:
        chunks, need = [], n
        with selectors.DefaultSelector() as sel:
            sel.register(self.fd_out, selectors.EVENT_READ)
            while need:
                self._wait(sel, selectors.EVENT_READ, deadline)
                try:
                    chunk = os.read(self.fd_out, min(need, 1 << 20))
                except BlockingIOError:
                    continue
                if not chunk:
                    self._died()
                chunks.append(chunk)
                need -= len(chunk)
        return b"".join(chunks)

    def _read(self, deadline: float):
        (n,) = struct.unpack(">I", self._read_exact(4, deadline))
        if n > self.limits.max_reply_mb << 20:
            self._die(f"protocol: a reply of {n} bytes is over the {self.limits.max_reply_mb} "
                      "MiB limit", "protocol")
        body = self._read_exact(n, deadline)
        try:
            return json.loads(body.decode("utf-8"))
        except (ValueError, RecursionError) as exc:  # bad UTF-8 or JSON, too deep, huge ints
            self._die(f"protocol: the reply is not usable JSON ({type(exc).__name__})",
                      "protocol")

    def exchange(self, message: dict, on_need, deadline: float):
        """Send ``message``; answer the child's requests for randomness; return its reply."""
        self._write(pack(message), deadline)
        while True:
            reply = self._read(deadline)
            if isinstance(reply, dict) and "need" in reply:
                n = reply["need"]
                if not isinstance(n, int) or isinstance(n, bool) or not 0 < n <= 1 << 16:
                    self._die("protocol: a bad request for randomness", "protocol")
                self._write(pack({"pool": on_need(n)}), deadline)
                continue
            return reply

    def _died(self):
        try:
            code = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            code = None
        lim = self.limits
        if not self.layers:  # died during set-up: its stderr is still the parent's pipe
            said = self._stderr()
            self._die(f"the child exited (status {code}) during set-up"
                      + (f": {said}" if said else ""), "start")
        if code is not None and code < 0:
            sig = -code
            if sig == signal.SIGXCPU:
                self._die(f"CPU time limit reached ({lim.cpu_sec} s per batch)", "cpu")
            if sig == signal.SIGKILL:
                self._die(f"killed by SIGKILL (the CPU hard limit of {lim.cpu_total_sec} s, "
                          "or out of memory)", "cpu")
            name = signal.Signals(sig).name if sig in signal.valid_signals() else str(sig)
            self._die(f"crashed ({name})", "crash")
        self._die(f"the child exited (status {code}) in the middle of a batch", "crash")

    def _die(self, message: str, limit: str):
        self.close()
        raise _Stop((1, message, limit))

    def close(self) -> None:
        self.alive = False
        self._finalizer()


class _Stop(Exception):
    def __init__(self, result: Result):
        super().__init__(result[1])
        self.result = result


def _result(value, best: bool = False) -> Result | None:
    """A result from the child, checked for shape (its value is checked by the caller);
    ``best``: a best-of result, ``[0, tag, value]``."""
    if not isinstance(value, list) or not value or value[0] not in (0, 1):
        return None
    if value[0] == 0 and len(value) == (3 if best else 2):
        return (0, value[1:]) if best else (0, value[1])
    if value[0] == 1 and len(value) == 3 and isinstance(value[1], str) and (
            value[2] is None or value[2] in LIMIT_NAMES):
        # the text ends up on terminals and in files: no control characters from the child
        text = "".join(c if c.isprintable() else "?" for c in value[1][:500])
        return (1, text, value[2])
    return None


def _check_state(v) -> bool:
    return isinstance(v, dict) and all(isinstance(x, bool) for x in v.values())


def _check_observation(v) -> bool:
    return (isinstance(v, dict) and set(v) == {"positive", "negative"} and all(
        isinstance(v[k], list) and all(isinstance(x, str) for x in v[k]) for k in v))


def _check_reward(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_step(v) -> bool:
    return isinstance(v, list) and len(v) == 2 and _check_state(v[0]) and _check_reward(v[1])


VALUE_CHECKS = {"sample_initial_state": _check_state, "sample_next_state": _check_state,
                "sample_observation": _check_observation, "reward": _check_reward,
                "step": _check_step}


class SandboxedProgram:
    """A program in its own child interpreter.

    :meth:`call` runs a function on every ``(args, n)`` item ``n`` times and returns one
    :data:`Result` per run; :meth:`best_of` runs it at most ``n`` times per
    ``(args, want, n)`` item, stopping at a result that matches ``want``, in one batch.
    ``rng`` (a seeded :class:`numpy.random.Generator`, or ``None`` for functions without
    randomness) supplies the uniforms the program's ``rng`` consumes."""

    def __init__(self, code: str, builtins: list[str], limits: Limits | None = None):
        self.code = code
        self.builtins = list(builtins)
        self.limits = limits or default_limits()
        self.dead: Result | None = None
        self._draws = 4.0  # uniforms per call, a running estimate for the pool's size
        self._child: _Child | None = None
        self._child = _Child(self.code, self.builtins, self.limits)
        if self._child.load_error is not None:
            self.dead = self._child.load_error
            self._child.close()

    @property
    def layers(self) -> dict:
        return dict(self._child.layers) if self._child is not None else {}

    def call(self, fn: str, items: list[tuple[list, int]], rng: np.random.Generator | None
             ) -> list[Result]:
        check = _value_check(fn)
        payload = [{"args": list(args), "n": int(n)} for args, n in items if n > 0]
        calls = sum(p["n"] for p in payload)
        return self._run(fn, payload, calls, calls, rng, lambda i, r: r if check(r[1]) else None)

    def best_of(self, fn: str, jobs: list[tuple[list, dict, int]], rng, *,
                literals: bool = False) -> list[Result]:
        """One result per job: ``(0, ("match", value))``, ``(0, ("miss", closest value))``
        or the error. Every claim is checked here: a "match" must match, a "miss" must
        not, or the reply is a protocol error."""
        check = _value_check(fn)
        payload = [{"args": list(args), "want": want, "n": max(1, int(n)),
                    **({"literals": True} if literals else {})} for args, want, n in jobs]

        def verify(i, r):
            if len(r) != 2 or not isinstance(r[1], list) or len(r[1]) != 2:
                return None
            tag, value = r[1]
            if tag not in ("match", "miss") or not check(value):
                return None
            want = payload[i]["want"]
            got = _literals(value) if literals else value
            matches = all(got.get(k) == v for k, v in want.items())
            return (0, (tag, value)) if matches == (tag == "match") else None

        return self._run(fn, payload, len(payload), sum(p["n"] for p in payload), rng,
                         verify, best=True)

    def _run(self, fn, payload, n_results, est_calls, rng, verify, best=False):
        if self.dead is not None or self._child is None or not self._child.alive:
            return [self.dead or (1, "the program is stopped", None)] * n_results

        def pool_of(n):
            return encode_array("<f8", [n], rng.random(n).astype("<f8").tobytes())

        pool = None
        if rng is not None and fn != "reward":
            pool = pool_of(int(min(1 << 16, est_calls * self._draws + 16)))
        try:
            reply = self._child.exchange(
                {"op": "call", "fn": fn, "items": payload, "pool": pool},
                lambda n: pool_of(n) if rng is not None else None,
                time.monotonic() + self.limits.wall_sec)
        except _Stop as stop:
            self.dead = stop.result
            return [self.dead] * n_results
        results: list[Result] = []
        got = reply.get("results") if isinstance(reply, dict) else None
        stop = _result(reply.get("stop")) if isinstance(reply, dict) and "stop" in reply \
            else None
        bad = not isinstance(got, list) or len(got) > n_results or (
            "stop" in reply and stop is None)
        for i, raw in enumerate(got if not bad else []):
            r = _result(raw, best)
            if r is not None and r[0] == 0:
                r = verify(i, r)
            if r is None:
                bad = True
                break
            results.append(r)
        if bad:
            self._child.close()
            self.dead = (1, f"protocol: a malformed reply to a batch of {fn}", "protocol")
        elif stop:  # the child stops after a refusal: so does the program
            results.append(stop)
            self._child.close()
            self.dead = stop
        else:
            calls, draws = reply.get("calls"), reply.get("draws")
            if isinstance(calls, int) and isinstance(draws, int) and calls > 0:
                self._draws = 0.5 * self._draws + 0.5 * max(1.0, draws / calls)
            if len(results) != n_results:
                self._child.close()
                self.dead = (1, f"protocol: a short reply to a batch of {fn}", "protocol")
        if self.dead is not None:
            results = results[:n_results]
            results += [self.dead] * (n_results - len(results))
        return results

    def close(self) -> None:
        if self._child is not None:
            self._child.close()
        if self.dead is None:
            self.dead = (1, "the program was closed", None)


def _value_check(fn: str):
    if fn not in VALUE_CHECKS:
        raise ValueError(f"no program function {fn!r}")
    return VALUE_CHECKS[fn]


def _literals(obs: dict) -> dict:
    return {**{f: True for f in obs["positive"]}, **{f: False for f in obs["negative"]}}


