"""Initial states of the two bodies from the paper's docking initial conditions.

The paper gives, at the first touch of the probe tip on the cone: the lateral offsets of the
touching point, the relative Cardan angles Phi = (alpha, beta, gamma) (R_GB = Ry(beta) Rz(gamma)
Rx(alpha)) and the approach velocity (0.1 m/s along x_G). :func:`relative_initial_state` turns
these (a :class:`sdhs.config.mechanisms.RelativeInitial`) and the mechanism's geometry into the
relative state of B a small gap before the touch; :func:`body_initial_states` into the two
bodies' inertial states.

Definitions (docs/mechanism.md):

* touching point: the probe's tip-sphere centre (with the buffer at rest); for plane_contact the
  sphere centre. Its lateral offset is the vector from the cone axis (for a plane: the line
  through ``plane_point`` along its normal) to it, normal to that axis, whose y_G and z_G
  components are ``lateral_offset``.
* first touch: the smallest advance of B along the axis at which some contact penetration
  (tip or rod) becomes positive or the tip reaches the latch pawls, found on the compiled
  mechanism's own contact geometry (each type's ``touch``, sdhs.mechanism.types).
* gap: B is then moved back by ``gap`` along the approach velocity, so with no rotation the
  touch happens after gap / |v|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdhs.math.rotations import quat_from_R, R_from_cardan, R_from_quat
from sdhs.mechanism import types


def lateral_offset_vector(a_G: np.ndarray, yz, path: str) -> np.ndarray:
    """The vector normal to a_G whose y and z components are yz."""
    if abs(a_G[0]) < 0.5:
        raise ValueError(f"{path}: the axis must be within 60 deg of x_G (got {a_G.tolist()} in G)")
    y, z = float(yz[0]), float(yz[1])
    return np.array([-(a_G[1] * y + a_G[2] * z) / a_G[0], y, z])


def relative_initial_state(mechanism, relative, p_AG_A, R_AG):
    """(p_AB_G, R_GB, v_AB_G, w_GB_G): B relative to A, in G, a gap before the first touch.

    mechanism: a mechanism spec whose type has a first-touch search (its registry record's
    ``touch``: probe_cone, plane_contact); relative: a RelativeInitial; p_AG_A, R_AG: the static
    frame G on A. v_AB_G is the rate of p_AB_G seen in G (m/s), w_GB_G B's angular velocity
    relative to A, in G (rad/s).
    """
    p_AG_A = np.asarray(p_AG_A, float)
    R_AG = np.asarray(R_AG, float)
    kind, built = types.build(mechanism, p_AG_A, R_AG)
    if kind.touch is None:
        touching = ", ".join(t.name for t in types.TYPES if t.touch is not None)
        raise ValueError(
            f"initial.relative: needs a contact mechanism (mechanism.type {touching}), got {mechanism.type!r}"
        )
    R_GB = R_from_cardan(relative.cardan)
    v = np.asarray(relative.approach_velocity, float)
    vhat = v / np.linalg.norm(v)
    p_GB_G = kind.touch(built, relative, R_GB, lateral_offset_vector)
    p_GB_G = p_GB_G - relative.gap * vhat
    p_AB_G = R_AG.T @ p_AG_A + p_GB_G
    return p_AB_G, R_GB, v.copy(), np.asarray(relative.angular_velocity, float).copy()


@dataclass(frozen=True)
class BodyStates:
    """Inertial states of both bodies: centroid position and velocity in N, attitude, body rate."""

    p_NA_N: np.ndarray
    v_NA_N: np.ndarray
    q_NA: np.ndarray
    w_NA_A: np.ndarray
    p_NB_N: np.ndarray
    v_NB_N: np.ndarray
    q_NB: np.ndarray
    w_NB_B: np.ndarray

    def as_initial(self) -> dict:
        """The scenario's ``initial`` blocks: {"active": {p_N, v_N, q_N, w_B}, "passive": {...}}."""

        def f(a):
            return [float(x) for x in a]

        return {
            "active": {"p_N": f(self.p_NA_N), "v_N": f(self.v_NA_N), "q_N": f(self.q_NA), "w_B": f(self.w_NA_A)},
            "passive": {"p_N": f(self.p_NB_N), "v_N": f(self.v_NB_N), "q_N": f(self.q_NB), "w_B": f(self.w_NB_B)},
        }


def body_initial_states(p_AB_G, R_GB, v_AB_G, w_GB_G, mass_active, mass_passive, R_AG,
                        momentum: str = "zero_total", q_NA=(1.0, 0.0, 0.0, 0.0)) -> BodyStates:
    """Both bodies' inertial states from the relative state (A's centroid at N's origin, A not rotating).

    ``momentum="zero_total"``: the velocities split so that the total linear momentum is zero
    (v_A = -m_B/(m_A+m_B) dv, v_B = m_A/(m_A+m_B) dv); ``"active_at_rest"``: v_A = 0, v_B = dv.
    A's attitude is q_NA (default: N's axes are A's at t = 0).
    """
    if momentum not in ("zero_total", "active_at_rest"):
        raise ValueError(f"initial.relative.momentum: 'zero_total' or 'active_at_rest' (got {momentum!r})")
    q_NA = np.asarray(q_NA, float) / np.linalg.norm(q_NA)
    R_NA = R_from_quat(q_NA)
    R_NG = R_NA @ np.asarray(R_AG, float)
    R_NB = R_NG @ np.asarray(R_GB, float)
    dv = R_NG @ np.asarray(v_AB_G, float)  # A does not rotate: no transport term
    mA, mB = float(mass_active), float(mass_passive)
    if momentum == "zero_total":
        vA, vB = -mB / (mA + mB) * dv, mA / (mA + mB) * dv
    else:
        vA, vB = np.zeros(3), dv
    w_NB_N = R_NG @ np.asarray(w_GB_G, float)
    return BodyStates(
        p_NA_N=np.zeros(3), v_NA_N=vA, q_NA=q_NA, w_NA_A=np.zeros(3),
        p_NB_N=R_NG @ np.asarray(p_AB_G, float), v_NB_N=vB, q_NB=quat_from_R(R_NB), w_NB_B=R_NB.T @ w_NB_N,
    )
