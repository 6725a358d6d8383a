"""The two spacecraft's constants as the dynamics kernels take them: the flat array ``body``.

Its layout is :data:`BODY`: masses, inertias about the centroids in the body frames (and their
inverses), where the static frame G, the plate centre P and the sensor S sit on the bodies.
Built once per scenario (:func:`body_params`), read-only in the Model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdhs.layout import Layout, mat3, scalar, vec3
from sdhs.math.inertia import validate_inertia
from sdhs.math.rotations import R_from_quat

BODY = Layout("dynamics.body", [
    scalar("m_A", "kg", "mass of the active spacecraft A"),
    scalar("m_B", "kg", "mass of the passive spacecraft B"),
    mat3("J_A", "A", "A's inertia about its centroid (kg m^2)"),
    mat3("JI_A", "A", "its inverse"),
    mat3("J_B", "B", "B's inertia about its centroid (kg m^2)"),
    mat3("JI_B", "B", "its inverse"),
    vec3("p_AG_A", "m", "A", "the static frame G's origin on A"),
    mat3("R_AG", "A", "G's orientation on A"),
    vec3("p_AG_G", "m", "G", "= R_GA p_AG_A"),
    vec3("p_BP_B", "m", "B", "plate centre P on B (the platform carries B's mechanism half; P's axes are B's)"),
    vec3("p_BS_B", "m", "B", "sensor origin S on B"),
    mat3("R_BS", "B", "the sensor's orientation on B"),
    scalar("G_is_A", "-", "1.0 if R_AG is the identity (G's axes are A's), else 0.0"),
])
M_A = BODY.at("m_A")
M_B = BODY.at("m_B")
J_A = BODY.at("J_A")
JI_A = BODY.at("JI_A")
J_B = BODY.at("J_B")
JI_B = BODY.at("JI_B")
P_AG_A = BODY.at("p_AG_A")
R_AG = BODY.at("R_AG")
P_AG_G = BODY.at("p_AG_G")
P_BP_B = BODY.at("p_BP_B")
P_BS_B = BODY.at("p_BS_B")
R_BS = BODY.at("R_BS")
G_IS_A = BODY.at("G_is_A")
NBP = BODY.size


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
    """The flat array ``body`` (:data:`BODY`), writable (the Model freezes it)."""
    bp = np.zeros(NBP)
    bp[M_A] = active.mass
    bp[M_B] = passive.mass
    bp[BODY.span("J_A")] = active.inertia.ravel()
    bp[BODY.span("JI_A")] = np.linalg.inv(active.inertia).ravel()
    bp[BODY.span("J_B")] = passive.inertia.ravel()
    bp[BODY.span("JI_B")] = np.linalg.inv(passive.inertia).ravel()
    R = R_from_quat(np.asarray(geom.q_AG, float) / np.linalg.norm(geom.q_AG))
    bp[BODY.span("p_AG_A")] = geom.p_AG_A
    bp[BODY.span("R_AG")] = R.ravel()
    bp[G_IS_A] = 1.0 if np.array_equal(R, np.eye(3)) else 0.0
    bp[BODY.span("p_AG_G")] = R.T @ np.asarray(geom.p_AG_A, float)
    bp[BODY.span("p_BP_B")] = geom.p_BP_B
    bp[BODY.span("p_BS_B")] = geom.p_BS_B
    bp[BODY.span("R_BS")] = R_from_quat(np.asarray(geom.q_BS, float) / np.linalg.norm(geom.q_BS)).ravel()
    return bp


def R_AG_of(bp: np.ndarray) -> np.ndarray:
    """R_AG (3, 3) of a body array."""
    return bp[BODY.span("R_AG")].reshape(3, 3)


def p_AG_A_of(bp: np.ndarray) -> np.ndarray:
    """p_AG_A (3,) of a body array: the origin of G on A, in A (m); a view."""
    return bp[BODY.span("p_AG_A")]
