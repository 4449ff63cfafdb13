"""The factored engine's goal-directed default policy and its step-cost upper bound, on a
small tabletop (the world's true domain, 2 drawers, 1 cup, 2 blocks, report action: the
only positive reward is the +500 of a report made while the goal holds)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from popddl.belief import ExactBelief
from popddl.solvers import factored_kernels as FK
from popddl.solvers.despot import DespotConfig
from popddl.solvers.factored import FactoredArrays, FactoredDespot, default_policy
from popddl.solvers.policies import BlindPolicy, RelaxedPolicy
from popddl.solvers.tabular import TabularModel

ground = pytest.importorskip("popddl.ground")
ROOT = Path(__file__).resolve().parents[2]
GAMMA = 0.99


@pytest.fixture(scope="module")
def tabletop(tmp_path_factory):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_tabletop_large as bench
    finally:
        sys.path.pop(0)
    out = tmp_path_factory.mktemp("tabletop")
    domain, problem = bench.task_text(2, 1, 2, 2, 0)
    (out / "domain.pddl").write_text(domain)
    (out / "problem.pddl").write_text(problem)
    return ground.load_model(str(out / "domain.pddl"), str(out / "problem.pddl"))


def _has(model, s, name):
    i = list(model.atom_names).index(name)
    return bool((int(s[i >> 6]) >> (i & 63)) & 1)


def _unsolved(model):
    """b0 states where the goal does not hold (the two blocks in different drawers)."""
    s = model.initial_belief().sample(64, np.random.default_rng(1))
    keep = [x for x in s if _has(model, x, "(in b0 d0)") != _has(model, x, "(in b1 d0)")]
    assert keep
    return np.array(keep)


def _one_state_default(model, s, policy, compiled):
    cfg = DespotConfig(K=1, D=30, rollout_depth=25, time_per_move=None, trials=1, gamma=GAMMA)
    d = FactoredDespot(model, cfg, policy, compiled=compiled)
    d.plan(ExactBelief(s[None], np.ones(1)), np.random.default_rng(0))
    return d


@pytest.mark.parametrize("compiled", [False, True] if FK.COMPILED else [False])
def test_goal_directed_default_reaches_the_goal_where_blind_does_not(tabletop, compiled):
    """From a known state with the blocks apart, the blind policy (report: the best single
    action from b0) reports falsely (-100); the goal-directed plan moves a block, closes
    the drawers and reports with the goal holding. +500 is the model's only positive
    reward and the plan's steps cost about 20 each, so a positive value means it got
    there; the upper bound is above it."""
    m = tabletop
    report = m.action_index("report_completion")
    s = _unsolved(m)[0]
    blind = _one_state_default(m, s, BlindPolicy(report), compiled)
    goal = _one_state_default(m, s, RelaxedPolicy(report), compiled)
    assert float(blind.vf[0, FK.V_DEFAULT]) == pytest.approx(-100.0)
    lo = float(goal.vf[0, FK.V_DEFAULT])
    assert 500.0 * GAMMA ** 25 - 25 * 26.0 < lo < 500.0
    assert lo > 0.0
    assert lo <= float(goal.vf[0, FK.V_UPPER]) + 1e-9
    plan = [m.action_names[a] for a in goal._work[0][15][:12]]
    i = plan.index("(report_completion)")
    assert any(a.startswith("(close_object") for a in plan[:i])  # the relaxation forgets it


@pytest.mark.skipif(not FK.COMPILED, reason="numba (the 'fast' extra) not installed")
def test_goal_directed_search_equals_its_twin(tabletop):
    """The compiled and interpreted kernels build the same tree with the goal plan."""
    m = tabletop
    report = m.action_index("report_completion")
    trees = []
    for compiled in (True, False):
        cfg = DespotConfig(K=16, D=10, rollout_depth=8, time_per_move=None, trials=6,
                           gamma=GAMMA, debug=True)
        d = FactoredDespot(m, cfg, RelaxedPolicy(report), compiled=compiled)
        d.plan(ExactBelief.initial(m), np.random.default_rng(5))
        n, nq = d.stats.vnodes, d.stats.qnodes
        trees.append((d.best_action(), d.stats.trials, d.stats.expansions, n, nq,
                      d.vf[:n].round(9).tolist(), d.qf[:nq].round(9).tolist()))
    assert trees[0] == trees[1]


def test_step_cost_bound_is_admissible_and_tighter(tabletop):
    """Every reachable state's relaxed bound (a one-scenario node) is at least its fully
    observable optimum over the same steps, which bounds every policy; with the step costs
    it is below the +500 the report pays wherever the goal needs moves first (without
    them it was 500 in every state)."""
    from popddl.solvers.bounds import MDPUpperBound

    m = tabletop
    arr = FactoredArrays(m)
    states = TabularModel.build(m).index.states
    states = states[~m.is_terminal(states)]
    for steps in (1, 4, 12):
        mdp = MDPUpperBound(m, GAMMA, steps).values(states, steps)
        ours = np.array([arr.node_bound(s[None], steps, GAMMA) for s in states])
        assert (ours >= mdp - 1e-9).all()
    apart = _unsolved(m)
    for s in apart:
        assert arr.node_bound(s[None], 12, GAMMA) < 500.0 - 20.0


def test_the_bound_is_above_what_the_search_finds(tabletop):
    """debug: the search raises when a node's lower bound exceeds its upper bound."""
    m = tabletop
    cfg = DespotConfig(K=40, D=20, rollout_depth=15, time_per_move=None, trials=40,
                       gamma=GAMMA, debug=True)
    d = FactoredDespot(m, cfg, RelaxedPolicy(m.action_index("report_completion")))
    d.plan(ExactBelief.initial(m), np.random.default_rng(2))
    assert d.stats.root_lower <= d.stats.root_upper + 1e-9
    n = d.stats.vnodes
    assert (d.vf[:n, FK.V_LOWER] <= d.vf[:n, FK.V_UPPER] + 1e-9).all()


def test_library_default_policy_is_the_cli_auto_choice(tabletop):
    """FactoredDespot(policy=None) takes the relaxed policy over the best blind action,
    as `popddl run --rollout auto` does on the factored DESPOT."""
    from popddl.cli.run import make_planner

    cfg = DespotConfig(K=8, D=5, rollout_depth=4, time_per_move=None, trials=1, gamma=GAMMA)
    d = FactoredDespot(tabletop, cfg)
    pol = default_policy(tabletop, cfg)
    assert isinstance(pol, RelaxedPolicy)
    assert d.policy_code == -2 - pol.blind
    cli = make_planner(tabletop, "despot", gamma=GAMMA, time_per_move=None, trials=1, depth=5,
                       scenarios=8, rollout_depth=4, lambda_=0.0, xi=0.95, upper="auto",
                       rollout="auto", r_max=None, c=10.0, horizon=90, seed=0,
                       engine="factored")()
    assert cli.policy_code == d.policy_code


@pytest.mark.parametrize("compiled", [False, True] if FK.COMPILED else [False])
def test_noise_readings_do_not_split_a_node(tabletop, compiled):
    """Looking at the cup in front of a closed drawer: every scenario's closed drawers give
    their 0.7 / 0.3 readings by the same ground rules (noise), and only the cup's liquid
    tells the scenarios apart, so the look has at most two children (one per reading of
    the liquid) with the merge and many without it; opening the free drawer splits by
    what it holds."""
    m = tabletop
    look = m.action_index("look_into_object_in_front_of_object_on_right c0 d1")
    report = m.action_index("report_completion")
    kids = {}
    for merge in (True, False):
        cfg = DespotConfig(K=60, D=6, rollout_depth=4, time_per_move=None, trials=1,
                           gamma=GAMMA)
        d = FactoredDespot(m, cfg, BlindPolicy(report), compiled=compiled, merge_noise=merge)
        d.plan(ExactBelief.initial(m), np.random.default_rng(4))
        first, nq = int(d.vi[0, FK.V_FIRST_Q]), int(d.vi[0, FK.V_NQ])
        kids[merge] = {int(d.qi[q, FK.Q_ACTION]): int(d.qi[q, FK.Q_NV])
                       for q in range(first, first + nq)}
    assert 1 <= kids[True][look] <= 2
    assert kids[False][look] > 10
    opened = m.action_index("open_object_on_left d0")
    assert kids[True][opened] >= 3  # b0 and b1 each in d0 or not, seen once it is open


def test_the_search_observes_the_readings_that_matter(tabletop):
    """observe="relevant" (the default): the search's observation function keeps the
    readings of atoms that are uncertain in b0 and appear in a positive reward's
    condition, here where the two goal blocks are; the cup's liquid (only a penalty
    depends on it) is left out, so a look at the cup no longer splits the root. Bad
    values are refused."""
    m = tabletop
    arr = FactoredArrays(m)
    keep = arr.relevant_observables()
    names = list(m.observable_names)
    kept = {n for i, n in enumerate(names) if (int(keep[i >> 6]) >> (i & 63)) & 1}
    assert kept == {f"(obs_in b{b} d{d})" for b in (0, 1) for d in (0, 1)}
    look = m.action_index("look_into_object_in_front_of_object_on_right c0 d1")
    kids = {}
    for observe in ("relevant", "all"):
        cfg = DespotConfig(K=60, D=6, rollout_depth=4, time_per_move=None, trials=1,
                           gamma=GAMMA)
        d = FactoredDespot(m, cfg, BlindPolicy(m.action_index("report_completion")),
                           observe=observe)
        d.plan(ExactBelief.initial(m), np.random.default_rng(4))
        first, nq = int(d.vi[0, FK.V_FIRST_Q]), int(d.vi[0, FK.V_NQ])
        kids[observe] = {int(d.qi[q, FK.Q_ACTION]): int(d.qi[q, FK.Q_NV])
                         for q in range(first, first + nq)}
    assert kids["relevant"][look] == 1
    assert kids["all"][look] == 2
    with pytest.raises(ValueError, match="observe"):
        FactoredDespot(m, DespotConfig(K=4, D=2, trials=1, time_per_move=None),
                       observe="everything")


def test_cli_search_observe_and_merge_noise(capsys):
    """``popddl run --search-observe all --no-merge-noise`` reaches the factored DESPOT and
    is recorded in the run's configuration; on another engine or solver either flag is a
    usage error that names it; an unknown value is refused by the option itself."""
    import json

    from popddl.cli import main

    tiger = (str(ROOT / "examples/tiger/domain.pddl"), str(ROOT / "examples/tiger/problem.pddl"))
    args = ["run", *tiger, "--episodes", "1", "--trials", "5", "--seed", "2", "--json"]
    assert main([*args, "--engine", "factored", "--search-observe", "all",
                 "--no-merge-noise"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["episodes"] == 1
    assert out["config"]["search_observe"] == "all"
    assert out["config"]["merge_noise"] is False
    assert main([*args, "--engine", "tabular", "--search-observe", "all"]) == 2
    err = capsys.readouterr().err
    assert "--search-observe needs --engine factored" in err and "--engine tabular" in err
    assert main([*args, "--engine", "factored", "--solver", "pomcp", "--no-merge-noise"]) == 2
    assert "--merge-noise needs --engine factored" in capsys.readouterr().err
    assert main([*args, "--engine", "factored", "--search-observe", "everything"]) == 2
    assert "everything" in capsys.readouterr().err
