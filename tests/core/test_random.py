import numpy as np

from popddl.model.random import draw_seeds, mix64, uniforms


def test_same_seed_same_stream_and_offsets_agree():
    seeds = draw_seeds(np.random.default_rng(7), 64)
    a = uniforms(seeds, 5)
    b = uniforms(seeds, 5)
    assert np.array_equal(a, b)
    # Column j of the stream does not depend on how many columns are asked for.
    assert np.array_equal(uniforms(seeds, 3, offset=2), a[:, 2:5])


def test_uniforms_in_unit_interval_and_roughly_uniform():
    u = uniforms(draw_seeds(np.random.default_rng(0), 200_000), 2)
    assert u.min() >= 0.0 and u.max() < 1.0
    counts, _ = np.histogram(u[:, 0], bins=10, range=(0, 1))
    # 20,000 expected per bin; 5 standard deviations is about 700.
    assert np.all(np.abs(counts - 20_000) < 700)
    # Draws of one seed are uncorrelated.
    assert abs(np.corrcoef(u[:, 0], u[:, 1])[0, 1]) < 0.01


def test_different_seeds_differ_and_mix_is_a_bijection_sample():
    x = np.arange(100_000, dtype=np.uint64)
    assert len(np.unique(mix64(x))) == len(x)
    seeds = draw_seeds(np.random.default_rng(1), 2)
    assert not np.array_equal(uniforms(seeds[:1], 4), uniforms(seeds[1:], 4))
