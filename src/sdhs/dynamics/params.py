"""Spacecraft parameters and the flat parameter array the dynamics kernels take."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdhs.dynamics import layout as L
from sdhs.math.rotations import quat_to_R_new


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


@dataclass(frozen=True)
class SpacecraftParams:
    """One rigid spacecraft: mass (kg), inertia about the centroid in its body frame (kg m^2)."""

    mass: float
    inertia: np.ndarray

    def __post_init__(self):
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"mass: must be > 0 (got {self.mass})")
        object.__setattr__(self, "inertia", validate_inertia(self.inertia))


@dataclass(frozen=True)
class BodyGeometry:
    """Where the static frame, the plate and the sensor sit on the bodies.

    p_AG_A, q_AG: origin and orientation of the static frame G on A (in A).
    p_BP_B: the plate centre P on B (in B); P's axes are B's axes (the paper's eq. 14).
    p_BS_B, q_BS: the sensor origin and orientation on B.
    """

    p_AG_A: np.ndarray
    q_AG: np.ndarray
    p_BP_B: np.ndarray
    p_BS_B: np.ndarray
    q_BS: np.ndarray


def body_params(active: SpacecraftParams, passive: SpacecraftParams, geom: BodyGeometry) -> np.ndarray:
    """The flat array ``bp`` (layout in :mod:`sdhs.dynamics.layout`)."""
    bp = np.zeros(L.NBP)
    bp[L.M_A] = active.mass
    bp[L.M_B] = passive.mass
    bp[L.J_A : L.J_A + 9] = active.inertia.ravel()
    bp[L.JI_A : L.JI_A + 9] = np.linalg.inv(active.inertia).ravel()
    bp[L.J_B : L.J_B + 9] = passive.inertia.ravel()
    bp[L.JI_B : L.JI_B + 9] = np.linalg.inv(passive.inertia).ravel()
    R_AG = quat_to_R_new(np.asarray(geom.q_AG, float) / np.linalg.norm(geom.q_AG))
    bp[L.P_AG_A : L.P_AG_A + 3] = geom.p_AG_A
    bp[L.R_AG : L.R_AG + 9] = R_AG.ravel()
    bp[L.G_IS_A] = 1.0 if np.array_equal(R_AG, np.eye(3)) else 0.0
    bp[L.P_AG_G : L.P_AG_G + 3] = R_AG.T @ np.asarray(geom.p_AG_A, float)
    bp[L.P_BP_B : L.P_BP_B + 3] = geom.p_BP_B
    bp[L.P_BS_B : L.P_BS_B + 3] = geom.p_BS_B
    bp[L.R_BS : L.R_BS + 9] = quat_to_R_new(np.asarray(geom.q_BS, float) / np.linalg.norm(geom.q_BS)).ravel()
    return bp
