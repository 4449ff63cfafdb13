"""The agent of the closed loop: belief + planner + observation module.

One step is *plan, act, perceive, update*:

1. **plan**: the planner picks an action for the current belief; the wall-clock time it
   took is measured (and charged in the reward by :func:`popddl.execution.loop.run_episode`).
2. **act**: the environment executes it and returns a :class:`StepFeedback`.
3. **perceive**: the observation module is consulted **only if the model has observation
   rules for the action** (``model.action_observes(a)`` when the model offers it; otherwise
   the action is judged informative when sampling ``Z(o | s', a)`` over the predicted belief
   gives more than one observation). Each consultation counts as one observation call.
4. **update**: ``b'(s') ∝ Z(o|s',a) Σ_s T(s'|s,a) b(s)``, additionally conditioned on the
   facts the world reports for certain (states contradicting them get weight 0) and, when
   the world reports it, on the realized effect mode. When nothing is consulted, ``o`` is
   left out of the update (no evidence), not replaced by a made-up "nothing" observation.

Model hooks used when present (the compiled model's symbol index): ``atom_index(name)``
for facts seen for certain, ``encode_observation(literals)`` to turn observed literals
into an observation id, ``action_observes(a)``, ``action_key(a)`` and
``set_outcome_probabilities(a, p)`` for online adaptation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.execution.adaptation import DirichletAdaptation
from popddl.execution.environment import StepFeedback
from popddl.model.random import draw_seeds


def _masks(model, true_names, false_names):
    if not true_names and not false_names:
        return None, None
    index = getattr(model, "atom_index", None)
    if index is None:
        return None, None
    must_set = np.zeros(model.state_words, dtype=np.uint64)
    must_clear = np.zeros(model.state_words, dtype=np.uint64)
    for names, mask in ((true_names, must_set), (false_names, must_clear)):
        for name in names:
            try:
                i = index(name)
            except (KeyError, ValueError, PopddlError):
                continue  # a fact the model has no atom for carries no evidence
            if i is None or i < 0:
                continue
            mask[i // 64] |= np.uint64(1) << np.uint64(i % 64)
    return (must_set if must_set.any() else None), (must_clear if must_clear.any() else None)


def as_planner(planner):
    """Accept a callable ``(belief, rng) -> action`` or a solver object."""
    if callable(planner) and not hasattr(planner, "search") and not hasattr(planner, "plan"):
        return planner
    for name in ("plan", "search", "action"):
        method = getattr(planner, name, None)
        if method is not None:

            def call(belief, rng, _m=method):
                out = _m(belief, rng)
                return out[0] if isinstance(out, tuple) else getattr(out, "action", out)

            return call
    raise TypeError(f"{planner!r} is not a planner")


@dataclass
class StepRecord:
    step: int
    action: str
    planning_time: float
    reward: float
    feedback: StepFeedback
    consulted: bool
    observation: str | None
    belief: str


class Agent:
    def __init__(
        self,
        model,
        belief,
        planner,
        rng: np.random.Generator,
        *,
        adaptation: DirichletAdaptation | None = None,
        informative_samples: int = 64,
    ):
        self.model = model
        self.belief = belief
        self.plan_fn = as_planner(planner)
        self.rng = rng
        self.adaptation = adaptation
        self.informative_samples = informative_samples
        self.observation_calls = 0

    # -- planning -----------------------------------------------------------------
    def plan(self) -> tuple[int, float]:
        start = time.perf_counter()
        action = int(self.plan_fn(self.belief, self.rng))
        return action, time.perf_counter() - start

    # -- perception ---------------------------------------------------------------
    def informative(self, action: int) -> bool:
        """Does the model have observation rules for ``action`` (under this belief)?"""
        hook = getattr(self.model, "action_observes", None)
        if hook is not None:
            return bool(hook(action))
        states = self._sample(self.informative_samples)
        nxt = self.model.step(states, action, draw_seeds(self.rng, len(states))).next_states
        obs = self.model.observe(nxt, action, draw_seeds(self.rng, len(nxt)))
        return len(np.unique(obs)) > 1

    def encode(self, observed) -> int:
        if isinstance(observed, (int, np.integer)):
            return int(observed)
        hook = getattr(self.model, "encode_observation", None)
        if hook is None:
            raise PopddlError(
                Diagnostic(
                    "error",
                    "R020",
                    "the model cannot encode observed literals",
                    expected="a model with encode_observation",
                    found=type(self.model).__name__,
                )
            )
        return int(hook(list(observed)))

    def _sample(self, n):
        if hasattr(self.belief, "sample"):
            try:
                return self.belief.sample(n, self.rng)
            except TypeError:
                pass
        return self.belief.states

    # -- update -------------------------------------------------------------------
    def update(
        self, action: int, feedback: StepFeedback, observation: int | None, step: str | None = None
    ):
        must_set, must_clear = _masks(self.model, feedback.facts_true, feedback.facts_false)
        kwargs = dict(
            outcome=feedback.outcome
            if feedback.outcome is not None and feedback.outcome >= 0
            else None,
            must_set=must_set,
            must_clear=must_clear,
            step=step,
        )
        if self.adaptation is not None and feedback.outcome is not None and feedback.outcome >= 0:
            self._adapt(action, feedback.outcome)
        try:
            self.belief = self.belief.update(self.model, action, observation, self.rng, **kwargs)
        except TypeError:  # exact beliefs take no Generator
            self.belief = self.belief.update(self.model, action, observation, **kwargs)

    def _adapt(self, action: int, mode: int) -> None:
        key_fn = getattr(self.model, "action_key", None)
        key = key_fn(action) if key_fn else self.model.action_name(action)
        if key not in self.adaptation.alpha:
            probs_fn = getattr(self.model, "outcome_probabilities", None)
            if probs_fn is None:
                return
            self.adaptation.register(key, probs_fn(action))
        mean = self.adaptation.observe(key, mode)
        setter = getattr(self.model, "set_outcome_probabilities", None)
        if setter is not None:
            setter(action, mean)

    def describe(self) -> str:
        summary = getattr(self.belief, "summary", None)
        return summary(self.model) if summary else repr(self.belief)
