"""Worker processes that die with their parent, even when the parent is SIGKILLed.

A killed parent cannot clean up, so each worker arranges its own end, twice over:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (through ``ctypes``): the kernel kills the
  worker the moment its parent dies;
* everywhere, a daemon thread that checks every half second whether the worker's parent is
  still the process that started it, and leaves (``os._exit``) when it is not (an orphan
  is re-parented to init or a subreaper).

:func:`worker_initializer` installs both; pass it as a process pool's ``initializer`` with
the parent's pid (``os.getpid()`` taken in the parent).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1


def _set_pdeathsig() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int, period: float) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(period)


def worker_initializer(parent: int, period: float = 0.5) -> None:
    """Make this (worker) process end when ``parent`` ends."""
    _set_pdeathsig()
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    threading.Thread(target=_watch, args=(parent, period), daemon=True,
                     name="popddl-parent-watchdog").start()
