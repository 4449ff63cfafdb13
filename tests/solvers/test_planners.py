"""DESPOT and POMCP: determinism, bound sanity, sensible Tiger decisions."""

import numpy as np
import pytest

from popddl.belief import ExactBelief, ParticleBelief
from popddl.model.protocol import INIT
from popddl.solvers.bounds import MDPUpperBound, TrivialUpperBound
from popddl.solvers.despot import Despot, DespotConfig
from popddl.solvers.policies import BlindPolicy, RandomPolicy
from popddl.solvers.pomcp import Pomcp, PomcpConfig
from popddl.solvers.toys import RockSample, TableModel, Tiger, classic_tiger


def tiger_after(m, heard):
    b = ExactBelief.initial(m).update(m, INIT, m.NOTHING)
    for o in heard:
        b = b.update(m, m.LISTEN, o)
    return b


def despot(m, upper=None, **kw):
    # debug checks ℓ <= μ; the MDP bound is only an expected-value bound on stochastic
    # models (TableModel), where a lucky scenario may beat it, so no debug there
    debug = not isinstance(m, TableModel) or isinstance(upper, TrivialUpperBound)
    cfg = DespotConfig(**{"time_per_move": None, "trials": 200, "debug": debug, **kw})
    return Despot(m, cfg, upper if upper is not None else MDPUpperBound(m, cfg.gamma, cfg.D))


@pytest.mark.parametrize("model", [Tiger(), RockSample(7, 8), TableModel(seed=1)],
                         ids=["tiger", "rs78", "table"])
def test_despot_same_seed_same_action_and_tree(model):
    runs = []
    for _ in range(2):
        d = despot(model, trials=15, K=100, D=15, rollout_depth=8)
        b = ExactBelief.initial(model)
        a = d.plan(b, np.random.default_rng(11))
        runs.append((a, d.stats.vnodes, d.stats.qnodes, d.stats.trials, d.stats.expansions,
                     d.stats.root_lower, d.stats.root_upper))
    assert runs[0] == runs[1]
    d = despot(model, trials=15, K=100, D=15, rollout_depth=8)
    d.plan(ExactBelief.initial(model), np.random.default_rng(12))
    assert d.stats.vnodes > 1


def test_despot_tiger_decisions():
    m = Tiger()
    d = despot(m)
    assert d.plan(tiger_after(m, []), np.random.default_rng(0)) == m.LISTEN
    assert d.plan(tiger_after(m, [0, 0, 0]), np.random.default_rng(0)) == m.OPEN_RIGHT
    assert d.plan(tiger_after(m, [1, 1, 1]), np.random.default_rng(0)) == m.OPEN_LEFT
    # root bounds bracket the exact value up to the scenario sampling error
    d.plan(tiger_after(m, []), np.random.default_rng(1))
    assert d.stats.root_lower <= d.stats.root_upper + 1e-9


@pytest.mark.parametrize("upper", ["mdp", "trivial"])
@pytest.mark.parametrize("model", [Tiger(), classic_tiger(), TableModel(seed=2)],
                         ids=["tiger", "classic", "table"])
def test_despot_bounds_stay_ordered(model, upper):
    gamma = 0.95
    ub = (MDPUpperBound(model, gamma, 30) if upper == "mdp"
          else TrivialUpperBound(model.r_max, gamma))
    for lam in (0.0, 0.5):
        d = despot(model, upper=ub, trials=40, K=100, D=30, lambda_=lam)
        d.plan(ExactBelief.initial(model), np.random.default_rng(3))  # debug=True checks ℓ <= μ
        t = d.tree
        v = slice(0, t.nv)
        assert np.all(t.v["lower"][v] <= t.v["upper"][v] + 1e-9)
        q = slice(0, t.nq)
        assert np.all(t.q["lower"][q] <= t.q["upper"][q] + 1e-9)


def test_despot_debug_catches_an_unsound_upper_bound():
    m = Tiger()

    class TooLow:
        name = "too-low"

        def values(self, states, steps_left):
            return np.full(len(states), -1000.0)

    d = despot(m, upper=TooLow(), trials=50)
    # μ0 is clamped to ℓ0 at creation; the backed-up action values then exceed it
    with pytest.raises(AssertionError, match="bound violation"):
        for seed in range(5):
            d.plan(ExactBelief.initial(m), np.random.default_rng(seed))


def test_despot_time_budget_and_particle_belief():
    m = classic_tiger()
    cfg = DespotConfig(time_per_move=0.05, D=30)
    d = Despot(m, cfg, MDPUpperBound(m, 0.95, 30), BlindPolicy(m.LISTEN))
    b = ParticleBelief.initial(m, 500, np.random.default_rng(0))
    a = d.plan(b, np.random.default_rng(0))
    assert a in (0, 1, 2)
    assert d.stats.trials >= 1 and d.stats.seconds < 1.0


def test_pomcp_same_seed_same_tree_and_action():
    m = Tiger()
    runs = []
    for _ in range(2):
        p = Pomcp(m, PomcpConfig(trials=500, time_per_move=None, depth=20, c=20))
        a = p.plan(tiger_after(m, [0]), np.random.default_rng(5))
        runs.append((a, p.stats.nodes, p.qN[:3].tolist(), p.qV[:3].tolist()))
    assert runs[0] == runs[1]


def test_pomcp_tiger_decisions():
    m = Tiger()
    p = Pomcp(m, PomcpConfig(trials=3000, time_per_move=None, depth=20, c=110),
              RandomPolicy())
    assert p.plan(tiger_after(m, [0, 0, 0, 0]), np.random.default_rng(0)) == m.OPEN_RIGHT
    assert p.plan(tiger_after(m, [1, 1, 1, 1]), np.random.default_rng(0)) == m.OPEN_LEFT
    assert p.plan(tiger_after(m, []), np.random.default_rng(0)) == m.LISTEN
    assert p.stats.simulations == 3000
