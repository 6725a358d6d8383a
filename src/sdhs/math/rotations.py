"""Rotations: unit quaternions (scalar first), rotation matrices, the paper's Cardan y-z-x angles.

Conventions (docs/conventions.md):

* ``q_AB = (w, x, y, z)`` is the unit quaternion of the rotation that maps B components to
  A components, ``v_A = R_AB v_B`` with ``R_AB = quat_to_R(q_AB)``.
* Composition: ``q_AC = q_AB (x) q_BC`` (Hamilton product), as ``R_AC = R_AB R_BC``.
* Quaternion kinematics with the body rate in the body frame: ``d q_NB/dt = 1/2 q_NB (x) (0, w_NB_B)``.
* Cardan y-z-x (the paper's ``Phi = (alpha, beta, gamma)``):
  ``R_GB = Ry(beta) Rz(gamma) Rx(alpha)``, the intrinsic sequence 'YZX' of scipy with
  angles (beta, gamma, alpha). gamma is in [-pi/2, pi/2]; at gamma = +-pi/2 the sequence is
  singular and :func:`R_to_cardan_yzx` returns alpha = 0 and puts the whole free angle in beta.

All functions are numba-compiled, take flat float64 arrays (3-vectors, 4-vectors, 3x3
matrices) and write into an ``out`` argument, so per-step code allocates nothing. The
wrappers at the end (:func:`R_from_quat`, :func:`quat_from_R`, :func:`R_from_cardan`,
:func:`cardan_from_R`, :func:`quat_product`, :func:`skew_matrix`) return fresh arrays for
use outside hot loops.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: |cos(gamma)| below which the Cardan y-z-x sequence is treated as singular.
CARDAN_SINGULAR_COS = 1e-9


@njit(cache=True, fastmath=False)
def skew(v, out):
    """out (3x3) = [v]x, so that out @ u = v x u."""
    out[0, 0] = 0.0
    out[0, 1] = -v[2]
    out[0, 2] = v[1]
    out[1, 0] = v[2]
    out[1, 1] = 0.0
    out[1, 2] = -v[0]
    out[2, 0] = -v[1]
    out[2, 1] = v[0]
    out[2, 2] = 0.0


@njit(cache=True, fastmath=False)
def cross(a, b, out):
    """out = a x b (out must not alias a or b)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True, fastmath=False)
def mat_vec(R, v, out):
    """out = R v (out must not alias v)."""
    for i in range(3):
        out[i] = R[i, 0] * v[0] + R[i, 1] * v[1] + R[i, 2] * v[2]


@njit(cache=True, fastmath=False)
def mat_T_vec(R, v, out):
    """out = R^T v (out must not alias v)."""
    for i in range(3):
        out[i] = R[0, i] * v[0] + R[1, i] * v[1] + R[2, i] * v[2]


@njit(cache=True, fastmath=False)
def mat_mat(A, B, out):
    """out = A B (3x3, out must not alias A or B)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True, fastmath=False)
def mat_T_mat(A, B, out):
    """out = A^T B (3x3, out must not alias A or B)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]


@njit(cache=True, fastmath=False)
def quat_mul(a, b, out):
    """Hamilton product out = a (x) b, scalar first (out must not alias a or b)."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw


@njit(cache=True, fastmath=False)
def quat_conj(q, out):
    """out = conjugate of q (the inverse of a unit quaternion)."""
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]


@njit(cache=True, fastmath=False)
def quat_normalize(q):
    """Scale q in place to unit norm; returns the norm it had."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    inv = 1.0 / n
    q[0] *= inv
    q[1] *= inv
    q[2] *= inv
    q[3] *= inv
    return n


@njit(cache=True, fastmath=False)
def quat_to_R(q, out):
    """Rotation matrix of a quaternion (normalised on the fly), R_AB from q_AB."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    out[0, 0] = 1.0 - s * (y * y + z * z)
    out[0, 1] = s * (x * y - w * z)
    out[0, 2] = s * (x * z + w * y)
    out[1, 0] = s * (x * y + w * z)
    out[1, 1] = 1.0 - s * (x * x + z * z)
    out[1, 2] = s * (y * z - w * x)
    out[2, 0] = s * (x * z - w * y)
    out[2, 1] = s * (y * z + w * x)
    out[2, 2] = 1.0 - s * (x * x + y * y)


@njit(cache=True, fastmath=False)
def R_to_quat(R, out):
    """Quaternion (w >= 0) of a rotation matrix, Shepperd's method (robust at every angle)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr >= R[0, 0] and tr >= R[1, 1] and tr >= R[2, 2]:
        s = math.sqrt(1.0 + tr) * 2.0
        out[0] = 0.25 * s
        out[1] = (R[2, 1] - R[1, 2]) / s
        out[2] = (R[0, 2] - R[2, 0]) / s
        out[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        out[0] = (R[2, 1] - R[1, 2]) / s
        out[1] = 0.25 * s
        out[2] = (R[0, 1] + R[1, 0]) / s
        out[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] >= R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        out[0] = (R[0, 2] - R[2, 0]) / s
        out[1] = (R[0, 1] + R[1, 0]) / s
        out[2] = 0.25 * s
        out[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        out[0] = (R[1, 0] - R[0, 1]) / s
        out[1] = (R[0, 2] + R[2, 0]) / s
        out[2] = (R[1, 2] + R[2, 1]) / s
        out[3] = 0.25 * s
    if out[0] < 0.0:
        for i in range(4):
            out[i] = -out[i]
    quat_normalize(out)


@njit(cache=True, fastmath=False)
def quat_derivative(q, w_body, out):
    """out = dq/dt = 1/2 q (x) (0, w_body), w_body the rate in the rotated (body) frame."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    p, r, s = w_body[0], w_body[1], w_body[2]
    out[0] = 0.5 * (-x * p - y * r - z * s)
    out[1] = 0.5 * (w * p + y * s - z * r)
    out[2] = 0.5 * (w * r - x * s + z * p)
    out[3] = 0.5 * (w * s + x * r - y * p)


@njit(cache=True, fastmath=False)
def cardan_yzx_to_R(alpha, beta, gamma, out):
    """R_GB = Ry(beta) Rz(gamma) Rx(alpha), the paper's relative-orientation convention."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    out[0, 0] = cb * cg
    out[0, 1] = -cb * sg * ca + sb * sa
    out[0, 2] = cb * sg * sa + sb * ca
    out[1, 0] = sg
    out[1, 1] = cg * ca
    out[1, 2] = -cg * sa
    out[2, 0] = -sb * cg
    out[2, 1] = sb * sg * ca + cb * sa
    out[2, 2] = -sb * sg * sa + cb * ca


@njit(cache=True, fastmath=False)
def R_to_cardan_yzx(R, out):
    """Cardan angles out = (alpha, beta, gamma) of R = Ry(beta) Rz(gamma) Rx(alpha).

    gamma in [-pi/2, pi/2], alpha and beta in (-pi, pi]. At the singularity
    (|cos gamma| < CARDAN_SINGULAR_COS) only beta + alpha (gamma = +pi/2) or beta - alpha
    (gamma = -pi/2) is defined; alpha is then set to 0. Returns True at the singularity.
    """
    sg = R[1, 0]
    cg = math.sqrt(R[0, 0] * R[0, 0] + R[2, 0] * R[2, 0])
    gamma = math.atan2(sg, cg)
    if cg > CARDAN_SINGULAR_COS:
        out[0] = math.atan2(-R[1, 2], R[1, 1])
        out[1] = math.atan2(-R[2, 0], R[0, 0])
        out[2] = gamma
        return False
    # gamma = +-pi/2: R01 = -sg cos(beta +- alpha), R21 = sg sin(beta +- alpha); take alpha = 0
    s = 1.0 if sg >= 0.0 else -1.0
    out[0] = 0.0
    out[1] = math.atan2(s * R[2, 1], -s * R[0, 1])
    out[2] = gamma
    return True


@njit(cache=True, fastmath=False)
def cardan_yzx_rates(phi, w_B, out):
    """The paper's eq. 13: out = (alpha', beta', gamma') from w_GB_B (rate of B relative to G, in B).

    With a = alpha, g = gamma:  beta'  = (cos a w_y - sin a w_z) / cos g
                                gamma' =  sin a w_y + cos a w_z
                                alpha' =  w_x - tan g (cos a w_y - sin a w_z)
    Singular at cos g = 0 (the caller must avoid it; quaternions do not have this problem).
    """
    a = phi[0]
    g = phi[2]
    ca, sa = math.cos(a), math.sin(a)
    cg = math.cos(g)
    tmp = ca * w_B[1] - sa * w_B[2]
    out[1] = tmp / cg
    out[2] = sa * w_B[1] + ca * w_B[2]
    out[0] = w_B[0] - math.sin(g) / cg * tmp


@njit(cache=True, fastmath=False)
def cardan_yzx_rate_matrix(phi, out):
    """The paper's matrix U of eq. 13: (beta', gamma', alpha') = U w_GB_B (rows in the paper's order)."""
    a = phi[0]
    g = phi[2]
    ca, sa = math.cos(a), math.sin(a)
    cg = math.cos(g)
    tg = math.tan(g)
    out[0, 0] = 0.0
    out[0, 1] = ca / cg
    out[0, 2] = -sa / cg
    out[1, 0] = 0.0
    out[1, 1] = sa
    out[1, 2] = ca
    out[2, 0] = 1.0
    out[2, 1] = -tg * ca
    out[2, 2] = tg * sa


# ---- convenience wrappers (allocate; for set-up code, tests and scripts) ----------------


def R_from_quat(q) -> np.ndarray:
    """The rotation matrix (3, 3) of the unit quaternion q (4,), scalar first (w, x, y, z)."""
    out = np.empty((3, 3))
    quat_to_R(np.ascontiguousarray(q, dtype=np.float64), out)
    return out


def quat_from_R(R) -> np.ndarray:
    """The unit quaternion (4,), scalar first and w >= 0, of the rotation matrix R (3, 3)."""
    out = np.empty(4)
    R_to_quat(np.ascontiguousarray(R, dtype=np.float64), out)
    return out


def R_from_cardan(phi) -> np.ndarray:
    """R_GB (3, 3) from the paper's Cardan angles Phi = (alpha, beta, gamma) (3,) rad, y-z-x."""
    out = np.empty((3, 3))
    cardan_yzx_to_R(float(phi[0]), float(phi[1]), float(phi[2]), out)
    return out


def cardan_from_R(R) -> np.ndarray:
    """The paper's Cardan angles Phi = (alpha, beta, gamma) (3,) rad, y-z-x, from R_GB (3, 3)."""
    out = np.empty(3)
    R_to_cardan_yzx(np.ascontiguousarray(R, dtype=np.float64), out)
    return out


def quat_product(a, b) -> np.ndarray:
    """The Hamilton product a * b (4,) of two quaternions (4,), scalar first: the rotation b, then a."""
    out = np.empty(4)
    quat_mul(np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64), out)
    return out


def skew_matrix(v) -> np.ndarray:
    """The cross-product matrix (3, 3) of v (3,): skew_matrix(v) @ u == v x u."""
    out = np.empty((3, 3))
    skew(np.ascontiguousarray(v, dtype=np.float64), out)
    return out
