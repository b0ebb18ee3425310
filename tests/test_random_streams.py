"""Per-vehicle counter-based random streams: batch independence, seeding, statistics."""

import math

import numpy as np
import pytest
from scipy import stats

from quadsmc_gym.random_streams import VehicleStreams, as_streams, mix64, seed_keys, unit_circle


# ------------------------------------------------------------------ batch independence
def test_a_vehicle_draws_the_same_alone_and_in_any_batch():
    seeds = list(range(100, 164))
    batch = VehicleStreams.from_seed(seeds, 64)
    alone = [VehicleStreams.from_seed(s, 1) for s in seeds]
    for k in (3, 15, 1, 4):  # odd and even counts, several calls in a row
        got = batch.normal(k)
        for i in (0, 1, 31, 63):
            np.testing.assert_array_equal(got[i], alone[i].normal(k)[0])
        for i in range(64):
            if i not in (0, 1, 31, 63):
                alone[i].normal(k)  # keep the others in step
    # a permuted batch gives the same rows
    perm = np.random.default_rng(0).permutation(64)
    shuffled = VehicleStreams.from_seed([seeds[i] for i in perm], 64)
    ref = VehicleStreams.from_seed(seeds, 64)
    np.testing.assert_array_equal(shuffled.normal(6), ref.normal(6)[perm])


def test_drawing_for_some_rows_leaves_the_others_alone():
    a = VehicleStreams.from_seed(3, 8)
    b = VehicleStreams.from_seed(3, 8)
    mask = np.array([True, False, True, False, False, True, False, False])
    part = a.normal(5, rows=mask)
    assert part.shape == (3, 5)
    np.testing.assert_array_equal(part, b.normal(5)[mask])  # same numbers as a full draw
    np.testing.assert_array_equal(a.counters, np.where(mask, 6, 0))
    # untouched rows continue where they were: their next draw is b's first
    c = VehicleStreams.from_seed(3, 8)
    np.testing.assert_array_equal(a.normal(2, rows=~mask), c.normal(2)[~mask])
    # index rows work like masks
    d = VehicleStreams.from_seed(3, 8)
    np.testing.assert_array_equal(d.uniform(4, rows=[5, 0]),
                                  VehicleStreams.from_seed(3, 8).uniform(4)[[5, 0]])


def test_select_and_reseed_restart_only_those_rows():
    s = VehicleStreams.from_seed(11, 6)
    s.normal(7)
    before = s.copy()
    fresh = VehicleStreams.from_seed([21, 22], 2)
    s.reseed([1, 4], fresh.keys)
    np.testing.assert_array_equal(s.counters, [8, 0, 8, 8, 0, 8])
    z = s.normal(3)
    np.testing.assert_array_equal(z[[1, 4]], fresh.normal(3))
    np.testing.assert_array_equal(z[[0, 2, 3, 5]], before.normal(3)[[0, 2, 3, 5]])
    # reseed with streams takes their counters too; select copies
    sub = s.select([2, 3])
    s.reseed([0, 5], sub)
    np.testing.assert_array_equal(s.keys[[0, 5]], sub.keys)
    np.testing.assert_array_equal(s.counters[[0, 5]], sub.counters)
    sub.normal(2)
    assert (s.counters[[2, 3]] != sub.counters).all()


# ------------------------------------------------------------------ seeding
def test_seed_keys_forms_and_prefix_consistency():
    k5 = seed_keys(7, 5)
    assert k5.dtype == np.uint64 and k5.shape == (5,)
    assert seed_keys(7, 1)[0] == k5[0]  # one vehicle of seed s = vehicle 0 of a batch seeded s
    np.testing.assert_array_equal(seed_keys([7, 8], 2), [seed_keys(7, 1)[0], seed_keys(8, 1)[0]])
    np.testing.assert_array_equal(seed_keys(np.random.SeedSequence(7), 5), k5)
    g1, g2 = np.random.default_rng(4), np.random.default_rng(4)
    np.testing.assert_array_equal(seed_keys(g1, 3), seed_keys(g2, 3))
    assert len(set(seed_keys(None, 4).tolist() + seed_keys(None, 4).tolist())) == 8
    st = VehicleStreams.from_seed(1, 3)
    np.testing.assert_array_equal(seed_keys(st, 3), st.keys)
    assert as_streams(st, 3) is not st


def test_same_seed_same_numbers_different_seed_differs():
    a = VehicleStreams.from_seed(5, 4).normal(20)
    b = VehicleStreams.from_seed(5, 4).normal(20)
    c = VehicleStreams.from_seed(6, 4).normal(20)
    np.testing.assert_array_equal(a, b)
    assert not np.isclose(a, c).any()


def test_spawned_children_differ_from_parent_and_each_other():
    p = VehicleStreams.from_seed(9, 200)
    kids = [p.spawn(j) for j in range(3)]
    keys = np.concatenate([p.keys] + [k.keys for k in kids])
    assert len(np.unique(keys)) == keys.size
    np.testing.assert_array_equal(p.spawn(1).keys, kids[1].keys)  # deterministic
    z = np.stack([k.normal(2000) for k in (p, *kids)])  # (4, 200, 2000)
    # correlation between parent and child streams, per vehicle: r ~ N(0, 1/2000)
    r = np.mean(z[0] * z[1:], axis=2)
    assert np.abs(r).max() < 5.0 / math.sqrt(2000) * 1.5  # 600 values: max < 7.5 sigma


@pytest.mark.parametrize("bad", [-1, 1.5, "x", True])
def test_bad_seeds_raise(bad):
    with pytest.raises(ValueError):
        seed_keys(bad, 2)


def test_bad_arguments_raise():
    s = VehicleStreams.from_seed(0, 3)
    with pytest.raises(ValueError, match="seeds"):
        seed_keys([1, 2], 3)
    with pytest.raises(ValueError, match="k ="):
        s.normal(-1)
    with pytest.raises(ValueError, match="mask"):
        s.normal(2, rows=np.array([True, False]))
    with pytest.raises(ValueError, match="range"):
        s.normal(2, rows=[3])
    with pytest.raises(ValueError, match="rows"):
        s.reseed([0], np.zeros(2, np.uint64))
    with pytest.raises(ValueError):
        VehicleStreams(np.zeros(0, np.uint64))
    with pytest.raises(ValueError, match="child"):
        s.spawn(-1)


# ------------------------------------------------------------------ statistics
# 2000 vehicles x 1000 draws = 2e6 samples per check. Tolerances are 5 standard errors of the
# estimator (so a correct generator fails with probability < 1e-6 per check; the seed is fixed,
# so the test is deterministic).
N_VEH, N_DRAW = 2000, 1000
M = N_VEH * N_DRAW


@pytest.fixture(scope="module")
def normals():
    return VehicleStreams.from_seed(2023, N_VEH).normal(N_DRAW)


def test_normal_moments(normals):
    z = normals.ravel()
    assert abs(z.mean()) < 5 / math.sqrt(M)                 # SE of the mean: 1 / sqrt(M)
    assert abs(z.std() - 1.0) < 5 / math.sqrt(2 * M)        # SE of the std: 1 / sqrt(2 M)
    assert abs(stats.skew(z)) < 5 * math.sqrt(6 / M)        # SE of the skewness: sqrt(6 / M)
    assert abs(stats.kurtosis(z)) < 5 * math.sqrt(24 / M)   # SE of the excess kurtosis
    # tails: P(|z| > 3) = 0.0026998, binomial SE
    p3 = 2 * stats.norm.sf(3)
    assert abs(np.mean(np.abs(z) > 3) - p3) < 5 * math.sqrt(p3 * (1 - p3) / M)
    assert stats.kstest(z[:200_000], "norm").pvalue > 1e-4


def test_no_correlation_between_vehicles_or_lags(normals):
    z = normals
    # lag-k autocorrelation within each stream (the draws of one call are words in a row;
    # lags 1..4 and m = 500, the cos / sin partner of a Box-Muller pair): SE 1 / sqrt(M)
    for lag in (1, 2, 3, 4, N_DRAW // 2):
        r = np.mean(z[:, :-lag] * z[:, lag:])
        assert abs(r) < 5 / math.sqrt(N_VEH * (N_DRAW - lag)), lag
    # neighbouring vehicles (rows i, i+1 and i, i+7): SE 1 / sqrt(M)
    for d in (1, 7):
        r = np.mean(z[:-d] * z[d:])
        assert abs(r) < 5 / math.sqrt((N_VEH - d) * N_DRAW), d
    # all pairs of the first 200 vehicles: r_ij ~ N(0, 1 / N_DRAW), so the mean of r^2 is
    # 1 / N_DRAW with SE sqrt(2) / N_DRAW / sqrt(#pairs)
    c = np.corrcoef(z[:200])
    off = c[np.triu_indices(200, 1)]
    npairs = off.size
    assert abs(np.mean(off**2) * N_DRAW - 1.0) < 5 * math.sqrt(2 / npairs)


def test_successive_calls_are_independent():
    s = VehicleStreams.from_seed(77, 20_000)
    a, b = s.normal(3), s.normal(3)
    assert abs(np.mean(a * b)) < 5 / math.sqrt(a.size)
    assert not np.array_equal(a, b)


def test_uniforms_are_uniform_inside_the_open_interval():
    u = VehicleStreams.from_seed(1, 1000).uniform(500).ravel()
    assert 0.0 < u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 5 * math.sqrt(1 / 12 / u.size)
    assert abs(u.var() - 1 / 12) < 5 * math.sqrt(1 / 180 / u.size)  # Var(u^2-ish) of U(0,1)
    assert stats.kstest(u[:200_000], "uniform").pvalue > 1e-4
    # bits: every one of the 53 used bits is set half the time (binomial SE 0.5 / sqrt(m))
    w = VehicleStreams.from_seed(2, 100).words(1000).ravel() >> np.uint64(11)
    bits = (w[:, None] >> np.arange(53, dtype=np.uint64)) & np.uint64(1)
    assert np.abs(bits.mean(axis=0) - 0.5).max() < 5 * 0.5 / math.sqrt(w.size)


def test_angle_table_is_accurate():
    u = VehicleStreams.from_seed(3, 1).uniform(100_000)[0]
    c, s = unit_circle(u)
    theta = 2 * np.pi * u
    # theta itself carries up to ~9e-16 rounding (ulp of 2 pi / 2), so compare at 2e-15
    np.testing.assert_allclose(c, np.cos(theta), rtol=0, atol=2e-15)
    np.testing.assert_allclose(s, np.sin(theta), rtol=0, atol=2e-15)
    np.testing.assert_allclose(c * c + s * s, 1.0, rtol=0, atol=1e-15)
    # exact table points (u = k / 4096) give the table values
    k = np.arange(0, 4096, 512)
    ck, sk = unit_circle(k / 4096.0)
    np.testing.assert_allclose(ck, np.cos(2 * np.pi * k / 4096), rtol=0, atol=1e-15)
    np.testing.assert_allclose(sk, np.sin(2 * np.pi * k / 4096), rtol=0, atol=1e-15)


def test_mix64_is_a_bijection_sample_and_scalar_safe():
    x = np.arange(100_000, dtype=np.uint64)
    y = mix64(x)
    assert len(np.unique(y)) == x.size   # no collisions (it is a bijection)
    assert mix64(np.uint64(2**64 - 1)) == mix64(np.array([2**64 - 1], np.uint64))[0]
    # avalanche: flipping input bit 0 flips about half of the output bits
    flips = np.unpackbits((mix64(x) ^ mix64(x ^ np.uint64(1))).view(np.uint8)).mean()
    assert abs(flips - 0.5) < 0.01
