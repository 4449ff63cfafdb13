"""The exact solver's Tiger values, model conformance, and bound soundness."""

import numpy as np
import pytest

from popddl.belief import ExactBelief
from popddl.model.protocol import INIT
from popddl.solvers.bounds import MDPUpperBound, StateIndex, TrivialUpperBound, reward_bound
from popddl.solvers.conformance import check_model
from popddl.solvers.exact import ExactSolver
from popddl.solvers.policies import BlindPolicy, RandomPolicy, rollout
from popddl.solvers.toys import RockSample, TableModel, Tiger, classic_tiger


@pytest.mark.parametrize("model", [Tiger(), classic_tiger(), RockSample(7, 8), RockSample(4, 3),
                                   TableModel(seed=0), TableModel(seed=5)],
                         ids=["tiger", "classic", "rs78", "rs43", "table0", "table5"])
def test_models_conform(model):
    assert check_model(model, np.random.default_rng(0)) == []


def test_conformance_catches_a_broken_likelihood():
    class Broken(Tiger):
        def observation_likelihood(self, states, action, observation):
            return np.full(len(states), 0.5)

    problems = check_model(Broken(), np.random.default_rng(0))
    assert any("likelihood" in p for p in problems)


def test_paper_tiger_optimal_values():
    assert ExactSolver(Tiger(), horizon=90, gamma=0.95).solve().value == pytest.approx(3.770, abs=5e-4)
    assert ExactSolver(Tiger(), horizon=90, gamma=1.0).solve().value == pytest.approx(5.160, abs=5e-4)


def test_exact_policy_listens_three_times_then_opens_the_other_door():
    m = Tiger()
    s = ExactSolver(m, horizon=50, gamma=0.95)
    b = ExactBelief.initial(m).update(m, INIT, m.NOTHING)
    assert s.action(b) == m.LISTEN
    b = b.update(m, m.LISTEN, m.HEAR_LEFT).update(m, m.LISTEN, m.HEAR_LEFT)
    assert s.action(b) == m.LISTEN  # 0.97 is not sure enough when opening ends the episode
    b = b.update(m, m.LISTEN, m.HEAR_LEFT)
    assert s.action(b) == m.OPEN_RIGHT
    q = s.q_values(b)
    assert q[m.OPEN_RIGHT] > q[m.LISTEN] > q[m.OPEN_LEFT]


def test_exact_horizon_one_is_best_immediate_reward():
    m = TableModel(seed=2)
    b = ExactBelief.initial(m)
    s = ExactSolver(m, horizon=1, gamma=0.9)
    best = max(float(np.sum(b.probs[:, None] * p * r))
               for a in range(m.num_actions)
               for _, p, r in [m.successors(b.states, a)])
    assert s.value(b, 1) == pytest.approx(best)


@pytest.mark.parametrize(("model", "h"), [(Tiger(), 12), (classic_tiger(), 12),
                                          (TableModel(seed=3), 4)],
                         ids=["tiger", "classic", "table"])
def test_mdp_bound_dominates_exact_pomdp_values(model, h):
    gamma = 0.95
    ub = MDPUpperBound(model, gamma, h)
    b0 = ExactBelief.initial(model)
    exact = ExactSolver(model, horizon=h, gamma=gamma)
    for i, s in enumerate(b0.states):
        point = ExactBelief(s[None, :], np.array([1.0]))
        for steps in (1, h // 2, h):
            assert ub.values(s[None, :], steps)[0] >= exact.value(point, steps) - 1e-9, (i, steps)
    triv = TrivialUpperBound(reward_bound(model), gamma)
    assert np.all(triv.values(ub.index.states, h) >= ub.values(ub.index.states, h) - 1e-9)


def test_state_index_lookup_multiword():
    states = np.array([[1, 2], [3, 4], [1, 5], [0, 0]], dtype=np.uint64)
    ix = StateIndex(states)
    found = ix.lookup(np.array([[3, 4], [9, 9], [1, 5]], dtype=np.uint64))
    assert found[1] == -1
    assert ix.states[found[0]].tolist() == [3, 4] and ix.states[found[2]].tolist() == [1, 5]


def test_rollout_values_and_blind_choice():
    m = Tiger()
    states = np.array([[0], [1]] * 50, dtype=np.uint64)
    seeds = np.arange(100 * 5, dtype=np.uint64).reshape(100, 5)
    v = rollout(m, BlindPolicy(m.LISTEN), states, seeds, 0, 5, 0.5)
    assert v == pytest.approx(np.full(100, -(1 + 0.5 + 0.25 + 0.125 + 0.0625)))
    # opening a door ends the paper's Tiger: one reward only
    v = rollout(m, BlindPolicy(m.OPEN_LEFT), states, seeds, 0, 5, 0.5)
    assert set(v.tolist()) == {10.0, -100.0}
    assert BlindPolicy.best(m, states, 0.95, 20, np.random.default_rng(0)).action == m.LISTEN
    rs = RockSample(7, 8)
    b = rs.initial_belief().sample(64, np.random.default_rng(0))
    assert BlindPolicy.best(rs, b, 0.95, 20, np.random.default_rng(0)).action == rs.EAST


def test_random_policy_only_picks_applicable_actions():
    m = TableModel(seed=4)
    states = m._pack(np.repeat(np.arange(m.S), 200))
    u = np.random.default_rng(0).random(len(states))
    acts = RandomPolicy().actions(m, states, u)
    assert np.all(m.applicable(states)[np.arange(len(states)), acts])
    # every applicable action of state 0 is used
    ok0 = np.flatnonzero(m.allowed[0])
    assert set(acts[:200].tolist()) == set(ok0.tolist())
