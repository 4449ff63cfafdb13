"""Pause the cyclic garbage collector while a loader builds many small objects.

Parsing and grounding a large model (RockSample(15,15): about 200,000 AST nodes) create
objects far faster than they die, and each young-generation collection then scans a
growing heap: the collector took about half of the parse time there. None of these
passes builds reference cycles worth collecting, so the collector is paused for their
duration and restored (if it was enabled) afterwards; reference counting frees memory
as usual meanwhile.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager


@contextmanager
def gc_paused():
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
