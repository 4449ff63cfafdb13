"""An action whose precondition fails in every scenario of a node is never offered there.

The regression: the kernel DESPOT checked the root gap before expanding the root; when the
default policy's value already met the upper bound (gap 0 at b0), the search stopped with
an unexpanded root and returned action 0, inapplicable in every state of the belief (the
README tour's learned drawer domain repeated ``close_object_on_left`` on a closed drawer at
-100 per step). The root is now always expanded, so the choice is among applicable actions.
"""

import numpy as np
import pytest

from popddl.belief import ExactBelief
from popddl.solvers import kernels
from popddl.solvers.bounds import MDPUpperBound
from popddl.solvers.despot import Despot, DespotConfig
from popddl.solvers.policies import BlindPolicy
from popddl.solvers.pomcp import PomcpConfig
from popddl.solvers.tabular import TabularDespot, TabularModel, TabularPomcp

ground = pytest.importorskip("popddl.ground")

DOMAIN = """(define (domain pruned)
  (:requirements :strips :pomdp)
  (:predicates (open-door) (done))
  (:observables (obs-nothing))
  (:functions (total-reward))
  (:action close
    :parameters ()
    :precondition (open-door)
    :effect (and (not (open-door)) (decrease (total-reward) 1)))
  (:action open
    :parameters ()
    :precondition (not (open-door))
    :effect (and (open-door) (decrease (total-reward) 1)))
  (:action finish
    :parameters ()
    :precondition ()
    :effect (and (done) (increase (total-reward) 10))))
"""
PROBLEM = """(define (problem pruned-1)
  (:domain pruned)
  (:init-belief)
  (:goal (done))
  (:metric maximize (total-reward)))
"""


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    d = tmp_path_factory.mktemp("pruned")
    (d / "domain.pddl").write_text(DOMAIN)
    (d / "problem.pddl").write_text(PROBLEM)
    return ground.load_model(str(d / "domain.pddl"), str(d / "problem.pddl"))


def _config(**kw):
    return DespotConfig(**{"K": 20, "D": 5, "rollout_depth": 3, "time_per_move": None,
                           "trials": 5, **kw})


def _setup(model):
    close, finish = model.action_index("close"), model.action_index("finish")
    assert close == 0  # the old fallback returned action 0
    b0 = ExactBelief.initial(model)
    assert not model.applicable_action(b0.sample(4, np.random.default_rng(0)), close).any()
    return close, finish, b0


@pytest.mark.parametrize("compiled", [False, True] if kernels.COMPILED else [False])
def test_kernel_despot_with_a_closed_gap_at_b0_picks_an_applicable_action(model, compiled):
    close, finish, b0 = _setup(model)
    cfg = _config()
    tab = TabularModel.build(model)
    ub = MDPUpperBound(model, cfg.gamma, cfg.D).values(tab.index.states, cfg.D)
    d = TabularDespot(model, cfg, tab, ub, BlindPolicy(finish), compiled=compiled)
    assert d.plan(b0, np.random.default_rng(1)) == finish
    # the default policy's value met the bound at once: the gap was closed at b0 ...
    assert d.stats.root_lower == pytest.approx(d.stats.root_upper)
    # ... and the root was still expanded, offering only what holds in some scenario
    first, nq = int(d.vi[0, kernels.V_FIRST_Q]), int(d.vi[0, kernels.V_NQ])
    offered = {int(d.qi[q, kernels.Q_ACTION]) for q in range(first, first + nq)}
    assert close not in offered and finish in offered
    # every expanded node of the tree offers only actions applicable in one of its scenarios
    for node in range(d.stats.vnodes):
        f, n = int(d.vi[node, kernels.V_FIRST_Q]), int(d.vi[node, kernels.V_NQ])
        if f < 0:
            continue
        s0, c = int(d.vi[node, kernels.V_START]), int(d.vi[node, kernels.V_COUNT])
        app = tab.app[d.pool_s[s0:s0 + c]].any(axis=0)
        for q in range(f, f + n):
            assert app[int(d.qi[q, kernels.Q_ACTION])]


def test_numpy_despot_never_offers_the_inapplicable_action(model):
    close, finish, b0 = _setup(model)
    cfg = _config()
    d = Despot(model, cfg, MDPUpperBound(model, cfg.gamma, cfg.D), BlindPolicy(finish))
    assert d.plan(b0, np.random.default_rng(1)) == finish
    assert close not in d.root_action_values()


@pytest.mark.parametrize("compiled", [False, True] if kernels.COMPILED else [False])
def test_kernel_pomcp_with_no_tried_action_falls_back_to_an_applicable_one(model, compiled):
    close, _, b0 = _setup(model)
    p = TabularPomcp(model, PomcpConfig(trials=1, time_per_move=None, depth=3, particles=10),
                     TabularModel.build(model), BlindPolicy(close), compiled=compiled)
    p.plan(b0, np.random.default_rng(0))
    p.qN[:model.num_actions] = 0  # as if no simulation had returned (the old answer: 0)
    a = p.best_action()
    assert a != close
    assert model.applicable_action(b0.sample(1, np.random.default_rng(0)), a).all()
