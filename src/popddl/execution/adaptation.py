"""Online adaptation of effect-mode probabilities (paper, appendix "Online Adaptation").

Each outcome of an executed action maps to one symbolic effect mode, so the planner can
recalibrate an operator's mode probabilities from what actually happens, without relearning
the domain. We keep a **Dirichlet posterior per operator key** (a ground action such as
``(pick_up_object_in_object_on_right blue_block green_drawer)``): the prior is
``alpha_k = c * p_k`` with ``p`` the learned mode probabilities and ``c`` the pseudo-count
(default 4: the learned model is worth four executions, about what the demonstrations
hold per skill); each observed mode ``k`` adds one to ``alpha_k``. The planner uses the
posterior mean ``alpha_k / sum(alpha)``.

``c`` trades stability against speed of adaptation: with ``c = 4`` and a learned success
rate of 1.0, three failures in a row bring the estimate to 3.96/7 = 0.57; with ``c = 10``
to 0.76. A zero learned probability would make a mode impossible forever; the prior therefore
gives every mode at least ``floor`` (default 0.01) before scaling.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class DirichletAdaptation:
    pseudo_count: float = 4.0
    floor: float = 0.01
    alpha: dict[str, np.ndarray] = field(default_factory=dict)
    prior: dict[str, np.ndarray] = field(default_factory=dict)
    history: list[tuple[int, str, int, np.ndarray]] = field(default_factory=list)
    steps: int = 0

    def register(self, key: str, learned) -> None:
        """Start the posterior of ``key`` from the learned mode probabilities."""
        p = np.maximum(np.asarray(learned, dtype=np.float64), self.floor)
        p = p / p.sum()
        self.prior[key] = self.pseudo_count * p
        self.alpha[key] = self.prior[key].copy()

    def observe(self, key: str, mode: int) -> np.ndarray:
        """Count one realized mode of ``key``; returns the new posterior mean."""
        if key not in self.alpha:
            raise KeyError(f"operator {key!r} was never registered")
        a = self.alpha[key]
        if not 0 <= mode < len(a):
            raise ValueError(f"mode {mode} out of range for {key!r} ({len(a)} modes)")
        a[mode] += 1.0
        self.steps += 1
        mean = self.mean(key)
        self.history.append((self.steps, key, mode, mean))
        return mean

    def mean(self, key: str) -> np.ndarray:
        a = self.alpha[key]
        return a / a.sum()

    def counts(self, key: str) -> np.ndarray:
        return self.alpha[key] - self.prior[key]

    def trace(self, key: str, mode: int = 0) -> tuple[list[int], list[float]]:
        """Update numbers and the estimated probability of ``mode`` of ``key`` after each."""
        p0 = self.prior[key] / self.prior[key].sum()
        steps, values = [0], [float(p0[mode])]
        for step, k, _, mean in self.history:
            if k == key:
                steps.append(step)
                values.append(float(mean[mode]))
        return steps, values


class AdaptedModel:
    """A model whose ground actions may take no effect more often than the model says.

    What the robot reports after a skill is its outcome label Y (success or not), so the
    posterior we can keep per ground action is over two modes: *took effect* and *no
    effect*. The model's own probability of no effect, ``f`` (its failure modes that leave
    the state unchanged), is the prior mean, with ``pseudo_count`` observations' weight;
    every executed step adds one count. When the posterior mean ``pi`` of *no effect*
    exceeds ``f``, :meth:`step` makes the transition a no-op with probability
    ``q = (pi - f) / (1 - f)``, so the total chance of no effect is ``pi``; otherwise the
    model's own distribution is used unchanged (adaptation only ever makes a skill less
    reliable than learned: raising reliability would need the effect modes reweighted,
    which the model protocol does not expose). A failure the model cannot explain at all
    (``f = 0``: a precondition the learner missed) is the case this most helps.

    Everything else is delegated to the wrapped model.
    """

    POLICY_FREE_DRAW = 48  # uniform draw index for the no-op choice, clear of the model's

    def __init__(self, model, adaptation: DirichletAdaptation | None = None, samples: int = 64):
        self.inner = model
        self.adaptation = adaptation or DirichletAdaptation()
        self.noop: dict[int, float] = {}
        self.samples = samples

    # A batched step over mixed actions would go to the wrapped model and skip the
    # adapted no-ops; callers then fall back to one adapted ``step`` per action.
    step_many = None

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def key(self, action: int) -> str:
        return self.inner.action_name(action)

    def no_effect_probability(self, states: np.ndarray, action: int) -> float:
        """The model's mean probability that ``action`` leaves the state unchanged."""
        if len(states) == 0:
            return 0.0
        nxt, probs, _ = self.inner.successors(states, action)
        same = np.all(nxt == states[:, None, :], axis=2)
        return float(np.mean(np.sum(probs * same, axis=1)))

    def record(self, action: int, took_effect: bool, states: np.ndarray) -> float | None:
        """Count one executed step of ``action`` (``states``: the belief before it).

        Returns the posterior mean of *no effect*, or None when the model itself never
        expects a change from this action (looking, for instance): nothing to adapt.
        """
        key = self.key(action)
        if key not in self.adaptation.alpha:
            ok = self.inner.applicable(states)[:, action] if len(states) else np.zeros(0, bool)
            f = self.no_effect_probability(states[ok][: self.samples], action) if ok.any() else 1.0
            if f >= 1.0 - 1e-9:
                return None
            self.adaptation.register(key, [1.0 - f, f])
            self._f = getattr(self, "_f", {})
            self._f[key] = f
        pi = float(self.adaptation.observe(key, 0 if took_effect else 1)[1])
        f = self._f[key]
        self.noop[action] = max(0.0, (pi - f) / (1.0 - f)) if f < 1 else 0.0
        return pi

    def success_probability(self, action: int) -> float:
        """Posterior mean of *took effect* (the plot's "estimated success probability")."""
        key = self.key(action)
        return float(self.adaptation.mean(key)[0]) if key in self.adaptation.alpha else float("nan")

    def step(self, states, action, seeds):
        batch = self.inner.step(states, action, seeds)
        q = self.noop.get(action, 0.0)
        if q <= 0.0:
            return batch
        from popddl.model.random import uniforms

        u = uniforms(seeds, 1, offset=self.POLICY_FREE_DRAW)[:, 0]
        ok = self.inner.applicable(states)[:, action]
        stay = (u < q) & ok
        if not stay.any():
            return batch
        nxt = batch.next_states.copy()
        nxt[stay] = states[stay]
        obs = batch.observations.copy()
        obs[stay] = self.inner.observe(states[stay], action, seeds[stay])
        terminal = batch.terminal.copy()
        terminal[stay] = self.inner.is_terminal(states[stay])
        outcomes = batch.outcomes.copy()
        outcomes[stay] = -2  # the adapted "no effect" mode
        rewards = batch.rewards.copy()
        # A no-op pays the action's cost: the reward of the model's least rewarding outcome.
        _, probs, rew = self.inner.successors(states[stay], action)
        rewards[stay] = np.where(probs > 0, rew, np.inf).min(axis=1)
        return type(batch)(nxt, rewards, obs, terminal, outcomes)

    def successors(self, states, action):
        nxt, probs, rew = self.inner.successors(states, action)
        q = self.noop.get(action, 0.0)
        if q <= 0.0:
            return nxt, probs, rew
        cost = np.where(probs > 0, rew, np.inf).min(axis=1, keepdims=True)
        nxt = np.concatenate([nxt, states[:, None, :]], axis=1)
        probs = np.concatenate([(1 - q) * probs, np.full((len(states), 1), q)], axis=1)
        rew = np.concatenate([rew, cost], axis=1)
        return nxt, probs, rew
