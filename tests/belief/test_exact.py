"""Exact belief updates against a brute-force Bayes filter written with plain loops."""

from collections import defaultdict

import numpy as np
import pytest

from popddl.belief import ExactBelief, ZeroLikelihoodError
from popddl.diagnostics import PopddlError
from popddl.model.protocol import INIT
from popddl.solvers.toys import RockSample, TableModel, Tiger


def brute_force(model, belief: dict, action, observation, outcome=None):
    """b'(s') ∝ Z(o|s',a) Σ_s T(s'|s,a) b(s), one state at a time."""
    out = defaultdict(float)
    for key, p in belief.items():
        s = np.frombuffer(key, dtype=np.uint64).reshape(1, -1)
        if action == INIT:
            out[key] += p
            continue
        nxt, probs, _ = model.successors(s, action)
        for k in range(probs.shape[1]):
            if outcome is not None and k != outcome:
                continue
            if probs[0, k] > 0:
                out[nxt[0, k].tobytes()] += p * probs[0, k]
    for key in list(out):
        s = np.frombuffer(key, dtype=np.uint64).reshape(1, -1)
        out[key] *= model.observation_likelihood(s, action, observation)[0]
    total = sum(out.values())
    return {k: v / total for k, v in out.items() if v > 0}


def as_dict(b: ExactBelief) -> dict:
    return {row.tobytes(): p for row, p in zip(b.states, b.probs, strict=True)}


def assert_same(b: ExactBelief, ref: dict):
    got = as_dict(b)
    assert set(got) == set(ref)
    for k, p in ref.items():
        assert got[k] == pytest.approx(p, abs=1e-12)
    # merged: no duplicate rows
    assert len(np.unique(b.states[:, 0])) == len(b.states)


@pytest.mark.parametrize("seed", range(6))
def test_table_model_random_histories_match_brute_force(seed):
    model = TableModel(seed=seed)
    rng = np.random.default_rng(100 + seed)
    b = ExactBelief.initial(model)
    ref = as_dict(b)
    for _ in range(6):
        a = int(rng.integers(model.num_actions))
        # pick an observation with positive probability under the current belief
        probs = [sum(brute_force(model, ref, a, o).values()) if _positive(model, ref, a, o) else 0
                 for o in range(model.O)]
        o = int(np.flatnonzero(probs)[rng.integers(np.count_nonzero(probs))])
        ref = brute_force(model, ref, a, o)
        b = b.update(model, a, o)
        assert b.recovery is None
        assert_same(b, ref)
        assert b.probs.sum() == pytest.approx(1.0)


def _positive(model, belief, a, o):
    total = 0.0
    for key, p in belief.items():
        s = np.frombuffer(key, dtype=np.uint64).reshape(1, -1)
        nxt, probs, _ = model.successors(s, a)
        for k in range(probs.shape[1]):
            total += p * probs[0, k] * model.observation_likelihood(nxt[0, k:k + 1], a, o)[0]
    return total > 0


def test_tiger_listen_posterior():
    m = Tiger()
    b = ExactBelief.initial(m).update(m, INIT, m.NOTHING)
    b = b.update(m, m.LISTEN, m.HEAR_LEFT)
    assert b.probability(np.array([[0], [1]], dtype=np.uint64)) == pytest.approx([0.85, 0.15])
    b = b.update(m, m.LISTEN, m.HEAR_LEFT)
    p_left = 0.85**2 / (0.85**2 + 0.15**2)
    assert b.probability(np.array([[0]], dtype=np.uint64))[0] == pytest.approx(p_left)


def test_rocksample_check_uses_distance():
    m = RockSample(7, 8)
    b = ExactBelief.initial(m)
    near, far = 1, 3  # rock 1 at (0,1) is 2 cells from the start (0,3); rock 3 at (6,3) is 6
    bn = b.update(m, 5 + near, m.GOOD)
    bf = b.update(m, 5 + far, m.GOOD)

    def p_good(belief, rock):
        good = ((belief.states[:, 0] >> np.uint64(rock)) & np.uint64(1)) == 1
        return belief.probs[good].sum()

    eff_near = 0.5 * (1 + 2 ** (-2 / 20))
    eff_far = 0.5 * (1 + 2 ** (-6 / 20))
    assert p_good(bn, near) == pytest.approx(eff_near)
    assert p_good(bf, far) == pytest.approx(eff_far)
    assert eff_far < eff_near


def test_zero_likelihood_raises_located_error():
    m = Tiger()
    b = ExactBelief.initial(m)
    with pytest.raises(ZeroLikelihoodError) as info:
        b.update(m, m.LISTEN, m.NOTHING, on_zero="raise", step="episode 2 > step 3")
    err = info.value
    assert isinstance(err, PopddlError)
    d = err.diagnostics[0]
    assert d.code == "R101" and d.breadcrumb == ("episode 2 > step 3",)
    assert "nothing" in d.found and "listen" in d.found


def test_zero_likelihood_recovers_from_prior():
    # After hearing left twice, facts saying the tiger is right have zero likelihood under
    # no state... make the belief certain first, then contradict it with an outcome filter.
    m = TableModel(seed=1)
    b = ExactBelief(m._pack([0]), np.array([1.0]))
    # a state outside b's successors but reachable from b0: condition on it as a fact
    target = None
    succ_b = set(b.predict(m, 0).states[:, 0].tolist())
    prior_succ = ExactBelief.initial(m).predict(m, 0)
    for s in prior_succ.states[:, 0].tolist():
        if s not in succ_b:
            target = s
            break
    assert target is not None
    mask = np.array([target], dtype=np.uint64)
    # must_set = all bits of target, must_clear = all other low bits: exactly that state
    clear = np.array([~np.uint64(target) & np.uint64(0xFF)], dtype=np.uint64)
    nb = b.update(m, 0, None, must_set=mask, must_clear=clear)
    assert nb.recovery is not None and nb.recovery.method == "prior"
    assert nb.states[:, 0].tolist() == [target]
    assert nb.probs.tolist() == [1.0]


def test_zero_likelihood_falls_back_to_predicted():
    m = Tiger()
    b = ExactBelief.initial(m)
    nb = b.update(m, m.LISTEN, m.NOTHING)  # no state can produce "nothing" after listening
    assert nb.recovery.method == "predicted"
    assert "zero likelihood" in nb.recovery.message
    assert nb.probs == pytest.approx([0.5, 0.5])


def test_condition_on_outcome_and_facts():
    m = Tiger()
    b = ExactBelief.initial(m)
    # outcome 1 of opening = the reset put the tiger on the right
    nb = b.update(m, m.OPEN_LEFT, m.NOTHING, outcome=1)
    assert nb.states[:, 0].tolist() == [3] and nb.probs.tolist() == [1.0]
    # the tiger is seen for certain on the left: bit 0 clear
    fb = b.condition_facts(must_clear=np.array([1], dtype=np.uint64))
    assert fb.states[:, 0].tolist() == [0]
    with pytest.raises(ZeroLikelihoodError):
        fb.condition_facts(must_set=np.array([1], dtype=np.uint64), on_zero="raise")
    kept = fb.condition_facts(must_set=np.array([1], dtype=np.uint64))
    assert kept.recovery.method == "predicted" and kept.states[:, 0].tolist() == [0]


def test_enumerate_limit_is_a_located_error():
    m = RockSample(7, 8)
    with pytest.raises(PopddlError) as info:
        ExactBelief.initial(m, limit=10)
    assert info.value.diagnostics[0].code == "R001"


def test_bad_on_zero_value():
    m = Tiger()
    with pytest.raises(ValueError):
        ExactBelief.initial(m).update(m, 0, 0, on_zero="ignore")
