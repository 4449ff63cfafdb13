"""The low-level kernels against plain Python: clause evaluation in both layouts (word-wise
and literal gather), scattered uniform draws, mask packing."""

from __future__ import annotations

import numpy as np
import pytest

from popddl.ground.compile import _masks
from popddl.model.compiled import ClauseSet, int_to_words, pair_uniforms, words_to_int
from popddl.model.random import uniforms


def _python_sat(state_int: int, pos_ids, neg_ids) -> bool:
    return all((state_int >> i) & 1 for i in pos_ids) and not any((state_int >> i) & 1 for i in neg_ids)


@pytest.mark.parametrize("words", [1, 3, 6, 9])
def test_clause_sets_match_python(words):
    rng = np.random.default_rng(words)
    nbits = words * 64
    clauses = []
    for _ in range(120):
        k = int(rng.integers(0, 4)) if rng.random() < 0.9 else int(rng.integers(7, 20))
        ids = rng.choice(nbits, size=min(nbits, 2 * k + 1), replace=False)
        pos, neg = ids[:k].tolist(), ids[k:2 * k].tolist()
        if rng.random() < 0.05:
            neg.append(pos[0] if pos else 0)  # contradictory clause: never holds
            pos = pos or [0]
        clauses.append((pos, neg))
    pos_m = _masks([c[0] for c in clauses], words)
    neg_m = _masks([c[1] for c in clauses], words)
    # dense states so that clauses do hold sometimes
    states = np.zeros((50, words), dtype=np.uint64)
    for i in range(50):
        for c, (p, _) in enumerate(clauses[:50]):
            if i == c:
                states[i] = int_to_words(sum(1 << b for b in p), words)
    states |= rng.integers(0, 2**63, size=(50, words), dtype=np.uint64) & rng.integers(0, 2**63, size=(50, words), dtype=np.uint64)
    cs = ClauseSet(pos_m, neg_m)
    got = cs.sat(states)
    assert (cs.buckets is not None) == (words > ClauseSet.WORDWISE_MAX_WORDS)
    expect = np.array([[_python_sat(words_to_int(s), p, n) for p, n in clauses] for s in states])
    assert np.array_equal(got, expect)
    # one state at a time takes the small-batch path where there is one
    one = np.concatenate([cs.sat(states[i:i + 1]) for i in range(len(states))])
    assert np.array_equal(one, expect)
    assert expect.any() and not expect.all()


def test_pair_uniforms_equal_uniforms_columns():
    rng = np.random.default_rng(0)
    seeds = rng.integers(0, 2**64 - 1, size=300, dtype=np.uint64)
    table = uniforms(seeds, 8)  # draws 0..7
    rows = rng.integers(0, 300, size=500)
    cols = rng.integers(0, 8, size=500)
    assert np.array_equal(pair_uniforms(seeds[rows], cols), table[rows, cols])
    assert np.array_equal(uniforms(seeds, 3, offset=1), table[:, 1:4])


def test_masks_pack_ids():
    m = _masks([(0, 63, 64), (), (130,)], 3)
    assert [words_to_int(r) for r in m] == [(1 << 0) | (1 << 63) | (1 << 64), 0, 1 << 130]


def test_sparse_branch_scatter_matches_dense():
    from ground.helpers import parse_pair

    from popddl.ground import compile_model, ground
    from popddl.model.random import draw_seeds

    n = 300  # 300 observables: 5 words, past the dense limit
    d, p = parse_pair("""
    (define (domain wide) (:types c)
      (:predicates (on ?c - c))
      (:observables (lit ?c - c) (obs-nothing))
      (:action tick :parameters () :precondition (and) :effect (and))
      (:observation glance :parameters (?c - c) :condition (on ?c)
        :distribution (probabilistic 0.6 (lit ?c) 0.3 (not (lit ?c)) 0.1 (obs-nothing))))
    """, f"""(define (problem wp) (:domain wide) (:objects {' '.join(f'c{i}' for i in range(n))} - c)
      (:init-belief {' '.join(f'(prob (on c{i}) 0.1)' for i in range(n))}))""")
    m = compile_model(ground(d, p))
    assert m.obs_words == 5 and m.obs_words > m.SPARSE_OBS_WORDS
    rng = np.random.default_rng(0)
    states = m.initial_belief().sample(400, rng)
    seeds = draw_seeds(rng, 400)
    sparse = m.observe(states, 0, seeds)
    m.SPARSE_OBS_WORDS = 99  # the dense twin on the same model
    dense = m.observe(states, 0, seeds)
    assert np.array_equal(sparse, dense)
    assert len(np.unique(dense)) > 100
