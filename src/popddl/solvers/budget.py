"""Search budgets per decision: one meaning on every command (``--budget``).

``trials:N``  N DESPOT trials, or N POMCP simulations, per decision. The search is then a
              function of the seed alone: the same on any machine, under any load, with any
              number of workers. The bench's default.
``time:S``    S seconds of wall-clock time per decision (a robot's budget). The search checks
              the clock between trials, so a decision takes a little longer than S, and how
              many trials fit depends on the machine and its load.
``cpu:S``     S seconds of this process's CPU time per decision (``time.process_time``):
              steadier than wall time on a shared machine (time the process waits for a core
              is not counted), still machine dependent.

A search also stops early when the root's bounds meet (DESPOT's gap below epsilon).
The planners read a budget through three config fields, ``trials``, ``time_per_move`` and
``clock`` (``"wall"`` or ``"cpu"``); :meth:`Budget.solver_fields` gives them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from popddl.diagnostics import Diagnostic, PopddlError

KINDS = ("trials", "time", "cpu")
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


@dataclass(frozen=True)
class Budget:
    """``kind`` one of :data:`KINDS`; ``amount`` trials (an int) or seconds."""

    kind: str
    amount: float

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"budget kind must be one of {', '.join(KINDS)}, not {self.kind!r}")

    @property
    def is_work(self) -> bool:
        """True for a trial budget: the search does not depend on the machine."""
        return self.kind == "trials"

    def solver_fields(self) -> dict:
        """``trials``, ``time_per_move`` and ``clock`` for DespotConfig / PomcpConfig."""
        if self.kind == "trials":
            return {"trials": int(self.amount), "time_per_move": None, "clock": "wall"}
        return {
            "trials": None,
            "time_per_move": float(self.amount),
            "clock": "cpu" if self.kind == "cpu" else "wall",
        }

    def __str__(self) -> str:
        if self.kind == "trials":
            return f"trials:{int(self.amount)}"
        return f"{self.kind}:{self.amount:g}"

    def to_json(self) -> dict:
        return {"kind": self.kind, "amount": self.amount, "text": str(self)}


def clock(name: str):
    """The clock a time budget is measured on: ``"wall"`` or ``"cpu"``."""
    try:
        return CLOCKS[name]
    except KeyError:
        raise ValueError(f"clock must be 'wall' or 'cpu', not {name!r}") from None


def _bad(text: str, why: str, where: str) -> PopddlError:
    return PopddlError(
        Diagnostic(
            "error",
            "U010",
            f"invalid search budget {text!r}: {why}",
            file=where or None,
            expected="trials:N (N >= 1 an integer), time:S or cpu:S (S > 0 seconds)",
            found=text,
        )
    )


# Beyond these a budget is a typo, and it would make one decision run for days.
MAX_TRIALS = 100_000_000
MAX_SECONDS = 86_400.0


def parse_budget(text: str, where: str = "--budget") -> Budget:
    """``"trials:200"`` -> ``Budget("trials", 200)``; a bad text is a located error
    (``where`` names the option or file it came from)."""
    raw = str(text).strip()
    kind, sep, amount = raw.partition(":")
    kind = kind.strip().lower()
    if not sep:
        raise _bad(raw, "no ':' between the kind and the amount", where)
    if kind not in KINDS:
        raise _bad(raw, f"unknown kind {kind!r} (one of {', '.join(KINDS)})", where)
    amount = amount.strip()
    if kind == "trials":
        try:
            n = int(amount)
        except ValueError:
            raise _bad(raw, f"{amount!r} is not a whole number of trials", where) from None
        if n < 1:
            raise _bad(raw, "at least one trial per decision is needed", where)
        if n > MAX_TRIALS:
            raise _bad(raw, f"more than {MAX_TRIALS:,} trials per decision", where)
        return Budget("trials", n)
    try:
        s = float(amount)
    except ValueError:
        raise _bad(raw, f"{amount!r} is not a number of seconds", where) from None
    if not math.isfinite(s) or s <= 0:
        raise _bad(raw, "the seconds must be a positive finite number", where)
    if s > MAX_SECONDS:
        raise _bad(raw, f"more than {MAX_SECONDS:g} seconds (a day) per decision", where)
    return Budget(kind, s)


def from_legacy(time_per_move: float | None, trials: int | None) -> Budget | None:
    """The budget the deprecated ``--time-per-move S`` / ``--trials N`` options meant."""
    if trials is not None:
        return Budget("trials", int(trials))
    if time_per_move is not None:
        return Budget("time", float(time_per_move))
    return None


def click_type():
    """A click parameter type for ``--budget`` (a bad value is a usage error, exit 2)."""
    import click

    class BudgetType(click.ParamType):
        name = "budget"

        def convert(self, value, param, ctx):
            if isinstance(value, Budget):
                return value
            try:
                return parse_budget(value, "--budget")
            except PopddlError as exc:
                d = exc.diagnostics[0]
                self.fail(f"{d.message}; expected {d.expected}", param, ctx)

    return BudgetType()
