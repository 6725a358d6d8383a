"""The physical check of an inertia tensor (used by the scenario schema and the body builder)."""

from __future__ import annotations

import numpy as np


def validate_inertia(J, name: str = "inertia") -> np.ndarray:
    """Return J as a (3, 3) float array after checking it is a physical inertia tensor.

    Symmetric (to 1e-9 relative), positive definite, and its principal moments satisfy the
    triangle inequality I1 + I2 >= I3 (every mass distribution does). Raises ValueError naming
    ``name``.
    """
    pre = f"{name}: " if name else ""
    J = np.asarray(J, dtype=float)
    if J.shape != (3, 3):
        raise ValueError(f"{pre}must be a 3x3 matrix (got shape {J.shape})")
    if not np.all(np.isfinite(J)):
        raise ValueError(f"{pre}must be finite")
    scale = np.abs(J).max()
    if scale == 0 or np.abs(J - J.T).max() > 1e-9 * scale:
        raise ValueError(f"{pre}must be symmetric and non-zero")
    J = 0.5 * (J + J.T)
    ev = np.linalg.eigvalsh(J)
    if ev[0] <= 0:
        raise ValueError(f"{pre}must be positive definite (principal moments {ev.tolist()})")
    if ev[0] + ev[1] < ev[2] * (1 - 1e-12):
        raise ValueError(
            f"{pre}principal moments {ev.tolist()} violate the triangle inequality I1 + I2 >= I3"
        )
    return J
