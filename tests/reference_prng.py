"""Plain-Python references of the kernels' generator (sdhs.math.prng)."""

from __future__ import annotations

import math

import numpy as np

from sdhs.math.prng import rng_state

M64 = (1 << 64) - 1


def ref_xoshiro256ss(s: list[int]):
    """xoshiro256** on Python ints, line by line from the reference C code (prng.di.unimi.it)."""
    def rotl(x, k):
        return ((x << k) | (x >> (64 - k))) & M64

    while True:
        result = (rotl((s[1] * 5) & M64, 7) * 9) & M64
        t = (s[1] << 17) & M64
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
        yield result


def ref_normals(seed: int, n: int) -> np.ndarray:
    """Box-Muller on the reference stream: what the compiled rng_normal must give."""
    g = ref_xoshiro256ss([int(v) for v in rng_state(seed)])
    out = np.empty(n)
    for i in range(n):
        u1 = 1.0 - (next(g) >> 11) * 2.0**-53
        u2 = (next(g) >> 11) * 2.0**-53
        out[i] = math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
    return out
