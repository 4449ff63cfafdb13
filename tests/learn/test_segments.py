"""The vectorized forward-backward pass agrees with its per-fact twin."""

import numpy as np
import pytest

from popddl.learn.reconstruction import segment_values, segment_values_naive


@pytest.mark.parametrize("seed", range(40))
def test_vectorized_segments_match_the_naive_pass(seed):
    rng = np.random.default_rng(seed)
    T = int(rng.integers(1, 9))
    F = int(rng.integers(1, 12))
    R = rng.choice(np.array([-1, 0, 1], dtype=np.int8), size=(T + 1, F), p=[0.3, 0.35, 0.35])
    can_change = rng.random((T, F)) < 0.3
    reveal = rng.random((T, F)) < 0.15
    latest = rng.random(F) < 0.5
    fast = segment_values(R, can_change, reveal, latest)
    slow = segment_values_naive(R, can_change, reveal, latest)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)


def test_backward_fill_and_latest_reading():
    # one fact, hidden (latest wins): unknown, reported 0 while closed, 1 once seen; step 2
    # may change it and makes it 0
    R = np.array([[-1], [0], [1], [0]], dtype=np.int8)
    can_change = np.array([[False], [False], [True]])
    initial, seen, eff = segment_values(R, can_change, np.zeros((3, 1), bool), np.array([True]))
    assert initial.tolist() == [True] and seen.tolist() == [True]
    assert eff[:, 0].tolist() == [-1, -1, 0]
    # the same readings for an always-seen predicate: the majority (0, 1 is a tie: none)
    initial, _, eff = segment_values(R, can_change, np.zeros((3, 1), bool), np.array([False]))
    assert initial.tolist() == [False] and eff[:, 0].tolist() == [-1, -1, -1]


@pytest.mark.parametrize("seed", range(20))
def test_vectorized_segments_match_the_naive_pass_with_rates(seed):
    rng = np.random.default_rng(100 + seed)
    T = int(rng.integers(1, 9))
    F = int(rng.integers(1, 12))
    R = rng.choice(np.array([-1, 0, 1], dtype=np.int8), size=(T + 1, F), p=[0.3, 0.35, 0.35])
    can_change = rng.random((T, F)) < 0.3
    reveal = rng.random((T, F)) < 0.15
    latest = rng.random(F) < 0.5
    rates = rng.uniform(0.01, 0.6, size=(2, T + 1, F))
    margin = rng.random(F) < 0.5
    fast = segment_values(R, can_change, reveal, latest, rates, margin)
    slow = segment_values_naive(R, can_change, reveal, latest, rates, margin)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)


def test_uninformative_readings_leave_a_fact_unknown():
    # four "absent" reports of a fact that is reported absent 90% of the time when present
    R = np.array([[0], [0], [0], [0]], dtype=np.int8)
    rates = np.array([[0.001], [0.9]])  # P(1 | false), P(0 | true)
    _, seen, _ = segment_values(R, np.zeros((3, 1), bool), np.zeros((3, 1), bool),
                                np.array([True]), rates, np.array([True]))
    assert seen.tolist() == [False]
    # a single sighting is decisive
    R[2, 0] = 1
    initial, seen, _ = segment_values(R, np.zeros((3, 1), bool), np.zeros((3, 1), bool),
                                      np.array([True]), rates, np.array([True]))
    assert seen.tolist() == [True] and initial.tolist() == [True]
