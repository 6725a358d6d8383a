"""The docking dynamics: exact two-body Newton-Euler model and the paper's reduced model.

Both models integrate the motion of the active body A and the passive body B under the
equal-and-opposite wrench of the (massless) mechanism between them. One right-hand side serves
every loop: the relative kinematics of the state (:func:`kinematics`), the wrench on B from its
*source*, and the model's equations of motion (:func:`rates`). The source is the Model's
mechanism (``Model.mech``, its type chosen at compile time, sdhs.mechanism.dispatch) or, in the
DCU, the force/torque sensor's sample (:class:`Measured`: the wrench on B measured at the sensor
origin S, in S, held over the step).

Exact model (``EXACT``), per body X with mass m, inertia J about the centroid in X:
    dp_NX_N = v_NX_N,  m dv_NX_N = F_X_N,  dq_NX = 1/2 q_NX (x) (0, w_NX_X),
    J dw_NX_X = M_X_X - w_NX_X x (J w_NX_X)
with F_A = -F_B and M_A = -M_B - p_AB x F_B about the centroids (angular momentum about
any point is conserved).

Paper model (``PAPER``, eq. 9-13 of the seed, the static frame G treated as inertial):
    d2 p_AB_G/dt2 = (m_A + m_B)/(m_A m_B) F_B_G                          (eq. 9)
    J_A dw1 + w1 x J_A w1 = M_A_A,  J_B dw2 + w2 x J_B w2 = M_B_B        (eq. 10, 11)
    w21 = w2 - R_BG R_GA w1  (in B)                                       (eq. 12)
    dPhi/dt = U(Phi) w21                                                  (eq. 13)
A's inertial translation and attitude are integrated as well (for output only).

The kinematics are computed on scalars (3x3 matrices as row-major 9-tuples, vectors as
3-tuples), which the compiler keeps in registers; :func:`put_kinematics` writes them into the
scratch ``ws`` (layout :data:`SCRATCH`) where outputs need them. Two entry points take the right-hand side,
:func:`rhs` (an integrator's stage: dx and the stored energy) and :func:`evaluate` (an accepted
state: also its kinematics, wrench and the mechanism's diagnostics, for its events and its
telemetry row). Each is compiled in two flavours, the same source with two sets of
floating-point flags, chosen by the source: with a mechanism (the full-digital loop, where the
step is the user's wait) with :data:`sdhs.math.fp.FAST` (fused multiply-add, reassociation);
with the sensor's sample (the DCU of the HIL loops) in plain IEEE order, so that the realtime
units compute the same bits on every machine. All kernels are allocation-free.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core import types as nbtypes
from numba.extending import overload

from sdhs.dynamics import bodies
from sdhs.dynamics.state import (
    AUX,
    EXACT_CODE,
    NBODY,
    XA_P,
    XA_Q,
    XA_V,
    XA_W,
    XB_P,
    XB_Q,
    XB_V,
    XB_W,
    XP_PA,
    XP_PHI,
    XP_QA,
    XP_R,
    XP_UNUSED,
    XP_V,
    XP_VA,
    XP_W1,
    XP_W2,
    is_exact_type,
)
from sdhs.layout import Layout, mat3, vec3
from sdhs.math.fp import FAST
from sdhs.math.rotations import R_to_quat, quat_normalize
from sdhs.mechanism import dispatch as mechanism
from sdhs.mechanism.slots import NAUX

#: Scratch ``ws`` of the dynamics: an evaluated state's kinematics and wrench, as outputs read them.
SCRATCH = Layout("dynamics.ws", [
    vec3("p_GB_G", "m", "G", "B's centroid from G's origin"),
    vec3("v_GB_G", "m/s", "G", "its rate seen in G"),
    vec3("w_GB_G", "rad/s", "G", "B's angular velocity relative to G (= relative to A)"),
    vec3("p_AB_G", "m", "G", "B's centroid from A's (R21)"),
    vec3("w_NA_A", "rad/s", "A", "A's body rate"),
    vec3("w_NB_B", "rad/s", "B", "B's body rate"),
    vec3("F_B_G", "N", "G", "the wrench's force on B"),
    vec3("M_B_G", "N m", "G", "its moment about B's centroid"),
    vec3("R_GN_v_AB_N", "m/s", "G", "temporaries of the exact kinematics"),
    vec3("tmp0", "-", "", "free"),
    mat3("R_NA", "N", "A's attitude"),
    mat3("R_NB", "N", "B's attitude"),
    mat3("R_NG", "N", "G's attitude"),
    mat3("R_GB", "G", "B relative to G"),
    vec3("w_NA_G", "rad/s", "G", "A's rate in G"),
    vec3("tmp1", "-", "", "free for the units' kernels"),
], size=80)
W_PGB = SCRATCH.at("p_GB_G")
W_VGB = SCRATCH.at("v_GB_G")
W_WGB = SCRATCH.at("w_GB_G")
W_PAB = SCRATCH.at("p_AB_G")
W_WA = SCRATCH.at("w_NA_A")
W_WB = SCRATCH.at("w_NB_B")
W_F = SCRATCH.at("F_B_G")
W_M = SCRATCH.at("M_B_G")
W_T0 = SCRATCH.at("R_GN_v_AB_N")
W_RNA = SCRATCH.at("R_NA")
W_RNB = SCRATCH.at("R_NB")
W_RNG = SCRATCH.at("R_NG")
W_RGB = SCRATCH.at("R_GB")
W_T1 = SCRATCH.at("w_NA_G")
W_FREE = SCRATCH.at("tmp1")
NWS_DYN = SCRATCH.size
NWM = 2  #: matrices in wm (2, 3, 3): wm[M_RGB] = R_GB for the 3x3 interfaces, wm[1] free
M_RGB = 0


class Measured(NamedTuple):
    """The DCU's wrench source: ``w`` (6,) = (F_S_S, M_S_S), the wrench the mechanism exerts on B
    measured at the sensor origin S, in S (N, N m), held over the step."""

    w: np.ndarray


# ---- kinematics on scalars ----------------------------------------------------------------


@njit(cache=True, inline="always")
def _q2r_terms(x, o):
    """R(x[o:o+4]) as a row-major 9-tuple, normalised on the fly."""
    w, a, b, c = x[o], x[o + 1], x[o + 2], x[o + 3]
    s = 2.0 / (w * w + a * a + b * b + c * c)
    return (
        1.0 - s * (b * b + c * c), s * (a * b - w * c), s * (a * c + w * b),
        s * (a * b + w * c), 1.0 - s * (a * a + c * c), s * (b * c - w * a),
        s * (a * c - w * b), s * (b * c + w * a), 1.0 - s * (a * a + b * b),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _cardan_terms(x, o):
    """Ry(beta) Rz(gamma) Rx(alpha) as a row-major 9-tuple, (alpha, beta, gamma) = x[o:o+3]."""
    ca, sa = math.cos(x[o]), math.sin(x[o])
    cb, sb = math.cos(x[o + 1]), math.sin(x[o + 1])
    cg, sg = math.cos(x[o + 2]), math.sin(x[o + 2])
    return (
        cb * cg, -cb * sg * ca + sb * sa, cb * sg * sa + sb * ca,
        sg, cg * ca, -cg * sa,
        -sb * cg, sb * sg * ca + cb * sa, -sb * sg * sa + cb * ca,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _mul(A, G):
    """A G of row-major 9-tuples."""
    return (
        A[0] * G[0] + A[1] * G[3] + A[2] * G[6], A[0] * G[1] + A[1] * G[4] + A[2] * G[7], A[0] * G[2] + A[1] * G[5] + A[2] * G[8],
        A[3] * G[0] + A[4] * G[3] + A[5] * G[6], A[3] * G[1] + A[4] * G[4] + A[5] * G[7], A[3] * G[2] + A[4] * G[5] + A[5] * G[8],
        A[6] * G[0] + A[7] * G[3] + A[8] * G[6], A[6] * G[1] + A[7] * G[4] + A[8] * G[7], A[6] * G[2] + A[7] * G[5] + A[8] * G[8],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _R_AG(bp):
    ra = bodies.R_AG
    return (bp[ra], bp[ra + 1], bp[ra + 2], bp[ra + 3], bp[ra + 4], bp[ra + 5], bp[ra + 6], bp[ra + 7], bp[ra + 8])


@njit(cache=True, inline="always")
def _relative_rates(bp, G, g_is_a, R, wa0, wa1, wa2, wb0, wb1, wb2):
    """(w_NA_G, w_GB_G): w_NA_G = R_GA w_NA_A (G is fixed to A); w_GB_G = R_GB w_NB_B - w_NA_G (the
    paper's eq. 12, expressed in G)."""
    if g_is_a:
        wx, wy, wz = wa0, wa1, wa2
    else:
        wx = G[0] * wa0 + G[3] * wa1 + G[6] * wa2
        wy = G[1] * wa0 + G[4] * wa1 + G[7] * wa2
        wz = G[2] * wa0 + G[5] * wa1 + G[8] * wa2
    W = (
        R[0] * wb0 + R[1] * wb1 + R[2] * wb2 - wx,
        R[3] * wb0 + R[4] * wb1 + R[5] * wb2 - wy,
        R[6] * wb0 + R[7] * wb1 + R[8] * wb2 - wz,
    )
    return (wx, wy, wz), W


@njit(cache=True, inline="always")
def _exact_kinematics(bp, x):
    """The exact model's relative kinematics (see :func:`kinematics`)."""
    A = _q2r_terms(x, XA_Q)
    B = _q2r_terms(x, XB_Q)
    G = _R_AG(bp)
    g_is_a = bp[bodies.G_IS_A] > 0.0
    # R_NG = R_NA R_AG (with R_AG = I the product is R_NA, to the bit: a 1 + b 0 + c 0 = a)
    N = A if g_is_a else _mul(A, G)
    # R_GB = R_NG^T R_NB
    R = (
        N[0] * B[0] + N[3] * B[3] + N[6] * B[6], N[0] * B[1] + N[3] * B[4] + N[6] * B[7], N[0] * B[2] + N[3] * B[5] + N[6] * B[8],
        N[1] * B[0] + N[4] * B[3] + N[7] * B[6], N[1] * B[1] + N[4] * B[4] + N[7] * B[7], N[1] * B[2] + N[4] * B[5] + N[7] * B[8],
        N[2] * B[0] + N[5] * B[3] + N[8] * B[6], N[2] * B[1] + N[5] * B[4] + N[8] * B[7], N[2] * B[2] + N[5] * B[5] + N[8] * B[8],
    )  # fmt: skip
    dpx, dpy, dpz = x[XB_P] - x[XA_P], x[XB_P + 1] - x[XA_P + 1], x[XB_P + 2] - x[XA_P + 2]
    dvx, dvy, dvz = x[XB_V] - x[XA_V], x[XB_V + 1] - x[XA_V + 1], x[XB_V + 2] - x[XA_V + 2]
    # p_AB_G = R_GN p_AB_N; T0 = R_GN v_AB_N
    P = (N[0] * dpx + N[3] * dpy + N[6] * dpz, N[1] * dpx + N[4] * dpy + N[7] * dpz, N[2] * dpx + N[5] * dpy + N[8] * dpz)
    T0 = (N[0] * dvx + N[3] * dvy + N[6] * dvz, N[1] * dvx + N[4] * dvy + N[7] * dvz, N[2] * dvx + N[5] * dvy + N[8] * dvz)
    WNA, W = _relative_rates(bp, G, g_is_a, R, x[XA_W], x[XA_W + 1], x[XA_W + 2], x[XB_W], x[XB_W + 1], x[XB_W + 2])
    wx, wy, wz = WNA
    # rate of p_AB_G seen in G: R_GN v_AB_N - w_NA_G x p_AB_G
    V = (T0[0] - (wy * P[2] - wz * P[1]), T0[1] - (wz * P[0] - wx * P[2]), T0[2] - (wx * P[1] - wy * P[0]))
    pg = bodies.P_AG_G
    Q = (P[0] - bp[pg], P[1] - bp[pg + 1], P[2] - bp[pg + 2])
    return A, B, N, R, P, T0, WNA, V, W, Q


@njit(cache=True, inline="always")
def _paper_kinematics(bp, x):
    """The paper model's relative kinematics (see :func:`kinematics`): R_GB from Phi, R_NB = R_NG
    R_GB (G treated as inertial), the relative position and its rate integrated directly."""
    A = _q2r_terms(x, XP_QA)
    G = _R_AG(bp)
    g_is_a = bp[bodies.G_IS_A] > 0.0
    N = A if g_is_a else _mul(A, G)
    R = _cardan_terms(x, XP_PHI)
    B = _mul(N, R)
    P = (x[XP_R], x[XP_R + 1], x[XP_R + 2])
    V = (x[XP_V], x[XP_V + 1], x[XP_V + 2])
    WNA, W = _relative_rates(bp, G, g_is_a, R, x[XP_W1], x[XP_W1 + 1], x[XP_W1 + 2], x[XP_W2], x[XP_W2 + 1], x[XP_W2 + 2])
    pg = bodies.P_AG_G
    Q = (P[0] - bp[pg], P[1] - bp[pg + 1], P[2] - bp[pg + 2])
    return A, B, N, R, P, (0.0, 0.0, 0.0), WNA, V, W, Q


@njit(cache=True, inline="always")
def kinematics(dyn, bp, x):
    """The relative kinematics of state x as tuples: (R_NA, R_NB, R_NG, R_GB (9 each, row-major),
    p_AB_G, R_GN v_AB_N (exact model; zeros for the paper's), w_NA_G, v_GB_G (the rate of p_GB_G
    seen in G), w_GB_G, p_GB_G (3 each))."""
    if dyn.code == EXACT_CODE:
        return _exact_kinematics(bp, x)
    return _paper_kinematics(bp, x)


@njit(cache=True, inline="always")
def put_kinematics(dyn, x, kin, ws, wm):
    """Write a :func:`kinematics` result into ws (:data:`SCRATCH`) and R_GB into wm[M_RGB]."""
    A, B, N, R, P, T0, T1, V, W, Q = kin
    wa, wb = (XA_W, XB_W) if dyn.code == EXACT_CODE else (XP_W1, XP_W2)
    for i in range(9):
        ws[W_RNA + i] = A[i]
        ws[W_RNB + i] = B[i]
        ws[W_RNG + i] = N[i]
        ws[W_RGB + i] = R[i]
    for i in range(3):
        ws[W_WA + i] = x[wa + i]
        ws[W_WB + i] = x[wb + i]
        ws[W_PAB + i] = P[i]
        ws[W_T0 + i] = T0[i]
        ws[W_T1 + i] = T1[i]
        ws[W_VGB + i] = V[i]
        ws[W_WGB + i] = W[i]
        ws[W_PGB + i] = Q[i]
    R_GB = wm[M_RGB]
    for i in range(3):
        for j in range(3):
            R_GB[i, j] = R[3 * i + j]


@njit(cache=True, _nrt=False, fastmath=False)
def relative_kinematics(dyn, bp, x, ws, wm):
    """The relative kinematics of state x into ws (:data:`SCRATCH`) and wm[M_RGB] (no wrench)."""
    put_kinematics(dyn, x, kinematics(dyn, bp, x), ws, wm)


# ---- the wrench on B from its source ------------------------------------------------------


@njit(cache=True, inline="always")
def sensor_to_body(bp, R, w_S):
    """(F_B_G, M_B_G about B's centroid) of the wrench (F_S_S, M_S_S) = w_S; R = R_GB (9-tuple)."""
    rs = bodies.R_BS
    # F_B = R_BS F_S ; M_Bo_B = R_BS M_S + p_BS_B x F_B
    fb0 = bp[rs + 0] * w_S[0] + bp[rs + 1] * w_S[1] + bp[rs + 2] * w_S[2]
    fb1 = bp[rs + 3] * w_S[0] + bp[rs + 4] * w_S[1] + bp[rs + 5] * w_S[2]
    fb2 = bp[rs + 6] * w_S[0] + bp[rs + 7] * w_S[1] + bp[rs + 8] * w_S[2]
    mb0 = bp[rs + 0] * w_S[3] + bp[rs + 1] * w_S[4] + bp[rs + 2] * w_S[5]
    mb1 = bp[rs + 3] * w_S[3] + bp[rs + 4] * w_S[4] + bp[rs + 5] * w_S[5]
    mb2 = bp[rs + 6] * w_S[3] + bp[rs + 7] * w_S[4] + bp[rs + 8] * w_S[5]
    sx, sy, sz = bp[bodies.P_BS_B], bp[bodies.P_BS_B + 1], bp[bodies.P_BS_B + 2]
    mb0 += sy * fb2 - sz * fb1
    mb1 += sz * fb0 - sx * fb2
    mb2 += sx * fb1 - sy * fb0
    F = (R[0] * fb0 + R[1] * fb1 + R[2] * fb2, R[3] * fb0 + R[4] * fb1 + R[5] * fb2, R[6] * fb0 + R[7] * fb1 + R[8] * fb2)
    M = (R[0] * mb0 + R[1] * mb1 + R[2] * mb2, R[3] * mb0 + R[4] * mb1 + R[5] * mb2, R[6] * mb0 + R[7] * mb1 + R[8] * mb2)
    return F, M


@njit(cache=True, inline="always")
def wrench_to_sensor(bp, R, ro, F0, F1, F2, M0, M1, M2, out, oo):
    """out[oo:oo+6] = (F_S_S, M_S_S): a wrench on B given in G (F, and M about B's centroid)
    moved to the sensor origin, in S. ``R[ro:ro+9]``: R_GB, row-major."""
    # in B: F_B = R_BG F_G; M_S_B = M_Bo_B - p_BS_B x F_B; then S: R_SB = R_BS^T
    fb0 = R[ro + 0] * F0 + R[ro + 3] * F1 + R[ro + 6] * F2
    fb1 = R[ro + 1] * F0 + R[ro + 4] * F1 + R[ro + 7] * F2
    fb2 = R[ro + 2] * F0 + R[ro + 5] * F1 + R[ro + 8] * F2
    mb0 = R[ro + 0] * M0 + R[ro + 3] * M1 + R[ro + 6] * M2
    mb1 = R[ro + 1] * M0 + R[ro + 4] * M1 + R[ro + 7] * M2
    mb2 = R[ro + 2] * M0 + R[ro + 5] * M1 + R[ro + 8] * M2
    sx, sy, sz = bp[bodies.P_BS_B], bp[bodies.P_BS_B + 1], bp[bodies.P_BS_B + 2]
    mb0 -= sy * fb2 - sz * fb1
    mb1 -= sz * fb0 - sx * fb2
    mb2 -= sx * fb1 - sy * fb0
    rs = bodies.R_BS
    for i in range(3):
        out[oo + i] = bp[rs + i] * fb0 + bp[rs + 3 + i] * fb1 + bp[rs + 6 + i] * fb2
        out[oo + 3 + i] = bp[rs + i] * mb0 + bp[rs + 3 + i] * mb1 + bp[rs + 6 + i] * mb2


def _is_measured(src) -> bool:
    return isinstance(src, nbtypes.BaseNamedTuple) and getattr(src, "instance_class", None) is Measured


# ---- equations of motion ------------------------------------------------------------------


@njit(cache=True, inline="always")
def _qdot(x, o, w0, w1, w2, dx):
    """dx[o:o+4] = 1/2 q (x) (0, w) for q = x[o:o+4], w in the rotated frame."""
    qw, qx, qy, qz = x[o], x[o + 1], x[o + 2], x[o + 3]
    dx[o + 0] = 0.5 * (-qx * w0 - qy * w1 - qz * w2)
    dx[o + 1] = 0.5 * (qw * w0 + qy * w2 - qz * w1)
    dx[o + 2] = 0.5 * (qw * w1 - qx * w2 + qz * w0)
    dx[o + 3] = 0.5 * (qw * w2 + qx * w1 - qy * w0)


@njit(cache=True, inline="always")
def _euler(bp, joff, jioff, x, o, Mx, My, Mz, dx):
    """dx[o:o+3] = J^-1 (M - w x J w) for w = x[o:o+3]."""
    w0, w1, w2 = x[o], x[o + 1], x[o + 2]
    jw0 = bp[joff + 0] * w0 + bp[joff + 1] * w1 + bp[joff + 2] * w2
    jw1 = bp[joff + 3] * w0 + bp[joff + 4] * w1 + bp[joff + 5] * w2
    jw2 = bp[joff + 6] * w0 + bp[joff + 7] * w1 + bp[joff + 8] * w2
    r0 = Mx - (w1 * jw2 - w2 * jw1)
    r1 = My - (w2 * jw0 - w0 * jw2)
    r2 = Mz - (w0 * jw1 - w1 * jw0)
    dx[o + 0] = bp[jioff + 0] * r0 + bp[jioff + 1] * r1 + bp[jioff + 2] * r2
    dx[o + 1] = bp[jioff + 3] * r0 + bp[jioff + 4] * r1 + bp[jioff + 5] * r2
    dx[o + 2] = bp[jioff + 6] * r0 + bp[jioff + 7] * r1 + bp[jioff + 8] * r2


@njit(cache=True, inline="always")
def _body_wrenches(bp, N, R, P, F, M):
    """The wrench on B (F = F_B_G, M = M_B_G about B's centroid) as each body's equations take it:
    (M_A_A, M_B_B, F_B_N), with N = R_NG, R = R_GB, P = p_AB_G."""
    Fx, Fy, Fz = F
    # moment on A about its centroid, in G: M_A = -M_B - p_AB x F_B
    px, py, pz = P
    mAx = -M[0] - (py * Fz - pz * Fy)
    mAy = -M[1] - (pz * Fx - px * Fz)
    mAz = -M[2] - (px * Fy - py * Fx)
    # to A's frame: M_A_A = R_AG M_A_G
    ra = bodies.R_AG
    if bp[bodies.G_IS_A] > 0.0:
        MA = (mAx, mAy, mAz)
    else:
        MA = (
            bp[ra + 0] * mAx + bp[ra + 1] * mAy + bp[ra + 2] * mAz,
            bp[ra + 3] * mAx + bp[ra + 4] * mAy + bp[ra + 5] * mAz,
            bp[ra + 6] * mAx + bp[ra + 7] * mAy + bp[ra + 8] * mAz,
        )
    # B's moment in B: R_BG M_B_G
    MB = (
        R[0] * M[0] + R[3] * M[1] + R[6] * M[2],
        R[1] * M[0] + R[4] * M[1] + R[7] * M[2],
        R[2] * M[0] + R[5] * M[1] + R[8] * M[2],
    )
    # force on B in N: R_NG F_B_G
    FN = (N[0] * Fx + N[1] * Fy + N[2] * Fz, N[3] * Fx + N[4] * Fy + N[5] * Fz, N[6] * Fx + N[7] * Fy + N[8] * Fz)
    return MA, MB, FN


@njit(cache=True, inline="always")
def exact_rates(bp, x, kin, F, M, dx):
    """dx of the bodies' entries of x by the exact model (Newton-Euler of each body in N)
    under the wrench on B (F = F_B_G, M = M_B_G about B's centroid), with the kinematics ``kin``
    of x."""
    _A, _B, N, R, P, _T0, _T1, _V, W, _Q = kin
    MA, MB, FN = _body_wrenches(bp, N, R, P, F, M)
    mA = bp[bodies.M_A]
    mB = bp[bodies.M_B]
    for i in range(3):
        dx[XA_P + i] = x[XA_V + i]
        dx[XB_P + i] = x[XB_V + i]
    dx[XA_V + 0] = -FN[0] / mA
    dx[XA_V + 1] = -FN[1] / mA
    dx[XA_V + 2] = -FN[2] / mA
    dx[XB_V + 0] = FN[0] / mB
    dx[XB_V + 1] = FN[1] / mB
    dx[XB_V + 2] = FN[2] / mB
    _qdot(x, XA_Q, x[XA_W], x[XA_W + 1], x[XA_W + 2], dx)
    _qdot(x, XB_Q, x[XB_W], x[XB_W + 1], x[XB_W + 2], dx)
    _euler(bp, bodies.J_A, bodies.JI_A, x, XA_W, MA[0], MA[1], MA[2], dx)
    _euler(bp, bodies.J_B, bodies.JI_B, x, XB_W, MB[0], MB[1], MB[2], dx)


@njit(cache=True, inline="always")
def paper_rates(bp, x, kin, F, M, dx):
    """dx of the bodies' entries of x by the paper model (eq. 9-13), and A's inertial motion,
    under the wrench on B (F = F_B_G, M = M_B_G about B's centroid), with the kinematics ``kin``
    of x."""
    _A, _B, N, R, P, _T0, _T1, _V, W, _Q = kin
    MA, MB, FN = _body_wrenches(bp, N, R, P, F, M)
    mA = bp[bodies.M_A]
    mB = bp[bodies.M_B]
    kred = (mA + mB) / (mA * mB)
    for i in range(3):
        dx[XP_R + i] = x[XP_V + i]
    dx[XP_V + 0] = kred * F[0]  # eq. 9 (F_1 = -F_B)
    dx[XP_V + 1] = kred * F[1]
    dx[XP_V + 2] = kred * F[2]
    _euler(bp, bodies.J_A, bodies.JI_A, x, XP_W1, MA[0], MA[1], MA[2], dx)  # eq. 10
    _euler(bp, bodies.J_B, bodies.JI_B, x, XP_W2, MB[0], MB[1], MB[2], dx)  # eq. 11
    # eq. 12: w21 in B = R_BG w_GB_G ; eq. 13: Phi' = U w21
    w0 = R[0] * W[0] + R[3] * W[1] + R[6] * W[2]
    w1 = R[1] * W[0] + R[4] * W[1] + R[7] * W[2]
    w2 = R[2] * W[0] + R[5] * W[1] + R[8] * W[2]
    ca, sa = math.cos(x[XP_PHI]), math.sin(x[XP_PHI])
    cg, sg = math.cos(x[XP_PHI + 2]), math.sin(x[XP_PHI + 2])
    tmp = ca * w1 - sa * w2
    dx[XP_PHI + 1] = tmp / cg  # beta'
    dx[XP_PHI + 2] = sa * w1 + ca * w2  # gamma'
    dx[XP_PHI + 0] = w0 - sg / cg * tmp  # alpha'
    for i in range(3):
        dx[XP_PA + i] = x[XP_VA + i]
    dx[XP_VA + 0] = -FN[0] / mA
    dx[XP_VA + 1] = -FN[1] / mA
    dx[XP_VA + 2] = -FN[2] / mA
    _qdot(x, XP_QA, x[XP_W1], x[XP_W1 + 1], x[XP_W1 + 2], dx)
    dx[XP_UNUSED] = 0.0


def model_kernels(dyn):
    """At compile time, for the numba type ``dyn`` of a dynamics model: its (kinematics, rates)
    kernels, ``(bp, x) -> kin`` and ``(bp, x, kin, F, M, dx)``, compiled into the right-hand
    side alone (the other model's equations are not compiled)."""
    if is_exact_type(dyn):
        return _exact_kinematics, exact_rates
    return _paper_kinematics, paper_rates


# ---- the right-hand side ------------------------------------------------------------------
#
# rhs and evaluate are compiled per source (numba's overload, by the source's type): a mechanism's
# with the fast flags, its type's wrench kernel compiled in; the sensor's in plain IEEE order.
# The dynamics model's kinematics and rates are chosen the same way, by the type of ``dyn``
# (:func:`model_kernels`): each compiles one model's equations (half the compile time of both).
# They take what they read (the model ``dyn`` and the bodies' ``bp``) rather than the whole
# Model: a call passes a NamedTuple argument field by field, and a stage is called three times a
# step.


def rhs(dyn, bp, src, x, md, dx, mws):
    """dx = dx/dt (NX,) of the state x of model ``dyn`` (EXACT / PAPER) with bodies ``bp``
    (BODY) under the wrench of ``src`` (``Model.mech`` or a :class:`Measured` sample), with the
    mechanism's discrete state md; returns the mechanism's stored energy (J). ``mws`` (NWS,) is
    the mechanism's scratch (no meaning afterwards). An integrator's stage: nothing else is
    written. Compiled code only (from Python: :func:`rhs_kernel`)."""
    raise NotImplementedError("sdhs.dynamics.two_body.rhs runs in compiled code (rhs_kernel from Python)")


def evaluate(dyn, bp, src, x, md, dx, ws, wm, mws):
    """:func:`rhs` of an accepted state, which also leaves its kinematics in ws (:data:`SCRATCH`)
    and wm[M_RGB] (R_GB), the wrench on B in ws[W_F:W_M+3] (in G, moment about B's centroid)
    and the mechanism's diagnostics in mws (for its update and the telemetry row). Compiled code
    only (from Python: :func:`evaluate_kernel`)."""
    raise NotImplementedError("sdhs.dynamics.two_body.evaluate runs in compiled code (evaluate_kernel from Python)")


@overload(rhs, jit_options={"fastmath": FAST, "_nrt": False})
def _rhs_mechanism(dyn, bp, src, x, md, dx, mws):
    if _is_measured(src):
        return None
    wrench = mechanism.kernels_of(src).wrench

    kinematics_of, rates_of = model_kernels(dyn)

    def impl(dyn, bp, src, x, md, dx, mws):
        kin = kinematics_of(bp, x)
        pose = (kin[9], kin[3], kin[7], kin[8])  # p_GB_G, R_GB, v_GB_G, w_GB_G
        u, F, M = wrench(src.p, md, x[AUX : AUX + NAUX], pose, mws, dx[AUX : AUX + NAUX], False)
        rates_of(bp, x, kin, F, M, dx)
        return u

    return impl


@overload(rhs, jit_options={"fastmath": FAST, "_nrt": False})
def _rhs_measured(dyn, bp, src, x, md, dx, mws):
    if not _is_measured(src):
        return None

    kinematics_of, rates_of = model_kernels(dyn)

    def impl(dyn, bp, src, x, md, dx, mws):
        kin = kinematics_of(bp, x)
        for i in range(NAUX):
            dx[AUX + i] = 0.0
        F, M = sensor_to_body(bp, kin[3], src.w)
        rates_of(bp, x, kin, F, M, dx)
        return 0.0

    return impl


@overload(evaluate, jit_options={"fastmath": FAST, "_nrt": False})
def _evaluate_mechanism(dyn, bp, src, x, md, dx, ws, wm, mws):
    if _is_measured(src):
        return None
    wrench = mechanism.kernels_of(src).wrench

    kinematics_of, rates_of = model_kernels(dyn)

    def impl(dyn, bp, src, x, md, dx, ws, wm, mws):
        kin = kinematics_of(bp, x)
        put_kinematics(dyn, x, kin, ws, wm)
        pose = (kin[9], kin[3], kin[7], kin[8])
        u, F, M = wrench(src.p, md, x[AUX : AUX + NAUX], pose, mws, dx[AUX : AUX + NAUX], True)
        for i in range(3):
            ws[W_F + i] = F[i]
            ws[W_M + i] = M[i]
        rates_of(bp, x, kin, F, M, dx)
        return u

    return impl


@overload(evaluate, jit_options={"fastmath": FAST, "_nrt": False})
def _evaluate_measured(dyn, bp, src, x, md, dx, ws, wm, mws):
    if not _is_measured(src):
        return None

    kinematics_of, rates_of = model_kernels(dyn)

    def impl(dyn, bp, src, x, md, dx, ws, wm, mws):
        kin = kinematics_of(bp, x)
        put_kinematics(dyn, x, kin, ws, wm)
        for i in range(NAUX):
            dx[AUX + i] = 0.0
        F, M = sensor_to_body(bp, kin[3], src.w)
        for i in range(3):
            ws[W_F + i] = F[i]
            ws[W_M + i] = M[i]
        rates_of(bp, x, kin, F, M, dx)
        return 0.0

    return impl


@njit(cache=True, _nrt=False, fastmath=False)
def rhs_kernel(dyn, bp, src, x, md, dx, mws):
    """:func:`rhs`, callable from Python (tests, set-up)."""
    return rhs(dyn, bp, src, x, md, dx, mws)


@njit(cache=True, _nrt=False, fastmath=False)
def evaluate_kernel(dyn, bp, src, x, md, dx, ws, wm, mws):
    """:func:`evaluate`, callable from Python (tests, set-up)."""
    return evaluate(dyn, bp, src, x, md, dx, ws, wm, mws)


# ---- after a step, and the invariants -----------------------------------------------------


@njit(cache=True, _nrt=False, fastmath=False)
def normalize_state(dyn, x):
    """Keep the quaternions unit (after each step); returns the smallest norm they had."""
    if dyn.code == EXACT_CODE:
        na = quat_normalize(x[XA_Q : XA_Q + 4])
        nb = quat_normalize(x[XB_Q : XB_Q + 4])
        return min(na, nb)
    return quat_normalize(x[XP_QA : XP_QA + 4])


@njit(cache=True, _nrt=False, fastmath=False)
def all_finite(x):
    """True if no entry of x is NaN or infinite (no early exit: a branch-free loop is cheaper here)."""
    ok = True
    for i in range(x.shape[0]):
        ok = ok & math.isfinite(x[i])
    return ok


@njit(cache=True, inline="always")
def inertial_states_from_kinematics(dyn, x, ws, wm, out):
    """out (NBODY,) = both bodies' inertial states in the exact layout, with the kinematics of x
    in ws/wm (:func:`evaluate`). Paper model: B's are derived from A's and the relative state
    under the model's own assumption (G treated as inertial): p_NB = p_NA + R_NG p_AB_G,
    v_NB = v_NA + R_NG v_AB_G, R_NB = R_NG R_GB, w_NB_B = w2."""
    if dyn.code == EXACT_CODE:
        for i in range(NBODY):
            out[i] = x[i]
        return
    n = W_RNG
    for i in range(3):
        out[XA_P + i] = x[XP_PA + i]
        out[XA_V + i] = x[XP_VA + i]
        out[XA_W + i] = x[XP_W1 + i]
        out[XB_W + i] = x[XP_W2 + i]
    for i in range(4):
        out[XA_Q + i] = x[XP_QA + i]
    for i in range(3):
        out[XB_P + i] = x[XP_PA + i] + ws[n + 3 * i] * x[XP_R] + ws[n + 3 * i + 1] * x[XP_R + 1] + ws[n + 3 * i + 2] * x[XP_R + 2]
        out[XB_V + i] = x[XP_VA + i] + ws[n + 3 * i] * x[XP_V] + ws[n + 3 * i + 1] * x[XP_V + 1] + ws[n + 3 * i + 2] * x[XP_V + 2]
    R_NB = wm[1]
    for i in range(3):
        for j in range(3):
            R_NB[i, j] = ws[W_RNB + 3 * i + j]
    R_to_quat(R_NB, out[XB_Q : XB_Q + 4])


@njit(cache=True, inline="always")
def kinetic_energy(bp, xi):
    """Total kinetic energy (J) of the inertial states xi (exact layout)."""
    e = 0.0
    for body in range(2):
        off = XA_P if body == 0 else XB_P
        mass = bp[bodies.M_A] if body == 0 else bp[bodies.M_B]
        joff = bodies.J_A if body == 0 else bodies.J_B
        for i in range(3):
            e += 0.5 * mass * xi[off + 3 + i] ** 2
        for i in range(3):
            for j in range(3):
                e += 0.5 * xi[off + 10 + i] * bp[joff + 3 * i + j] * xi[off + 10 + j]
    return e


@njit(cache=True, inline="always")
def momentum(bp, xi, out):
    """Inertial states xi (exact layout): out[0:3] total linear momentum in N, out[3:6] total
    angular momentum about N's origin."""
    for i in range(6):
        out[i] = 0.0
    for body in range(2):
        off = XA_P if body == 0 else XB_P
        mass = bp[bodies.M_A] if body == 0 else bp[bodies.M_B]
        joff = bodies.J_A if body == 0 else bodies.J_B
        q = off + 6
        w_, a, b, c = xi[q], xi[q + 1], xi[q + 2], xi[q + 3]
        s = 2.0 / (w_ * w_ + a * a + b * b + c * c)
        R = (
            1.0 - s * (b * b + c * c), s * (a * b - w_ * c), s * (a * c + w_ * b),
            s * (a * b + w_ * c), 1.0 - s * (a * a + c * c), s * (b * c - w_ * a),
            s * (a * c - w_ * b), s * (b * c + w_ * a), 1.0 - s * (a * a + b * b),
        )  # fmt: skip
        p0, p1, p2 = xi[off], xi[off + 1], xi[off + 2]
        v0, v1, v2 = xi[off + 3], xi[off + 4], xi[off + 5]
        w0, w1, w2 = xi[off + 10], xi[off + 11], xi[off + 12]
        out[0] += mass * v0
        out[1] += mass * v1
        out[2] += mass * v2
        out[3] += mass * (p1 * v2 - p2 * v1)
        out[4] += mass * (p2 * v0 - p0 * v2)
        out[5] += mass * (p0 * v1 - p1 * v0)
        h0 = bp[joff + 0] * w0 + bp[joff + 1] * w1 + bp[joff + 2] * w2
        h1 = bp[joff + 3] * w0 + bp[joff + 4] * w1 + bp[joff + 5] * w2
        h2 = bp[joff + 6] * w0 + bp[joff + 7] * w1 + bp[joff + 8] * w2
        for i in range(3):
            out[3 + i] += R[3 * i] * h0 + R[3 * i + 1] * h1 + R[3 * i + 2] * h2


@njit(cache=True, inline="always")
def plate_location(bp, ws, out):
    """The paper's eq. 14 from the relative kinematics in ws: out = p_GP_G = R_GB p_BP_B + p_GB_G."""
    g = W_RGB
    for i in range(3):
        out[i] = (
            ws[g + 3 * i] * bp[bodies.P_BP_B]
            + ws[g + 3 * i + 1] * bp[bodies.P_BP_B + 1]
            + ws[g + 3 * i + 2] * bp[bodies.P_BP_B + 2]
            + ws[W_PGB + i]
        )
