"""Observation semantics: sampled frequencies against computed likelihoods, merging,
obs-nothing, :last-action contexts, and the id scheme."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from ground.helpers import OFFICIAL, corrected_official_problem, parse_pair

from popddl.ground import compile_model, ground, load_model
from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds

OVERLAP = """
(define (domain ov) (:requirements :typing)
  (:types box)
  (:predicates (full ?b - box) (looked))
  (:observables (seen ?b - box) (obs-nothing) (beep))
  (:action look :parameters () :precondition (and) :effect (looked))
  (:action wait :parameters () :precondition (and) :effect (not (looked)))
  ; two rules report the same observable: true from either wins
  (:observation noisy :last-action look :parameters (?b - box) :condition (full ?b)
    :distribution (probabilistic 0.7 (seen ?b) 0.3 (not (seen ?b))))
  (:observation echo :last-action look :parameters (?b - box) :condition (and)
    :distribution (probabilistic 0.2 (seen ?b) 0.5 (not (seen ?b)) 0.3 (and)))
  (:observation quiet :parameters () :condition (and)
    :distribution (probabilistic 0.6 (obs-nothing) 0.4 (beep)))
  (:observation first :last-action init :parameters () :condition (and)
    :distribution (probabilistic 0.5 (beep) 0.5 (not (beep)))))
"""
OVERLAP_PROBLEM = """
(define (problem ovp) (:domain ov) (:objects b1 b2 - box)
  (:init-belief (prob (full b1) 0.5) (prob (full b2) 0.9)))
"""


def frequencies_match(model, state, action, n=40_000, seed=0):
    """Sampled observation frequencies agree with the exact distribution (4.5 sigma)."""
    rng = np.random.default_rng(seed)
    states = np.repeat(state[None, :], n, axis=0)
    obs = model.observe(states, action, draw_seeds(rng, n))
    counts = Counter(obs.tolist())
    ids, probs = model.observation_distribution(state, action)
    assert abs(probs.sum() - 1.0) < 1e-12
    dist = dict(zip(ids.tolist(), probs.tolist(), strict=True))
    assert set(counts) <= {i for i, p in dist.items() if p > 0}
    for i, p in dist.items():
        f = counts.get(i, 0) / n
        sigma = np.sqrt(p * (1 - p) / n)
        assert abs(f - p) <= 4.5 * sigma + 1e-9, (model.observation_name(i), f, p)
        lik = model.observation_likelihood(state[None, :], action, i)
        assert lik.shape == (1,) and abs(lik[0] - p) < 1e-12
    return dist


@pytest.fixture(scope="module")
def overlap():
    d, p = parse_pair(OVERLAP, OVERLAP_PROBLEM)
    return compile_model(ground(d, p))


def test_overlapping_rules_and_obs_nothing(overlap):
    m = overlap
    s = m.state_from_atoms(["(full b1)", "(full b2)", "(looked)"])
    dist = frequencies_match(m, s, m.action_index("look"))
    # seen b1 is reported true unless both rules fail to say true: 1 - 0.3*0.8
    p_true = sum(p for i, p in dist.items() if m.observation_assignment(i).get("(seen b1)") is True)
    assert p_true == pytest.approx(1 - 0.3 * 0.8)
    # obs-nothing survives only with no positive observable, which is impossible here
    # unless both seen are false and quiet picked obs-nothing
    p_nothing = sum(p for i, p in dist.items() if "(obs-nothing)" in m.observation_assignment(i))
    p_no_seen = (0.3 * 0.8) ** 2
    assert p_nothing == pytest.approx(0.6 * p_no_seen)


def test_init_context_and_any_rule(overlap):
    m = overlap
    s = m.state_from_atoms(["(full b2)"])
    dist = frequencies_match(m, s, INIT)
    named = {m.observation_name(i): p for i, p in dist.items()}
    # only 'quiet' (any context) and 'first' (init) apply before any action; a true beep
    # from either wins and then drops obs-nothing
    assert named == pytest.approx({"(beep)": 0.7, "(obs-nothing) (not (beep))": 0.3})
    assert m.rules_for(INIT) == ["(quiet)", "(first)"]
    assert sorted(m.rules_for(m.action_index("wait"))) == ["(quiet)"]


def test_no_enabled_rule_gives_empty_observation():
    d, p = parse_pair(OVERLAP.replace(":condition (and)\n    :distribution (probabilistic 0.6", ":condition (looked)\n    :distribution (probabilistic 0.6"), OVERLAP_PROBLEM)
    m = compile_model(ground(d, p))
    s = m.state_from_atoms([])
    ids, probs = m.observation_distribution(s, m.action_index("wait"))
    assert ids.tolist() == [0] and probs.tolist() == [1.0]
    assert m.observation_name(0) == "(nothing)"
    assert m.observe(s[None, :], m.action_index("wait"), np.array([7], dtype=np.uint64)).tolist() == [0]


def test_likelihood_batch_matches_per_state(overlap):
    m = overlap
    a = m.action_index("look")
    states = np.array([m.state_from_atoms(x) for x in (["(full b1)"], ["(full b2)"], [], ["(full b1)", "(full b2)"])])
    rng = np.random.default_rng(3)
    for o in np.unique(m.observe(np.repeat(states, 50, axis=0), a, draw_seeds(rng, 200))):
        lik = m.observation_likelihood(states, a, int(o))
        for k in range(len(states)):
            ids, probs = m.observation_distribution(states[k], a)
            expect = dict(zip(ids.tolist(), probs.tolist(), strict=True)).get(int(o), 0.0)
            assert lik[k] == pytest.approx(expect, abs=1e-12)


def test_official_domain_observations(tmp_path):
    m = load_model(OFFICIAL / "domain.pddl", corrected_official_problem(tmp_path))
    rng = np.random.default_rng(0)
    s0 = m.true_initial_state(rng)
    # the passive liquid glance: 0.857143 true when there is liquid, never otherwise
    liquid = s0 | m.state_from_atoms(["(has_dark_liquid green_cup)"])
    dist = frequencies_match(m, liquid, INIT)
    p = sum(q for i, q in dist.items() if m.observation_assignment(i).get("(obs_has_dark_liquid green_cup)"))
    assert p == pytest.approx(0.857143 / (0.857143 + 0.142857))
    # after opening the left drawer with a block inside, the block is seen
    a = m.action_index("(open_object_on_left yellow_drawer)")
    s = m.state_from_atoms(["(gripper_empty)", "(in blue_block yellow_drawer)", "(in red_block green_drawer)"])
    out = m.step(s[None, :], a, draw_seeds(rng, 1))
    assert out.outcomes[0] == 0
    assign = m.observation_assignment(int(out.observations[0]))
    assert assign == {"(obs_in blue_block yellow_drawer)": True, "(obs_in red_block yellow_drawer)": False}
    frequencies_match(m, out.next_states[0], a, n=2000)


def test_step_observation_equals_observe_with_same_seeds(overlap):
    m = overlap
    rng = np.random.default_rng(5)
    states = m.initial_belief().sample(500, rng)
    seeds = draw_seeds(rng, 500)
    a = m.action_index("look")
    out = m.step(states, a, seeds)
    assert np.array_equal(out.observations, m.observe(out.next_states, a, seeds))


def test_interned_ids_when_many_observables():
    n = 40
    d, p = parse_pair("""
    (define (domain many) (:types c)
      (:predicates (on ?c - c))
      (:observables (lit ?c - c))
      (:action tick :parameters () :precondition (and) :effect (and))
      (:observation glance :parameters (?c - c) :condition (on ?c)
        :distribution (probabilistic 0.9 (lit ?c) 0.1 (not (lit ?c)))))
    """, f"""(define (problem mp) (:domain many) (:objects {' '.join(f'c{i}' for i in range(n))} - c)
      (:init-belief {' '.join(f'(prob (on c{i}) 0.5)' for i in range(n))}))""")
    m = compile_model(ground(d, p))
    assert m.num_observables == n
    rng = np.random.default_rng(1)
    s = m.state_from_atoms(["(on c3)", "(on c17)"])
    dist = frequencies_match(m, s, m.action_index("tick"), n=20_000)
    assert len(dist) == 4
    for i in dist:
        assert m.observation_id(m.observation_assignment(i)) == i
    # the empty observation is id 0 under content ids too
    assert m.observation_name(0) == "(nothing)"
    # ids depend on the observation only: a second model from the same input agrees, and
    # decodes an id it has not produced yet once it knows the observation
    m2 = compile_model(ground(d, p))
    for i in dist:
        assert m2.observation_id(m.observation_assignment(i)) == i
    with pytest.raises(ValueError, match="never produced"):
        compile_model(ground(d, p)).observation_name(max(dist))
    states = m.initial_belief().sample(300, rng)
    obs = m.observe(states, 0, draw_seeds(rng, 300))
    for k in range(0, 300, 37):
        lik = m.observation_likelihood(states[k:k + 1], 0, int(obs[k]))
        assert lik[0] > 0


@pytest.mark.parametrize("seed", range(20))
def test_likelihood_matches_enumeration_on_random_domains(seed):
    from ground.helpers import RandomDomain, reachable_states

    rd = RandomDomain(seed)
    d, p = parse_pair(rd.domain_text(), rd.problem_text())
    m = compile_model(ground(d, p))
    rng = np.random.default_rng(seed)
    states = reachable_states(m, rng, limit=20)
    for a in [INIT, *range(m.num_actions)]:
        seen = set()
        for s in states:
            ids, probs = m.observation_distribution(s, a)
            assert abs(probs.sum() - 1) < 1e-12
            for i, q in zip(ids.tolist(), probs.tolist(), strict=True):
                assert m.observation_likelihood(s[None, :], a, i)[0] == pytest.approx(q, abs=1e-12)
            seen.update(ids.tolist())
        # ids possible elsewhere but not in this state have likelihood 0 here
        for s in states[:5]:
            ids, _ = m.observation_distribution(s, a)
            for i in seen - set(ids.tolist()):
                assert m.observation_likelihood(s[None, :], a, i)[0] == 0.0


def test_unused_rule_parameter_grounds_once():
    # 'noise' ranges over ?d without using it: one rule, uniform noise, not two samplers
    d, p = parse_pair("""
    (define (domain un) (:types door) (:constants d_left d_right - door)
      (:predicates (tiger-at ?d - door))
      (:observables (obs-hear ?d - door))
      (:action open :parameters (?d - door) :precondition (and) :effect (and))
      (:observation noise :last-action open :parameters (?d - door) :condition (and)
        :distribution (probabilistic 0.5 (obs-hear d_left) 0.5 (obs-hear d_right))))
    """, "(define (problem up) (:domain un) (:init-belief (oneof (and (tiger-at d_left)) (and (tiger-at d_right)))))")
    m = compile_model(ground(d, p))
    a = m.action_index("(open d_left)")
    assert m.rules_for(a) == ["(noise d_left)"]
    s = m.state_from_atoms(["(tiger-at d_right)"])
    ids, probs = m.observation_distribution(s, a)
    assert sorted(m.observation_name(i) for i in ids) == ["(obs-hear d_left)", "(obs-hear d_right)"]
    assert probs.tolist() == [0.5, 0.5]


def _both_methods_agree(m, states, action, observations):
    for o in observations:
        fast = m.observation_likelihood(states, action, int(o))
        exact = m.observation_likelihood(states, action, int(o), method="patterns")
        assert np.allclose(fast, exact, rtol=1e-12, atol=1e-15), m.observation_name(int(o))


@pytest.mark.parametrize("seed", range(20))
def test_vectorized_likelihood_equals_patterns_random(seed):
    from ground.helpers import RandomDomain, reachable_states

    rd = RandomDomain(seed)
    d, p = parse_pair(rd.domain_text(), rd.problem_text())
    m = compile_model(ground(d, p))
    rng = np.random.default_rng(seed)
    states = reachable_states(m, rng, limit=30)
    for a in [INIT, *range(m.num_actions)]:
        obs = np.unique(m.observe(np.repeat(states, 5, axis=0), a, draw_seeds(rng, 5 * len(states))))
        _both_methods_agree(m, states, a, obs)


def test_vectorized_likelihood_equals_patterns_overlap_and_official(overlap, tmp_path):
    rng = np.random.default_rng(9)
    m = overlap
    states = m.initial_belief().sample(64, rng) | m.state_from_atoms(["(looked)"])
    for a in (INIT, m.action_index("look"), m.action_index("wait")):
        obs = np.unique(m.observe(states, a, draw_seeds(rng, 64)))
        _both_methods_agree(m, states, a, obs)
    off = load_model(OFFICIAL / "domain.pddl", corrected_official_problem(tmp_path))
    from ground.helpers import reachable_states

    states = reachable_states(off, rng, limit=80, walk=15, walks=20)
    for a in (INIT, *range(0, off.num_actions, 3)):
        obs = np.unique(off.observe(states, a, draw_seeds(rng, len(states))))
        _both_methods_agree(off, states, a, obs)
