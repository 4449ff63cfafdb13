"""Shared option types and decorators: one vocabulary and one validation for every command.

Every numeric option is checked when the command line is parsed, so a bad value is a usage
error (exit 2) naming the option, never a hang or a traceback later: floats must be finite
(click's ``FloatRange`` lets ``nan`` through, since every comparison with it is false) and in
range; integers are bounded above as well as below, so ``--episodes 1e30``-like values do not
overflow a C integer deep inside numpy.

Names (agreed for all commands, see docs/cli.md): ``--dialect auto|po-pddl|ppddl`` (``popddl``
is a hidden alias of ``po-pddl``); DESPOT ``-K/--scenarios``, ``-D/--depth``,
``--rollout-depth``, ``--lambda`` (DESPOT's regularization only), ``--xi``; ``--seed`` a
non-negative integer; ``--workers`` at least 1.
"""

from __future__ import annotations

import math

import click

# Upper bounds: generous for any real use, small enough for numpy's int64 and for memory.
MAX_SEED = 2**63 - 1
MAX_COUNT = 10_000_000  # episodes, trials, steps
MAX_PARTICLES = 10_000_000
MAX_SCENARIOS = 1_000_000
MAX_DEPTH = 100_000
MAX_WORKERS = 1024
MAX_MAGNITUDE = 1e9  # rewards, bounds and constants: beyond this a value is a typo

DIALECTS = ("auto", "po-pddl", "ppddl")
DIALECT_ALIASES = {"popddl": "po-pddl", "po_pddl": "po-pddl"}


class FiniteFloat(click.FloatRange):
    """A finite float, optionally within ``[lo, hi]`` (``lo_open``/``hi_open`` exclude the
    ends). ``click.FloatRange`` alone accepts ``nan`` (it compares false with both ends)."""

    name = "float"

    def __init__(self, lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False, hi_open: bool = False):
        super().__init__(min=lo, max=hi, min_open=lo_open, max_open=hi_open)

    def convert(self, value, param, ctx):
        x = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(x):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return super().convert(x, param, ctx)


def count(lo: int = 1, hi: int = MAX_COUNT) -> click.IntRange:
    """An integer in ``[lo, hi]``: click parses arbitrary-size ints, the bound keeps it sane."""
    return click.IntRange(lo, hi)


class DialectChoice(click.Choice):
    """``auto|po-pddl|ppddl``; ``popddl`` is accepted (and not listed) as ``po-pddl``."""

    def __init__(self):
        super().__init__(list(DIALECTS), case_sensitive=False)

    def convert(self, value, param, ctx):
        text = str(value).strip().lower()
        if text in DIALECT_ALIASES:
            return DIALECT_ALIASES[text]
        return super().convert(text, param, ctx)


PROBABILITY = FiniteFloat(0.0, 1.0)
DISCOUNT = FiniteFloat(0.0, 1.0, lo_open=True)
SEED = click.IntRange(0, MAX_SEED)


def dialect_option(f):
    return click.option(
        "--dialect", type=DialectChoice(), default="auto", show_default=True,
        help="How to read the files: auto (by clear signs, see docs/language.md), po-pddl "
             "or ppddl.")(f)


def seed_option(help: str = "Seed of every random draw (a non-negative integer).",
                default: int = 0):
    return click.option("--seed", type=SEED, default=default, show_default=True, help=help)


def json_option(help: str = "Print one JSON object instead of text."):
    return click.option("--json", "as_json", is_flag=True, help=help)


def despot_options(*, K: int = 500, D: int = 50, rollout_depth: int | None = None,
                   lambda_: float | None = None, xi: float | None = None):
    """``-K/--scenarios`` and ``-D/--depth`` (and, when given defaults, ``--rollout-depth``,
    ``--lambda`` and ``--xi``), the names of every command that runs DESPOT."""

    def decorate(f):
        opts = []
        opts.append(click.option(
            "-K", "--scenarios", "K", type=count(1, MAX_SCENARIOS), default=K, show_default=True,
            help="DESPOT: sampled scenarios K."))
        opts.append(click.option(
            "-D", "--depth", "D", type=count(1, MAX_DEPTH), default=D, show_default=True,
            help="DESPOT search depth D (POMCP: simulation depth)."))
        if rollout_depth is not None:
            opts.append(click.option(
                "--rollout-depth", type=count(0, MAX_DEPTH), default=rollout_depth,
                show_default=True, help="Steps of the default policy at a new leaf."))
        if lambda_ is not None:
            opts.append(click.option(
                "--lambda", "lambda_", type=FiniteFloat(0.0, MAX_MAGNITUDE), default=lambda_,
                show_default=True, help="DESPOT regularization λ (penalty per tree node)."))
        if xi is not None:
            opts.append(click.option(
                "--xi", type=FiniteFloat(0.0, 1.0, lo_open=True), default=xi, show_default=True,
                help="DESPOT ξ: a trial stops where the gap is below ξ times the root's."))
        for opt in reversed(opts):
            f = opt(f)
        return f

    return decorate


def particles_option(default: int = 2000):
    return click.option(
        "--particles", type=count(1, MAX_PARTICLES), default=default, show_default=True,
        help="Particles of the particle belief (at least 1).")


def show_states_option(f):
    return click.option(
        "--show-states", type=count(0, 1000), default=0, show_default=True,
        help="Also print the N most probable full states of the belief.")(f)
