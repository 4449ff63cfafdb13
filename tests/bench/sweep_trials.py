"""Toy trials for the executor and sweep tests: the Tiger closed loop (toy_trials), plus
a trial that kills its own worker process once, one that raises, and a run log."""

import os
import signal
import time
from pathlib import Path

import toy_trials

RUNLOG = "POPDDL_TEST_RUNLOG"  # a file each trial appends "task method trial seed K" to
SLOW = "POPDDL_TEST_SLOW"  # seconds each trial sleeps first


def _log(job):
    path = os.environ.get(RUNLOG)
    if path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(f"{ident(job)}\n")


def ident(job) -> str:
    return f"{job.task.id} {job.method.id} {job.trial} {job.world_seed} {job.settings['K']}"


def logged_trial(job, artifacts):
    if os.environ.get(SLOW):
        time.sleep(float(os.environ[SLOW]))
    result = toy_trials.tiger_trial(job, artifacts)
    _log(job)
    return result


def killer_trial(job, artifacts):
    """Trial 1 of the oracle's K=50 push_box cells kills its worker process the first time it
    runs (a marker file in ``artifacts["markers"]`` remembers), then succeeds when retried."""
    if (job.trial, job.method.id, job.task.id, job.settings["K"]) == (1, "oracle", "push_box",
                                                                       50):
        marker = Path(artifacts["markers"]) / ident(job).replace(" ", "-")
        if not marker.exists():
            marker.write_text("killed")
            os.kill(os.getpid(), signal.SIGKILL)
    return logged_trial(job, artifacts)


def raising_trial(job, artifacts):
    if job.trial == 0 and job.task.id == "push_box":
        raise RuntimeError("the gripper driver fell over")
    return logged_trial(job, artifacts)


def marker_prepare(markers):
    def prepare(config, out, methods):
        return {"markers": str(markers)}

    return prepare
