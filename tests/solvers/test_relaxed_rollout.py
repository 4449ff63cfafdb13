"""The factored engine's relaxed default policy (``--rollout relaxed``): the same trees as
its interpreted twin, a valid lower bound (below the upper bound in every node, below the
exact optimum), and on a built case a reward the blind rollout never reaches."""

from pathlib import Path

import numpy as np
import pytest

from popddl.belief import ExactBelief
from popddl.solvers import factored_kernels as FK
from popddl.solvers.despot import DespotConfig
from popddl.solvers.factored import FactoredArrays, FactoredDespot
from popddl.solvers.policies import BlindPolicy, RelaxedPolicy
from popddl.solvers.tabular import TabularModel

ground = pytest.importorskip("popddl.ground")
ROOT = Path(__file__).resolve().parents[2]
TIGER = (str(ROOT / "examples/tiger/domain.pddl"), str(ROOT / "examples/tiger/problem.pddl"))
BLIND = {"tiger": "listen", "rocksample": "east"}


def _planner(model, which, relaxed, compiled, **kw):
    cfg = DespotConfig(**{"K": 40, "D": 8, "rollout_depth": 6, "time_per_move": None,
                          "trials": 8, **kw})
    a = model.action_index(BLIND[which])
    pol = RelaxedPolicy(a) if relaxed else BlindPolicy(a)
    return FactoredDespot(model, cfg, pol, compiled=compiled)


def _tree(d):
    """The tree's shape exactly and its values to 9 places: at K 40 the compiled and the
    interpreted sums already differ in the last bits with blind rollouts (K 12, the other
    twin tests' setting, has at most 16 scenarios a node, so it would skip the screen)."""
    n, nq = d.stats.vnodes, d.stats.qnodes
    return (d.best_action(), d.stats.trials, d.stats.expansions, n, nq,
            d.vf[:n].round(9).tolist(), d.qf[:nq].round(9).tolist())


@pytest.mark.skipif(not FK.COMPILED, reason="numba (the 'fast' extra) not installed")
@pytest.mark.parametrize("which", ["tiger", "rocksample"])
def test_relaxed_rollouts_equal_their_twin(request, which):
    model = request.getfixturevalue(which)
    trees = []
    for compiled in (True, False):
        d = _planner(model, which, True, compiled)
        d.plan(ExactBelief.initial(model), np.random.default_rng(7))
        trees.append(_tree(d))
    assert trees[0] == trees[1]


@pytest.mark.parametrize("which", ["tiger", "rocksample"])
def test_relaxed_lower_bound_is_valid_in_the_search(request, which):
    """debug: the search raises on a node whose lower bound exceeds its upper bound; the
    relaxed default value is never below the blind one (it keeps the better)."""
    model = request.getfixturevalue(which)
    roots = {}
    for relaxed in (False, True):
        d = _planner(model, which, relaxed, FK.COMPILED, debug=True, trials=30, K=40, D=20,
                     rollout_depth=15)
        d.plan(ExactBelief.initial(model), np.random.default_rng(3))
        assert d.stats.root_lower <= d.stats.root_upper + 1e-9
        roots[relaxed] = float(d.vf[0, FK.V_DEFAULT])
    assert roots[True] >= roots[False] - 1e-12


def _known_states(model):
    states = TabularModel.build(model).index.states
    return states[~model.is_terminal(states)]


def test_relaxed_default_is_below_the_exact_optimum(rocksample):
    """From every reachable RockSample(4,3) state, known (a one-state belief: the rollout
    is deterministic, so its value is exact), the relaxed default value over R steps is at
    most the exact optimum over R steps, and at least the blind one."""
    from popddl.solvers.exact import ExactSolver

    R = 8
    exact = ExactSolver(rocksample, horizon=R, gamma=0.95)
    cfg = DespotConfig(K=1, D=R + 1, rollout_depth=R, time_per_move=None, trials=1)
    east = rocksample.action_index("east")
    relaxed = FactoredDespot(rocksample, cfg, RelaxedPolicy(east))
    blind = FactoredDespot(rocksample, cfg, BlindPolicy(east))
    better = 0
    for s in _known_states(rocksample):
        b = ExactBelief(s[None], np.ones(1))
        relaxed.plan(b, np.random.default_rng(0))
        blind.plan(b, np.random.default_rng(0))
        lo, lo_blind = float(relaxed.vf[0, FK.V_DEFAULT]), float(blind.vf[0, FK.V_DEFAULT])
        assert lo <= exact.value(b, R) + 1e-9
        assert lo >= lo_blind - 1e-12
        better += lo > lo_blind + 1e-9
    assert better > 0  # somewhere it aims at a rock the blind policy never samples


def test_relaxed_plan_reaches_a_good_rock_the_blind_policy_passes_by(rocksample):
    """Built case: the robot on the west edge, every rock good. The relaxed plan walks to
    the nearest rock and samples it (+10 on its last step); east rollouts never sample."""
    m = rocksample
    arr = FactoredArrays(m)
    atoms = list(m.atom_names)
    states = _known_states(m)
    goods = [i for i, a in enumerate(atoms) if a.startswith("(good")]
    at = [i for i, a in enumerate(atoms) if a.startswith("(at ")]

    def has(s, i):
        return bool((int(s[i >> 6]) >> (i & 63)) & 1)

    pick = None
    for s in states:
        if all(has(s, i) for i in goods) and has(s, atoms.index("(at c_0_0)")):
            pick = s
            break
    assert pick is not None and at
    hx_i, hx_f, _, _, _ = arr.relaxed_tables()
    hw_i, hw_f, hbuf = arr.relaxed_work()
    mod = FK.twin()
    P = pick.copy()
    N = ~pick & hbuf[2]
    with np.errstate(over="ignore"):  # the interpreted bit tricks wrap on purpose
        mod.relaxed_node(P, N, 10, 0.95, hx_i, hx_f, hw_i, hw_f)
        grp_val = hw_f[1]
        g = int(np.argmax(grp_val))
        assert grp_val[g] > 0
        n = mod.relaxed_plan(g, hx_i, hw_i)
    plan = [int(a) for a in hw_i[13][:n]]
    assert m.action_names[plan[-1]].strip("()") == "sample"
    s, total = pick[None].copy(), 0.0
    for a in plan:
        b = m.step(s, a, np.zeros(1, dtype=np.uint64))
        total += float(b.rewards[0])
        s = b.next_states
    assert total == pytest.approx(10.0)  # moves are free, the good rock pays +10
    east = m.action_index("east")
    s = pick[None].copy()
    for _ in range(10):
        b = m.step(s, east, np.zeros(1, dtype=np.uint64))
        s = b.next_states
        if b.terminal[0]:
            break
    assert not any(has(s[0], i) != has(pick, i) for i in goods)  # no rock sampled


def test_cli_rollout_relaxed(capsys, tmp_path):
    """``popddl run --rollout relaxed`` runs the factored DESPOT with it, and is a usage
    error on another engine or solver."""
    import json

    from popddl.cli import main

    args = ["run", *TIGER, "--episodes", "1", "--trials", "5", "--seed", "2", "--json",
            "--rollout", "relaxed"]
    assert main([*args, "--engine", "factored"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 1
    assert main([*args, "--engine", "tabular"]) == 2
    assert "--rollout relaxed" in capsys.readouterr().err
    assert main([*args, "--engine", "factored", "--solver", "pomcp"]) == 2
    assert "--rollout relaxed" in capsys.readouterr().err
