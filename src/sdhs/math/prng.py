"""A small seeded random generator for compiled kernels: xoshiro256** on a uint64[4] state.

The sensor model draws its white noise inside the realtime rig's tick. A
``numpy.random.Generator`` passed into a numba kernel is unboxed on every call, which costs
far more than passing a plain array, so the kernels take their generator state as a plain
``uint64`` array instead:

* :func:`rng_state` seeds the 4-word state from an integer with SplitMix64, as the
  generator's authors recommend (Blackman & Vigna, "Scrambled linear pseudorandom number
  generators", ACM TOMS 47(4), 2021; reference code at prng.di.unimi.it).
* :func:`rng_next` is xoshiro256** (period 2^256 - 1; passes BigCrush), one uint64 per call.
* :func:`rng_uniform` gives a double in [0, 1) from the top 53 bits; :func:`rng_normal` a
  standard normal by the Box-Muller transform (one value per two uniforms, no cached spare,
  so that the state alone determines the stream).

All kernels advance the state in place and allocate nothing; the same seed gives the same
stream in every process (the distributed rig equals the in-process loop bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NRNG = 4  #: words of state
_M64 = (1 << 64) - 1


def _splitmix64(x: int) -> tuple[int, int]:
    """(next state, output) of SplitMix64 on Python ints (the seeding step)."""
    x = (x + 0x9E3779B97F4A7C15) & _M64
    z = x
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return x, z ^ (z >> 31)


def rng_state(seed: int) -> np.ndarray:
    """A fresh uint64[4] state from an integer seed (SplitMix64; never all zero)."""
    x = int(seed) & _M64
    words = []
    for _ in range(NRNG):
        x, z = _splitmix64(x)
        words.append(z)
    if not any(words):  # unreachable for SplitMix64 outputs, kept as the generator's precondition
        words[0] = 1
    return np.array(words, dtype=np.uint64)


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, fastmath=False)
def rng_next(s):
    """xoshiro256**: the next uint64 of the stream; advances ``s`` (uint64[4]) in place."""
    result = _rotl(s[1] * np.uint64(5), 7) * np.uint64(9)
    t = s[1] << np.uint64(17)
    s[2] ^= s[0]
    s[3] ^= s[1]
    s[1] ^= s[2]
    s[0] ^= s[3]
    s[2] ^= t
    s[3] = _rotl(s[3], 45)
    return result


@njit(cache=True, fastmath=False)
def rng_uniform(s):
    """A double in [0, 1): the top 53 bits of :func:`rng_next` times 2^-53."""
    return float(rng_next(s) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, fastmath=False)
def rng_normal(s):
    """A standard normal: Box-Muller, ``sqrt(-2 ln u1) cos(2 pi u2)`` with u1 in (0, 1]."""
    u1 = 1.0 - rng_uniform(s)
    u2 = rng_uniform(s)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
