"""The factored DESPOT kernels: against the compiled model's own step, against their
interpreted twin, against the tabular kernel where the sampling agrees; engine choice and
the episodes' true start state."""

import json
from pathlib import Path

import numpy as np
import pytest

from popddl.belief import ExactBelief
from popddl.model.random import draw_seeds
from popddl.solvers import factored_kernels as FK
from popddl.solvers.despot import DespotConfig
from popddl.solvers.factored import (
    FactoredArrays,
    FactoredDespot,
    FactoredPomcp,
    bounded_reachable_count,
    choose_engine,
    prefix_bound,
)
from popddl.solvers.policies import BlindPolicy
from popddl.solvers.simulate import true_start_state
from popddl.solvers.tabular import TabularDespot, TabularModel

ground = pytest.importorskip("popddl.ground")
ROOT = Path(__file__).resolve().parents[2]
TIGER = (str(ROOT / "examples/tiger/domain.pddl"), str(ROOT / "examples/tiger/problem.pddl"))
COMPILED = [False, True] if FK.COMPILED else [False]


def _walk(model, n, steps, rng):
    """States reached by random actions from b0 (the kernels must agree on all of them)."""
    s = model.initial_belief().sample(n, rng)
    seen = [s]
    for _ in range(steps):
        a = int(rng.integers(model.num_actions))
        b = model.step(s, a, draw_seeds(rng, n))
        s = np.where(b.terminal[:, None], s, b.next_states)
        seen.append(s)
    return np.concatenate(seen)


@pytest.mark.parametrize("which", ["tiger", "rocksample"])
@pytest.mark.parametrize("compiled", COMPILED)
def test_kernel_step_is_the_compiled_models_step(request, which, compiled):
    model = request.getfixturevalue(which)
    arr = FactoredArrays(model)
    rng = np.random.default_rng(3)
    states = _walk(model, 20, 4, rng)
    actions = rng.integers(0, model.num_actions, len(states))
    seeds = draw_seeds(rng, len(states))
    nxt, rew, keys, term = arr.step(states, actions, seeds, compiled=compiled)
    for a in np.unique(actions):
        sel = np.flatnonzero(actions == a)
        b = model.step(states[sel], int(a), seeds[sel])
        assert np.array_equal(b.next_states, nxt[sel])
        assert np.allclose(b.rewards, rew[sel])
        assert np.array_equal(b.terminal, term[sel])
        # equal observations exactly when equal keys
        same_obs = b.observations[:, None] == b.observations[None, :]
        assert np.array_equal(same_obs, keys[sel][:, None] == keys[sel][None, :])


def _search(model, policy, compiled, upper="relaxed", **kw):
    cfg = DespotConfig(**{"K": 12, "D": 5, "rollout_depth": 3, "time_per_move": None,
                          "trials": 6, **kw})
    d = FactoredDespot(model, cfg, policy, upper=upper, compiled=compiled)
    a = d.plan(ExactBelief.initial(model), np.random.default_rng(7))
    n = d.stats.vnodes
    return d, (a, d.stats.trials, d.stats.expansions, n, d.stats.qnodes,
               d.vf[:n].round(12).tolist(), d.qf[:d.stats.qnodes].round(12).tolist())


@pytest.mark.skipif(not FK.COMPILED, reason="numba (the 'fast' extra) not installed")
@pytest.mark.parametrize("which,action", [("tiger", "listen"), ("rocksample", "east")])
@pytest.mark.parametrize("upper", ["relaxed", "trivial"])
def test_factored_despot_equals_its_twin(request, which, action, upper):
    model = request.getfixturevalue(which)
    policy = BlindPolicy(model.action_index(action))
    _, fast = _search(model, policy, True, upper)
    _, slow = _search(model, policy, False, upper)
    assert fast == slow


@pytest.mark.skipif(not FK.COMPILED, reason="numba (the 'fast' extra) not installed")
@pytest.mark.parametrize("n_init", [0, 1])
@pytest.mark.parametrize("which", ["tiger", "rocksample"])
def test_factored_pomcp_equals_its_twin(request, which, n_init):
    from popddl.solvers.pomcp import PomcpConfig

    model = request.getfixturevalue(which)
    out = []
    for compiled in (True, False):
        p = FactoredPomcp(model, PomcpConfig(trials=60, time_per_move=None, depth=8, c=20,
                                             particles=50, n_init=n_init, v_init=-1.0),
                          None, compiled=compiled)
        a = p.plan(ExactBelief.initial(model), np.random.default_rng(5))
        nq = int(p.vfirst.max()) + model.num_actions
        out.append((a, p.stats.simulations, p.stats.nodes, p.qN[:nq].tolist(),
                    np.round(p.qV[:nq], 9).tolist()))
    assert out[0] == out[1]
    assert model.applicable(ExactBelief.initial(model).sample(50, np.random.default_rng(0)))[
        :, out[0][0]].any()


@pytest.mark.parametrize("which,action", [("tiger", "listen"), ("rocksample", "east")])
def test_factored_root_agrees_with_the_tabular_kernel(request, which, action):
    """Same scenarios and streams: the default policy's value at b0 and every root action's
    immediate reward do not depend on how observations are sampled, so they agree."""
    model = request.getfixturevalue(which)
    policy = BlindPolicy(model.action_index(action))
    cfg = DespotConfig(K=30, D=8, rollout_depth=5, time_per_move=None, trials=1)
    fd = FactoredDespot(model, cfg, policy)
    td = TabularDespot(model, cfg, TabularModel.build(model), None, policy)
    b0 = ExactBelief.initial(model)
    fd.plan(b0, np.random.default_rng(11))
    td.plan(b0, np.random.default_rng(11))
    assert fd.vf[0, FK.V_DEFAULT] == pytest.approx(td.vf[0, 2], abs=1e-9)

    def root(d):
        first, nq = int(d.vi[0, 1]), int(d.vi[0, 2])
        return sorted((int(d.qi[q, 0]), round(float(d.qf[q, 0]), 9))
                      for q in range(first, first + nq))

    assert root(fd) == root(td)


def test_bounds_hold_on_the_tiger(tiger):
    """Tiger: opening a door ends the episode, so the relaxed bound is one +10, and it is
    never below what the search finds (debug raises on ℓ > μ)."""
    arr = FactoredArrays(tiger)
    assert arr.r_max() == pytest.approx(10.0)
    d, _ = _search(tiger, BlindPolicy(tiger.action_index("listen")), FK.COMPILED, debug=True,
                   trials=20)
    states = ExactBelief.initial(tiger).sample(20, np.random.default_rng(0))
    for compiled in COMPILED:  # the relaxed bound of every scenario: one +10, then the end
        assert arr.node_bound(states, 5, 0.95, compiled=compiled) == pytest.approx(200.0)
    assert d.stats.root_upper <= 10.0 + 1e-9
    assert d.stats.root_lower <= d.stats.root_upper + 1e-9


@pytest.mark.parametrize("which", ["tiger", "rocksample"])
def test_relaxed_bound_is_above_the_mdp_value_of_every_state(request, which):
    """The per-node relaxed bound of each reachable state (as a one-scenario node) is at
    least that state's fully observable optimum over the same steps, which bounds every
    policy; and it is far below the trivial bound on RockSample (the one-shot rocks)."""
    from popddl.solvers.bounds import MDPUpperBound
    from popddl.solvers.factored import trivial_bound

    model = request.getfixturevalue(which)
    arr = FactoredArrays(model)
    states = TabularModel.build(model).index.states
    states = states[~model.is_terminal(states)]
    for steps in (1, 4, 12):
        mdp = MDPUpperBound(model, 0.95, steps).values(states, steps)
        ours = np.array([arr.node_bound(s[None], steps, 0.95) for s in states])
        assert (ours >= mdp - 1e-9).all()
    if which == "rocksample":
        assert arr.at_most_one_groups()  # the robot's cell
        assert ours.max() < 0.5 * trivial_bound(arr.r_max(), 0.95, 12)[0]


def test_a_reused_planner_gives_the_same_tree(rocksample):
    """plan() reuses its tree and scratch buffers: a search after another one is the same
    as a fresh planner's (nothing left from the earlier tree is read)."""
    policy = BlindPolicy(rocksample.action_index("east"))
    d, first = _search(rocksample, policy, FK.COMPILED, trials=15)
    d.plan(ExactBelief.initial(rocksample), np.random.default_rng(99))
    d.plan(ExactBelief.initial(rocksample), np.random.default_rng(7))
    n = d.stats.vnodes
    again = (d.best_action(), d.stats.trials, d.stats.expansions, n, d.stats.qnodes,
             d.vf[:n].round(12).tolist(), d.qf[:d.stats.qnodes].round(12).tolist())
    assert again == first


@pytest.mark.parametrize("compiled", COMPILED)
def test_expansion_cap_stops_a_trial_where_it_is(rocksample, compiled):
    """Under a time budget each kernel call makes at most exp_cap expansions (status 4: the
    trial under way stops, is backed up and counted), so a move overruns its deadline by a
    few expansions at most; trial budgets pass no cap (0)."""
    policy = BlindPolicy(rocksample.action_index("east"))
    mod = FK if compiled else FK.twin()
    calls = []

    def spy(*args):
        status = mod.run_trials(*args)
        calls.append((args[-1], status))
        return status

    for budget in ({"time_per_move": 0.05, "trials": None}, {"time_per_move": None,
                                                               "trials": 5}):
        calls.clear()
        cfg = DespotConfig(K=12, D=30, rollout_depth=3, clock="cpu", epsilon=-1.0, **budget)
        d = FactoredDespot(rocksample, cfg, policy, compiled=compiled)
        d._mod = type("Spy", (), {"run_trials": staticmethod(spy),
                                  "init_root": staticmethod(mod.init_root)})
        d.plan(ExactBelief.initial(rocksample), np.random.default_rng(3))
        if budget["trials"] is None:
            assert calls[0] == (1, 4)  # one expansion, then back to the clock
            assert all(cap >= 1 for cap, _ in calls)
        else:
            assert all(cap == 0 for cap, _ in calls) and d.stats.trials == 5


def test_fast_seeds_are_draw_seeds():
    from popddl.solvers.factored import fast_seeds

    a, b = np.random.default_rng(5), np.random.default_rng(5)
    assert np.array_equal(fast_seeds(a, (7, 3)), draw_seeds(b, (7, 3)))
    assert a.random() == b.random()  # the Generators advanced alike


def test_prefix_bound_allows_stopping_early():
    m = np.array([-1.0, -1.0, 5.0, 5.0])
    ub = prefix_bound(m, 1.0, 3)
    assert ub[0] == pytest.approx(3.0)  # -1 - 1 + 5
    assert ub[3] == 0.0 and ub[2] == pytest.approx(5.0)
    ub = prefix_bound(np.full(4, -1.0), 0.9, 3, g=np.full(4, 10.0))
    assert ub[0] == pytest.approx(10.0)  # the first step may end the episode with +10


def test_engine_auto_counts_with_a_cap_and_a_clock(tiger, rocksample):
    assert bounded_reachable_count(tiger) == TabularModel.build(tiger).num_states
    assert choose_engine(tiger) == "tabular"
    assert bounded_reachable_count(rocksample, cap=10) is None
    assert choose_engine(rocksample, cap=10) == "factored"
    assert choose_engine(rocksample, seconds=0.0) == "factored"


def test_true_state_init_or_belief(rocksample):
    init = {true_start_state(rocksample, "init", np.random.default_rng(k)).tobytes()
            for k in range(10)}
    assert len(init) == 1  # :init states the rock qualities
    drawn = np.concatenate([true_start_state(rocksample, "belief", np.random.default_rng(k))
                            for k in range(10)])
    assert len({row.tobytes() for row in drawn}) > 1
    assert (rocksample.initial_belief().probability(drawn) > 0).all()
    with pytest.raises(ValueError, match="true_state"):
        true_start_state(rocksample, "prior", np.random.default_rng(0))


def test_cli_engine_and_true_state(capsys):
    from popddl.cli import main

    args = ["run", *TIGER, "--episodes", "2", "--trials", "5", "--seed", "2", "--json"]
    assert main([*args, "--engine", "factored", "--true-state", "init"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["episodes"] == 2
    assert main([*args, "--engine", "kernel"]) == 0  # the old name of tabular
    capsys.readouterr()
    assert main([*args, "--engine", "factored", "--solver", "pomcp"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    assert main([*args, "--engine", "factored", "--upper", "mdp"]) == 2
    assert "--upper mdp" in capsys.readouterr().err
    assert main([*args, "--engine", "tabular", "--upper", "relaxed"]) == 2
