"""6-DOF linear spring-damper between a frame Fa on A and a frame Fb on B (a cushioning buffer).

Stiffness and damping are diagonal in Fa (fixed in G). With ``d = p_Fb - p_Fa`` and the
rotation ``R_FaFb = R_GFa^T R_GB R_BFb`` whose rotation vector is ``theta`` (in Fa, |theta| <= pi):

    U = 1/2 sum_i kt_i d_i^2 + 1/2 sum_i kr_i theta_i^2           (d, theta in Fa)
    F on B at Fb = -Kt d - Ct d'            (d' = velocity of Fb relative to A, in Fa)
    couple on B  = -Jl^-T(theta) Kr theta - Cr w   (w = angular velocity of B relative to A, in Fa)

``Jl^-T(theta) = I + 1/2 [theta]x + beta [theta]x^2``, ``beta = 1/theta^2 - (1 + cos theta) / (2 theta sin theta)``
is the transpose of the inverse left Jacobian of SO(3): since a rotation dphi of B (in Fa)
changes theta by ``Jl^-1(theta) dphi``, this couple is exactly ``-dU/dphi`` for any stiffness
diagonal, so the spring conserves energy (for equal kr_i it reduces to ``-kr theta``). The
dampers dissipate ``d'.Ct d' + w.Cr w`` (aux NXM+0 and NXM+1). Rest: the frames coincide.

Parameters: :data:`PARAMS`. Telemetry: d (3, m, in Fa), theta (3, rad, in Fa), |F| (N), |couple| (N m).
"""

from __future__ import annotations

import math

from typing import NamedTuple

import numpy as np
from numba import njit

from sdhs.config.mechanisms import Buffer6Mechanism
from sdhs.layout import Layout, mat3, vec3
from sdhs.math.rotations import R_to_quat, R_from_quat
from sdhs.mechanism.geometry import frame_maps
from sdhs.mechanism.interface import Built, Column, MechanismType
from sdhs.mechanism.slots import NAUX, ND, NTEL, NXM, WS_DIAG, WS_TMP

CODE = 3

PARAMS = Layout("buffer6.params", [
    vec3("frame_active", "m", "G", "p_GFa_G: origin of the frame Fa on A"),
    mat3("R_GFa", "G", "orientation of Fa"),
    vec3("frame_passive", "m", "B", "p_BFb_B: origin of the frame Fb on B"),
    mat3("R_BFb", "B", "orientation of Fb"),
    vec3("stiffness", "N/m", "Fa", "kt"),
    vec3("damping", "N s/m", "Fa", "ct"),
    vec3("rot_stiffness", "N m/rad", "Fa", "kr"),
    vec3("rot_damping", "N m s/rad", "Fa", "cr"),
])
P_PA = PARAMS.at("frame_active")
P_RA = PARAMS.at("R_GFa")
P_PB = PARAMS.at("frame_passive")
P_RB = PARAMS.at("R_BFb")
P_KT = PARAMS.at("stiffness")
P_CT = PARAMS.at("damping")
P_KR = PARAMS.at("rot_stiffness")
P_CR = PARAMS.at("rot_damping")
NP = PARAMS.size

DISS_NAMES = ("buffer_translational", "buffer_rotational")
COLUMNS = (
    Column("d_x", "m", "offset d of Fb from Fa, in Fa"),
    Column("d_y", "m", "offset d of Fb from Fa, in Fa"),
    Column("d_z", "m", "offset d of Fb from Fa, in Fa"),
    Column("theta_x", "rad", "rotation vector theta of R_FaFb, in Fa"),
    Column("theta_y", "rad", "rotation vector theta of R_FaFb, in Fa"),
    Column("theta_z", "rad", "rotation vector theta of R_FaFb, in Fa"),
    Column("F_buffer", "N", "|force| of the buffer"),
    Column("M_buffer", "N m", "|couple| of the buffer"),
)
TEL_NAMES = tuple(c.name for c in COLUMNS)


class Buffer6Params(NamedTuple):
    """The 6-DOF buffer's compiled constants: ``p`` (NP,), read-only, layout :data:`PARAMS`."""

    p: np.ndarray


@njit(cache=True, fastmath=False)
def buffer6_eval(mp, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux):
    """Wrench on B (in G, about B's centroid) into out_w and damper powers; returns stored
    energy (J). The pose as tuples (R_GB row-major 9). Also writes d (3), theta (3), |F|,
    |couple| to ws[WS_DIAG:+8].
    """
    ra = mp[P_RA:P_RA + 9]
    rb = mp[P_RB:P_RB + 9]
    # lever of Fb from B's centroid, in G
    lx = R_GB[0] * mp[P_PB] + R_GB[1] * mp[P_PB + 1] + R_GB[2] * mp[P_PB + 2]
    ly = R_GB[3] * mp[P_PB] + R_GB[4] * mp[P_PB + 1] + R_GB[5] * mp[P_PB + 2]
    lz = R_GB[6] * mp[P_PB] + R_GB[7] * mp[P_PB + 1] + R_GB[8] * mp[P_PB + 2]
    dgx = p_GB_G[0] + lx - mp[P_PA]
    dgy = p_GB_G[1] + ly - mp[P_PA + 1]
    dgz = p_GB_G[2] + lz - mp[P_PA + 2]
    wx, wy, wz = w_GB_G[0], w_GB_G[1], w_GB_G[2]
    vgx = v_GB_G[0] + wy * lz - wz * ly
    vgy = v_GB_G[1] + wz * lx - wx * lz
    vgz = v_GB_G[2] + wx * ly - wy * lx
    # R_FaFb = R_GFa^T R_GB R_BFb into a 3x3 view of the scratch
    tmp = ws[WS_TMP:WS_TMP + 9].reshape((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                # (R_GFa^T R_GB)[i, k] = sum_m ra[m, i] R_GB[m, k]
                rk = ra[i] * R_GB[3 * 0 + k] + ra[3 + i] * R_GB[3 * 1 + k] + ra[6 + i] * R_GB[3 * 2 + k]
                s += rk * rb[3 * k + j]
            tmp[i, j] = s
    q = ws[WS_TMP + 9:WS_TMP + 13]
    R_to_quat(tmp, q)
    sv = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    ang = 2.0 * math.atan2(sv, q[0])
    if sv > 1e-300:
        f = ang / sv
    else:
        f = 2.0
    tx, ty, tz = f * q[1], f * q[2], f * q[3]
    u = 0.0
    fa = ws[WS_TMP + 13:WS_TMP + 16]
    ma = ws[WS_TMP + 16:WS_TMP + 19]
    pt = 0.0
    pr = 0.0
    # beta of Jl^-T (series below 1e-4 rad)
    if ang < 1e-4:
        beta = 1.0 / 12.0 + ang * ang / 720.0
    else:
        beta = 1.0 / (ang * ang) - (1.0 + math.cos(ang)) / (2.0 * ang * math.sin(ang))
    kx, ky, kz = mp[P_KR] * tx, mp[P_KR + 1] * ty, mp[P_KR + 2] * tz
    # t x K t and t x (t x K t)
    c1x = ty * kz - tz * ky
    c1y = tz * kx - tx * kz
    c1z = tx * ky - ty * kx
    c2x = ty * c1z - tz * c1y
    c2y = tz * c1x - tx * c1z
    c2z = tx * c1y - ty * c1x
    jt = (kx + 0.5 * c1x + beta * c2x, ky + 0.5 * c1y + beta * c2y, kz + 0.5 * c1z + beta * c2z)
    th = (tx, ty, tz)
    for i in range(3):
        d = ra[i] * dgx + ra[3 + i] * dgy + ra[6 + i] * dgz
        v = ra[i] * vgx + ra[3 + i] * vgy + ra[6 + i] * vgz
        w = ra[i] * wx + ra[3 + i] * wy + ra[6 + i] * wz
        fa[i] = -mp[P_KT + i] * d - mp[P_CT + i] * v
        ma[i] = -jt[i] - mp[P_CR + i] * w
        u += 0.5 * mp[P_KT + i] * d * d + 0.5 * mp[P_KR + i] * th[i] * th[i]
        pt += mp[P_CT + i] * v * v
        pr += mp[P_CR + i] * w * w
        ws[WS_DIAG + i] = d
        ws[WS_DIAG + 3 + i] = th[i]
    for i in range(3):
        out_w[i] = ra[3 * i] * fa[0] + ra[3 * i + 1] * fa[1] + ra[3 * i + 2] * fa[2]
        out_w[3 + i] = ra[3 * i] * ma[0] + ra[3 * i + 1] * ma[1] + ra[3 * i + 2] * ma[2]
    fx, fy, fz = out_w[0], out_w[1], out_w[2]
    out_w[3] += ly * fz - lz * fy
    out_w[4] += lz * fx - lx * fz
    out_w[5] += lx * fy - ly * fx
    out_daux[NXM + 0] = pt
    out_daux[NXM + 1] = pr
    ws[WS_DIAG + 6] = math.sqrt(fa[0] * fa[0] + fa[1] * fa[1] + fa[2] * fa[2])
    ws[WS_DIAG + 7] = math.sqrt(ma[0] * ma[0] + ma[1] * ma[1] + ma[2] * ma[2])
    return u


@njit(cache=True, fastmath=False)
def wrench(mp, md, aux, pose, ws, daux, diag):
    """The 6-DOF buffer's wrench on B (sdhs.mechanism.interface); it always leaves its
    diagnostics in ws."""
    p_GB_G, R_GB, v_GB_G, w_GB_G = pose
    for i in range(NAUX):
        daux[i] = 0.0
    w6 = ws[WS_TMP + 20:WS_TMP + 26]
    u = buffer6_eval(mp, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, w6, daux)
    return u, (w6[0], w6[1], w6[2]), (w6[3], w6[4], w6[5])


@njit(cache=True, fastmath=False)
def update(mp, md, aux, ws, t):
    """No discrete events."""
    return 0


@njit(cache=True, fastmath=False)
def telemetry(mp, md, aux, ws, out_tel):
    """d, theta, |F|, |couple| (:data:`COLUMNS`) from the diagnostics of :func:`wrench`."""
    for i in range(NTEL):
        out_tel[i] = 0.0
    for i in range(8):
        out_tel[i] = ws[WS_DIAG + i]


def build(spec: Buffer6Mechanism, p_AG_A, R_AG) -> Built:
    """The compiled constants of a 6-DOF buffer spec; ``p_AG_A``, ``R_AG`` locate G on A."""
    to_G, _ = frame_maps(p_AG_A, R_AG)
    R_GA = np.asarray(R_AG, float).T
    mp = np.zeros(NP)
    R_AFa = R_from_quat(spec.q_active)
    mp[PARAMS.span("frame_active")] = to_G(spec.frame_active)
    mp[PARAMS.span("R_GFa")] = (R_GA @ R_AFa).ravel()
    mp[PARAMS.span("frame_passive")] = spec.frame_passive
    mp[PARAMS.span("R_BFb")] = R_from_quat(spec.q_passive).ravel()
    mp[PARAMS.span("stiffness")] = spec.stiffness
    mp[PARAMS.span("damping")] = spec.damping
    mp[PARAMS.span("rot_stiffness")] = spec.rot_stiffness
    mp[PARAMS.span("rot_damping")] = spec.rot_damping
    mp.setflags(write=False)
    return Built(Buffer6Params(mp), np.zeros(ND), np.zeros(NAUX))


TYPE = MechanismType(
    code=CODE,
    name="buffer6",
    spec=Buffer6Mechanism,
    params=Buffer6Params,
    build=build,
    wrench=wrench,
    update=update,
    telemetry=telemetry,
    dissipation=DISS_NAMES,
    columns=COLUMNS,
    doc="6-DOF linear spring-damper between a frame on A and a frame on B",
)
