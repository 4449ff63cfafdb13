"""Sparse mask rows (``popddl.model.masks``) against dense arithmetic, and a model whose
tables stay sparse against the same model with dense tables: same kernels' results, same
public arrays once they are read."""

from __future__ import annotations

import numpy as np
import pytest

import popddl.model.compiled as compiled_mod
from popddl.ground import load_model
from popddl.model.masks import MaskRows
from popddl.model.random import draw_seeds


def _random_lists(rng, rows, words):
    out = []
    for _ in range(rows):
        k = int(rng.integers(0, 5))
        out.append(tuple(int(x) for x in rng.integers(0, 64 * words, size=k)))  # repeats too
    return out


def _dense(lists, words):
    out = np.zeros((len(lists), words), dtype=np.uint64)
    for r, ids in enumerate(lists):
        for i in ids:
            out[r, i >> 6] |= np.uint64(1) << np.uint64(i & 63)
    return out


@pytest.mark.parametrize("words", [1, 3, 9])
def test_mask_rows_match_dense_arithmetic(words):
    rng = np.random.default_rng(words)
    a_lists, b_lists = _random_lists(rng, 40, words), _random_lists(rng, 40, words)
    a, b = MaskRows.from_id_lists(a_lists, words), MaskRows.from_id_lists(b_lists, words)
    da, db = _dense(a_lists, words), _dense(b_lists, words)
    assert a.shape == da.shape
    idx = rng.integers(0, 40, size=25)
    fresh = MaskRows.from_id_lists(a_lists, words)  # take_dense before dense() is built
    assert np.array_equal(fresh.take_dense(idx), da[idx])
    assert fresh._dense is None
    assert np.array_equal(a.dense(), da)
    assert np.array_equal(a.take(idx).dense(), da[idx])
    assert np.array_equal(a.slice(5, 17).dense(), da[5:17])
    assert np.array_equal(a.overlaps(b), (da & db).any(axis=1))
    rows, ids = a.literals()
    expect = sorted((r, i) for r, lst in enumerate(a_lists) for i in set(lst))
    assert list(zip(rows.tolist(), ids.tolist(), strict=True)) == expect
    starts = np.array([0, 3, 3, 20])
    got = a.or_reduce(starts)
    for g, s0 in enumerate(starts):
        s1 = starts[g + 1] if g + 1 < len(starts) else 40
        assert np.array_equal(got[g], np.bitwise_or.reduce(da[s0:s1], axis=0) if s1 > s0
                              else np.zeros(words, np.uint64))
    back = MaskRows.from_dense(da)
    assert np.array_equal(back.indptr, a.indptr) and np.array_equal(back.word, a.word)
    assert np.array_equal(back.bits, a.bits)
    with pytest.raises(ValueError):
        MaskRows.from_id_lists([(64 * words,)], words)


_DOMAIN = """
(define (domain wide_shelves)
  (:requirements :typing :probabilistic-effects :negative-preconditions :conditional-effects)
  (:types item shelf)
  (:predicates (on ?x - item ?s - shelf) (held ?x - item) (free) (lit ?s - shelf))
  (:observables (seen ?x - item ?s - shelf))
  (:functions (total-reward))
  (:action take :parameters (?x - item ?s - shelf)
    :precondition (and (free) (on ?x ?s))
    :effect (and (decrease (total-reward) 1)
      (probabilistic 0.7 (and (held ?x) (not (free)) (not (on ?x ?s))
                              (when (lit ?s) (decrease (total-reward) 2))))))
  (:action put :parameters (?x - item ?s - shelf)
    :precondition (held ?x)
    :effect (and (free) (on ?x ?s) (not (held ?x)) (when (not (lit ?s)) (lit ?s))))
  (:action look :parameters (?s - shelf) :precondition (free) :effect (decrease (total-reward) 1))
  (:observation see :last-action look :parameters (?s - shelf ?x - item)
    :condition (on ?x ?s) :distribution (probabilistic 0.8 (seen ?x ?s) 0.2 (not (seen ?x ?s)))))
"""


def _problem(items, shelves):
    xs = " ".join(f"i{k}" for k in range(items))
    ss = " ".join(f"s{k}" for k in range(shelves))
    belief = ["(free)"] + [
        "(oneof " + " ".join(f"(on i{k} s{(k + j) % shelves})" for j in range(3)) + ")"
        for k in range(items)]
    goal = " ".join(f"(on i{k} s0)" for k in range(3))
    return (f"(define (problem p) (:domain wide_shelves) (:objects {xs} - item {ss} - shelf)\n"
            f" (:init-belief {' '.join(belief)}) (:goal (and {goal})) (:goal-reward 10))\n")


def test_sparse_tables_step_as_dense_ones(tmp_path, monkeypatch):
    (tmp_path / "d.pddl").write_text(_DOMAIN)
    (tmp_path / "p.pddl").write_text(_problem(30, 12))  # 30 x 12 atoms: 6 state words
    dense = load_model(tmp_path / "d.pddl", tmp_path / "p.pddl")
    monkeypatch.setattr(compiled_mod, "_SMALL_DENSE", 0)  # every table stays sparse
    sparse = load_model(tmp_path / "d.pddl", tmp_path / "p.pddl")
    assert sparse.state_words > 4 and sparse.part_start[-1] > 0
    rng = np.random.default_rng(3)
    states = sparse.initial_belief().sample(64, rng)
    for a in range(sparse.num_actions):
        seeds = draw_seeds(rng, len(states))
        x, y = dense.step(states, a, seeds), sparse.step(states, a, seeds)
        for f in ("next_states", "rewards", "observations", "terminal"):
            assert np.array_equal(getattr(x, f), getattr(y, f)), (a, f)
    assert np.array_equal(dense.applicable(states), sparse.applicable(states))
    for name in ("out_add", "out_del", "part_add", "part_del"):
        assert sparse.mask_rows(name)._dense is None  # stepping read the sparse rows only
        assert np.array_equal(getattr(sparse, name), getattr(dense, name))
        assert getattr(sparse, name).dtype == np.uint64
    assert sparse._pre._pos is None
    assert np.array_equal(sparse._pre.pos, dense._pre.pos)
    assert np.array_equal(sparse._rule_cond.neg, dense._rule_cond.neg)


def test_observation_contexts_are_built_on_first_use(tmp_path):
    (tmp_path / "d.pddl").write_text(_DOMAIN)
    (tmp_path / "p.pddl").write_text(_problem(6, 4))
    m = load_model(tmp_path / "d.pddl", tmp_path / "p.pddl")
    assert all(c is None for c in m._contexts._items)
    look = m.action_index("(look s1)")
    ctx = m._context(look)
    built = [c is not None for c in m._contexts._items]
    assert sum(built) == 1 and len(ctx.rules) == 6 * 4
    assert len(m._contexts[:-1]) == len(m._contexts) - 1  # slices build what they return
    assert all(c is not None for c in m._contexts._items[:-1])
    # the branches as integers, rebuilt from the sparse rows
    j = 0
    p, rep, val = ctx.branches[j][0]
    assert p == pytest.approx(0.8) and rep == val and bin(rep).count("1") == 1
