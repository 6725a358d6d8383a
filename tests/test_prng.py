"""The kernels' generator (sdhs.math.prng) against the published algorithms and statistics."""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy import stats

from reference_prng import ref_normals, ref_xoshiro256ss

from sdhs.math.prng import _splitmix64, rng_next, rng_normal, rng_state, rng_uniform

@njit
def _draw(s, n, kind):
    out = np.empty(n)
    for i in range(n):
        out[i] = rng_uniform(s) if kind == 0 else rng_normal(s)
    return out


def test_splitmix64_seeding_matches_the_published_vector():
    # SplitMix64 from seed 1234567 (the reference implementation's test values)
    x, got = 1234567, []
    for _ in range(5):
        x, z = _splitmix64(x)
        got.append(z)
    assert got == [6457827717110365317, 3203168211198807973, 9817491932198370423, 4593380528125082431, 16408922859458223821]
    assert rng_state(1234567).tolist() == got[:4]


def test_xoshiro256starstar_matches_the_reference_stream():
    s = np.array([1, 2, 3, 4], dtype=np.uint64)
    got = [int(rng_next(s)) for _ in range(1000)]
    # the first values for the state {1, 2, 3, 4}, worked by hand from the algorithm
    assert got[:4] == [11520, 0, 1509978240, 1215971899390074240]
    ref = ref_xoshiro256ss([1, 2, 3, 4])
    assert got == [next(ref) for _ in range(1000)]
    s2 = rng_state(99)
    ref2 = ref_xoshiro256ss([int(v) for v in s2])
    assert [int(rng_next(s2)) for _ in range(500)] == [next(ref2) for _ in range(500)]


def test_normals_equal_the_reference_and_are_standard_normal():
    s = rng_state(2024)
    z = _draw(s, 200_000, 1)
    np.testing.assert_array_equal(z[:2000], ref_normals(2024, 2000))
    assert abs(z.mean()) < 4 * 1 / math.sqrt(z.size)
    assert abs(z.std() - 1.0) < 4 * math.sqrt(0.5 / z.size)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < 4 / math.sqrt(z.size)


def test_uniforms_in_unit_interval_and_uniform():
    u = _draw(rng_state(7), 200_000, 0)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3


def test_same_seed_same_stream_state_advances_in_place():
    a, b = rng_state(5), rng_state(5)
    assert np.array_equal(_draw(a, 100, 1), _draw(b, 100, 1))
    assert np.array_equal(a, b) and not np.array_equal(a, rng_state(5))
    assert not np.array_equal(rng_state(5), rng_state(6))
