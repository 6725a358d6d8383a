"""Moving between the interface's view (B relative to G) and a type kernel's view (Q relative to C).

A contact mechanism has two halves; the half with the moving geometry of interest is on body
Q, the other on body C (probe on Q, cone on C; sphere on Q, plane on C). Either may be the
passive body B, the other one being the active body A, whose geometry is stored in its static
frame G. The type kernels work in C's frame with Q's pose relative to C and return the wrench
on Q in C about Q's origin; these two functions convert in and out.

``q_on_B = True``:  C = G, Q = B: the pose is (p_GB_G, R_GB, v_GB_G, w_GB_G) itself.
``q_on_B = False``: C = B, Q = G (A's side):  p_BG_B = -R_GB^T p_GB_G,  R_BG = R_GB^T,
``w_BG_B = -R_GB^T w_GB_G``, ``v_BG_B = R_GB^T (-v_GB_G + w_GB_G x p_GB_G)`` (the rate of p_BG_B seen in B).
"""

from __future__ import annotations

from numba import njit

from sdhs.mechanism.slots import WS_P, WS_R, WS_V, WS_W, WS_WQ

# The ``*_terms`` / ``*_tuple(s)`` twins (inlined into their callers) take or give the pose and
# the wrench as scalars instead of through ws: the probe/cone's kernel works on scalars alone.


@njit(cache=True, inline="always")
def pose_of_q_in_c_tuples(q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G):
    """:func:`pose_of_q_in_c` from tuples (p, v, w: 3; R_GB: 9, row-major) to an 18-tuple
    (p (3), R_CQ row-major (9), v (3), w (3)), nothing written."""
    px, py, pz = p_GB_G
    vx, vy, vz = v_GB_G
    wx, wy, wz = w_GB_G
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R_GB
    if q_on_B:
        out = (px, py, pz, r00, r01, r02, r10, r11, r12, r20, r21, r22, vx, vy, vz, wx, wy, wz)
    else:
        # -v + w x p, in G
        ux = -vx + wy * pz - wz * py
        uy = -vy + wz * px - wx * pz
        uz = -vz + wx * py - wy * px
        out = (
            -(r00 * px + r10 * py + r20 * pz), -(r01 * px + r11 * py + r21 * pz), -(r02 * px + r12 * py + r22 * pz),
            r00, r10, r20, r01, r11, r21, r02, r12, r22,
            r00 * ux + r10 * uy + r20 * uz, r01 * ux + r11 * uy + r21 * uz, r02 * ux + r12 * uy + r22 * uz,
            -(r00 * wx + r10 * wy + r20 * wz), -(r01 * wx + r11 * wy + r21 * wz), -(r02 * wx + r12 * wy + r22 * wz),
        )
    return out


@njit(cache=True, inline="always")
def pose_of_q_in_c_terms(q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G):
    """:func:`pose_of_q_in_c` as an 18-tuple (p (3), R_CQ row-major (9), v (3), w (3)), nothing written."""
    return pose_of_q_in_c_tuples(
        q_on_B,
        (p_GB_G[0], p_GB_G[1], p_GB_G[2]),
        (R_GB[0, 0], R_GB[0, 1], R_GB[0, 2], R_GB[1, 0], R_GB[1, 1], R_GB[1, 2], R_GB[2, 0], R_GB[2, 1], R_GB[2, 2]),
        (v_GB_G[0], v_GB_G[1], v_GB_G[2]),
        (w_GB_G[0], w_GB_G[1], w_GB_G[2]),
    )


@njit(cache=True, inline="always")
def wrench_on_b_tuple(q_on_B, R_GB, rx, ry, rz, fx, fy, fz, mqx, mqy, mqz):
    """:func:`wrench_on_b_terms` as a 6-tuple (force, moment about B's centroid, in G), R_GB a
    row-major 9-tuple."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R_GB
    if q_on_B:
        out = (fx, fy, fz, mqx, mqy, mqz)
    else:
        mx = -mqx - (ry * fz - rz * fy)
        my = -mqy - (rz * fx - rx * fz)
        mz = -mqz - (rx * fy - ry * fx)
        out = (
            -(r00 * fx + r01 * fy + r02 * fz),
            -(r10 * fx + r11 * fy + r12 * fz),
            -(r20 * fx + r21 * fy + r22 * fz),
            r00 * mx + r01 * my + r02 * mz,
            r10 * mx + r11 * my + r12 * mz,
            r20 * mx + r21 * my + r22 * mz,
        )
    return out


@njit(cache=True, inline="always")
def wrench_on_b_terms(q_on_B, R_GB, rx, ry, rz, fx, fy, fz, mqx, mqy, mqz, out_w):
    """:func:`wrench_on_b` from scalars: (f, mq) the wrench on Q about Q's origin, r = Q's origin in C."""
    o0, o1, o2, o3, o4, o5 = wrench_on_b_tuple(
        q_on_B,
        (R_GB[0, 0], R_GB[0, 1], R_GB[0, 2], R_GB[1, 0], R_GB[1, 1], R_GB[1, 2], R_GB[2, 0], R_GB[2, 1], R_GB[2, 2]),
        rx, ry, rz, fx, fy, fz, mqx, mqy, mqz,
    )
    out_w[0] = o0
    out_w[1] = o1
    out_w[2] = o2
    out_w[3] = o3
    out_w[4] = o4
    out_w[5] = o5


@njit(cache=True)
def pose_of_q_in_c(q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G, ws):
    """Write Q's pose and twist relative to C into ws[WS_P:WS_W+3] (layout in slots.py)."""
    if q_on_B:
        for i in range(3):
            ws[WS_P + i] = p_GB_G[i]
            ws[WS_V + i] = v_GB_G[i]
            ws[WS_W + i] = w_GB_G[i]
            for j in range(3):
                ws[WS_R + 3 * i + j] = R_GB[i, j]
        return
    px, py, pz = p_GB_G[0], p_GB_G[1], p_GB_G[2]
    wx, wy, wz = w_GB_G[0], w_GB_G[1], w_GB_G[2]
    # -v + w x p, in G
    ux = -v_GB_G[0] + wy * pz - wz * py
    uy = -v_GB_G[1] + wz * px - wx * pz
    uz = -v_GB_G[2] + wx * py - wy * px
    for i in range(3):
        ws[WS_P + i] = -(R_GB[0, i] * px + R_GB[1, i] * py + R_GB[2, i] * pz)
        ws[WS_W + i] = -(R_GB[0, i] * wx + R_GB[1, i] * wy + R_GB[2, i] * wz)
        ws[WS_V + i] = R_GB[0, i] * ux + R_GB[1, i] * uy + R_GB[2, i] * uz
        for j in range(3):
            ws[WS_R + 3 * i + j] = R_GB[j, i]


@njit(cache=True)
def wrench_on_b(q_on_B, R_GB, ws, out_w):
    """out_w = wrench on B (force, moment about B's centroid, in G) from the wrench on Q in ws[WS_WQ:+6]."""
    if q_on_B:
        for i in range(6):
            out_w[i] = ws[WS_WQ + i]
        return
    # wrench on A's side about G's origin, in B: (F, M). On B: (-F, -M) about the same point;
    # about B's centroid: M_B = -M - p_BG_B x F.
    fx, fy, fz = ws[WS_WQ], ws[WS_WQ + 1], ws[WS_WQ + 2]
    rx, ry, rz = ws[WS_P], ws[WS_P + 1], ws[WS_P + 2]
    mx = -ws[WS_WQ + 3] - (ry * fz - rz * fy)
    my = -ws[WS_WQ + 4] - (rz * fx - rx * fz)
    mz = -ws[WS_WQ + 5] - (rx * fy - ry * fx)
    for i in range(3):
        out_w[i] = -(R_GB[i, 0] * fx + R_GB[i, 1] * fy + R_GB[i, 2] * fz)
        out_w[3 + i] = R_GB[i, 0] * mx + R_GB[i, 1] * my + R_GB[i, 2] * mz
