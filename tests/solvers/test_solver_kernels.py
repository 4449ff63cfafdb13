"""The compiled kernels against their pure-Python twin, and popddl without numba."""

import os
import subprocess
import sys

import numpy as np
import pytest

from popddl.belief import ExactBelief
from popddl.solvers import kernels
from popddl.solvers.bounds import MDPUpperBound
from popddl.solvers.despot import DespotConfig
from popddl.solvers.policies import BlindPolicy, RandomPolicy
from popddl.solvers.pomcp import PomcpConfig
from popddl.solvers.tabular import TabularDespot, TabularModel, TabularPomcp
from popddl.solvers.toys import RockSample, TableModel, Tiger, classic_tiger

needs_numba = pytest.mark.skipif(not kernels.COMPILED, reason="numba (the 'fast' extra) not installed")


def despot_run(model, tab, compiled, policy, lower="rollout", **cfg):
    config = DespotConfig(**{"time_per_move": None, "trials": 15, "K": 60, "D": 12,
                             "rollout_depth": 6, **cfg})
    ub = MDPUpperBound(model, config.gamma, config.D).values(tab.index.states, config.D)
    d = TabularDespot(model, config, tab, ub, policy, compiled=compiled, lower=lower)
    a = d.plan(ExactBelief.initial(model), np.random.default_rng(4))
    s = d.stats
    n = s.vnodes
    return (a, s.trials, s.expansions, s.vnodes, s.qnodes, s.root_lower, s.root_upper,
            d.vf[:n].round(12).tolist())


@needs_numba
@pytest.mark.parametrize(("model", "policy", "lower"), [
    (Tiger(), RandomPolicy(), "rollout"),
    (classic_tiger(), BlindPolicy(0), "rollout"),
    (RockSample(4, 3), BlindPolicy(1), "expected"),
    (TableModel(seed=3), RandomPolicy(), "rollout"),
], ids=["tiger", "classic", "rs43", "table"])
def test_despot_kernel_equals_twin(model, policy, lower):
    tab = TabularModel.build(model)
    assert despot_run(model, tab, True, policy, lower) == despot_run(model, tab, False, policy, lower)


@needs_numba
@pytest.mark.parametrize("n_init", [0, 1])
@pytest.mark.parametrize("model", [Tiger(), classic_tiger(), TableModel(seed=1)],
                         ids=["tiger", "classic", "table"])
def test_pomcp_kernel_equals_twin(model, n_init):
    tab = TabularModel.build(model)
    out = []
    for compiled in (True, False):
        p = TabularPomcp(model, PomcpConfig(trials=150, time_per_move=None, depth=15, c=50,
                                            particles=100, n_init=n_init, v_init=-3.0), tab,
                         RandomPolicy(), compiled=compiled)
        a = p.plan(ExactBelief.initial(model), np.random.default_rng(2))
        out.append((a, p.stats.simulations, p.stats.nodes, p.qN[:p.vfirst.max() + model.num_actions].tolist(),
                    np.round(p.qV[:model.num_actions * 4], 9).tolist()))
    assert out[0] == out[1]


def test_tabular_tables_match_the_model():
    m = TableModel(seed=2)
    tab = TabularModel.build(m)
    states = tab.index.states
    for a in range(m.num_actions):
        nxt, p, r = m.successors(states, a)
        # expected reward from the table equals the model's
        assert np.allclose(np.sum(tab.prob[:, a] * tab.rew[:, a], axis=1), np.sum(p * r, axis=1))
    # blind-policy expected values equal a direct recursion through successors
    v = tab.policy_values(0, 0.9, 3)
    direct = np.zeros(len(states))
    for _ in range(3):
        nxt, p, r = m.successors(states, 0)
        cont = np.where(m.is_terminal(nxt.reshape(-1, 1)).reshape(p.shape), 0.0,
                        direct[tab.index.lookup(nxt.reshape(-1, 1)).reshape(p.shape)])
        direct = np.where(m.is_terminal(states), 0.0, np.sum(p * (r + 0.9 * cont), axis=1))
    assert np.allclose(v[3], direct)


def test_tabular_despot_deterministic_and_sensible_on_tiger():
    m = Tiger()
    tab = TabularModel.build(m)
    ub = MDPUpperBound(m, 0.95, 50).values(tab.index.states, 50)
    cfg = DespotConfig(time_per_move=None, trials=300)
    d1 = TabularDespot(m, cfg, tab, ub, RandomPolicy())
    d2 = TabularDespot(m, cfg, tab, ub, RandomPolicy())
    b = ExactBelief.initial(m).update(m, -1, m.NOTHING)
    assert d1.plan(b, np.random.default_rng(1)) == d2.plan(b, np.random.default_rng(1)) == m.LISTEN
    fields = ("trials", "expansions", "vnodes", "qnodes", "root_lower", "root_upper")
    assert [getattr(d1.stats, f) for f in fields] == [getattr(d2.stats, f) for f in fields]
    for _ in range(3):
        b = b.update(m, m.LISTEN, m.HEAR_RIGHT)
    assert d1.plan(b, np.random.default_rng(1)) == m.OPEN_LEFT
    assert d1.stats.root_lower <= d1.stats.root_upper


def test_works_without_numba():
    """Hide numba from the import system: the kernels run as the interpreted twin."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from popddl.solvers import kernels\n"
        "assert not kernels.HAVE_NUMBA and not kernels.COMPILED\n"
        "from popddl.solvers.tabular import TabularDespot, TabularPomcp, TabularModel\n"
        "from popddl.solvers.despot import DespotConfig\n"
        "from popddl.solvers.pomcp import PomcpConfig\n"
        "from popddl.solvers.toys import Tiger\n"
        "from popddl.belief import ExactBelief\n"
        "m = Tiger(); tab = TabularModel.build(m)\n"
        "d = TabularDespot(m, DespotConfig(trials=10, time_per_move=None, K=50, D=10), tab, r_max=10)\n"
        "assert not d.compiled\n"
        "a = d.plan(ExactBelief.initial(m), np.random.default_rng(0))\n"
        "p = TabularPomcp(m, PomcpConfig(trials=50, time_per_move=None, depth=10), tab)\n"
        "b = p.plan(ExactBelief.initial(m), np.random.default_rng(0))\n"
        "print(a, b, d.stats.trials, p.stats.simulations)\n"
    )
    env = dict(os.environ)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    a, b, trials, sims = out.stdout.split()
    assert a in "012" and b in "012" and int(trials) >= 1 and int(sims) == 50
