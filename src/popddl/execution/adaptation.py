"""Online adaptation of effect-mode probabilities (paper, appendix "Online Adaptation").

Each outcome of an executed action maps to one symbolic effect mode, so the planner can
recalibrate an operator's mode probabilities from what actually happens, without relearning
the domain. We keep a **Dirichlet posterior per operator key** (a ground action such as
``pick_up_object_in_object_on_right(blue_block, green_drawer)``, or its lifted schema when
``lifted=True``): the prior is ``alpha_k = c * p_k`` with ``p`` the learned mode
probabilities and ``c`` the pseudo-count (default 10, i.e. the learned model is worth ten
observations); each observed mode ``k`` adds one to ``alpha_k``. The planner uses the
posterior mean ``alpha_k / sum(alpha)``.

``c`` trades stability against speed of adaptation: with ``c = 10`` and a learned success
rate of 1.0, three failures in a row bring the estimate to 10/13 = 0.77; with ``c = 2`` to
0.4. A zero learned probability would make a mode impossible forever; the prior therefore
gives every mode at least ``floor`` (default 0.01) before scaling.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class DirichletAdaptation:
    pseudo_count: float = 10.0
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
