"""A learn run that is interrupted leaves a folder that says it is incomplete.

``run-status.json`` is written ``complete: false`` before a run touches the folder (and the
previous run's domain, prior and report are removed), ``complete: true`` as the run's last
write. A rerun killed half-way therefore never reads as one complete run.
"""

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from popddl.learn.artifacts import RUN_STATUS, run_complete
from popddl.learn.pipeline import learn

SLOW_RERUN = textwrap.dedent(
    """
    import sys, time
    import popddl.learn.pipeline as p
    original = p.save_stage

    def slow(run_dir, name, artifact):
        out = original(run_dir, name, artifact)
        time.sleep(2.0)  # time for the test to kill the run between two stages
        return out

    p.save_stage = slow
    p.learn({data!r}, {out!r})
    """
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from popddl.tabletop.demos import generate_dataset

    root = tmp_path_factory.mktemp("demos") / "demos"
    generate_dataset(root, seed=0, workers=1)
    return root


def test_a_finished_run_says_it_is_complete(dataset, tmp_path):
    out = tmp_path / "run"
    learn(dataset, out)
    assert run_complete(out) is True
    status = json.loads((out / RUN_STATUS).read_text())
    assert "domain.pddl" in status["outputs"] and "report.json" in status["outputs"]


def test_a_killed_rerun_is_recognisably_incomplete(dataset, tmp_path):
    out = tmp_path / "run"
    learn(dataset, out)
    assert (out / "report.json").is_file()
    script = SLOW_RERUN.format(data=str(dataset), out=str(out))
    proc = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and run_complete(out) is not False:
            time.sleep(0.05)
        assert run_complete(out) is False, "the rerun never marked the folder incomplete"
        time.sleep(0.5)  # inside the first stage's pause: new stages next to old ones
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert run_complete(out) is False
    # the earlier run's outputs are gone: nothing reads as a finished run
    assert not (out / "report.json").exists() and not (out / "domain.pddl").exists()
    # a rerun to the end makes it one complete run again
    learn(dataset, out)
    assert run_complete(out) is True and (out / "report.json").is_file()


def test_a_folder_with_only_an_interrupted_status_can_be_rerun(dataset, tmp_path):
    from popddl.learn.artifacts import mark_incomplete

    out = tmp_path / "run"
    mark_incomplete(out)  # killed before writing any stage
    learn(dataset, out)
    assert run_complete(out) is True
    assert Path(out / "domain.pddl").is_file()
