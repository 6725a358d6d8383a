"""The docking dynamics: exact two-body Newton-Euler model and the paper's reduced model.

Both models integrate the motion of the active body A and the passive body B under the
equal-and-opposite wrench of the (massless) mechanism between them. They share one
interface (:func:`deriv`), so every loop, integrator and output works with either.

The wrench comes either from the mechanism model (``mtype >= 0``, evaluated on the
relative pose) or, in the DCU, from the force/torque sensor (``mtype = EXTERNAL``): the
wrench on B measured at the sensor origin S, in S, held in ``ext[0:6] = (F_S_S, M_S_S)``.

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

All kernels are numba-compiled and allocation-free; see :mod:`sdhs.dynamics.layout` for
the array layouts.
"""

from __future__ import annotations

import math

from numba import njit

from sdhs.dynamics import layout as L
from sdhs.math.fp import FAST
from sdhs.math.rotations import R_to_quat, quat_normalize
from sdhs.mechanism.kernel import (
    MECH_PROBE_CONE,
    NAUX,
    mech_diagnostics,
    mech_eval,
    probe_cone_stage_terms,
    probe_cone_wrench_terms,
)

EXTERNAL = -1  #: mtype for "wrench measured by the sensor, in ext"

# ws slots (scratch). The kernels index flat slots (no array views): views cost more than the
# arithmetic at this size (measured: 147 ns vs 28 ns for the relative kinematics).
W_PGB = 0  # p_GB_G
W_VGB = 3  # v_GB_G (d/dt in G)
W_WGB = 6  # w_GB_G
W_PAB = 9  # p_AB_G
W_WA = 12  # w_NA_A
W_WB = 15  # w_NB_B
W_F = 18  # F_B_G
W_M = 21  # M_B_G (about B's centroid)
W_T0 = 24  # temporaries 24..29
W_RNA = 30  # R_NA (row-major 9)
W_RNB = 39  # R_NB
W_RNG = 48  # R_NG
W_RGB = 57  # R_GB
W_T1 = 66  # temporaries 66..79

# wm matrices: wm[M_RGB] holds R_GB as a 3x3 array for the mechanism interface
M_RGB = 0


# Helpers of the scalar path (deriv_diag, deriv_events, deriv_stage below). They are inlined:
# numba's calls between compiled functions are not inlined by LLVM, and tuples returned from a
# call go through memory. Every inlined copy costs compile time, so they are few and inlined in
# few places.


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
def _q2r(x, o, ws, r):
    """ws[r:r+9] = R(x[o:o+4]) row-major, normalised on the fly."""
    w, a, b, c = x[o], x[o + 1], x[o + 2], x[o + 3]
    s = 2.0 / (w * w + a * a + b * b + c * c)
    ws[r + 0] = 1.0 - s * (b * b + c * c)
    ws[r + 1] = s * (a * b - w * c)
    ws[r + 2] = s * (a * c + w * b)
    ws[r + 3] = s * (a * b + w * c)
    ws[r + 4] = 1.0 - s * (a * a + c * c)
    ws[r + 5] = s * (b * c - w * a)
    ws[r + 6] = s * (a * c - w * b)
    ws[r + 7] = s * (b * c + w * a)
    ws[r + 8] = 1.0 - s * (a * a + b * b)


@njit(cache=True, inline="always")
def _exact_kinematics(bp, x):
    """The exact model's relative kinematics from the state x as tuples: (R_NA, R_NB, R_NG, R_GB,
    p_AB_G, R_GN v_AB_N, w_NA_G, v_GB_G, w_GB_G, p_GB_G), :func:`relative_kinematics`'s numbers
    (the same arithmetic in the same order), on scalars."""
    A = _q2r_terms(x, L.XA_Q)
    B = _q2r_terms(x, L.XB_Q)
    ra = L.R_AG
    G = (bp[ra], bp[ra + 1], bp[ra + 2], bp[ra + 3], bp[ra + 4], bp[ra + 5], bp[ra + 6], bp[ra + 7], bp[ra + 8])
    g_is_a = bp[L.G_IS_A] > 0.0
    # R_NG = R_NA R_AG (with R_AG = I the product is R_NA, to the bit: a 1 + b 0 + c 0 = a)
    if g_is_a:
        N = A
    else:
        N = (
            A[0] * G[0] + A[1] * G[3] + A[2] * G[6], A[0] * G[1] + A[1] * G[4] + A[2] * G[7], A[0] * G[2] + A[1] * G[5] + A[2] * G[8],
            A[3] * G[0] + A[4] * G[3] + A[5] * G[6], A[3] * G[1] + A[4] * G[4] + A[5] * G[7], A[3] * G[2] + A[4] * G[5] + A[5] * G[8],
            A[6] * G[0] + A[7] * G[3] + A[8] * G[6], A[6] * G[1] + A[7] * G[4] + A[8] * G[7], A[6] * G[2] + A[7] * G[5] + A[8] * G[8],
        )  # fmt: skip
    # R_GB = R_NG^T R_NB
    R = (
        N[0] * B[0] + N[3] * B[3] + N[6] * B[6], N[0] * B[1] + N[3] * B[4] + N[6] * B[7], N[0] * B[2] + N[3] * B[5] + N[6] * B[8],
        N[1] * B[0] + N[4] * B[3] + N[7] * B[6], N[1] * B[1] + N[4] * B[4] + N[7] * B[7], N[1] * B[2] + N[4] * B[5] + N[7] * B[8],
        N[2] * B[0] + N[5] * B[3] + N[8] * B[6], N[2] * B[1] + N[5] * B[4] + N[8] * B[7], N[2] * B[2] + N[5] * B[5] + N[8] * B[8],
    )  # fmt: skip
    dpx, dpy, dpz = x[L.XB_P] - x[L.XA_P], x[L.XB_P + 1] - x[L.XA_P + 1], x[L.XB_P + 2] - x[L.XA_P + 2]
    dvx, dvy, dvz = x[L.XB_V] - x[L.XA_V], x[L.XB_V + 1] - x[L.XA_V + 1], x[L.XB_V + 2] - x[L.XA_V + 2]
    # p_AB_G = R_GN p_AB_N; T0 = R_GN v_AB_N
    P = (N[0] * dpx + N[3] * dpy + N[6] * dpz, N[1] * dpx + N[4] * dpy + N[7] * dpz, N[2] * dpx + N[5] * dpy + N[8] * dpz)
    T0 = (N[0] * dvx + N[3] * dvy + N[6] * dvz, N[1] * dvx + N[4] * dvy + N[7] * dvz, N[2] * dvx + N[5] * dvy + N[8] * dvz)
    # w_NA_G = R_GA w_NA_A (G is fixed to A)
    wa0, wa1, wa2 = x[L.XA_W], x[L.XA_W + 1], x[L.XA_W + 2]
    if g_is_a:
        wx, wy, wz = wa0, wa1, wa2
    else:
        wx = G[0] * wa0 + G[3] * wa1 + G[6] * wa2
        wy = G[1] * wa0 + G[4] * wa1 + G[7] * wa2
        wz = G[2] * wa0 + G[5] * wa1 + G[8] * wa2
    # rate of p_AB_G seen in G: R_GN v_AB_N - w_NA_G x p_AB_G
    V = (T0[0] - (wy * P[2] - wz * P[1]), T0[1] - (wz * P[0] - wx * P[2]), T0[2] - (wx * P[1] - wy * P[0]))
    # w_GB_G = R_GB w_NB_B - w_NA_G (the paper's eq. 12, expressed in G)
    wb0, wb1, wb2 = x[L.XB_W], x[L.XB_W + 1], x[L.XB_W + 2]
    W = (
        R[0] * wb0 + R[1] * wb1 + R[2] * wb2 - wx,
        R[3] * wb0 + R[4] * wb1 + R[5] * wb2 - wy,
        R[6] * wb0 + R[7] * wb1 + R[8] * wb2 - wz,
    )
    pg = L.P_AG_G
    Q = (P[0] - bp[pg], P[1] - bp[pg + 1], P[2] - bp[pg + 2])
    return A, B, N, R, P, T0, (wx, wy, wz), V, W, Q


@njit(cache=True, inline="always")
def _put_exact_kinematics(x, kin, ws, wm):
    """Write an :func:`_exact_kinematics` result into ws and wm where :func:`relative_kinematics` does."""
    A, B, N, R, P, T0, T1, V, W, Q = kin
    for i in range(9):
        ws[W_RNA + i] = A[i]
        ws[W_RNB + i] = B[i]
        ws[W_RNG + i] = N[i]
        ws[W_RGB + i] = R[i]
    for i in range(3):
        ws[W_WA + i] = x[L.XA_W + i]
        ws[W_WB + i] = x[L.XB_W + i]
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


@njit(cache=True, inline="always")
def _cardan2r(x, o, ws, r):
    """ws[r:r+9] = Ry(beta) Rz(gamma) Rx(alpha) with (alpha, beta, gamma) = x[o:o+3]."""
    ca, sa = math.cos(x[o]), math.sin(x[o])
    cb, sb = math.cos(x[o + 1]), math.sin(x[o + 1])
    cg, sg = math.cos(x[o + 2]), math.sin(x[o + 2])
    ws[r + 0] = cb * cg
    ws[r + 1] = -cb * sg * ca + sb * sa
    ws[r + 2] = cb * sg * sa + sb * ca
    ws[r + 3] = sg
    ws[r + 4] = cg * ca
    ws[r + 5] = -cg * sa
    ws[r + 6] = -sb * cg
    ws[r + 7] = sb * sg * ca + cb * sa
    ws[r + 8] = -sb * sg * sa + cb * ca


@njit(cache=True, inline="always")
def _qdot(x, o, w0, w1, w2, dx):
    """dx[o:o+4] = 1/2 q (x) (0, w) for q = x[o:o+4], w in the rotated frame."""
    qw, qx, qy, qz = x[o], x[o + 1], x[o + 2], x[o + 3]
    dx[o + 0] = 0.5 * (-qx * w0 - qy * w1 - qz * w2)
    dx[o + 1] = 0.5 * (qw * w0 + qy * w2 - qz * w1)
    dx[o + 2] = 0.5 * (qw * w1 - qx * w2 + qz * w0)
    dx[o + 3] = 0.5 * (qw * w2 + qx * w1 - qy * w0)


@njit(cache=True, inline="always")
def relative_kinematics(model, bp, x, ws, wm):
    """Fill ws[W_PGB .. W_WB+3], the rotations ws[W_RNA], ws[W_RNB], ws[W_RNG], ws[W_RGB]
    and wm[M_RGB] (= R_GB as 3x3) from the state x."""
    ra = L.R_AG
    if model == L.EXACT:
        _q2r(x, L.XA_Q, ws, W_RNA)
        _q2r(x, L.XB_Q, ws, W_RNB)
        # R_NG = R_NA R_AG
        for i in range(3):
            a0, a1, a2 = ws[W_RNA + 3 * i], ws[W_RNA + 3 * i + 1], ws[W_RNA + 3 * i + 2]
            for j in range(3):
                ws[W_RNG + 3 * i + j] = a0 * bp[ra + j] + a1 * bp[ra + 3 + j] + a2 * bp[ra + 6 + j]
        # R_GB = R_NG^T R_NB
        for i in range(3):
            for j in range(3):
                ws[W_RGB + 3 * i + j] = (
                    ws[W_RNG + i] * ws[W_RNB + j]
                    + ws[W_RNG + 3 + i] * ws[W_RNB + 3 + j]
                    + ws[W_RNG + 6 + i] * ws[W_RNB + 6 + j]
                )
        dpx, dpy, dpz = x[L.XB_P] - x[L.XA_P], x[L.XB_P + 1] - x[L.XA_P + 1], x[L.XB_P + 2] - x[L.XA_P + 2]
        dvx, dvy, dvz = x[L.XB_V] - x[L.XA_V], x[L.XB_V + 1] - x[L.XA_V + 1], x[L.XB_V + 2] - x[L.XA_V + 2]
        for i in range(3):
            ws[W_WA + i] = x[L.XA_W + i]
            ws[W_WB + i] = x[L.XB_W + i]
            # p_AB_G = R_GN p_AB_N; T0 = R_GN v_AB_N
            ws[W_PAB + i] = ws[W_RNG + i] * dpx + ws[W_RNG + 3 + i] * dpy + ws[W_RNG + 6 + i] * dpz
            ws[W_T0 + i] = ws[W_RNG + i] * dvx + ws[W_RNG + 3 + i] * dvy + ws[W_RNG + 6 + i] * dvz
    else:
        _q2r(x, L.XP_QA, ws, W_RNA)
        for i in range(3):
            a0, a1, a2 = ws[W_RNA + 3 * i], ws[W_RNA + 3 * i + 1], ws[W_RNA + 3 * i + 2]
            for j in range(3):
                ws[W_RNG + 3 * i + j] = a0 * bp[ra + j] + a1 * bp[ra + 3 + j] + a2 * bp[ra + 6 + j]
        _cardan2r(x, L.XP_PHI, ws, W_RGB)
        # R_NB = R_NG R_GB
        for i in range(3):
            a0, a1, a2 = ws[W_RNG + 3 * i], ws[W_RNG + 3 * i + 1], ws[W_RNG + 3 * i + 2]
            for j in range(3):
                ws[W_RNB + 3 * i + j] = a0 * ws[W_RGB + j] + a1 * ws[W_RGB + 3 + j] + a2 * ws[W_RGB + 6 + j]
        for i in range(3):
            ws[W_PAB + i] = x[L.XP_R + i]
            ws[W_VGB + i] = x[L.XP_V + i]
            ws[W_WA + i] = x[L.XP_W1 + i]
            ws[W_WB + i] = x[L.XP_W2 + i]
    # w_NA_G = R_GA w_NA_A (G is fixed to A)
    for i in range(3):
        ws[W_T1 + i] = bp[ra + i] * ws[W_WA] + bp[ra + 3 + i] * ws[W_WA + 1] + bp[ra + 6 + i] * ws[W_WA + 2]
    if model == L.EXACT:
        # rate of p_AB_G seen in G: R_GN v_AB_N - w_NA_G x p_AB_G
        wx, wy, wz = ws[W_T1], ws[W_T1 + 1], ws[W_T1 + 2]
        px, py, pz = ws[W_PAB], ws[W_PAB + 1], ws[W_PAB + 2]
        ws[W_VGB + 0] = ws[W_T0] - (wy * pz - wz * py)
        ws[W_VGB + 1] = ws[W_T0 + 1] - (wz * px - wx * pz)
        ws[W_VGB + 2] = ws[W_T0 + 2] - (wx * py - wy * px)
    R_GB = wm[M_RGB]
    for i in range(3):
        # w_GB_G = R_GB w_NB_B - w_NA_G (the paper's eq. 12, expressed in G)
        ws[W_WGB + i] = (
            ws[W_RGB + 3 * i] * ws[W_WB] + ws[W_RGB + 3 * i + 1] * ws[W_WB + 1] + ws[W_RGB + 3 * i + 2] * ws[W_WB + 2]
            - ws[W_T1 + i]
        )
        ws[W_PGB + i] = ws[W_PAB + i] - bp[L.P_AG_G + i]
        for j in range(3):
            R_GB[i, j] = ws[W_RGB + 3 * i + j]


@njit(cache=True, inline="always")
def sensor_to_body_wrench(bp, ws, ext):
    """ws[W_F], ws[W_M] = wrench on B (in G, moment about B's centroid) from (F_S_S, M_S_S) in ext."""
    rs = L.R_BS
    # F_B = R_BS F_S ; M_Bo_B = R_BS M_S + p_BS_B x F_B
    fb0 = bp[rs + 0] * ext[0] + bp[rs + 1] * ext[1] + bp[rs + 2] * ext[2]
    fb1 = bp[rs + 3] * ext[0] + bp[rs + 4] * ext[1] + bp[rs + 5] * ext[2]
    fb2 = bp[rs + 6] * ext[0] + bp[rs + 7] * ext[1] + bp[rs + 8] * ext[2]
    mb0 = bp[rs + 0] * ext[3] + bp[rs + 1] * ext[4] + bp[rs + 2] * ext[5]
    mb1 = bp[rs + 3] * ext[3] + bp[rs + 4] * ext[4] + bp[rs + 5] * ext[5]
    mb2 = bp[rs + 6] * ext[3] + bp[rs + 7] * ext[4] + bp[rs + 8] * ext[5]
    sx, sy, sz = bp[L.P_BS_B], bp[L.P_BS_B + 1], bp[L.P_BS_B + 2]
    mb0 += sy * fb2 - sz * fb1
    mb1 += sz * fb0 - sx * fb2
    mb2 += sx * fb1 - sy * fb0
    g = W_RGB
    for i in range(3):
        ws[W_F + i] = ws[g + 3 * i] * fb0 + ws[g + 3 * i + 1] * fb1 + ws[g + 3 * i + 2] * fb2
        ws[W_M + i] = ws[g + 3 * i] * mb0 + ws[g + 3 * i + 1] * mb1 + ws[g + 3 * i + 2] * mb2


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
    sx, sy, sz = bp[L.P_BS_B], bp[L.P_BS_B + 1], bp[L.P_BS_B + 2]
    mb0 -= sy * fb2 - sz * fb1
    mb1 -= sz * fb0 - sx * fb2
    mb2 -= sx * fb1 - sy * fb0
    rs = L.R_BS
    for i in range(3):
        out[oo + i] = bp[rs + i] * fb0 + bp[rs + 3 + i] * fb1 + bp[rs + 6 + i] * fb2
        out[oo + 3 + i] = bp[rs + i] * mb0 + bp[rs + 3 + i] * mb1 + bp[rs + 6 + i] * mb2


@njit(cache=True, _nrt=False)
def body_to_sensor_wrench(bp, ws, out):
    """out = (F_S_S, M_S_S): the wrench on B in ws[W_F], ws[W_M] moved to the sensor origin, in S."""
    wrench_to_sensor(bp, ws, W_RGB, ws[W_F], ws[W_F + 1], ws[W_F + 2], ws[W_M], ws[W_M + 1], ws[W_M + 2], out, 0)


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


@njit(cache=True, _nrt=False)
def deriv(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx):
    """dx = dx/dt for the state x; returns the mechanism's stored energy (J).

    After the call ws holds the relative kinematics (W_PGB ...) and the wrench on B
    (ws[W_F], ws[W_M], in G about B's centroid) at this state.
    """
    relative_kinematics(model, bp, x, ws, wm)
    stored = 0.0
    if mtype == EXTERNAL:
        sensor_to_body_wrench(bp, ws, ext)
        for i in range(NAUX):
            dx[L.AUX + i] = 0.0
    else:
        stored = mech_eval(
            mtype,
            mp,
            md,
            x[L.AUX : L.AUX + NAUX],
            ws[W_PGB : W_PGB + 3],
            wm[M_RGB],
            ws[W_VGB : W_VGB + 3],
            ws[W_WGB : W_WGB + 3],
            mws,
            ws[W_F : W_F + 6],
            dx[L.AUX : L.AUX + NAUX],
        )
    Fx, Fy, Fz = ws[W_F], ws[W_F + 1], ws[W_F + 2]
    # moment on A about its centroid, in G: M_A = -M_B - p_AB x F_B
    px, py, pz = ws[W_PAB], ws[W_PAB + 1], ws[W_PAB + 2]
    mAx = -ws[W_M] - (py * Fz - pz * Fy)
    mAy = -ws[W_M + 1] - (pz * Fx - px * Fz)
    mAz = -ws[W_M + 2] - (px * Fy - py * Fx)
    # to A's frame: M_A_A = R_AG M_A_G
    ra = L.R_AG
    MA0 = bp[ra + 0] * mAx + bp[ra + 1] * mAy + bp[ra + 2] * mAz
    MA1 = bp[ra + 3] * mAx + bp[ra + 4] * mAy + bp[ra + 5] * mAz
    MA2 = bp[ra + 6] * mAx + bp[ra + 7] * mAy + bp[ra + 8] * mAz
    # B's moment in B: R_BG M_B_G
    g = W_RGB
    MB0 = ws[g + 0] * ws[W_M] + ws[g + 3] * ws[W_M + 1] + ws[g + 6] * ws[W_M + 2]
    MB1 = ws[g + 1] * ws[W_M] + ws[g + 4] * ws[W_M + 1] + ws[g + 7] * ws[W_M + 2]
    MB2 = ws[g + 2] * ws[W_M] + ws[g + 5] * ws[W_M + 1] + ws[g + 8] * ws[W_M + 2]
    # force on B in N: R_NG F_B_G
    n = W_RNG
    FN0 = ws[n + 0] * Fx + ws[n + 1] * Fy + ws[n + 2] * Fz
    FN1 = ws[n + 3] * Fx + ws[n + 4] * Fy + ws[n + 5] * Fz
    FN2 = ws[n + 6] * Fx + ws[n + 7] * Fy + ws[n + 8] * Fz
    mA = bp[L.M_A]
    mB = bp[L.M_B]
    if model == L.EXACT:
        for i in range(3):
            dx[L.XA_P + i] = x[L.XA_V + i]
            dx[L.XB_P + i] = x[L.XB_V + i]
        dx[L.XA_V + 0] = -FN0 / mA
        dx[L.XA_V + 1] = -FN1 / mA
        dx[L.XA_V + 2] = -FN2 / mA
        dx[L.XB_V + 0] = FN0 / mB
        dx[L.XB_V + 1] = FN1 / mB
        dx[L.XB_V + 2] = FN2 / mB
        _qdot(x, L.XA_Q, x[L.XA_W], x[L.XA_W + 1], x[L.XA_W + 2], dx)
        _qdot(x, L.XB_Q, x[L.XB_W], x[L.XB_W + 1], x[L.XB_W + 2], dx)
        _euler(bp, L.J_A, L.JI_A, x, L.XA_W, MA0, MA1, MA2, dx)
        _euler(bp, L.J_B, L.JI_B, x, L.XB_W, MB0, MB1, MB2, dx)
    else:
        kred = (mA + mB) / (mA * mB)
        for i in range(3):
            dx[L.XP_R + i] = x[L.XP_V + i]
        dx[L.XP_V + 0] = kred * Fx  # eq. 9 (F_1 = -F_B)
        dx[L.XP_V + 1] = kred * Fy
        dx[L.XP_V + 2] = kred * Fz
        _euler(bp, L.J_A, L.JI_A, x, L.XP_W1, MA0, MA1, MA2, dx)  # eq. 10
        _euler(bp, L.J_B, L.JI_B, x, L.XP_W2, MB0, MB1, MB2, dx)  # eq. 11
        # eq. 12: w21 in B = R_BG w_GB_G ; eq. 13: Phi' = U w21
        w0 = ws[g + 0] * ws[W_WGB] + ws[g + 3] * ws[W_WGB + 1] + ws[g + 6] * ws[W_WGB + 2]
        w1 = ws[g + 1] * ws[W_WGB] + ws[g + 4] * ws[W_WGB + 1] + ws[g + 7] * ws[W_WGB + 2]
        w2 = ws[g + 2] * ws[W_WGB] + ws[g + 5] * ws[W_WGB + 1] + ws[g + 8] * ws[W_WGB + 2]
        ca, sa = math.cos(x[L.XP_PHI]), math.sin(x[L.XP_PHI])
        cg, sg = math.cos(x[L.XP_PHI + 2]), math.sin(x[L.XP_PHI + 2])
        tmp = ca * w1 - sa * w2
        dx[L.XP_PHI + 1] = tmp / cg  # beta'
        dx[L.XP_PHI + 2] = sa * w1 + ca * w2  # gamma'
        dx[L.XP_PHI + 0] = w0 - sg / cg * tmp  # alpha'
        for i in range(3):
            dx[L.XP_PA + i] = x[L.XP_VA + i]
        dx[L.XP_VA + 0] = -FN0 / mA
        dx[L.XP_VA + 1] = -FN1 / mA
        dx[L.XP_VA + 2] = -FN2 / mA
        _qdot(x, L.XP_QA, x[L.XP_W1], x[L.XP_W1 + 1], x[L.XP_W1 + 2], dx)
        dx[25] = 0.0
    return stored


# The exact model with the probe/cone (the ideal loop's case) has a second path, on scalars:
# 3x3 matrices as row-major 9-tuples and vectors as 3-tuples, which the compiler keeps in
# registers (through ws, each number costs a store and a reload). It does the same arithmetic in
# the same order as deriv (_exact_kinematics mirrors relative_kinematics, _body_wrenches and
# _exact_rates the equations of motion), compiled with sdhs.math.fp.FAST (fused multiply-add,
# reassociation), so the two differ in the last bits only: tests/test_ideal_loop.py checks them
# against each other to 1e-11 of each component's scale. deriv keeps its own copy: the tuple
# helpers inlined there as well would cost compile time (numba's inlining is slow) for no gain
# outside this case.


@njit(cache=True, _nrt=False, fastmath=FAST)
def deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx):
    """:func:`deriv` (the same dx and stored energy, up to rounding: see above) that also
    leaves the mechanism's diagnostics in mws (:func:`sdhs.mechanism.kernel.mech_diagnostics`),
    for the mechanism's update and telemetry of this state (outputs.fill_row, which the ideal
    loop's rows are made with)."""
    if model == L.EXACT and mtype == MECH_PROBE_CONE:
        kin = _exact_kinematics(bp, x)
        _put_exact_kinematics(x, kin, ws, wm)
        _A, _B, N, R, P, _T0, _T1, V, W, Q = kin
        u, F, M = probe_cone_wrench_terms(mp, md, x[L.AUX : L.AUX + NAUX], Q, R, V, W, mws, dx[L.AUX : L.AUX + NAUX])
        for i in range(3):
            ws[W_F + i] = F[i]
            ws[W_M + i] = M[i]
        MA, MB, FN = _body_wrenches(bp, N, R, P, F, M)
        _exact_rates(bp, x, MA, MB, FN, dx)
        return u
    stored = deriv(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx)
    if mtype >= 0:
        mech_diagnostics(
            mtype, mp, md, x[L.AUX : L.AUX + NAUX], ws[W_PGB : W_PGB + 3], wm[M_RGB], ws[W_VGB : W_VGB + 3],
            ws[W_WGB : W_WGB + 3], mws,
        )
    return stored


@njit(cache=True, _nrt=False, fastmath=FAST)
def deriv_events(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx):
    """:func:`deriv_diag` as the mechanism's events need it (the ideal loop's evaluation of an
    accepted state, whose row the row thread makes from an evaluation of its own): the same dx,
    stored energy and diagnostics in mws, but the exact model with the probe/cone leaves ws and
    wm undefined (its update reads the diagnostics alone). The other cases are deriv_diag's."""
    if model == L.EXACT and mtype == MECH_PROBE_CONE:
        _A, _B, N, R, P, _T0, _T1, V, W, Q = _exact_kinematics(bp, x)
        u, F, M = probe_cone_wrench_terms(mp, md, x[L.AUX : L.AUX + NAUX], Q, R, V, W, mws, dx[L.AUX : L.AUX + NAUX])
        MA, MB, FN = _body_wrenches(bp, N, R, P, F, M)
        _exact_rates(bp, x, MA, MB, FN, dx)
        return u
    return deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx)


@njit(cache=True, inline="always")
def deriv_stage(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx):
    """:func:`deriv` for an integrator's stage: the same dx and stored energy (up to rounding), but ws
    and wm are left undefined (no caller reads them after a stage); the exact model with the
    probe/cone runs on the scalar path (:func:`_exact_probe_cone_stage`)."""
    if model == L.EXACT and mtype == MECH_PROBE_CONE:
        return _exact_probe_cone_stage(bp, mp, md, x, mws, dx)
    return deriv(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx)


@njit(cache=True, _nrt=False, fastmath=FAST)
def _exact_probe_cone_stage(bp, mp, md, x, mws, dx):
    """dx and the stored energy of the exact model with the probe/cone, on scalars, nothing else
    written (mws is the mechanism's scratch)."""
    _A, _B, N, R, P, _T0, _T1, V, W, Q = _exact_kinematics(bp, x)
    u, F, M = probe_cone_stage_terms(mp, md, x[L.AUX : L.AUX + NAUX], Q, R, V, W, mws, dx[L.AUX : L.AUX + NAUX])
    MA, MB, FN = _body_wrenches(bp, N, R, P, F, M)
    _exact_rates(bp, x, MA, MB, FN, dx)
    return u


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
    ra = L.R_AG
    if bp[L.G_IS_A] > 0.0:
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
def _exact_rates(bp, x, MA, MB, FN, dx):
    """dx of the exact model's body states (Newton-Euler of A and B) under (M_A_A, M_B_B, F_B_N)."""
    mA = bp[L.M_A]
    mB = bp[L.M_B]
    for i in range(3):
        dx[L.XA_P + i] = x[L.XA_V + i]
        dx[L.XB_P + i] = x[L.XB_V + i]
    dx[L.XA_V + 0] = -FN[0] / mA
    dx[L.XA_V + 1] = -FN[1] / mA
    dx[L.XA_V + 2] = -FN[2] / mA
    dx[L.XB_V + 0] = FN[0] / mB
    dx[L.XB_V + 1] = FN[1] / mB
    dx[L.XB_V + 2] = FN[2] / mB
    _qdot(x, L.XA_Q, x[L.XA_W], x[L.XA_W + 1], x[L.XA_W + 2], dx)
    _qdot(x, L.XB_Q, x[L.XB_W], x[L.XB_W + 1], x[L.XB_W + 2], dx)
    _euler(bp, L.J_A, L.JI_A, x, L.XA_W, MA[0], MA[1], MA[2], dx)
    _euler(bp, L.J_B, L.JI_B, x, L.XB_W, MB[0], MB[1], MB[2], dx)


@njit(cache=True, _nrt=False)
def normalize_state(model, x):
    """Keep the quaternions unit (after each step); returns the smallest norm they had."""
    if model == L.EXACT:
        na = quat_normalize(x[L.XA_Q : L.XA_Q + 4])
        nb = quat_normalize(x[L.XB_Q : L.XB_Q + 4])
        return min(na, nb)
    return quat_normalize(x[L.XP_QA : L.XP_QA + 4])


@njit(cache=True, _nrt=False)
def inertial_states(model, bp, x, ws, wm, out):
    """out (26) = both bodies' inertial states in the EXACT layout.

    Paper model: B's are derived from A's and the relative state under the model's own
    assumption (G treated as inertial): p_NB = p_NA + R_NG p_AB_G, v_NB = v_NA + R_NG v_AB_G,
    R_NB = R_NG R_GB, w_NB_B = w2. Leaves the relative kinematics in ws/wm.
    """
    relative_kinematics(model, bp, x, ws, wm)
    inertial_states_from_kinematics(model, x, ws, wm, out)


@njit(cache=True, inline="always")
def inertial_states_from_kinematics(model, x, ws, wm, out):
    """:func:`inertial_states` with the relative kinematics of x already in ws/wm (from deriv)."""
    if model == L.EXACT:
        for i in range(L.NBODY):
            out[i] = x[i]
        return
    n = W_RNG
    for i in range(3):
        out[L.XA_P + i] = x[L.XP_PA + i]
        out[L.XA_V + i] = x[L.XP_VA + i]
        out[L.XA_W + i] = x[L.XP_W1 + i]
        out[L.XB_W + i] = x[L.XP_W2 + i]
    for i in range(4):
        out[L.XA_Q + i] = x[L.XP_QA + i]
    for i in range(3):
        out[L.XB_P + i] = x[L.XP_PA + i] + ws[n + 3 * i] * x[L.XP_R] + ws[n + 3 * i + 1] * x[L.XP_R + 1] + ws[n + 3 * i + 2] * x[L.XP_R + 2]
        out[L.XB_V + i] = x[L.XP_VA + i] + ws[n + 3 * i] * x[L.XP_V] + ws[n + 3 * i + 1] * x[L.XP_V + 1] + ws[n + 3 * i + 2] * x[L.XP_V + 2]
    R_NB = wm[1]
    for i in range(3):
        for j in range(3):
            R_NB[i, j] = ws[W_RNB + 3 * i + j]
    R_to_quat(R_NB, out[L.XB_Q : L.XB_Q + 4])


@njit(cache=True, _nrt=False)
def kinetic_energy(bp, xi):
    """Total kinetic energy (J) of the inertial states xi (EXACT layout)."""
    e = 0.0
    for body in range(2):
        off = 0 if body == 0 else 13
        m = bp[L.M_A] if body == 0 else bp[L.M_B]
        joff = L.J_A if body == 0 else L.J_B
        for i in range(3):
            e += 0.5 * m * xi[off + 3 + i] ** 2
        for i in range(3):
            for j in range(3):
                e += 0.5 * xi[off + 10 + i] * bp[joff + 3 * i + j] * xi[off + 10 + j]
    return e


@njit(cache=True, _nrt=False)
def momentum(bp, x, ws, out):
    """Inertial states x (EXACT layout): out[0:3] total linear momentum in N, out[3:6] total angular momentum about N's origin."""
    mA = bp[L.M_A]
    mB = bp[L.M_B]
    for i in range(6):
        out[i] = 0.0
    for body in range(2):
        off = 0 if body == 0 else 13
        m = mA if body == 0 else mB
        joff = L.J_A if body == 0 else L.J_B
        _q2r(x, off + 6, ws, W_T1)
        t = W_T1
        p = x[off : off + 3]
        v = x[off + 3 : off + 6]
        w = x[off + 10 : off + 13]
        out[0] += m * v[0]
        out[1] += m * v[1]
        out[2] += m * v[2]
        out[3] += m * (p[1] * v[2] - p[2] * v[1])
        out[4] += m * (p[2] * v[0] - p[0] * v[2])
        out[5] += m * (p[0] * v[1] - p[1] * v[0])
        h0 = bp[joff + 0] * w[0] + bp[joff + 1] * w[1] + bp[joff + 2] * w[2]
        h1 = bp[joff + 3] * w[0] + bp[joff + 4] * w[1] + bp[joff + 5] * w[2]
        h2 = bp[joff + 6] * w[0] + bp[joff + 7] * w[1] + bp[joff + 8] * w[2]
        for i in range(3):
            out[3 + i] += ws[t + 3 * i] * h0 + ws[t + 3 * i + 1] * h1 + ws[t + 3 * i + 2] * h2


@njit(cache=True, _nrt=False)
def plate_location(bp, ws, wm, out):
    """The paper's eq. 14 from the relative kinematics in ws/wm: out = p_GP_G = R_GB p_BP_B + p_GB_G."""
    g = W_RGB
    for i in range(3):
        out[i] = (
            ws[g + 3 * i] * bp[L.P_BP_B]
            + ws[g + 3 * i + 1] * bp[L.P_BP_B + 1]
            + ws[g + 3 * i + 2] * bp[L.P_BP_B + 2]
            + ws[W_PGB + i]
        )


@njit(cache=True, _nrt=False)
def all_finite(x):
    """True if no entry of x is NaN or infinite (no early exit: a branch-free loop is cheaper here)."""
    ok = True
    for i in range(x.shape[0]):
        ok = ok & math.isfinite(x[i])
    return ok
