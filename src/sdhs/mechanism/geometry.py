"""Set-up geometry shared by the mechanism builders (Python, not compiled)."""

from __future__ import annotations

import numpy as np


def unit_vector(v, path: str) -> np.ndarray:
    """v / |v|; ValueError naming ``path`` for a zero or non-finite vector."""
    v = np.asarray(v, float)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"{path}: must be a non-zero vector (got {v.tolist()})")
    return v / n


def normal_to(a: np.ndarray) -> np.ndarray:
    """A unit vector normal to the unit vector a (the basis vector least aligned with a, made normal)."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(a)))] = 1.0
    e = e - (e @ a) * a
    return e / np.linalg.norm(e)


def frame_maps(p_AG_A, R_AG):
    """(to_G, dir_G): a point of A (in A) and a direction of A into the static frame G, which
    sits at p_AG_A on A with orientation R_AG. A-side geometry is stored in G (fixed there)."""
    R_GA = np.asarray(R_AG, float).T
    p_AG_A = np.asarray(p_AG_A, float)

    def to_G(p_A):
        return R_GA @ (np.asarray(p_A, float) - p_AG_A)

    def dir_G(d_A):
        return R_GA @ np.asarray(d_A, float)

    return to_G, dir_G
