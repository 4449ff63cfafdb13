"""The reachability grounder against the naive oracle: same ground actions where it matters
and the same transition, observation, goal and initial distributions on reachable states."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from ground.helpers import (
    RandomDomain,
    example_pairs,
    parse_pair,
    reachable_states,
    reference_pairs,
)
from popddl.ground import compile_model, ground, ground_naive
from popddl.lang import load
from popddl.model.protocol import INIT


def _names(model, task, state) -> frozenset:
    static = {"(" + " ".join(a) + ")" for a in task.static_atoms}
    return frozenset(model.atoms_of(state)) | static


def _to_naive(naive, names) -> np.ndarray:
    return naive.state_from_atoms(sorted(names))


def _succ_dist(model, task, state, action):
    nxt, probs, rew = model.successors(state[None, :], action)
    out = defaultdict(float)
    for k in range(nxt.shape[1]):
        if probs[0, k] > 0:
            out[(_names(model, task, nxt[0, k]), round(float(rew[0, k]), 9))] += float(probs[0, k])
    return out


def _obs_dist(model, state, action):
    ids, probs = model.observation_distribution(state, action)
    out = defaultdict(float)
    for i, p in zip(ids, probs, strict=True):
        if p > 0:
            out[frozenset(model.observation_assignment(int(i)).items())] += float(p)
    return out


def _same(d1, d2, tol=1e-9):
    keys = set(d1) | set(d2)
    return all(abs(d1.get(k, 0.0) - d2.get(k, 0.0)) <= tol for k in keys)


def compare(domain, problem, seed=0):
    fast_t = ground(domain, problem)
    naive_t = ground_naive(domain, problem)
    fast, naive = compile_model(fast_t), compile_model(naive_t)
    fast_names = set(fast.action_names)
    assert fast_names <= set(naive.action_names)
    # the initial belief, as distributions over sets of true atoms
    fs, fp = fast.initial_belief().enumerate()
    ns, npb = naive.initial_belief().enumerate()
    bf, bn = defaultdict(float), defaultdict(float)
    for s, p in zip(fs, fp, strict=True):
        bf[_names(fast, fast_t, s)] += p
    for s, p in zip(ns, npb, strict=True):
        bn[_names(naive, naive_t, s)] += p
    assert _same(bf, bn)
    rng = np.random.default_rng(seed)
    states = reachable_states(fast, rng)
    checked = 0
    for s in states:
        names = _names(fast, fast_t, s)
        sn = _to_naive(naive, names)
        app_f = fast.applicable(s[None, :])[0]
        app_n = naive.applicable(sn[None, :])[0]
        for a_n, name in enumerate(naive.action_names):
            if name not in fast_names:
                assert not app_n[a_n], f"{name} applicable but pruned by reachability"
        assert fast.is_terminal(s[None, :])[0] == naive.is_terminal(sn[None, :])[0]
        for a, name in enumerate(fast.action_names):
            a_n = naive.action_index(name)
            assert app_f[a] == app_n[a_n], name
            assert _same(_succ_dist(fast, fast_t, s, a), _succ_dist(naive, naive_t, sn, a_n)), name
            assert _same(_obs_dist(fast, s, a), _obs_dist(naive, sn, a_n)), name
            checked += 1
        assert _same(_obs_dist(fast, s, INIT), _obs_dist(naive, sn, INIT))
    return checked, len(fast.action_names), len(naive.action_names)


@pytest.mark.parametrize("seed", range(40))
def test_random_domains_fast_equals_naive(seed):
    rd = RandomDomain(seed)
    domain, problem = parse_pair(rd.domain_text(), rd.problem_text())
    compare(domain, problem, seed)


def _small(pairs):
    # the naive oracle enumerates every type-compatible atom: keep to small files
    keep = ("tiger", "test2", "bomb-toilet", "coffee", "search-and-rescue", "sysAdmin", "p01.pddl", "hidden")
    return [p for p in pairs if any(k in (p[1] or p[0]) for k in keep)]


@pytest.mark.parametrize("pair", _small(reference_pairs() + example_pairs()), ids=lambda p: (p[1] or p[0]).split("/")[-1])
def test_files_fast_equals_naive(pair):
    domain, problem, _ = load(*pair)
    checked, n_fast, n_naive = compare(domain, problem)
    assert checked > 0 and n_fast <= n_naive


def test_reachability_prunes_and_folds():
    # blocksworld: the fast grounder folds nothing static here but must prune the
    # actions whose preconditions can never hold
    text = """
    (define (domain d) (:requirements :typing)
      (:types t)
      (:predicates (p ?x - t) (q ?x - t) (link ?x ?y - t))
      (:action a :parameters (?x ?y - t) :precondition (and (p ?x) (link ?x ?y)) :effect (and (p ?y) (not (p ?x))))
      (:action b :parameters (?x - t) :precondition (q ?x) :effect (not (q ?x))))
    """
    problem = """
    (define (problem pr) (:domain d) (:objects o1 o2 o3 - t)
      (:init (p o1) (link o1 o2)))
    """
    d, p = parse_pair(text, problem)
    t = ground(d, p)
    names = sorted(a.name for a in t.actions)
    assert names == ["(a o1 o2)"]
    # link is static (known, never changed): folded out of the state
    assert ("link", "o1", "o2") in t.static_atoms
    assert sorted(t.atoms) == [("p", "o1"), ("p", "o2")]
    tn = ground_naive(d, p)
    assert len(tn.actions) == 9 + 3
