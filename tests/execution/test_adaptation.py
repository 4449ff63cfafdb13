import numpy as np
import pytest

from popddl.execution import Agent, StepFeedback
from popddl.execution.adaptation import AdaptedModel, DirichletAdaptation
from popddl.model.random import draw_seeds
from popddl.solvers.toys import Tiger


def _states(model, n=200, seed=0):
    return model.initial_belief().sample(n, np.random.default_rng(seed))


def test_actions_the_model_never_expects_to_change_anything_are_not_adapted():
    model = AdaptedModel(Tiger())
    assert model.record(Tiger.LISTEN, False, _states(model)) is None
    assert model.noop == {}


def test_failures_raise_the_no_effect_posterior_and_the_noop_rate():
    model = AdaptedModel(Tiger(), DirichletAdaptation(pseudo_count=4.0))
    states = _states(model)
    pis = [model.record(Tiger.OPEN_LEFT, False, states) for _ in range(3)]
    # prior 4 * (1, 0.01) / 1.01 (the floor keeps "no effect" possible), then three counts
    a0 = 4 * 0.01 / 1.01
    assert pis == pytest.approx([(a0 + k) / (4 + k) for k in (1, 2, 3)])
    assert model.success_probability(Tiger.OPEN_LEFT) == pytest.approx(1 - pis[-1])
    q = model.noop[Tiger.OPEN_LEFT]
    assert q == pytest.approx(pis[-1])  # the model itself never fails: q = pi
    # stepping: about a fraction q of the transitions are now no-ops paying the action cost
    s = _states(model, 4000, 1)
    batch = model.step(s, Tiger.OPEN_LEFT, draw_seeds(np.random.default_rng(2), len(s)))
    stayed = np.all(batch.next_states == s, axis=1)
    assert abs(stayed.mean() - q) < 0.03
    assert np.all(batch.outcomes[stayed] == -2) and not batch.terminal[stayed].any()
    # successors agree with step: an extra no-op column with probability q
    nxt, probs, _rew = model.successors(s[:5], Tiger.OPEN_LEFT)
    assert np.allclose(probs.sum(axis=1), 1.0) and np.allclose(probs[:, -1], q)
    assert np.all(nxt[:, -1] == s[:5])


def test_successes_bring_it_back_but_never_below_the_model():
    model = AdaptedModel(Tiger(), DirichletAdaptation(pseudo_count=4.0))
    states = _states(model)
    model.record(Tiger.OPEN_LEFT, False, states)
    for _ in range(20):
        model.record(Tiger.OPEN_LEFT, True, states)
    assert model.noop[Tiger.OPEN_LEFT] < 0.05


def test_agent_records_outcome_labels_into_the_adapted_model():
    from popddl.belief import ParticleBelief

    model = AdaptedModel(Tiger())
    rng = np.random.default_rng(0)
    agent = Agent(model, ParticleBelief.initial(model, 100, rng), lambda b, r: Tiger.OPEN_LEFT, rng)
    agent.update(Tiger.OPEN_LEFT, StepFeedback(reward=-1.0, success=False), None)
    assert agent.adapted and agent.adapted[-1][0] == "open-left"
    assert agent.adapted[-1][1] == pytest.approx(model.success_probability(Tiger.OPEN_LEFT))


def test_mixed_action_steps_keep_the_adapted_no_ops():
    from popddl.solvers.policies import step_mixed

    class WithStepMany(Tiger):
        def step_many(self, states, actions, seeds):  # would bypass the adaptation
            raise AssertionError("the wrapped model's step_many was used")

    model = AdaptedModel(WithStepMany())
    model.noop = {1: 1.0, 2: 1.0}  # opening a door never takes effect
    states = np.array([[0], [1]], dtype=np.uint64)
    nxt, _, _, term = step_mixed(model, states, np.array([1, 2]), np.array([5, 6], np.uint64))
    assert np.array_equal(nxt, states) and not term.any()
