"""Sphere against plane: the primitive for impact tests and the restitution benchmark.

Body Q carries a sphere (centre ``c_Q``, radius ``r``), body C a plane (point ``p0_C``, unit
normal ``n_C`` pointing to the free side). Penetration ``delta = r - (c - p0) . n``; the
contact force acts on Q along +n at the middle of the overlap, ``c - (r - delta/2) n``, with the
law of :mod:`sdhs.mechanism.contact_laws` and its friction.

Arrays: parameters :data:`PARAMS`, discrete state :data:`DISCRETE`; aux dissipation slots
NXM+0 normal (damping and the clipped spring return), NXM+1 friction; diagnostics in ws
``[penetration, its rate, F_n, |F_t|]``. Telemetry: :data:`COLUMNS`. Event functions
(:data:`EVENT_NAMES`): the penetration (onset and end of the overlap) and the unclipped normal
force while overlapping (the non-adhesive release, where the clip max(0, F) takes over).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from sdhs.config.mechanisms import PlaneContactMechanism
from sdhs.layout import Block, Layout, scalar, vec3
from sdhs.mechanism import contact_laws
from sdhs.mechanism.geometry import frame_maps, unit_vector
from sdhs.mechanism.interface import Built, Column, MechanismType
from sdhs.mechanism.relative_pose import pose_of_q_in_c_tuples, wrench_on_b_tuple
from sdhs.mechanism.slots import NAUX, ND, NEV, NTEL, NXM, WS_DIAG, WS_P, WS_R, WS_RES, WS_V, WS_W, WS_WQ

CODE = 2

PARAMS = Layout("plane_contact.params", [
    scalar("sphere_on_B", "-", "1 if the sphere is on B (Q = B, C = G), 0 if on A (Q = G, C = B)"),
    vec3("center", "m", "Q", "sphere centre c_Q"),
    scalar("radius", "m", "sphere radius r"),
    vec3("plane_point", "m", "C", "a point p0_C of the plane"),
    vec3("normal", "-", "C", "unit normal n_C, pointing to the free side"),
    Block("law", contact_laws.NCL, "-", "", "contact law block (sdhs.mechanism.contact_laws)"),
])
P_ON_B = PARAMS.at("sphere_on_B")
P_C = PARAMS.at("center")
P_R = PARAMS.at("radius")
P_P0 = PARAMS.at("plane_point")
P_N = PARAMS.at("normal")
P_LAW = PARAMS.at("law")
NP = PARAMS.size

DISCRETE = Layout("plane_contact.md", [
    scalar("in_contact", "-", "1 while in contact"),
    scalar("onset_speed", "m/s", "normal approach speed at this contact's onset"),
    scalar("impacts", "-", "number of impacts"),
    scalar("t_first_impact", "s", "time of the first impact (-1 before)"),
    scalar("last_onset_speed", "m/s", "onset speed of the last impact"),
    scalar("last_separation_speed", "m/s", "separation speed of the last impact"),
    scalar("last_restitution", "-", "their ratio, the last impact's coefficient of restitution (-1 before one has ended)"),
], size=ND)
MD_IN = DISCRETE.at("in_contact")
MD_V0 = DISCRETE.at("onset_speed")
MD_NIMP = DISCRETE.at("impacts")
MD_T0 = DISCRETE.at("t_first_impact")
MD_VON = DISCRETE.at("last_onset_speed")
MD_VSEP = DISCRETE.at("last_separation_speed")
MD_E = DISCRETE.at("last_restitution")

DISS_NAMES = ("contact_normal", "contact_friction")
EVENT_NAMES = ("contact", "contact_release")
COLUMNS = (
    Column("penetration", "m", "penetration of the sphere into the plane (<= 0: apart)"),
    Column("penetration_rate", "m/s", "its rate (> 0 approaching)"),
    Column("F_normal", "N", "normal contact force"),
    Column("F_friction", "N", "friction force"),
    Column("restitution_last", "-", "coefficient of restitution of the last finished impact (-1 before one)"),
    Column("impacts", "-", "number of impacts so far"),
)
TEL_NAMES = tuple(c.name for c in COLUMNS)


class PlaneContactParams(NamedTuple):
    """The plane contact's compiled constants: ``p`` (NP,), read-only, layout :data:`PARAMS`."""

    p: np.ndarray


@njit(cache=True, fastmath=False)
def plane_core(mp, md, ws, out_daux):
    """Wrench on Q into ws[WS_WQ:+6] (in C, about Q's origin); returns stored energy (J).

    ws[WS_DIAG:+4] = penetration, its rate, F_n, |F_t|.
    """
    px, py, pz = ws[WS_P], ws[WS_P + 1], ws[WS_P + 2]
    r = ws[WS_R:WS_R + 9]
    # sphere centre in C
    cx = px + r[0] * mp[P_C] + r[1] * mp[P_C + 1] + r[2] * mp[P_C + 2]
    cy = py + r[3] * mp[P_C] + r[4] * mp[P_C + 1] + r[5] * mp[P_C + 2]
    cz = pz + r[6] * mp[P_C] + r[7] * mp[P_C + 1] + r[8] * mp[P_C + 2]
    nx, ny, nz = mp[P_N], mp[P_N + 1], mp[P_N + 2]
    rad = mp[P_R]
    d = (cx - mp[P_P0]) * nx + (cy - mp[P_P0 + 1]) * ny + (cz - mp[P_P0 + 2]) * nz
    delta = rad - d
    for i in range(6):
        ws[WS_WQ + i] = 0.0
    res = ws[WS_RES:WS_RES + 12]
    h = rad - 0.5 * delta
    contact_laws.point_contact(
        mp, P_LAW, delta, nx, ny, nz, cx - h * nx, cy - h * ny, cz - h * nz, px, py, pz,
        ws[WS_V], ws[WS_V + 1], ws[WS_V + 2], ws[WS_W], ws[WS_W + 1], ws[WS_W + 2], md[MD_V0], res,
    )
    u = 0.0
    if delta > 0.0:
        for i in range(6):
            ws[WS_WQ + i] = res[i]
        u = res[8]
        out_daux[NXM + 0] = res[9]
        out_daux[NXM + 1] = res[10]
    ws[WS_DIAG] = delta
    ws[WS_DIAG + 1] = res[11]
    ws[WS_DIAG + 2] = res[6] if delta > 0.0 else 0.0
    ws[WS_DIAG + 3] = res[7] if delta > 0.0 else 0.0
    return u


@njit(cache=True, fastmath=False)
def update(mp, md, aux, ws, t):
    """Record impact onsets and separations (ws holds the diagnostics of :func:`wrench`)."""
    delta = ws[WS_DIAG]
    ddot = ws[WS_DIAG + 1]
    if delta > 0.0:
        if md[MD_IN] == 0.0:
            md[MD_IN] = 1.0
            v0 = ddot if ddot > 1e-12 else 1e-12
            md[MD_V0] = v0
            md[MD_VON] = v0
            md[MD_NIMP] += 1.0
            if md[MD_T0] < 0.0:
                md[MD_T0] = t
    elif md[MD_IN] != 0.0:
        md[MD_IN] = 0.0
        md[MD_V0] = 0.0
        md[MD_VSEP] = -ddot
        md[MD_E] = -ddot / md[MD_VON]
    return 0


@njit(cache=True, fastmath=False)
def events(mp, md, aux, ws, t, g):
    """The event functions (:data:`EVENT_NAMES`) from the diagnostics of :func:`wrench`: the
    penetration, and the unclipped normal force while the sphere overlaps the plane."""
    for i in range(NEV):
        g[i] = 1.0
    delta = ws[WS_DIAG]
    g[0] = delta
    g[1] = contact_laws.release_function(mp, P_LAW, delta, ws[WS_DIAG + 1], md[MD_V0])


@njit(cache=True, fastmath=False)
def telemetry(mp, md, aux, ws, out_tel):
    """The telemetry values (:data:`COLUMNS`) from the diagnostics of :func:`wrench`."""
    for i in range(NTEL):
        out_tel[i] = 0.0
    out_tel[0] = ws[WS_DIAG]
    out_tel[1] = ws[WS_DIAG + 1]
    out_tel[2] = ws[WS_DIAG + 2]
    out_tel[3] = ws[WS_DIAG + 3]
    out_tel[4] = md[MD_E]
    out_tel[5] = md[MD_NIMP]


@njit(cache=True, fastmath=False)
def wrench(mp, md, aux, pose, ws, daux, diag):
    """The plane contact's wrench on B (sdhs.mechanism.interface); it always leaves its
    diagnostics in ws (they cost nothing extra)."""
    p_GB_G, R_GB, v_GB_G, w_GB_G = pose
    q_on_B = mp[P_ON_B] > 0.0
    t = pose_of_q_in_c_tuples(q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G)
    for i in range(18):
        ws[WS_P + i] = t[i]
    for i in range(NAUX):
        daux[i] = 0.0
    u = plane_core(mp, md, ws, daux)
    o0, o1, o2, o3, o4, o5 = wrench_on_b_tuple(
        q_on_B, R_GB, ws[WS_P], ws[WS_P + 1], ws[WS_P + 2],
        ws[WS_WQ], ws[WS_WQ + 1], ws[WS_WQ + 2], ws[WS_WQ + 3], ws[WS_WQ + 4], ws[WS_WQ + 5],
    )
    return u, (o0, o1, o2), (o3, o4, o5)


def build(spec: PlaneContactMechanism, p_AG_A, R_AG) -> Built:
    """The compiled constants of a plane contact spec; ``p_AG_A``, ``R_AG`` locate G on A."""
    to_G, dir_G = frame_maps(p_AG_A, R_AG)
    mp = np.zeros(NP)
    on_b = spec.sphere_on == "passive"
    mp[P_ON_B] = 1.0 if on_b else 0.0
    n = unit_vector(spec.plane_normal, "mechanism.plane_normal")
    if on_b:  # sphere on B (given in B), plane on A (given in A -> G)
        mp[PARAMS.span("center")] = spec.sphere_center
        mp[PARAMS.span("plane_point")] = to_G(spec.plane_point)
        mp[PARAMS.span("normal")] = dir_G(n)
    else:  # sphere on A (-> G), plane on B
        mp[PARAMS.span("center")] = to_G(spec.sphere_center)
        mp[PARAMS.span("plane_point")] = spec.plane_point
        mp[PARAMS.span("normal")] = n
    mp[P_R] = spec.sphere_radius
    mp[PARAMS.span("law")] = contact_laws.law_block_of(spec.contact)
    md0 = np.zeros(ND)
    md0[MD_T0] = -1.0
    md0[MD_E] = -1.0
    info = {"law_block": mp[PARAMS.span("law")].copy()}
    mp.setflags(write=False)
    return Built(PlaneContactParams(mp), md0, np.zeros(NAUX), info)


def touch(built: Built, relative, R_GB: np.ndarray, lateral) -> np.ndarray:
    """p_GB_G at the first touch: the sphere centre one radius in front of the plane, offset
    laterally from the line through the plane point along its normal."""
    mp = built.params.p
    on_b = mp[P_ON_B] > 0.0
    n_C = mp[PARAMS.span("normal")]
    p0_C = mp[PARAMS.span("plane_point")]
    c_Q = mp[PARAMS.span("center")]
    r = mp[P_R]
    a_G = -(n_C if on_b else R_GB @ n_C)
    d_perp = lateral(a_G, relative.lateral_offset, "mechanism.plane_normal")
    xi = -r  # sphere centre one radius in front of the plane
    if on_b:
        return p0_C + xi * a_G + d_perp - R_GB @ c_Q
    p0_G = c_Q - xi * a_G - d_perp
    return p0_G - R_GB @ p0_C


TYPE = MechanismType(
    code=CODE,
    name="plane_contact",
    spec=PlaneContactMechanism,
    params=PlaneContactParams,
    build=build,
    wrench=wrench,
    update=update,
    telemetry=telemetry,
    events=events,
    event_names=EVENT_NAMES,
    dissipation=DISS_NAMES,
    columns=COLUMNS,
    touch=touch,
    doc="sphere against plane (impact tests, the restitution benchmark)",
)
