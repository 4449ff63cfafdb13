"""The sandbox's child side: the bootstrap a fresh interpreter runs before a program.

This file is run as a script by ``python -I -S -B child.py`` (isolated mode, no ``site``,
so nothing outside the standard library is importable) and is also imported by the parent
for the frame format. It must therefore depend on the standard library only, and it never
imports numpy: numpy's C internals (``__array_interface__`` pointers, ``ctypeslib``) would
hand a program that escapes the restricted namespace raw memory access.

Order of events in the child (see ``docs/llm.md``, "Sandbox"):

1. read the setup message (limits, the throwaway directory);
2. leave the network: ``unshare(CLONE_NEWNET)`` as root, else
   ``unshare(CLONE_NEWUSER | CLONE_NEWNET)`` where unprivileged user namespaces exist;
3. ``chroot`` into the empty throwaway directory (when step 2 gave the privilege), drop to
   uid/gid 65534 when root, drop all capabilities, set no-new-privileges and non-dumpable;
4. resource limits: CPU seconds, address space, file size 0, no new files or descriptors
   beyond stdin/stdout/stderr, no new processes or threads, no core files;
5. install the PEP 578 audit hook: from then on every audited operation is refused except
   running the program's own code object and the bootstrap's per-request CPU limit;
6. only then read the program text, run it in a namespace with a small set of builtins,
   and answer batched calls over stdin/stdout.

Frames are a 4-byte big-endian length and a UTF-8 JSON document. Numeric arrays travel as
``{"$nd": [dtype, shape, base64 bytes]}`` (float64, int64, uint8, bool only): never pickle.
"""

from __future__ import annotations

import binascii
import os
import sys

MAX_FRAME = 1 << 30  # the parent enforces its own, smaller, cap on what it reads
FILENAME = "<pomdp-program>"
NOBODY = 65534
CLONE_NEWUSER = 0x10000000
CLONE_NEWNET = 0x40000000

CodeType = type(compile("", FILENAME, "exec"))
_TYPECODES = {"<f8": "d", "<i8": "q", "|u1": "B", "|b1": "?"}


# ---------------------------------------------------------------------------- frames


def _json_codec():
    """``dumps`` and ``loads`` from the C accelerator ``_json`` alone: the ``json`` package
    imports ``re``, which costs a child more start-up time than all the rest. Checked on
    a sample; any difference (another CPython) falls back to ``json``."""
    try:
        import _json

        class Context:
            strict = True
            object_hook = object_pairs_hook = None
            parse_float, parse_int, parse_constant = float, int, float

        def refuse(value):
            raise TypeError(f"{type(value).__name__} is not JSON")

        scan = _json.make_scanner(Context())
        encode = _json.make_encoder(None, refuse, _json.encode_basestring, None, ":", ",",
                                    False, False, True)

        def dumps(value) -> str:
            return "".join(encode(value, 0))

        def loads(text: str):
            try:
                value, end = scan(text, 0)
            except StopIteration:
                raise ValueError("not a JSON document") from None
            if end != len(text):
                raise ValueError("text after the JSON document")
            return value

        sample = {"a": [1, -2.5, True, False, None, 'q"\\\n\u00e9', {"$nd": []}], "b": {}}
        if loads(dumps(sample)) != sample or dumps([1.0, "x"]) != '[1.0,"x"]':
            raise ValueError("unexpected _json behaviour")
        return dumps, loads
    except Exception:
        import json

        return (lambda v: json.dumps(v, separators=(",", ":"), ensure_ascii=False)), json.loads


dumps, loads = _json_codec()


def encode_array(dtype: str, shape: list[int], data: bytes) -> dict:
    return {"$nd": [dtype, list(shape), binascii.b2a_base64(data, newline=False).decode()]}


def decode_array(value):
    """``{"$nd": ...}`` to a flat read-only memoryview (``array.array`` creation is an
    audited event, which the child refuses once it is locked)."""
    dtype, shape, data = value["$nd"]
    out = memoryview(binascii.a2b_base64(data)).cast(_TYPECODES[dtype])
    n = 1
    for d in shape:
        n *= int(d)
    if len(out) != n:
        raise ValueError("array data does not match its shape")
    return out


def pack(message) -> bytes:
    body = dumps(message).encode("utf-8")
    return len(body).to_bytes(4, "big") + body


def _read_exact(fd: int, n: int) -> bytes:
    chunks = []
    while n:
        chunk = os.read(fd, min(n, 1 << 20))
        if not chunk:
            raise EOFError("the parent closed the pipe")
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def read_frame(fd: int = 0):
    n = int.from_bytes(_read_exact(fd, 4), "big")
    if n > MAX_FRAME:
        raise ValueError("frame too large")
    return loads(_read_exact(fd, n).decode("utf-8"))


def write_frame(message, fd: int = 1) -> None:
    data = memoryview(pack(message))
    while data:
        data = data[os.write(fd, data):]


# ---------------------------------------------------------------------------- setup


def _libc():
    import ctypes

    return ctypes, ctypes.CDLL(None, use_errno=True)


def _leave_network(layers: dict) -> None:
    """A new network namespace (only a loopback device, down): no route anywhere."""
    try:
        ctypes, libc = _libc()
    except (ImportError, OSError, AttributeError) as exc:
        layers["netns"] = f"unavailable (no ctypes: {exc})"
        return
    unshare = getattr(libc, "unshare", None)
    if unshare is None:
        layers["netns"] = "unavailable (no unshare on this OS)"
        return
    if os.geteuid() == 0 and unshare(CLONE_NEWNET) == 0:
        layers["netns"] = "yes"
        return
    if unshare(CLONE_NEWUSER | CLONE_NEWNET) == 0:
        layers["netns"] = "yes (in a user namespace)"
        layers["userns"] = True
        return
    layers["netns"] = f"unavailable ({os.strerror(ctypes.get_errno())})"


def _jail_and_drop(jail: str, layers: dict) -> None:
    """chroot into the empty directory, lose root and every capability."""
    root = os.geteuid() == 0 and not layers.get("userns")
    try:
        os.chroot(jail)
        os.chdir("/")
        layers["chroot"] = "yes"
    except OSError as exc:
        os.chdir(jail)
        layers["chroot"] = f"no ({exc.strerror}); cwd is the throwaway directory"
    if root:
        os.setgroups([])
        os.setgid(NOBODY)
        os.setuid(NOBODY)
    layers["uid"] = os.getuid()
    try:
        ctypes, libc = _libc()

        # struct __user_cap_header_struct {version, pid} and two zeroed data structs
        header = (ctypes.c_uint32 * 2)(0x20080522, 0)
        data = (ctypes.c_uint32 * 6)()
        layers["capabilities"] = "none" if libc.capset(header, data) == 0 else "unchanged"
        libc.prctl(38, 1, 0, 0, 0)  # PR_SET_NO_NEW_PRIVS
        libc.prctl(4, 0, 0, 0, 0)  # PR_SET_DUMPABLE 0: no ptrace, no /proc/<pid> peeking
    except (ImportError, OSError, AttributeError):
        layers["capabilities"] = "unchanged (no capset/prctl)"
    for name in [m for m in sys.modules if m == "_ctypes" or m.split(".")[0] == "ctypes"]:
        del sys.modules[name]  # ctypes cannot be reached by name after this


def _limits(limits: dict, layers: dict, keep: int) -> None:
    import resource

    os.closerange(3, keep)
    os.closerange(keep + 1, 1 << 16)
    set_ = resource.setrlimit
    set_(resource.RLIMIT_CORE, (0, 0))
    set_(resource.RLIMIT_FSIZE, (0, 0))
    set_(resource.RLIMIT_NOFILE, (3, 3))  # stdin, stdout, stderr: nothing new
    try:  # (the others must hold: a failure there stops the set-up, M074)
        set_(resource.RLIMIT_AS, (limits["memory"], limits["memory"]))
        layers["memory"] = f"{limits['memory'] >> 20} MiB"
    except (ValueError, OSError) as exc:
        layers["memory"] = f"unset ({exc})"
    set_(resource.RLIMIT_CPU, (limits["cpu"], limits["cpu_total"]))
    try:
        set_(resource.RLIMIT_NPROC, (0, 0))
        layers["nproc"] = "0" if os.getuid() != 0 else "0 (not enforced for root)"
    except (ValueError, OSError) as exc:
        layers["nproc"] = f"unset ({exc})"


def _describe(value) -> str:
    """An audit argument in words, without running any of its methods."""
    if isinstance(value, (str, bytes, int, float)) and not isinstance(value, bool):
        text = repr(value)
        return text if len(text) <= 80 else text[:77] + "..."
    return type(value).__name__


class Refused(Exception):
    """Raised by the audit hook; recorded too, so catching it does not help."""


class CallBudget(BaseException):
    """More CPU than the budget in one call (``except Exception`` does not catch it)."""


def _make_hook(cpu_hard: int, rlimit_cpu: int, refused: list):
    ok_exec = FILENAME
    compile_once = [True]  # the program text's own compile; nothing compiles after it

    def hook(event, args):
        if event == "compile" and compile_once and len(args) > 1 and args[1] == ok_exec:
            compile_once.pop()
            return
        if event == "exec":
            code = args[0] if args else None
            if type(code) is CodeType and code.co_filename == ok_exec:
                return
        elif event == "resource.setrlimit" and (
                len(args) == 2 and args[0] == rlimit_cpu and isinstance(args[1], tuple)
                and len(args[1]) == 2 and args[1][1] == cpu_hard and args[1][0] <= cpu_hard):
            return
        what = event if not args else f"{event}({_describe(args[0])})"
        if len(refused) < 8:
            refused.append(what)
        raise Refused(f"refused by the sandbox: {what}")

    return hook


# ---------------------------------------------------------------------------- the program


class Rng:
    """The program's randomness: uniforms drawn by the parent from its seeded numpy
    Generator, consumed in order (``random``, ``integers``, ``choice``)."""

    __slots__ = ("_pool", "_pos", "_refill", "_used")

    def __init__(self, pool, refill):
        self._pool = pool
        self._pos = 0
        self._refill = refill
        self._used = 0

    def random(self) -> float:
        if self._pos >= len(self._pool):
            self._pool = self._refill()
            self._pos = 0
        u = self._pool[self._pos]
        self._pos += 1
        self._used += 1
        return u

    def integers(self, low, high=None) -> int:
        low = int(low)
        if high is None:
            low, high = 0, low
        high = int(high)
        if high <= low:
            raise ValueError("high <= low")
        return min(high - 1, low + int(self.random() * (high - low)))

    def choice(self, items):
        items = list(items)
        if not items:
            raise ValueError("choice from an empty sequence")
        return items[self.integers(len(items))]


def _short(exc: BaseException) -> str:
    try:
        text = f"{type(exc).__name__}: {exc}"
    except Exception:
        text = type(exc).__name__
    return text if len(text) <= 400 else text[:397] + "..."


def _state(value, where):
    if not isinstance(value, dict):
        raise TypeError(f"{where} must return a dict of facts, not {type(value).__name__}")
    return {str(k): bool(v) for k, v in value.items()}


def _observation(value, where):
    if not isinstance(value, dict) or not all(
            isinstance(value.get(k, []), (list, tuple, set)) for k in ("positive", "negative")):
        raise TypeError("sample_observation must return {'positive': [...], 'negative': [...]}")
    return {"positive": [str(x) for x in value.get("positive", [])],
            "negative": [str(x) for x in value.get("negative", [])]}


def _reward(value, where):
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"reward must return a number, not {_short_repr(value)}") from None


def _short_repr(value) -> str:
    try:
        text = repr(value)
    except Exception:
        text = type(value).__name__
    return text if len(text) <= 80 else text[:77] + "..."


CHECKS = {"sample_initial_state": _state, "sample_next_state": _state,
          "sample_observation": _observation, "reward": _reward}
NEEDS_RNG = {"sample_initial_state", "sample_next_state", "sample_observation", "step"}
PROGRAM_FUNCTIONS = tuple(CHECKS)
# "step": a transition and its reward in one call (the planner's lookahead), one round
# trip and one copy of the states fewer than two batches
CHECKS["step"] = lambda value, where: list(value)


def _copy(value):
    """A fresh shallow copy of an argument for each call (a program may change it)."""
    return dict(value) if isinstance(value, dict) else value


def main() -> None:
    import _signal as signal  # (the signal module would import enum)
    import builtins
    import math
    import resource

    setup = read_frame()
    limits = setup["limits"]
    layers: dict = {}
    _leave_network(layers)
    devnull = os.open(os.devnull, os.O_WRONLY)
    _jail_and_drop(setup["jail"], layers)
    _limits(limits, layers, devnull)
    call_sec = float(limits["call_cpu"])
    namespace: dict = {}
    refused: list = []
    cpu_hard = int(limits["cpu_total"])
    cpu_step = int(limits["cpu"])
    getrusage, setrlimit = resource.getrusage, resource.setrlimit
    RLIMIT_CPU, RUSAGE_SELF = resource.RLIMIT_CPU, resource.RUSAGE_SELF
    # the per-call budget: a CPU-time timer whose handler interrupts Python code (a loop in
    # one C call is left to the per-batch RLIMIT_CPU); it keeps firing every 50 ms, so a
    # program that swallows the first interruption meets the next one
    in_call = [False]

    def on_timer(signum, frame):
        if in_call[0]:
            raise CallBudget()

    signal.signal(signal.SIGPROF, on_timer)
    signal.signal(signal.SIGXCPU, signal.SIG_DFL)
    setitimer, ITIMER_PROF = signal.setitimer, signal.ITIMER_PROF
    for name in ("signal", "_signal", "resource"):  # not importable by name from here on
        sys.modules.pop(name, None)
    sys.addaudithook(_make_hook(cpu_hard, RLIMIT_CPU, refused))
    os.dup2(devnull, 2)  # set-up failures went to the parent; the program writes nowhere
    os.close(devnull)
    write_frame({"ready": True, "layers": layers})

    def cpu_budget() -> None:
        used = getrusage(RUSAGE_SELF)
        soft = min(cpu_hard, math.ceil(used.ru_utime + used.ru_stime) + cpu_step)
        setrlimit(RLIMIT_CPU, (soft, cpu_hard))

    def run(thunk):
        """(0, value) or (1, message, limit); ``limit`` names what stopped the call."""
        try:
            in_call[0] = True
            setitimer(ITIMER_PROF, call_sec, 0.05)
            value = thunk()
            in_call[0] = False
            return (0, value)
        except CallBudget:
            return (1, f"more than {call_sec:g} s of CPU in one call (an endless loop?)",
                    "call")
        except MemoryError:
            return (1, f"memory limit reached ({limits['memory'] >> 20} MiB of address "
                    "space): MemoryError", "memory")
        except RecursionError as exc:
            return (1, f"recursion limit reached: {_short(exc)}", "recursion")
        except RuntimeError as exc:
            if "can't start new thread" in str(exc):
                return (1, "no new processes or threads (RLIMIT_NPROC is 0): "
                        f"{_short(exc)}", "processes")
            return (1, _short(exc), None)
        except BaseException as exc:  # the model's code failing is a finding, not a crash
            return (1, _short(exc), None)
        finally:
            in_call[0] = False
            setitimer(ITIMER_PROF, 0, 0)

    def fatal_after(result):
        if refused:
            return (1, f"refused by the sandbox: {refused[0]}", "refused")
        return None

    # ------------------------------------------------------------------ load
    load = read_frame()
    safe = {name: getattr(builtins, name) for name in load["builtins"] if hasattr(builtins, name)}
    namespace["__builtins__"] = safe
    try:
        code = compile(load["code"], FILENAME, "exec")  # the one compile the hook allows
    except (SyntaxError, ValueError) as exc:
        write_frame({"loaded": False, "error": [1, _short(exc), None]})
        return
    cpu_budget()
    result = run(lambda: exec(code, namespace))
    stop = fatal_after(result)
    if stop or result[0]:
        write_frame({"loaded": False, "error": list(stop or result)})
        return
    missing = [f for f in PROGRAM_FUNCTIONS if not callable(namespace.get(f))]
    if missing:
        write_frame({"loaded": False, "error": [1, f"function {missing[0]} is missing", None]})
        return
    functions = {f: namespace[f] for f in PROGRAM_FUNCTIONS}
    move, gain = functions["sample_next_state"], functions["reward"]

    def step(state, action, rng):
        nxt = _state(move(dict(state), dict(action), rng), "sample_next_state")
        return nxt, _reward(gain(dict(state), dict(action), dict(nxt)), "reward")

    functions["step"] = step
    write_frame({"loaded": True})

    # ------------------------------------------------------------------ calls
    while True:
        request = read_frame()
        if request.get("op") != "call":
            return
        cpu_budget()
        reply = _serve_call(request, functions, run, fatal_after)
        write_frame(reply)
        if "stop" in reply:
            return


def _literals(obs: dict) -> dict:
    return {**{f: True for f in obs["positive"]}, **{f: False for f in obs["negative"]}}


def _misses(want: dict, got: dict) -> int:
    return sum(1 for k, v in want.items() if got.get(k) != v)


def _serve_call(request: dict, functions: dict, run, fatal_after) -> dict:
    """Plain items ``{"args", "n"}`` give ``n`` results each. Items with a ``want`` run
    at most ``n`` times, stopping at the first result that matches it (``literals``: an
    observation compared as fact -> bool), and give one result: ``[0, "match", value]``,
    ``[0, "miss", the closest value]`` or the error. The parent checks every claim."""
    name = request["fn"]
    fn, check = functions[name], CHECKS[name]
    chunk = [64]

    def refill():
        write_frame({"need": chunk[0]})
        reply = read_frame()
        chunk[0] = min(chunk[0] * 2, 1 << 16)
        pool = decode_array(reply["pool"]) if reply.get("pool") is not None else ()
        if not len(pool):
            raise ValueError("no randomness available for this call")
        return pool

    pool = decode_array(request["pool"]) if request.get("pool") else ()
    rng = Rng(pool, refill) if name in NEEDS_RNG else None
    results, calls = [], 0

    def reply(stop=None):
        out = {"results": results, "calls": calls, "draws": rng._used if rng else 0}
        if stop:
            out["stop"] = list(stop)
        return out

    for item in request["items"]:
        args, want = item["args"], item.get("want")
        best, best_misses = None, None
        for _ in range(int(item.get("n", 1))):
            call_args = [_copy(a) for a in args] + ([rng] if rng is not None else [])
            result = run(lambda a=call_args: check(fn(*a), name))
            calls += 1
            stop = fatal_after(result)
            if stop:
                return reply(stop)
            if want is None:
                results.append(result)
                continue
            if result[0]:
                best = result
                break
            value = result[1]
            misses = _misses(want, _literals(value) if item.get("literals") else value)
            if misses == 0:
                best = (0, "match", value)
                break
            if best_misses is None or misses < best_misses:
                best, best_misses = (0, "miss", value), misses
        if want is not None:
            results.append(best)
    return reply()


if __name__ == "__main__":
    try:  # noqa: SIM105 - contextlib would cost start-up time
        main()
    except EOFError:
        pass
