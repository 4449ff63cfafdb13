"""Where a result came from: versions, commit, machine and its load (``results.json``).

Everything here describes the run, not its outcome: two runs of the same configuration and
seed give the same results and differ only in this block and in the measured-time fields
(:data:`popddl.bench.results.MEASURED_FIELDS`). Nothing here may fail a bench: a missing
``git``, a package installed from a wheel, or a platform without ``/proc/cpuinfo`` give
``None`` for that entry.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from pathlib import Path


def _version() -> str | None:
    try:
        from importlib.metadata import version

        return version("popddl")
    except Exception:
        return getattr(sys.modules.get("popddl"), "__version__", None)


def _git(*args: str) -> str | None:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), *args],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_commit() -> dict:
    """The source checkout's commit and whether it had uncommitted changes (else Nones)."""
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (OSError, AttributeError):
        return None


def provenance() -> dict:
    """The run's provenance, taken at its start."""
    import numpy

    versions = {"popddl": _version(), "python": platform.python_version(),
                "numpy": numpy.__version__}
    try:
        import numba

        versions["numba"] = numba.__version__
    except ImportError:
        versions["numba"] = None
    return {
        "versions": versions,
        "git": git_commit(),
        "machine": {
            "cpu_model": cpu_model(),
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
        },
        "load_average_start": _load(),
        "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "argv": list(sys.argv),
    }


def finish(info: dict, wall_seconds: float) -> dict:
    """``info`` with the run's wall time and the load at its end."""
    return {**info, "wall_seconds": round(wall_seconds, 3), "load_average_end": _load()}
