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
from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds


def _takes_rng(belief) -> bool:
    """Particle beliefs draw from a Generator in ``update``; exact ones do not."""
    import inspect

    return "rng" in inspect.signature(belief.update).parameters


def pddl_name(key: str) -> str:
    """``"in(a,b)"`` -> ``"(in a b)"``, the compiled model's spelling."""
    from popddl.problems.scene import parse_fact

    try:
        pred, args = parse_fact(key)
    except ValueError:
        return key
    return "(" + " ".join((pred, *args)) + ")"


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
                i = index(pddl_name(name))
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
        self.warnings: list[str] = []
        self.corrections = 0
        self.adapted: list[tuple[str, float]] = []  # (action, estimated success) per update

    # -- planning -----------------------------------------------------------------
    def plan(self) -> tuple[int, float]:
        start = time.perf_counter()
        action = int(self.plan_fn(self.belief, self.rng))
        return action, time.perf_counter() - start

    # -- perception ---------------------------------------------------------------
    def reportable(
        self, action: int, successors: np.ndarray | None = None
    ) -> tuple[bool, set[str] | None]:
        """Is ``action`` informative, and which observables may the model report after it?

        No observation rule for the action (``rules_for``) means no call. Otherwise the
        predicted belief is sampled: an action whose observation is empty (or, for a model
        without observable names, always the same) in every sample is not informative.
        The names (``None`` for models without them) bound what the VLM is asked about.
        """
        rules = getattr(self.model, "rules_for", None)
        if rules is not None and not rules(action):
            return False, set()
        if successors is not None:
            states = successors[: self.informative_samples * 4]
        else:
            states = self._sample(self.informative_samples)
            if action != INIT:
                states = self.model.step(
                    states, action, draw_seeds(self.rng, len(states))
                ).next_states
        obs = np.unique(self.model.observe(states, action, draw_seeds(self.rng, len(states))))
        assign = getattr(self.model, "observation_assignment", None)
        if assign is None:
            return len(obs) > 1, None
        names: set[str] = set()
        for o in obs:
            names |= set(assign(int(o)))
        return bool(names), names

    def informative(self, action: int) -> bool:
        hook = getattr(self.model, "action_observes", None)
        if hook is not None:
            self._names = None
            return bool(hook(action))
        ok, self._names = self.reportable(action)
        return ok

    def encode(self, observed) -> int:
        """An observation id from what the observation module returned.

        Literals (``"obs_in(a,b)"``, ``"not obs_in(a,b)"``) are kept only for observables the
        model may report after this action: the module is asked about those, and a report
        the model cannot produce would have zero likelihood for reasons of wording only.
        """
        if isinstance(observed, (int, np.integer)):
            return int(observed)
        to_id = getattr(self.model, "observation_id", None)
        if to_id is not None:
            from popddl.execution.feedback import parse_literal

            wanted = getattr(self, "_names", None)
            assignment = {}
            for lit in observed:
                positive, key = parse_literal(lit)
                name = pddl_name(key)
                if wanted is None or name in wanted:
                    assignment[name] = positive
            return int(to_id(assignment))
        hook = getattr(self.model, "encode_observation", None)
        if hook is None:
            raise PopddlError(
                Diagnostic(
                    "error",
                    "R020",
                    "the model cannot encode observed literals",
                    expected="a model with observation_id or encode_observation",
                    found=type(self.model).__name__,
                )
            )
        return int(hook(list(observed)))

    def initial_update(self, observed) -> bool:
        """Condition b0 on the initial observation when the model has ``init`` rules."""
        ok, self._names = self.reportable(INIT)
        if not ok:
            return False
        observation = self.encode(observed)
        if _takes_rng(self.belief):
            self.belief = self.belief.update(
                self.model, INIT, observation, self.rng, step="initial observation"
            )
        else:
            self.belief = self.belief.update(
                self.model, INIT, observation, step="initial observation"
            )
        return True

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
        record = getattr(self.model, "record", None)
        if record is not None and feedback.success is not None:
            before = self._sample(self.informative_samples)
            pi = record(action, bool(feedback.success), before)
            if pi is not None:
                self.adapted.append((self.model.action_name(action), float(1.0 - pi)))
        if _takes_rng(self.belief):
            self.belief = self.belief.update(self.model, action, observation, self.rng, **kwargs)
        else:  # exact beliefs take no Generator
            self.belief = self.belief.update(self.model, action, observation, **kwargs)
        recovery = getattr(self.belief, "recovery", None)
        if recovery is not None and (must_set is not None or must_clear is not None):
            self._correct(must_set, must_clear, step, recovery.message)

    def _correct(self, must_set, must_clear, step, why: str) -> None:
        """The model could not explain what the robot saw for certain (an effect or a
        precondition the model lacks): overwrite the fully observable bits of every state
        with what was seen, keeping the uncertainty about hidden facts."""
        states = getattr(self.belief, "states", None)
        if states is None:
            return
        fixed = states.copy()
        if must_clear is not None:
            fixed &= ~np.asarray(must_clear, dtype=np.uint64)[None, :]
        if must_set is not None:
            fixed |= np.asarray(must_set, dtype=np.uint64)[None, :]
        weights = getattr(self.belief, "weights", None)
        if weights is None:
            weights = getattr(self.belief, "probs", None)
        self.belief = type(self.belief)(fixed, weights)
        self.corrections += 1
        self.warnings.append(
            f"{step}: {why}; corrected the fully observable facts to what was seen"
        )

    def act_update(self, action: int, feedback: StepFeedback, observe, step: str | None = None):
        """Update on one executed step, consulting the observation module only if useful.

        Order matters: the predicted belief is first conditioned on the facts seen for
        certain and the realized outcome; which observables the model can report is then
        read off *that* belief, so a report about a drawer that stayed closed (the open
        failed) is not taken as evidence the model cannot explain. Returns
        ``(consulted, observation id or None)``.
        """
        self.update(action, feedback, None, step)
        states = getattr(self.belief, "states", None)
        hook = getattr(self.model, "action_observes", None)
        if hook is not None:
            ok, self._names = bool(hook(action)), None
        else:
            ok, self._names = self.reportable(action, states)
        if not ok:
            return False, None
        self.observation_calls += 1
        observation = self.encode(observe())
        weights = getattr(self.belief, "weights", None)
        attr = "weights"
        if weights is None:
            weights, attr = getattr(self.belief, "probs", None), "probs"
        if states is None or weights is None:
            return True, observation
        lik = self.model.observation_likelihood(states, action, observation)
        w = weights * lik
        if not w.sum() > 0:
            # The report contradicts every state we hold: keep the belief and say so.
            self.warnings.append(
                f"{step}: observation {self.model.observation_name(observation)} has zero "
                "likelihood under the belief; ignored"
            )
            return True, observation
        new = type(self.belief)(states, w / w.sum())
        if attr == "weights" and hasattr(new, "ess") and new.ess() < 0.5 * len(new):
            new = new.resample(self.rng)
        self.belief = new
        return True, observation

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
