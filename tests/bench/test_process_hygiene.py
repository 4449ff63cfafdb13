"""A SIGKILLed bench leaves no worker behind."""

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

SCRIPT = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {tests!r})
    import toy_trials
    from popddl.bench import episode
    from popddl.cli import main

    def slow_trial(job, artifacts):
        time.sleep(0.3)
        return toy_trials.tiger_trial(job, artifacts)

    episode.prepare = toy_trials.no_prepare
    episode.run_trial = slow_trial
    sys.exit(main(["bench", "--tasks", "push_box", "--methods", "po-pddl", "--trials", "200",
                   "--workers", "2", "--no-figure", "--out", {out!r}]))
    """
)


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out |= {int(c) for c in (task / "children").read_text().split()}
    return out


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status  # a zombie has already died


def test_sigkill_of_a_bench_kills_its_workers(tmp_path):
    tests = str(Path(__file__).parent)
    script = SCRIPT.format(tests=tests, out=str(tmp_path / "out"))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(workers) < 2:
            workers = _children(proc.pid)
            time.sleep(0.1)
        assert len(workers) >= 2, "the bench did not start its 2 workers"
        time.sleep(0.5)  # the workers are running trials
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.1)
        survivors = [w for w in workers if _alive(w)]
        assert not survivors, f"workers {survivors} outlived the SIGKILLed bench"
    finally:
        if proc.poll() is None:
            proc.kill()
        for w in workers:  # never leave a worker behind, even when the test fails
            if _alive(w):
                with contextlib.suppress(OSError):
                    os.kill(w, signal.SIGKILL)
