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


@njit(cache=True, inline="always")
def pose_of_q_in_c_tuples(q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G):
    """Q's pose and twist relative to C from B's relative to G (tuples: p, v, w: 3; R_GB: 9,
    row-major) as an 18-tuple (p (3), R_CQ row-major (9), v (3), w (3)). Inlined."""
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
def wrench_on_b_tuple(q_on_B, R_GB, rx, ry, rz, fx, fy, fz, mqx, mqy, mqz):
    """The wrench on B (force, moment about B's centroid, in G) as a 6-tuple from the wrench on Q
    (f, mq about Q's origin, in C) with r = Q's origin in C; R_GB a row-major 9-tuple. Inlined."""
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
