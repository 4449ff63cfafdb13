"""POMCP's node prior N_init / V_init (Silver and Veness 2010; pomdp_py's num_visits_init and
value_init), on the numpy planner and the kernel."""

import json
from pathlib import Path

import numpy as np
import pytest

from popddl.belief import ExactBelief
from popddl.cli import main
from popddl.solvers.policies import RandomPolicy
from popddl.solvers.pomcp import Pomcp, PomcpConfig
from popddl.solvers.tabular import TabularModel, TabularPomcp
from popddl.solvers.toys import TableModel, classic_tiger

ROOT = Path(__file__).resolve().parents[2]
CLASSIC = [str(ROOT / "examples/tiger-classic/domain.pddl"),
           str(ROOT / "examples/tiger-classic/problem.pddl")]


def planners(model, **cfg):
    config = PomcpConfig(time_per_move=None, particles=200, **cfg)
    yield "numpy", Pomcp(model, config, RandomPolicy())
    yield "kernel", TabularPomcp(model, config, TabularModel.build(model), RandomPolicy())


def root_stats(p, A):
    first = int(p.vfirst[0])
    return p.qN[first:first + A].copy(), p.qV[first:first + A].copy(), int(p.vN[0])


@pytest.mark.parametrize("n_init", [0, 2])
def test_prior_visits_are_counted_once_per_new_node(n_init):
    m = classic_tiger()
    for name, p in planners(m, trials=40, depth=10, c=20.0, n_init=n_init, v_init=5.0):
        p.plan(ExactBelief.initial(m), np.random.default_rng(1))
        qN, _, vN = root_stats(p, m.num_actions)
        # the root is expanded before the first simulation, so all 40 back up through it
        assert qN.sum() == 40 + m.num_actions * n_init, name
        assert vN == 40 + n_init, name


def test_a_single_backup_averages_with_the_prior():
    m = classic_tiger()
    for name, p in planners(m, trials=1, depth=6, c=0.0, n_init=3, v_init=40.0):
        p.plan(ExactBelief.initial(m), np.random.default_rng(0))
        qN, qV, _ = root_stats(p, m.num_actions)
        # all UCB scores tie at V_init, so the one simulation takes action 0
        assert qN.tolist() == [4, 3, 3], name
        assert qV[1] == qV[2] == 40.0, name
        # (3 * 40 + R) / 4 for the one return R; R of a listen-first 6-step path lies in
        # [-1 - 5 * 100, -1 + 5 * 10]
        ret = 4 * qV[0] - 3 * 40.0
        assert -501.0 <= ret <= 49.0, name


def test_an_optimistic_prior_keeps_a_greedy_search_exploring():
    m = TableModel(seed=3)
    A = m.num_actions
    for name, p in planners(m, trials=60, depth=8, c=0.0, n_init=1, v_init=1e4):
        p.plan(ExactBelief.initial(m), np.random.default_rng(2))
        qN, _, _ = root_stats(p, A)
        real = qN - 1
        # with c = 0 only the prior makes untried or rarely tried actions attractive
        assert real.min() >= 5, (name, real.tolist())
    for name, p in planners(m, trials=60, depth=8, c=0.0, n_init=0):
        p.plan(ExactBelief.initial(m), np.random.default_rng(2))
        qN, _, _ = root_stats(p, A)
        assert qN.min() >= 1 and qN.max() >= 59 - 2 * (A - 1), (name, qN.tolist())


def test_the_best_action_ignores_prior_only_actions():
    m = classic_tiger()
    for name, p in planners(m, trials=1, depth=6, c=0.0, n_init=1, v_init=1e6):
        # only action 0 has a real visit; its mean is far below the others' prior 1e6
        assert p.plan(ExactBelief.initial(m), np.random.default_rng(0)) == 0, name


def test_negative_prior_visits_are_rejected():
    with pytest.raises(ValueError, match="n_init"):
        PomcpConfig(n_init=-1)


def test_run_cli_takes_the_prior(capsys):
    code = main(["run", *CLASSIC, "--solver", "pomcp", "--n-init", "1", "--v-init", "0",
                 "--c", "110", "--depth", "10", "--trials", "200", "--episodes", "2",
                 "--max-steps", "5", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    summary = json.loads(out)
    assert summary["episodes"] == 2 and summary["mean_steps"] == 5
    code = main(["run", *CLASSIC, "--solver", "pomcp", "--n-init", "-1", "--trials", "5"])
    err = capsys.readouterr().err
    assert code != 0 and "--n-init" in err
