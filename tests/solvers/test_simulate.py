"""The episode runner: determinism, returns against the exact optimum, belief warnings."""

import numpy as np
import pytest

from popddl.solvers.bounds import MDPUpperBound
from popddl.solvers.despot import DespotConfig
from popddl.solvers.exact import ExactSolver
from popddl.solvers.policies import BlindPolicy
from popddl.solvers.simulate import run_episodes, summarize
from popddl.solvers.tabular import TabularDespot, TabularModel
from popddl.solvers.toys import TableBelief, Tiger


class ExactPlanner:
    def __init__(self, model):
        self.solver = ExactSolver(model, horizon=40, gamma=0.95)

    def plan(self, belief, rng):
        return self.solver.action(belief)


def test_exact_policy_return_matches_the_optimum():
    m = Tiger()
    s, results = run_episodes(m, lambda: ExactPlanner(m), episodes=3000, seed=5, gamma=0.95,
                              max_steps=90)
    # a fixed seed: deterministic; the tolerance is three standard errors of this estimate
    assert abs(s.mean_discounted_return - 3.770) < 3 * s.se_discounted_return
    assert s.se_discounted_return < 0.2
    assert all(r.reached_terminal for r in results)
    assert s.mean_steps == pytest.approx(np.mean([r.steps for r in results]))


def test_despot_kernel_episodes_are_reproducible_and_good():
    m = Tiger()
    tab = TabularModel.build(m)
    ub = MDPUpperBound(m, 0.95, 30).values(tab.index.states, 30)
    cfg = DespotConfig(K=200, D=30, time_per_move=None, trials=40)

    def make():
        return TabularDespot(m, cfg, tab, ub, BlindPolicy(m.LISTEN))

    a, ra = run_episodes(m, make, episodes=300, seed=9, gamma=0.95, max_steps=90)
    b, rb = run_episodes(m, make, episodes=300, seed=9, gamma=0.95, max_steps=90)
    assert [r.total_return for r in ra] == [r.total_return for r in rb]
    assert a.mean_return == b.mean_return
    # far above always-open (-45) and always-listen (about -20 over 90 steps)
    assert a.mean_discounted_return > 3.770 - 3 * a.se_discounted_return
    assert a.planning_time_per_step["max"] >= a.planning_time_per_step["median"] > 0


def test_zero_likelihood_observation_is_reported():
    class SureTiger(Tiger):
        """Perfect hearing, a belief certain of 'left', a tiger on the right."""

        def __init__(self):
            super().__init__(accuracy=1.0)

        def initial_belief(self):
            return TableBelief(np.array([[0]], dtype=np.uint64), np.array([1.0]))

        def true_initial_state(self, rng):
            return np.array([1], dtype=np.uint64)

    m = SureTiger()

    class Listen:
        def plan(self, belief, rng):
            return m.LISTEN

    seen = []
    s, results = run_episodes(m, Listen, episodes=2, seed=0, gamma=0.95, max_steps=3,
                              on_warning=seen.append, true_state="init")
    assert s.warnings == 6 and len(seen) == 6
    assert "warning[R101]" in seen[0] and "zero likelihood" in seen[0]
    assert results[0].steps == 3


def test_summary_of_no_planning_steps():
    s = summarize([])
    assert s.episodes == 0 and s.planning_time_per_step == {"median": 0.0, "max": 0.0}
