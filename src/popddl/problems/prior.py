"""The learner's empirical prior over hidden initial facts.

Two JSON forms are read (``--prior PRIOR.json``):

* ``{"initial_states": [{"in(blue_block,green_drawer)": 1, ...}, ...]}``: the reconstructed
  initial states of the demonstrations (values 1, 0 or null). The empirical probability of
  an assignment to a group of hidden facts is its frequency among the states that know every
  fact of the group.
* ``{"facts": {"has_dark_liquid(pink_cup)": 0.5, ...}}``: marginal probabilities only. An
  exactly-one group then gets its members' marginals, normalized; an independent fact its
  marginal.

Both may be present (states win where they know the group). An optional
``"hidden_predicates"`` list (what ``popddl learn`` writes) names the predicates the learner
found partially observable; problem generation then hides exactly those. Keys may also be
``"(pred a b)"``. Anything else is a located error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.problems.scene import parse_fact
from popddl.util.io import read_json

Fact = tuple[str, tuple[str, ...]]


@dataclass(frozen=True)
class EmpiricalPrior:
    initial_states: tuple[dict[Fact, int | None], ...] = ()
    marginals: dict[Fact, float] = field(default_factory=dict)
    source: str = "<prior>"
    hidden_predicates: tuple[str, ...] | None = (
        None  # the learner's partially observable predicates
    )

    @staticmethod
    def empty() -> EmpiricalPrior:
        return EmpiricalPrior()

    @staticmethod
    def from_dict(data: object, source: str = "<prior>") -> EmpiricalPrior:
        def fail(message, breadcrumb=(), expected=None, found=None):
            return PopddlError(
                Diagnostic(
                    "error",
                    "R011",
                    message,
                    file=source,
                    breadcrumb=breadcrumb,
                    expected=expected,
                    found=found,
                )
            )

        if isinstance(data, list):
            data = {"initial_states": data}
        if not isinstance(data, dict) or not ({"initial_states", "facts"} & set(data)):
            raise fail(
                "cannot read the empirical prior",
                expected='{"initial_states": [...]} or {"facts": {...}}',
                found=type(data).__name__
                if not isinstance(data, dict)
                else "keys " + ", ".join(map(str, data)),
            )
        states = []
        for i, state in enumerate(data.get("initial_states") or []):
            if not isinstance(state, dict):
                raise fail(
                    "bad initial state",
                    ("initial_states", str(i)),
                    expected="an object",
                    found=repr(state),
                )
            parsed: dict[Fact, int | None] = {}
            for key, value in state.items():
                try:
                    fact = parse_fact(key)
                except ValueError:
                    raise fail(
                        "cannot read fact",
                        ("initial_states", str(i), key),
                        expected="pred(a,b)",
                        found=repr(key),
                    ) from None
                if value not in (0, 1, None):
                    raise fail(
                        "bad fact value",
                        ("initial_states", str(i), key),
                        expected="1, 0 or null",
                        found=repr(value),
                    )
                parsed[fact] = None if value is None else int(value)
            states.append(parsed)
        marginals: dict[Fact, float] = {}
        for key, value in (data.get("facts") or {}).items():
            try:
                fact = parse_fact(key)
            except ValueError:
                raise fail(
                    "cannot read fact", ("facts", key), expected="pred(a,b)", found=repr(key)
                ) from None
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not 0.0 <= value <= 1.0
            ):
                raise fail(
                    "bad probability",
                    ("facts", key),
                    expected="a number in [0, 1]",
                    found=repr(value),
                )
            marginals[fact] = float(value)
        hidden = data.get("hidden_predicates")
        if hidden is not None and (
            not isinstance(hidden, list) or not all(isinstance(h, str) for h in hidden)
        ):
            raise fail(
                "bad hidden_predicates",
                ("hidden_predicates",),
                expected="a list of predicate names",
                found=repr(hidden),
            )
        return EmpiricalPrior(
            tuple(states),
            marginals,
            source,
            None if hidden is None else tuple(h.lower() for h in hidden),
        )


def load_prior(path: str | Path) -> EmpiricalPrior:
    data = read_json(path, "R011", "prior")
    return EmpiricalPrior.from_dict(data, str(path))
