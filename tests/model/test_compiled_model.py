"""The compiled model: protocol conformance, transitions, rewards, goal, inapplicable
actions, PPDDL residual branches, the initial belief, check_model and the symbol index."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from ground.helpers import (
    OFFICIAL,
    REF,
    corrected_official_problem,
    example_pairs,
    parse_pair,
    reachable_states,
    reference_pairs,
)

from popddl.ground import check_model, compile_model, ground, load_model
from popddl.model.protocol import INIT, EnumerableModel, InitialBelief, POMDPModel
from popddl.model.random import draw_seeds

TIGER = """
(define (domain tiger) (:requirements :typing :probabilistic-effects)
  (:types door) (:constants d_left d_right - door)
  (:predicates (tiger-at ?d - door) (opened))
  (:observables (obs-hear ?d - door))
  (:action listen :parameters () :precondition (not (opened)) :effect (decrease (total-reward) 1))
  (:action open :parameters (?d - door) :precondition (not (opened))
    :effect (and (opened)
      (when (tiger-at ?d) (decrease (total-reward) 100))
      (when (not (tiger-at ?d)) (increase (total-reward) 10))))
  (:observation hear :last-action listen :parameters (?d - door) :condition (tiger-at ?d)
    :distribution (probabilistic 0.85 (obs-hear ?d) 0.15 (and))))
"""
TIGER_PROBLEM = """
(define (problem tp) (:domain tiger)
  (:init-belief (oneof (and (tiger-at d_left)) (and (tiger-at d_right))))
  (:goal (opened)) (:goal-reward 7))
"""


@pytest.fixture(scope="module")
def tiger():
    d, p = parse_pair(TIGER, TIGER_PROBLEM)
    return compile_model(ground(d, p))


@pytest.fixture(scope="module")
def official(tmp_path_factory):
    return load_model(OFFICIAL / "domain.pddl", corrected_official_problem(tmp_path_factory.mktemp("off")))


def test_protocol_conformance(tiger, official):
    for m in (tiger, official):
        assert isinstance(m, POMDPModel) and isinstance(m, EnumerableModel)
        assert isinstance(m.initial_belief(), InitialBelief)
        rng = np.random.default_rng(0)
        s = m.initial_belief().sample(64, rng)
        assert s.dtype == np.uint64 and s.shape == (64, m.state_words)
        app = m.applicable(s)
        assert app.dtype == bool and app.shape == (64, m.num_actions)
        a = int(np.flatnonzero(app[0])[0])
        out = m.step(s, a, draw_seeds(rng, 64))
        assert out.next_states.dtype == np.uint64 and out.next_states.shape == s.shape
        assert out.rewards.dtype == np.float64 and out.observations.dtype == np.int64
        assert out.terminal.dtype == bool and out.outcomes.dtype == np.int32
        assert isinstance(m.action_name(a), str) and isinstance(m.observation_name(int(out.observations[0])), str)
        nxt, probs, rew = m.successors(s[:3], a)
        assert nxt.shape[:2] == probs.shape == rew.shape and nxt.shape[2] == m.state_words
        assert np.allclose(probs.sum(axis=1), 1.0)
        ids, p = m.observation_distribution(s[0], INIT)
        assert ids.dtype == np.int64 and abs(p.sum() - 1) < 1e-12
        assert m.is_terminal(s).shape == (64,)


def test_same_seed_same_trace(official):
    m = official
    rng = np.random.default_rng(11)
    s = m.initial_belief().sample(200, rng)
    seeds = draw_seeds(rng, 200)
    a = m.action_index("(pick_up_object_in_object_on_left blue_block yellow_drawer)")
    s = s | m.state_from_atoms(["(open yellow_drawer)"])
    one, two = m.step(s, a, seeds), m.step(s, a, seeds)
    for x, y in zip(one, two, strict=True):
        assert np.array_equal(x, y)
    # outcome frequencies follow the table (0.636364 success when applicable)
    ok = m.applicable(s)[:, a]
    big = np.repeat(s[ok][:1], 20_000, axis=0)
    out = m.step(big, a, draw_seeds(rng, 20_000))
    f = (out.outcomes == 0).mean()
    assert abs(f - 0.636364) < 4.5 * np.sqrt(0.25 / 20_000)


def test_transition_is_step_without_its_observation(official, tiger):
    for m in (official, tiger):
        rng = np.random.default_rng(5)
        states = reachable_states(m, rng, limit=25)
        for a in range(m.num_actions):  # applicable or not: both paths agree
            seeds = draw_seeds(rng, len(states))
            full = m.step(states, a, seeds)
            nxt, rew, term = m.transition(states, a, seeds)
            assert np.array_equal(nxt, full.next_states)
            assert np.array_equal(rew, full.rewards)
            assert np.array_equal(term, full.terminal)


def test_step_agrees_with_successors(official):
    m = official
    rng = np.random.default_rng(2)
    states = reachable_states(m, rng, limit=25)
    for s in states[:10]:
        for a in np.flatnonzero(m.applicable(s[None, :])[0]):
            nxt, probs, rew = m.successors(s[None, :], int(a))
            n = 4000
            out = m.step(np.repeat(s[None, :], n, axis=0), int(a), draw_seeds(rng, n))
            counts = Counter((o.tobytes(), r) for o, r in zip(out.next_states, out.rewards, strict=True))
            expect = Counter()
            for k in range(nxt.shape[1]):
                expect[(nxt[0, k].tobytes(), rew[0, k])] += probs[0, k]
            for key, p in expect.items():
                assert abs(counts.get(key, 0) / n - p) <= 4.5 * np.sqrt(p * (1 - p) / n) + 1e-9
            assert set(counts) <= {k for k, p in expect.items() if p > 0}


def test_goal_terminal_and_rewards(tiger):
    m = tiger
    left = m.state_from_atoms(["(tiger-at d_left)"])
    a_left, a_right = m.action_index("open d_left"), m.action_index("(open d_right)")
    out = m.step(np.stack([left, left]), a_left, np.array([1, 2], dtype=np.uint64))
    # conditional reward on the pre-state plus the goal reward, and the goal ends it
    assert out.rewards.tolist() == [-100 + 7, -100 + 7]
    assert out.terminal.all()
    out = m.step(left[None, :], a_right, np.array([3], dtype=np.uint64))
    assert out.rewards.tolist() == [10 + 7]
    listen = m.action_index("listen")
    out = m.step(left[None, :], listen, np.array([3], dtype=np.uint64))
    assert out.rewards.tolist() == [-1.0] and not out.terminal[0]
    nxt, probs, rew = m.successors(left[None, :], a_left)
    assert rew[0, 0] == -93 and probs[0, 0] == 1.0
    assert m.is_terminal(nxt[0]).all()


def test_inapplicable_action(tiger):
    m = tiger
    done = m.state_from_atoms(["(tiger-at d_left)", "(opened)"])
    listen = m.action_index("listen")
    assert not m.applicable(done[None, :])[0].any()
    out = m.step(done[None, :], listen, np.array([9], dtype=np.uint64))
    assert np.array_equal(out.next_states[0], done)
    assert out.rewards[0] == m.inapplicable_reward == -100.0
    assert out.outcomes[0] == -1
    # the observation is sampled in the unchanged state after the action
    assert out.observations[0] == m.observe(done[None, :], listen, np.array([9], dtype=np.uint64))[0]
    nxt, probs, rew = m.successors(done[None, :], listen)
    assert probs[0].tolist()[0] == 1.0 and rew[0, 0] == -100.0 and np.array_equal(nxt[0, 0], done)


def test_inapplicable_reward_is_configurable():
    from popddl.ground import GroundConfig

    d, p = parse_pair(TIGER, TIGER_PROBLEM)
    m = compile_model(ground(d, p, GroundConfig(inapplicable_reward=-3.5)))
    assert m.inapplicable_reward == -3.5


def test_ppddl_residual_branch():
    d, p = parse_pair("""
    (define (domain flip) (:requirements :probabilistic-effects :rewards)
      (:predicates (up) (down))
      (:action toss :parameters () :effect (and (increase (reward) 2)
         (probabilistic 0.25 (up) 1/4 (down)))))
    """, "(define (problem fp) (:domain flip) (:init))", dialect="ppddl")
    m = compile_model(ground(d, p))
    assert m.outcome_count(0) == 3
    s = np.zeros((1, m.state_words), dtype=np.uint64)
    nxt, probs, rew = m.successors(s, 0)
    got = {m.describe_state(nxt[0, k]): probs[0, k] for k in range(3)}
    assert got == pytest.approx({"(up)": 0.25, "(down)": 0.25, "(no fluent atom true)": 0.5})
    assert rew[0].tolist() == [2.0, 2.0, 2.0]
    assert m.out_label[m.out_start[0] + 2] == ("residual",)


def test_po_pddl_weights_are_normalized():
    d, p = parse_pair("""
    (define (domain w) (:predicates (a) (b))
      (:action go :parameters () :effect (probabilistic 0.636364 (a) 0.363636 (b) 1 (and))))
    """, "(define (problem wp) (:domain w) (:init-belief))")
    m = compile_model(ground(d, p))
    assert m.out_prob.sum() == pytest.approx(1.0)
    assert m.out_prob.tolist() == pytest.approx([0.318182, 0.181818, 0.5])


def test_reference_residuals():
    m = load_model(REF / "ppddl/ippc08/triangle-tireworld/domain.pddl", REF / "ppddl/ippc08/triangle-tireworld/p01.pddl")
    a = next(i for i, n in enumerate(m.action_names) if n.startswith("(move-car"))
    labels = m.out_label[m.out_start[a]:m.out_start[a + 1]]
    assert ("residual",) in labels
    assert m.out_prob[m.out_start[a]:m.out_start[a + 1]].sum() == pytest.approx(1.0)


def test_initial_belief_sampling_matches_enumeration(official):
    b = official.initial_belief()
    states, probs = b.enumerate()
    assert len(states) == 16 and probs.sum() == pytest.approx(1.0)
    assert np.allclose(b.probability(states), probs)
    rng = np.random.default_rng(4)
    n = 40_000
    sample = b.sample(n, rng)
    counts = Counter(x.tobytes() for x in sample)
    for s, p in zip(states, probs, strict=True):
        assert abs(counts.get(s.tobytes(), 0) / n - p) <= 4.5 * np.sqrt(p * (1 - p) / n)
    assert set(counts) <= {s.tobytes() for s in states}
    with pytest.raises(Exception, match="too large"):
        b.enumerate(limit=8)


def test_true_initial_state(official, tiger):
    rng = np.random.default_rng(0)
    s0 = official.true_initial_state(rng)
    assert official.describe_state(s0) == (
        "(gripper_empty) (in_front_of green_cup green_drawer) (in_front_of pink_cup yellow_drawer) "
        "(on_top_of black_box green_drawer)")
    # no :init: sampled from the belief (both doors over seeds)
    seen = {tiger.describe_state(tiger.true_initial_state(np.random.default_rng(k))) for k in range(20)}
    assert seen == {"(tiger-at d_left)", "(tiger-at d_right)"}


def test_symbol_index(official):
    m = official
    i = m.atom_index("in blue_block green_drawer")
    assert i == m.atom_index("(in blue_block green_drawer)") == m.atom_index("(IN  blue_block green_drawer)")
    assert m.atom_names[i] == "(in blue_block green_drawer)"
    a = m.action_index("(open_object_on_left green_drawer)")
    assert m.schema_names[m.action_schema[a]] == "open_object_on_left"
    assert m.action_args[a] == ("green_drawer",)
    with pytest.raises(KeyError):
        m.atom_index("(in nothing nowhere)")


def all_compiled():
    pairs = reference_pairs() + example_pairs()
    return pairs


@pytest.mark.parametrize("pair", all_compiled(), ids=lambda p: (p[1] or p[0]).split("/")[-1])
def test_check_model_on_every_file(pair):
    m = load_model(*pair)
    assert check_model(m) == []


def test_check_model_official(official):
    assert check_model(official) == []


def test_check_model_finds_broken_tables(official):
    m = load_model(OFFICIAL / "domain.pddl", corrected_official_problem(__import__("tempfile").mkdtemp()))
    a = m.action_index("(pick_up_object_in_object_on_left blue_block yellow_drawer)")
    m.out_prob[m.out_start[a]] = 0.5
    m._rule_branches[0][0] = (0.9, *m._rule_branches[0][0][1:])
    m._belief.factors[0][1][0] = 0.7
    found = check_model(m)
    codes = [(d.code, d.breadcrumb[0]) for d in found]
    assert len(found) == 3 and all(c == "G040" for c, _ in codes)
    assert found[0].file.endswith("domain.pddl") and found[0].line > 0
    assert found[2].file.endswith(".pddl") and found[2].line > 0
    with pytest.raises(Exception, match="G040"):
        check_model(m, raise_errors=True)


def test_multiword_states_beyond_64_atoms():
    n = 70
    d, p = parse_pair("""
    (define (domain wide) (:types c)
      (:predicates (on ?c - c) (lit ?c - c))
      (:action light :parameters (?c - c) :precondition (on ?c) :effect (and (lit ?c) (not (on ?c)))))
    """, f"""(define (problem wp) (:domain wide) (:objects {' '.join(f'c{i}' for i in range(n))} - c)
      (:init-belief {' '.join(f'(prob (on c{i}) 0.5)' for i in range(n))}) (:goal (lit c69)))""")
    m = compile_model(ground(d, p))
    assert len(m.atom_names) == 2 * n and m.state_words == 3
    s = m.state_from_atoms(["(on c69)", "(on c0)"])
    a = m.action_index("light c69")
    out = m.step(s[None, :], a, np.array([0], dtype=np.uint64))
    assert m.atoms_of(out.next_states[0]) == ["(on c0)", "(lit c69)"]
    assert out.terminal[0]
    assert m.applicable(s[None, :])[0].sum() == 2


def test_set_outcome_probabilities(official):
    m = load_model(OFFICIAL / "domain.pddl", corrected_official_problem(__import__("tempfile").mkdtemp()))
    a = m.action_index("(pick_up_object_in_object_on_left blue_block yellow_drawer)")
    assert m.num_outcomes(a) == 2 and m.action_key(a) == m.action_names[a]
    assert m.outcome_probabilities(a) == pytest.approx([0.636364, 0.363636])
    m.set_outcome_probabilities(a, [0.9, 0.1])
    s = m.state_from_atoms(["(gripper_empty)", "(open yellow_drawer)", "(in blue_block yellow_drawer)"])
    out = m.step(np.repeat(s[None, :], 20_000, axis=0), a, draw_seeds(np.random.default_rng(0), 20_000))
    assert abs((out.outcomes == 0).mean() - 0.9) < 4.5 * np.sqrt(0.09 / 20_000)
    assert m.successors(s[None, :], a)[1][0].tolist() == pytest.approx([0.9, 0.1])
    assert check_model(m) == []
    with pytest.raises(ValueError):
        m.set_outcome_probabilities(a, [0.5, 0.2])


@pytest.mark.parametrize("pair", [p for p in all_compiled() if "rectangle" not in p[0] and "blocksworld" not in p[0]],
                         ids=lambda p: (p[1] or p[0]).split("/")[-1])
def test_solver_conformance_check(pair):
    from popddl.solvers.conformance import check_model as conformance

    m = load_model(*pair)
    assert conformance(m, np.random.default_rng(0), states=16, samples=2000) == []


def test_solver_conformance_official(official):
    from popddl.solvers.conformance import check_model as conformance

    assert conformance(official, np.random.default_rng(1), states=16, samples=2000) == []


@pytest.mark.parametrize("name", ["coffee", "bomb-toilet"])
def test_ppddl_probabilistic_init_belief(name):
    m = load_model(REF / f"ppddl/mdpsim/{name}-domain.pddl", REF / f"ppddl/mdpsim/{name}-problem.pddl")
    b = m.initial_belief()
    states, probs = b.enumerate()
    assert probs.sum() == pytest.approx(1.0) and len(states) == b.support_size()
    rng = np.random.default_rng(7)
    n = 20_000
    counts = Counter(x.tobytes() for x in b.sample(n, rng))
    for s, p in zip(states, probs, strict=True):
        assert abs(counts.get(s.tobytes(), 0) / n - p) <= 4.5 * np.sqrt(p * (1 - p) / n)
    # with no :init-belief, the true state is drawn from the same :init distribution
    seen = Counter(m.true_initial_state(np.random.default_rng(k)).tobytes() for k in range(200))
    assert set(seen) <= {s.tobytes() for s in states} and len(seen) >= min(len(states), 40)


def test_mdpsim_tiger_true_state_is_random():
    m = load_model(REF / "ppddl/mdpsim/tiger.pddl")
    seen = {m.describe_state(m.true_initial_state(np.random.default_rng(k))) for k in range(30)}
    assert seen == {"(tiger-on-left)", "(no fluent atom true)"}


def test_goal_and_schema_helpers(official, tiger):
    assert tiger.has_goal and tiger.describe_goal() == "(and (opened))"
    a = official.action_index("(open_object_on_left green_drawer)")
    assert official.action_schema_name(a) == "open_object_on_left"
    goal = official.describe_goal()
    assert goal.count("(and ") == 2 and "(not (open green_drawer))" in goal
    m = load_model(REF / "ppddl/mdpsim/tiger.pddl")
    assert not m.has_goal and m.describe_goal() == "(no goal)"
    assert not m.is_terminal(m.initial_belief().sample(5, np.random.default_rng(0))).any()
