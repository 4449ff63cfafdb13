"""Particle beliefs: convergence to the exact filter, determinism, recovery, resampling."""

import numpy as np
import pytest

from popddl.belief import ExactBelief, ParticleBelief
from popddl.belief.common import merge_duplicates
from popddl.solvers.toys import TableModel, Tiger


def total_variation(p: ParticleBelief, e: ExactBelief) -> float:
    states, w = p.distribution()
    exact = dict(zip(e.states[:, 0].tolist(), e.probs.tolist(), strict=True))
    approx = dict(zip(states[:, 0].tolist(), w.tolist(), strict=True))
    keys = set(exact) | set(approx)
    return 0.5 * sum(abs(exact.get(k, 0.0) - approx.get(k, 0.0)) for k in keys)


@pytest.mark.parametrize("seed", [0, 3])
def test_particle_filter_converges_to_exact(seed):
    model = TableModel(seed=seed, terminal=False)
    rng = np.random.default_rng(seed)
    history = [(int(rng.integers(model.num_actions)), int(rng.integers(model.O))) for _ in range(4)]
    errors = []
    for n in (500, 40_000):
        e = ExactBelief.initial(model)
        p = ParticleBelief.initial(model, n, np.random.default_rng(7))
        prng = np.random.default_rng(8)
        for a, o in history:
            e = e.update(model, a, o)
            p = p.update(model, a, o, prng)
            assert p.recovery is None
        errors.append(total_variation(p, e))
    # Monte-Carlo error shrinks like 1/sqrt(n): the large filter is close, closer than the small
    assert errors[1] < 0.03
    assert errors[1] < errors[0]


def test_same_seed_same_particles():
    m = Tiger()
    out = []
    for _ in range(2):
        p = ParticleBelief.initial(m, 300, np.random.default_rng(1))
        rng = np.random.default_rng(2)
        for o in (0, 0, 1):
            p = p.update(m, m.LISTEN, o, rng)
        out.append((p.states.copy(), p.weights.copy()))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_resampling_when_ess_low():
    m = Tiger()
    p = ParticleBelief.initial(m, 1000, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    # five consistent "hear-left": weights become very uneven; resampling restores equal weights
    resampled = 0
    for _ in range(5):
        p = p.update(m, m.LISTEN, m.HEAR_LEFT, rng, resample_threshold=0.9)
        resampled += np.allclose(p.weights, 1.0 / len(p))
        assert p.ess() >= 0.9 * len(p) - 1e-9
        assert p.weights.sum() == pytest.approx(1.0)
    assert resampled >= 1
    states, w = merge_duplicates(p.states, p.weights)
    left = w[states[:, 0] == 0].sum()
    exact = 0.85**5 / (0.85**5 + 0.15**5)
    assert abs(left - exact) < 0.02


def test_zero_likelihood_reinvigorates_or_falls_back():
    m = Tiger()
    rng = np.random.default_rng(0)
    # a belief certain the tiger is left, then an outcome saying it was reset to the right
    p = ParticleBelief(np.zeros((50, 1), dtype=np.uint64))
    q = p.update(m, m.LISTEN, m.HEAR_LEFT, rng, outcome=1)  # listen has only outcome 0
    assert q.recovery.method == "predicted"
    r = p.condition_facts(must_set=np.array([1], dtype=np.uint64))
    assert r.recovery.method == "predicted"
    # prior reinvigoration: certain "left", then facts "tiger right" after listening
    s = p.update(m, m.LISTEN, m.HEAR_RIGHT, rng, must_set=np.array([1], dtype=np.uint64))
    assert s.recovery.method == "prior"
    assert np.all(s.states[s.weights > 0, 0] == 1)
    with pytest.raises(Exception) as info:
        p.update(m, m.LISTEN, m.NOTHING, rng, on_zero="raise")
    assert info.value.diagnostics[0].code == "R101"


def test_outcome_conditioning():
    m = Tiger()
    p = ParticleBelief.initial(m, 400, np.random.default_rng(0))
    q = p.update(m, m.OPEN_LEFT, m.NOTHING, np.random.default_rng(1), outcome=0)
    assert q.recovery is None
    assert np.all(q.states[q.weights > 0, 0] == 2)  # reset to the left, opened
