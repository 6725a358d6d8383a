"""Probe/cone docking mechanism: contact guidance, capture latch, cushioning buffer, retraction.

Geometry (docs/mechanism.md has the figure and the reasoning). Body C carries the cone, body
Q the probe; C = G (A's side) and Q = B by default (:mod:`sdhs.mechanism.relative_pose`).

Cone, in C: socket point ``S`` (where the latched tip centre sits), unit axis ``a`` pointing
from the mouth into the cone. Axial coordinate ``xi = (x - S).a`` (the mouth is at xi < 0),
radial distance ``rho``. The inner surface is the meridian polyline, with the solid outside::

    flange  (xi_m, R_f) -> (xi_m, R_m)      the front face around the mouth
    cone    (xi_m, R_m) -> (xi_t, r_b)      half-angle theta
    bore    (xi_t, r_b) -> (xi_b, r_b)      the socket bore, radius r_b > tip radius
    bottom  (xi_b, r_b) -> (xi_b, 0)

Probe, in Q: base ``b``, unit axis ``u`` (base -> tip), lateral axes ``v1, v2``; tip sphere
(radius r_t) at the head centre ``H = b + (L - r - s) u + d1 v1 + d2 v2`` with the buffer
stroke ``s`` (compression > 0), lateral deflections ``d1, d2`` and retraction travel ``r``;
rod: the capsule axis ``b -> b + L_rod u`` of radius r_r (L_rod ends where the rod meets the
tip sphere).

Before capture the buffer is locked (probe rigid, s = d = r = 0). Contacts: the tip sphere
against each polyline segment (convex edges - the mouth rim and the throat - belong to one
segment each, so the distance is continuous), the rod against the mouth rim circle; the law
and friction of :mod:`sdhs.mechanism.contact_laws`. Latch pawls in the bore, ``-w_p <= xi <= 0``:
a conservative bump ``E_p sin^2(pi (xi + w_p) / w_p)`` that the tip must push past (it resists,
then pulls the head in), plus a damper ``c_p xi'``.

Capture (:func:`update`): the tip centre at ``xi >= 0`` within the radial tolerance, slower than
the latch's maximum speed and touching no wall. Then the latch closes over ``tau``: ``lam``
rises at 1/tau to 1 and the grip ``f(lam) = 10 lam^3 - 15 lam^4 + 6 lam^5`` scales the
spherical joint (a stiff spring-damper holding H where the jaws caught it) and the aligning
torsion spring-damper on the angle between u and a. The energy the closing puts into these
springs is booked (negative) in the latch slot. The tip-wall contacts and the pawls stop acting;
the capture condition makes them zero at that moment. From the capture on the buffer is free:
the massless head balances the joint force against the buffer (axial spring-damper with stiff
end stops beyond s_min, s_max; lateral spring-dampers), so s, d1, d2 follow first-order
equations. Energy: with ``F_j`` the joint force on the head and the head's balance
``F_j.u + (k_a s + c_a s' + F_stop) = 0``, ``F_j.v_k - k_l d_k - c_l d_k' = 0``, the time
derivative of kinetic + stored energy is ``-f c_j |H'|^2 - c_a s'^2 - c_l |d'|^2
- (k_a s + c_a s' + F_stop) r' + 1/2 k_j |H - S*|^2 df/dt`` (plus the aligning spring's
analogue): dampers, the retraction drive and the closing latch, each booked in its slot.
Retraction (optional) moves the buffer's carriage at speed v_r up to r_final (stopped by
:func:`update`), pulling the craft together.

Arrays: parameters :data:`PARAMS`, discrete state :data:`DISCRETE`, continuous states
:data:`STATES` and the dissipation accumulators :data:`DISS_NAMES` in aux, diagnostics
:data:`DIAG` in ws (sdhs.mechanism.slots).

The kernel works on scalars (pose in, wrench out), computes the diagnostics only when asked
(for :func:`update` and :func:`telemetry`), and skips the contact geometry where a cheap bound
shows there is no contact (the tip in front of the mouth plane; the rod away from the rim). A
contact's penetration diagnostic is then <= 0 like any other non-contact's: only its sign is
used (its value carries no meaning).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit, typeof, types

from sdhs.config.mechanisms import ProbeConeMechanism
from sdhs.layout import Block, Layout, scalar, vec3
from sdhs.math.fp import FAST
from sdhs.mechanism import contact_laws
from sdhs.mechanism.geometry import frame_maps, normal_to, unit_vector
from sdhs.mechanism.interface import Built, Column, MechanismType
from sdhs.mechanism.relative_pose import pose_of_q_in_c_tuples, wrench_on_b_tuple
from sdhs.mechanism.slots import (
    AUX,
    D_DRIVES,
    END_ALIGNED,
    END_BOUNCED_OFF,
    END_ESCAPED,
    END_FAILURES,
    END_NAMES,
    END_NO_CAPTURE,
    END_NONE,
    END_OUT_OF_STROKE,
    NAUX,
    ND,
    NDIAG,
    NEV,
    NTEL,
    NWS as NWS_MECH,
    NXM,
    WS_DIAG,
)

CODE = 4  #: the type's code (sdhs.mechanism.types)

PARAMS = Layout("probe_cone.params", [
    scalar("probe_on_B", "-", "1 if the probe is on B (C = G, Q = B), 0 if on A"),
    vec3("socket", "m", "C", "socket point S (where the latched tip centre sits)"),
    vec3("cone_axis", "-", "C", "cone axis a, unit, mouth -> socket"),
    vec3("radial", "-", "C", "a unit vector normal to a (radial direction when the tip is on the axis)"),
    scalar("cos_half_angle"), scalar("sin_half_angle"),
    scalar("mouth_radius", "m", "R_m"),
    scalar("xi_mouth", "m", "xi of the mouth plane (< 0)"),
    scalar("flange_radius", "m", "flange outer radius R_f"),
    scalar("xi_throat", "m", "xi of the throat"),
    scalar("bore_radius", "m", "r_b"),
    scalar("xi_bottom", "m", "xi of the bottom face"),
    scalar("generator", "m", "length of the cone's generator (mouth rim -> throat)"),
    vec3("base", "m", "Q", "probe base b"),
    vec3("probe_axis", "-", "Q", "probe axis u (base -> tip)"),
    vec3("lateral_1", "-", "Q", "lateral axis v1"),
    vec3("lateral_2", "-", "Q", "lateral axis v2 = u x v1"),
    scalar("length", "m", "base -> tip centre, buffer at rest"),
    scalar("tip_radius", "m"), scalar("rod_radius", "m"),
    scalar("rod_length", "m", "rod capsule length (to where the rod meets the tip sphere)"),
    scalar("pawl_width", "m", "pawl zone width w_p"),
    scalar("pawl_energy", "J", "pawl energy barrier E_p"),
    scalar("pawl_damping", "N s/m"),
    scalar("latch_tolerance", "m", "latch radial tolerance"),
    scalar("latch_max_speed", "m/s", "latch maximum relative speed of the tip"),
    scalar("latch_closing_time", "s"),
    scalar("joint_stiffness", "N/m"), scalar("joint_damping", "N s/m"),
    scalar("axial_stiffness", "N/m"), scalar("axial_damping", "N s/m"),
    scalar("stroke_min", "m", "stroke of the extension stop (<= 0)"),
    scalar("stroke_max", "m", "stroke of the compression stop (> 0)"),
    scalar("stop_stiffness", "N/m", "end-stop stiffness"),
    scalar("lateral_stiffness", "N/m"), scalar("lateral_damping", "N s/m"),
    scalar("aligning_stiffness", "N m/rad"), scalar("aligning_damping", "N m s/rad"),
    scalar("retraction", "-", "1 if the retraction is enabled"),
    scalar("retraction_speed", "m/s"),
    scalar("retraction_travel", "m", "final retraction travel"),
    scalar("retraction_delay", "s", "retraction start delay after the latch has closed"),
    scalar("aligned_angle", "rad", "aligned: angle tolerance"),
    scalar("aligned_lateral", "m", "aligned: lateral deflection tolerance"),
    scalar("aligned_speed", "m/s", "aligned: head relative speed tolerance"),
    scalar("aligned_rate", "rad/s", "aligned: relative bending rate tolerance"),
    scalar("aligned_hold", "s", "aligned: how long the tolerances must hold"),
    scalar("end_on_failure", "-", "1: failures end the run"),
    scalar("end_on_aligned", "-", "1: reaching 'aligned' ends the run"),
    scalar("escape_margin", "m", "escape margin in front of the mouth"),
    scalar("capture_timeout", "s", "capture timeout after the first contact (0: none)"),
    Block("law", contact_laws.NCL, "-", "", "contact law block of the tip and the rod (sdhs.mechanism.contact_laws)"),
])
P_ON_B = PARAMS.at("probe_on_B")
P_SOCKET = PARAMS.at("socket")
P_AXIS = PARAMS.at("cone_axis")
P_E1 = PARAMS.at("radial")
P_COS = PARAMS.at("cos_half_angle")
P_SIN = PARAMS.at("sin_half_angle")
P_RM = PARAMS.at("mouth_radius")
P_XIM = PARAMS.at("xi_mouth")
P_RF = PARAMS.at("flange_radius")
P_XIT = PARAMS.at("xi_throat")
P_RB = PARAMS.at("bore_radius")
P_XIB = PARAMS.at("xi_bottom")
P_LC = PARAMS.at("generator")
P_BASE = PARAMS.at("base")
P_U = PARAMS.at("probe_axis")
P_V1 = PARAMS.at("lateral_1")
P_V2 = PARAMS.at("lateral_2")
P_L = PARAMS.at("length")
P_RT = PARAMS.at("tip_radius")
P_RR = PARAMS.at("rod_radius")
P_LROD = PARAMS.at("rod_length")
P_PW = PARAMS.at("pawl_width")
P_PE = PARAMS.at("pawl_energy")
P_PC = PARAMS.at("pawl_damping")
P_LTOL = PARAMS.at("latch_tolerance")
P_LVMAX = PARAMS.at("latch_max_speed")
P_LTAU = PARAMS.at("latch_closing_time")
P_KJ = PARAMS.at("joint_stiffness")
P_CJ = PARAMS.at("joint_damping")
P_KA = PARAMS.at("axial_stiffness")
P_CA = PARAMS.at("axial_damping")
P_SMIN = PARAMS.at("stroke_min")
P_SMAX = PARAMS.at("stroke_max")
P_KSTOP = PARAMS.at("stop_stiffness")
P_KL = PARAMS.at("lateral_stiffness")
P_CL = PARAMS.at("lateral_damping")
P_KTH = PARAMS.at("aligning_stiffness")
P_CTH = PARAMS.at("aligning_damping")
P_RET = PARAMS.at("retraction")
P_VR = PARAMS.at("retraction_speed")
P_RFIN = PARAMS.at("retraction_travel")
P_RDEL = PARAMS.at("retraction_delay")
P_ATH = PARAMS.at("aligned_angle")
P_ALAT = PARAMS.at("aligned_lateral")
P_AV = PARAMS.at("aligned_speed")
P_AW = PARAMS.at("aligned_rate")
P_AHOLD = PARAMS.at("aligned_hold")
P_ENDF = PARAMS.at("end_on_failure")
P_ENDA = PARAMS.at("end_on_aligned")
P_ESC = PARAMS.at("escape_margin")
P_TMAX = PARAMS.at("capture_timeout")
P_LAW = PARAMS.at("law")
NP = PARAMS.size

DISCRETE = Layout("probe_cone.md", [
    scalar("phase", "-", "phase code (PHASE_NAMES)"),
    scalar("latched", "-", "1 once the latch holds"),
    scalar("retracting", "-", "1 while the retraction drives"),
    scalar("retraction_done", "-", "1 once the retraction has ended"),
    scalar("contact_ever", "-", "1 after the first contact"),
    scalar("t_contact", "s", "first contact (-1 before)"),
    scalar("t_capture", "s", "capture (-1 before)"),
    scalar("t_cushion", "s", "latch closed: cushioning-aligning begins (-1 before)"),
    scalar("t_retraction_start", "s"), scalar("t_retraction_end", "s"),
    scalar("t_aligned", "s"), scalar("t_failed", "s"),
    scalar("aligned_since", "s", "since when the alignment tolerances hold (-1: they do not)"),
    scalar("end", "-", "the end code the run reached"),
    Block("onset_speed", 5, "m/s", "", "onset speeds of the contacts: tip on flange, cone, bore, bottom; rod on rim"),
    vec3("head_at_capture", "m", "C", "H - S at capture: where the latch jaws hold the head"),
], size=ND)
MD_PHASE = DISCRETE.at("phase")
MD_LATCHED = DISCRETE.at("latched")
MD_RETRACTING = DISCRETE.at("retracting")
MD_RETDONE = DISCRETE.at("retraction_done")
MD_CONTACT_EVER = DISCRETE.at("contact_ever")
MD_T_CONTACT = DISCRETE.at("t_contact")
MD_T_CAPTURE = DISCRETE.at("t_capture")
MD_T_CUSHION = DISCRETE.at("t_cushion")
MD_T_RET0 = DISCRETE.at("t_retraction_start")
MD_T_RET1 = DISCRETE.at("t_retraction_end")
MD_T_ALIGNED = DISCRETE.at("t_aligned")
MD_T_FAIL = DISCRETE.at("t_failed")
MD_ALIGN_SINCE = DISCRETE.at("aligned_since")
MD_END = DISCRETE.at("end")
MD_V0 = DISCRETE.at("onset_speed")
MD_HC = DISCRETE.at("head_at_capture")
MD_TIMES = (MD_T_CONTACT, MD_T_CAPTURE, MD_T_CUSHION, MD_T_RET0, MD_T_RET1, MD_T_ALIGNED, MD_T_FAIL, MD_ALIGN_SINCE)

PHASE_FREE = 0
PHASE_CONTACT = 1
PHASE_CAPTURED = 2
PHASE_CUSHIONING = 3
PHASE_ALIGNED = 4
PHASE_BOUNCED_OFF = 5
PHASE_ESCAPED = 6
PHASE_OUT_OF_STROKE = 7
PHASE_STALLED = 8
PHASE_NAMES = (
    "free", "contact", "captured", "cushioning_aligning", "aligned", "bounced_off", "escaped", "out_of_stroke", "stalled",
)

STATES = Layout("probe_cone.aux", [
    scalar("stroke", "m", "buffer stroke s (compression > 0)"),
    scalar("lateral_1", "m", "lateral deflection d1"),
    scalar("lateral_2", "m", "lateral deflection d2"),
    scalar("latch", "-", "latch closing lam (0 open .. 1 closed)"),
    scalar("retraction", "m", "retraction travel r"),
], size=NXM)
X_S = STATES.at("stroke")
X_D1 = STATES.at("lateral_1")
X_D2 = STATES.at("lateral_2")
X_LAM = STATES.at("latch")
X_R = STATES.at("retraction")

DISS_NAMES = (
    "tip_normal", "tip_friction", "rod_normal", "rod_friction", "pawl_damper", "joint_damper",
    "buffer_dampers", "aligning_damper",
)
D_TIP_N, D_TIP_T, D_ROD_N, D_ROD_T, D_PAWL, D_JOINT, D_BUFFER, D_BEND = range(len(DISS_NAMES))
#: the drives' work in (J), accumulators D_DRIVES + j: the closing jaws, the retraction motor
DRIVE_NAMES = ("latch_closing", "retraction_drive")
D_LATCH, D_DRIVE = D_DRIVES, D_DRIVES + 1

NSEG = 4  #: tip contact segments: flange, cone, bore, bottom
DIAG = Layout("probe_cone.diag", [
    scalar("pen_tip", "m", "largest tip penetration (<= 0: none)"),
    scalar("pen_rod", "m", "rod penetration at the rim (<= 0: none)"),
    scalar("F_tip_normal", "N"), scalar("F_tip_friction", "N"), scalar("F_rod", "N"),
    scalar("F_pawl", "N"), scalar("F_joint", "N"), scalar("M_aligning", "N m"),
    scalar("xi", "m", "tip centre's axial coordinate"), scalar("rho", "m", "tip centre's radial distance"),
    scalar("axis_angle", "rad"), scalar("lateral", "m", "lateral deflection |d|"),
    scalar("head_speed", "m/s", "head speed relative to C"), scalar("bending_rate", "rad/s"),
    scalar("axial_speed", "m/s", "head speed along the cone axis"),
    Block("pen_segment", NSEG, "m", "", "penetration per tip segment"),
    scalar("pen_rod_rim", "m"),
    Block("pen_rate_segment", NSEG, "m/s", "", "penetration rate per tip segment"),
    scalar("pen_rate_rod", "m/s"),
    scalar("rod_t", "-", "rod contact parameter along the capsule (0..1), -1 if none"),
    vec3("head_rel_socket", "m", "C", "H - S"),
    vec3("base_rel_socket", "m", "C", "b - S (the probe base relative to the socket)"),
], size=NDIAG)
G_PEN_TIP = DIAG.at("pen_tip")
G_PEN_ROD = DIAG.at("pen_rod")
G_FTIP_N = DIAG.at("F_tip_normal")
G_FTIP_T = DIAG.at("F_tip_friction")
G_FROD = DIAG.at("F_rod")
G_FPAWL = DIAG.at("F_pawl")
G_FJ = DIAG.at("F_joint")
G_MB = DIAG.at("M_aligning")
G_XI = DIAG.at("xi")
G_RHO = DIAG.at("rho")
G_TH = DIAG.at("axis_angle")
G_LAT = DIAG.at("lateral")
G_VH = DIAG.at("head_speed")
G_WP = DIAG.at("bending_rate")
G_VAX = DIAG.at("axial_speed")
G_SEG_D = DIAG.at("pen_segment")
G_ROD_D = DIAG.at("pen_rod_rim")
G_SEG_DD = DIAG.at("pen_rate_segment")
G_ROD_DD = DIAG.at("pen_rate_rod")
G_ROD_T = DIAG.at("rod_t")
G_HS = DIAG.at("head_rel_socket")
G_BS = DIAG.at("base_rel_socket")
NG_USED = DIAG.used  #: diagnostics slots written (zeroed first)

COLUMNS = (
    Column("phase", "-", "docking phase code (PHASE_NAMES: free, contact, captured, cushioning_aligning, aligned, ...)"),
    Column("tip_penetration", "m", "largest penetration of the tip sphere into the cone (0: none)"),
    Column("rod_penetration", "m", "penetration of the rod at the mouth rim (0: none)"),
    Column("F_tip_normal", "N", "normal force of the tip contacts"),
    Column("F_tip_friction", "N", "friction force of the tip contacts"),
    Column("F_rod_normal", "N", "force of the rod contact (normal and friction)"),
    Column("F_pawl", "N", "axial force of the latch pawls"),
    Column("latch_closure", "-", "grip of the closing latch f(lam), 0..1"),
    Column("buffer_stroke", "m", "buffer stroke s (compression > 0)"),
    Column("retraction", "m", "retraction travel r"),
    Column("lateral_deflection", "m", "lateral buffer deflection |d|"),
    Column("axis_angle", "rad", "angle between the probe and cone axes"),
    Column("F_joint", "N", "force of the latch's spherical joint"),
    Column("tip_xi", "m", "tip centre's axial coordinate in the cone (0 at the socket, < 0 towards the mouth)"),
    Column("tip_rho", "m", "tip centre's distance from the cone axis"),
    Column("M_aligning", "N m", "torque of the aligning spring-damper"),
    Column("probe_base_x", "m", "probe base relative to the socket, in C"),
    Column("probe_base_y", "m", "probe base relative to the socket, in C"),
    Column("probe_base_z", "m", "probe base relative to the socket, in C"),
    Column("tip_speed", "m/s", "head speed relative to the cone"),
)
TEL_NAMES = tuple(c.name for c in COLUMNS)
assert len(COLUMNS) <= NTEL and len(DISS_NAMES) <= AUX.block("dissipated").size
assert len(DRIVE_NAMES) <= AUX.block("drive_work").size


class ProbeConeParams(NamedTuple):
    """The probe/cone's compiled constants: ``p`` (NP,), read-only, layout :data:`PARAMS`."""

    p: np.ndarray


@njit(cache=True, inline="always")
def tip_segment(mp, k, xi, rho):
    """Distance of the tip centre (xi, rho) to segment k of the cone's meridian polyline.

    Returns (active, d, n_xi, n_rho): active 1.0 if the centre lies in the segment's region
    (its interior, or the region of a convex edge the segment owns) and not more than one tip
    radius behind its surface; d the signed distance (> 0 on the free side); n the free-side
    unit normal in the meridian plane (n_xi along a, n_rho along the outward radial direction).
    Segments: 0 flange (owns its outer edge), 1 cone (owns the mouth rim), 2 bore (owns the
    throat), 3 bottom.
    """
    xim = mp[P_XIM]
    rm = mp[P_RM]
    c = mp[P_COS]
    s = mp[P_SIN]
    act = 0.0
    d = 0.0
    nx = 0.0
    nr = 0.0
    if k == 0:
        rf = mp[P_RF]
        if rho >= rm and rho <= rf:
            act, d, nx, nr = 1.0, xim - xi, -1.0, 0.0
        elif rho > rf and xi < xim:
            ex, er = xi - xim, rho - rf
            d = math.sqrt(ex * ex + er * er)
            if d > 0.0:
                act, nx, nr = 1.0, ex / d, er / d
    elif k == 1:
        ex, er = xi - xim, rho - rm
        tau = (ex * c - er * s) / mp[P_LC]
        if tau >= 0.0 and tau <= 1.0:
            act, d, nx, nr = 1.0, -ex * s - er * c, -s, -c
        elif tau < 0.0 and rho < rm:
            d = math.sqrt(ex * ex + er * er)
            if d > 0.0:
                act, nx, nr = 1.0, ex / d, er / d
    elif k == 2:
        xit = mp[P_XIT]
        rb = mp[P_RB]
        if xi >= xit and xi <= mp[P_XIB]:
            act, d, nx, nr = 1.0, rb - rho, 0.0, -1.0
        elif xi < xit:
            ex, er = xi - xim, rho - rm
            tau = (ex * c - er * s) / mp[P_LC]
            if tau > 1.0:
                ex, er = xi - xit, rho - rb
                d = math.sqrt(ex * ex + er * er)
                if d > 0.0:
                    act, nx, nr = 1.0, ex / d, er / d
    else:
        if rho <= mp[P_RB]:
            act, d, nx, nr = 1.0, mp[P_XIB] - xi, -1.0, 0.0
    if d < -mp[P_RT]:
        act = 0.0
    return act, d, nx, nr


@njit(cache=True, inline="always")
def rod_rim_closest(mp, b0, b1, b2, u0, u1, u2):
    """Closest points of the rod capsule axis (b + t L_rod u, t in [0, 1]) and the mouth rim circle.

    Alternating projections from the rod's crossing of the mouth plane (8 rounds). Returns
    (t, P (3), C (3)): the parameter, the rod axis point and the rim point, all in C.
    """
    ax, ay, az = mp[P_AXIS], mp[P_AXIS + 1], mp[P_AXIS + 2]
    xim = mp[P_XIM]
    rm = mp[P_RM]
    mx = mp[P_SOCKET] + xim * ax
    my = mp[P_SOCKET + 1] + xim * ay
    mz = mp[P_SOCKET + 2] + xim * az
    lr = mp[P_LROD]
    dx, dy, dz = lr * u0, lr * u1, lr * u2
    da = dx * ax + dy * ay + dz * az
    if abs(da) > 1e-12:
        t = ((mx - b0) * ax + (my - b1) * ay + (mz - b2) * az) / da
    else:
        t = 0.5
    t = min(max(t, 0.0), 1.0)
    dd = dx * dx + dy * dy + dz * dz
    e1x, e1y, e1z = mp[P_E1], mp[P_E1 + 1], mp[P_E1 + 2]
    cx, cy, cz = mx, my, mz
    px, py, pz = b0, b1, b2
    for _ in range(9):
        px, py, pz = b0 + t * dx, b1 + t * dy, b2 + t * dz
        qx, qy, qz = px - mx, py - my, pz - mz
        qa = qx * ax + qy * ay + qz * az
        qx -= qa * ax
        qy -= qa * ay
        qz -= qa * az
        qn = math.sqrt(qx * qx + qy * qy + qz * qz)
        if qn < 1e-12:
            qx, qy, qz, qn = e1x, e1y, e1z, 1.0
        cx, cy, cz = mx + rm * qx / qn, my + rm * qy / qn, mz + rm * qz / qn
        t = ((cx - b0) * dx + (cy - b1) * dy + (cz - b2) * dz) / dd
        t = min(max(t, 0.0), 1.0)
    return t, px, py, pz, cx, cy, cz


AXIS_SERIES_MAX = 0.125  #: sin of the largest axis angle (7.2 deg) that axis_angle takes from its series


@njit(cache=True, inline="always")
def axis_angle(sn, cs):
    """(theta, theta / sin theta) of the angle between two unit vectors from sn = |a x u| >= 0
    and cs = a . u: atan2(sn, cs), and the ratio the aligning spring's torque needs (1 at 0).

    Below sin theta = AXIS_SERIES_MAX (with cs > 0) from the Maclaurin series of asin(s)/s to s^16
    (the next term is below 6e-19 of the sum there, so the result is atan2's to rounding, and
    cheaper: the aligned probe's case at every RK stage); else from atan2.
    """
    if sn <= AXIS_SERIES_MAX and cs > 0.0:
        s2 = sn * sn
        r = 1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0 + s2 * (35.0 / 1152.0 + s2 * (
            63.0 / 2816.0 + s2 * (231.0 / 13312.0 + s2 * (143.0 / 10240.0 + s2 * (6435.0 / 557056.0))))))))
        return sn * r, r
    th = math.atan2(sn, cs)
    return th, (th / sn if sn > 1e-15 else 1.0)


@njit(cache=True, inline="always")
def closure(lc):
    """Grip of the closing latch, f(lam) = lam^3 (10 - 15 lam + 6 lam^2), for lam in [0, 1]."""
    return lc * lc * lc * (10.0 + lc * (-15.0 + 6.0 * lc))


# Bounds that rule contacts out before their geometry is computed. They only skip work whose
# result would be "no contact": the margin (m) covers the rounding of the exact test.
BOUND_MARGIN = 1e-6


@njit(cache=True, inline="always")
def rod_may_touch_rim(mp, b0, b1, b2, u0, u1, u2):
    """False if the rod capsule (axis b -> b + L_rod u, radius r_r) cannot reach the mouth rim circle.

    Lower bounds of the distance between a point of the rod's axis and the rim circle: its axial
    distance from the mouth plane (linear along the axis: both ends on one side bound it), and
    R_m minus its distance from the cone axis (convex along the axis: the ends bound it).
    """
    ax, ay, az = mp[P_AXIS], mp[P_AXIS + 1], mp[P_AXIS + 2]
    lr = mp[P_LROD]
    reach = mp[P_RR] + BOUND_MARGIN
    lim = mp[P_RM] - reach
    # both ends relative to the mouth centre
    mx = b0 - mp[P_SOCKET] - mp[P_XIM] * ax
    my = b1 - mp[P_SOCKET + 1] - mp[P_XIM] * ay
    mz = b2 - mp[P_SOCKET + 2] - mp[P_XIM] * az
    nx, ny, nz = mx + lr * u0, my + lr * u1, mz + lr * u2
    xb = mx * ax + my * ay + mz * az
    xe = nx * ax + ny * ay + nz * az
    may = True
    if (xb > reach and xe > reach) or (xb < -reach and xe < -reach):
        may = False
    elif lim > 0.0:
        rbx, rby, rbz = mx - xb * ax, my - xb * ay, mz - xb * az
        rex, rey, rez = nx - xe * ax, ny - xe * ay, nz - xe * az
        lim2 = lim * lim
        if rbx * rbx + rby * rby + rbz * rbz < lim2 and rex * rex + rey * rey + rez * rez < lim2:
            may = False
    return may


@njit(cache=True, _nrt=False, fastmath=FAST)
def probe_cone_terms(mp, md, aux, px, py, pz, R0, R1, R2, R3, R4, R5, R6, R7, R8, vx, vy, vz, wx, wy, wz,
                     ws, da, do, diag):
    """The probe/cone wrench from Q's pose and twist relative to C given as scalars.

    (p, R = R_CQ row-major, v, w) as in slots.py's WS_P .. WS_W. Returns (U, F (3), M (3)): the
    stored energy (J) and the wrench on Q in C about Q's origin. Adds d aux/dt into
    ``da[do:do+NAUX]``. With ``diag`` it also writes the diagnostics ws[WS_DIAG + G_*] that
    ``update`` and ``telemetry`` read; without, they are not computed (an RK stage needs none).
    ``do`` and ``diag`` are constants at each call, so numba compiles one version per call site
    with the unused branches removed. Compiled without reference counting (docs/design.md says why).
    """
    W0 = 0.0
    W1 = 0.0
    W2 = 0.0
    W3 = 0.0
    W4 = 0.0
    W5 = 0.0
    if diag:
        for i in range(NG_USED):
            ws[WS_DIAG + i] = 0.0
        ws[WS_DIAG + G_ROD_T] = -1.0
    latched = md[MD_LATCHED] > 0.0

    # probe frame and base in C
    u0 = R0 * mp[P_U] + R1 * mp[P_U + 1] + R2 * mp[P_U + 2]
    u1 = R3 * mp[P_U] + R4 * mp[P_U + 1] + R5 * mp[P_U + 2]
    u2 = R6 * mp[P_U] + R7 * mp[P_U + 1] + R8 * mp[P_U + 2]
    e10 = R0 * mp[P_V1] + R1 * mp[P_V1 + 1] + R2 * mp[P_V1 + 2]
    e11 = R3 * mp[P_V1] + R4 * mp[P_V1 + 1] + R5 * mp[P_V1 + 2]
    e12 = R6 * mp[P_V1] + R7 * mp[P_V1 + 1] + R8 * mp[P_V1 + 2]
    e20 = R0 * mp[P_V2] + R1 * mp[P_V2 + 1] + R2 * mp[P_V2 + 2]
    e21 = R3 * mp[P_V2] + R4 * mp[P_V2 + 1] + R5 * mp[P_V2 + 2]
    e22 = R6 * mp[P_V2] + R7 * mp[P_V2 + 1] + R8 * mp[P_V2 + 2]
    b0 = px + R0 * mp[P_BASE] + R1 * mp[P_BASE + 1] + R2 * mp[P_BASE + 2]
    b1 = py + R3 * mp[P_BASE] + R4 * mp[P_BASE + 1] + R5 * mp[P_BASE + 2]
    b2 = pz + R6 * mp[P_BASE] + R7 * mp[P_BASE + 1] + R8 * mp[P_BASE + 2]

    s_b = aux[X_S]
    d1 = aux[X_D1]
    d2 = aux[X_D2]
    r_e = aux[X_R]
    r_dot = mp[P_VR] if md[MD_RETRACTING] > 0.0 else 0.0

    axl = mp[P_L] - r_e - s_b
    h0 = b0 + axl * u0 + d1 * e10 + d2 * e20
    h1 = b1 + axl * u1 + d1 * e11 + d2 * e21
    h2 = b2 + axl * u2 + d1 * e12 + d2 * e22
    # velocity of Q's material point at H, relative to C
    rh0, rh1, rh2 = h0 - px, h1 - py, h2 - pz
    q0 = vx + wy * rh2 - wz * rh1
    q1 = vy + wz * rh0 - wx * rh2
    q2 = vz + wx * rh1 - wy * rh0

    # tip centre in cone coordinates
    ax, ay, az = mp[P_AXIS], mp[P_AXIS + 1], mp[P_AXIS + 2]
    hx, hy, hz = h0 - mp[P_SOCKET], h1 - mp[P_SOCKET + 1], h2 - mp[P_SOCKET + 2]
    xi = hx * ax + hy * ay + hz * az
    if diag:
        rdx, rdy, rdz = hx - xi * ax, hy - xi * ay, hz - xi * az
        ws[WS_DIAG + G_XI] = xi
        ws[WS_DIAG + G_RHO] = math.sqrt(rdx * rdx + rdy * rdy + rdz * rdz)
        ws[WS_DIAG + G_HS] = hx
        ws[WS_DIAG + G_HS + 1] = hy
        ws[WS_DIAG + G_HS + 2] = hz
        ws[WS_DIAG + G_BS] = b0 - mp[P_SOCKET]
        ws[WS_DIAG + G_BS + 1] = b1 - mp[P_SOCKET + 1]
        ws[WS_DIAG + G_BS + 2] = b2 - mp[P_SOCKET + 2]

    energy = 0.0
    rt = mp[P_RT]
    if not latched:
        # ---- tip against the cone's inner surface. In front of the mouth plane by more than the
        # tip radius, the tip cannot reach any segment (they all lie at xi >= xi_m).
        pen_max = -1e300
        if xi >= mp[P_XIM] - rt - BOUND_MARGIN:
            rx, ry, rz = hx - xi * ax, hy - xi * ay, hz - xi * az
            rho = math.sqrt(rx * rx + ry * ry + rz * rz)
            if rho > 1e-12:
                rx, ry, rz = rx / rho, ry / rho, rz / rho
            else:
                rx, ry, rz = mp[P_E1], mp[P_E1 + 1], mp[P_E1 + 2]
            for k in range(NSEG):
                act, d, nxi, nrho = tip_segment(mp, k, xi, rho)
                delta = rt - d
                if act > 0.0:
                    if diag:
                        ws[WS_DIAG + G_SEG_D + k] = delta
                    if delta > pen_max:
                        pen_max = delta
                elif diag:
                    ws[WS_DIAG + G_SEG_D + k] = -1.0
                if act > 0.0 and delta > 0.0:
                    n0 = nxi * ax + nrho * rx
                    n1 = nxi * ay + nrho * ry
                    n2 = nxi * az + nrho * rz
                    hh = rt - 0.5 * delta
                    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11 = contact_laws.point_contact_terms(
                        mp, P_LAW, delta, n0, n1, n2, h0 - hh * n0, h1 - hh * n1, h2 - hh * n2,
                        px, py, pz, vx, vy, vz, wx, wy, wz, md[MD_V0 + k],
                    )
                    W0 += c0
                    W1 += c1
                    W2 += c2
                    W3 += c3
                    W4 += c4
                    W5 += c5
                    energy += c8
                    da[do + NXM + D_TIP_N] += c9
                    da[do + NXM + D_TIP_T] += c10
                    if diag:
                        ws[WS_DIAG + G_FTIP_N] += c6
                        ws[WS_DIAG + G_FTIP_T] += c7
                        ws[WS_DIAG + G_SEG_DD + k] = c11
        elif diag:
            for k in range(NSEG):
                ws[WS_DIAG + G_SEG_D + k] = -1.0
        if diag:
            ws[WS_DIAG + G_PEN_TIP] = pen_max
        # ---- latch pawls: a bump the tip pushes past
        wp = mp[P_PW]
        if xi >= -wp and xi <= 0.0 and wp > 0.0:
            ph = math.pi * (xi + wp) / wp
            sp = math.sin(ph)
            energy += mp[P_PE] * sp * sp
            xidot = q0 * ax + q1 * ay + q2 * az
            fa = -mp[P_PE] * math.pi / wp * math.sin(2.0 * ph) - mp[P_PC] * xidot
            da[do + NXM + D_PAWL] += mp[P_PC] * xidot * xidot
            fx, fy, fz = fa * ax, fa * ay, fa * az
            W0 += fx
            W1 += fy
            W2 += fz
            W3 += rh1 * fz - rh2 * fy
            W4 += rh2 * fx - rh0 * fz
            W5 += rh0 * fy - rh1 * fx
            if diag:
                ws[WS_DIAG + G_FPAWL] = fa
        vh0, vh1, vh2 = q0, q1, q2
    else:
        # latch closure: lam rises at 1/tau to 1; the jaws' grip follows f(lam) = 10 lam^3 - 15 lam^4
        # + 6 lam^5, whose first and second derivatives vanish at both ends (no kink for the integrator)
        lc = min(max(aux[X_LAM], 0.0), 1.0)
        lam = closure(lc)
        # lam rises until update records the latch closed (lam >= 1; f and its derivatives are
        # clamped at 1 beyond): its rate changes with md alone, at the event the ideal loop locates
        lam_dot = 1.0 / mp[P_LTAU] if md[MD_T_CUSHION] < 0.0 else 0.0
        flam_dot = 30.0 * lc * lc * (1.0 - lc) * (1.0 - lc) * lam_dot  # d f / dt
        # ---- spherical joint in series with the buffer (massless head). The jaws hold the head
        # where they caught it: anchor S + hc (hc = H - S at capture, within the latch tolerance).
        kj = lam * mp[P_KJ]
        cj = lam * mp[P_CJ]
        ej0 = hx - md[MD_HC]
        ej1 = hy - md[MD_HC + 1]
        ej2 = hz - md[MD_HC + 2]
        eu = ej0 * u0 + ej1 * u1 + ej2 * u2
        ea = ej0 * e10 + ej1 * e11 + ej2 * e12
        eb = ej0 * e20 + ej1 * e21 + ej2 * e22
        qu = q0 * u0 + q1 * u1 + q2 * u2
        qa = q0 * e10 + q1 * e11 + q2 * e12
        qb = q0 * e20 + q1 * e21 + q2 * e22
        smin, smax, kst = mp[P_SMIN], mp[P_SMAX], mp[P_KSTOP]
        fstop = 0.0
        ustop = 0.0
        if s_b > smax:
            fstop = kst * (s_b - smax)
            ustop = 0.5 * kst * (s_b - smax) ** 2
        elif s_b < smin:
            fstop = kst * (s_b - smin)
            ustop = 0.5 * kst * (s_b - smin) ** 2
        ka, ca, kl, cl = mp[P_KA], mp[P_CA], mp[P_KL], mp[P_CL]
        s_dot = (kj * eu + cj * (qu - r_dot) - ka * s_b - fstop) / (cj + ca)
        d1_dot = (-kj * ea - cj * qa - kl * d1) / (cj + cl)
        d2_dot = (-kj * eb - cj * qb - kl * d2) / (cj + cl)
        hr = -r_dot - s_dot
        # head velocity relative to C
        vh0 = q0 + hr * u0 + d1_dot * e10 + d2_dot * e20
        vh1 = q1 + hr * u1 + d1_dot * e11 + d2_dot * e21
        vh2 = q2 + hr * u2 + d1_dot * e12 + d2_dot * e22
        fx = -kj * ej0 - cj * vh0
        fy = -kj * ej1 - cj * vh1
        fz = -kj * ej2 - cj * vh2
        W0 += fx
        W1 += fy
        W2 += fz
        W3 += rh1 * fz - rh2 * fy
        W4 += rh2 * fx - rh0 * fz
        W5 += rh0 * fy - rh1 * fx
        e2 = ej0 * ej0 + ej1 * ej1 + ej2 * ej2
        energy += 0.5 * kj * e2 + 0.5 * ka * s_b * s_b + ustop + 0.5 * kl * (d1 * d1 + d2 * d2)
        da[do + NXM + D_JOINT] += cj * (vh0 * vh0 + vh1 * vh1 + vh2 * vh2)
        da[do + NXM + D_BUFFER] += ca * s_dot * s_dot + cl * (d1_dot * d1_dot + d2_dot * d2_dot)
        # the motor's work in: it shortens the buffer's rest length against the buffer's force
        da[do + NXM + D_DRIVE] -= (ka * s_b + ca * s_dot + fstop) * r_dot
        # the closing jaws stiffen the joint and the aligning spring: work in dU/dlam lam_dot (>= 0)
        da[do + NXM + D_LATCH] += 0.5 * mp[P_KJ] * e2 * flam_dot
        # ---- aligning torsion spring-damper on the angle between u and a
        cx_ = ay * u2 - az * u1
        cy_ = az * u0 - ax * u2
        cz_ = ax * u1 - ay * u0
        sn = math.sqrt(cx_ * cx_ + cy_ * cy_ + cz_ * cz_)
        th, th_over_sn = axis_angle(sn, ax * u0 + ay * u1 + az * u2)
        kth = lam * mp[P_KTH]
        cth = lam * mp[P_CTH]
        f = kth * th_over_sn
        wu = wx * u0 + wy * u1 + wz * u2
        wp0, wp1, wp2 = wx - wu * u0, wy - wu * u1, wz - wu * u2
        m0 = -f * cx_ - cth * wp0
        m1 = -f * cy_ - cth * wp1
        m2 = -f * cz_ - cth * wp2
        W3 += m0
        W4 += m1
        W5 += m2
        energy += 0.5 * kth * th * th
        da[do + NXM + D_BEND] += cth * (wp0 * wp0 + wp1 * wp1 + wp2 * wp2)
        da[do + NXM + D_LATCH] += 0.5 * mp[P_KTH] * th * th * flam_dot
        da[do + X_S] = s_dot
        da[do + X_D1] = d1_dot
        da[do + X_D2] = d2_dot
        da[do + X_LAM] = lam_dot
        da[do + X_R] = r_dot
        if diag:
            ws[WS_DIAG + G_FJ] = math.sqrt(fx * fx + fy * fy + fz * fz)
            ws[WS_DIAG + G_LAT] = math.sqrt(d1 * d1 + d2 * d2)
            ws[WS_DIAG + G_MB] = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            ws[WS_DIAG + G_TH] = th
            ws[WS_DIAG + G_WP] = math.sqrt(wp0 * wp0 + wp1 * wp1 + wp2 * wp2)
            ws[WS_DIAG + G_PEN_TIP] = -1.0
            for k in range(NSEG):
                ws[WS_DIAG + G_SEG_D + k] = -1.0

    # ---- rod against the mouth rim (always)
    if diag:
        ws[WS_DIAG + G_ROD_D] = -1.0
        ws[WS_DIAG + G_PEN_ROD] = -1.0
    if rod_may_touch_rim(mp, b0, b1, b2, u0, u1, u2):
        t, pp0, pp1, pp2, cc0, cc1, cc2 = rod_rim_closest(mp, b0, b1, b2, u0, u1, u2)
        dx, dy, dz = pp0 - cc0, pp1 - cc1, pp2 - cc2
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if t > 0.0 and t < 1.0 and dist > 1e-12:
            delta = mp[P_RR] - dist
            if diag:
                ws[WS_DIAG + G_ROD_D] = delta
                ws[WS_DIAG + G_PEN_ROD] = delta
            if delta > 0.0:
                n0, n1, n2 = dx / dist, dy / dist, dz / dist
                hh = 0.5 * delta
                c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11 = contact_laws.point_contact_terms(
                    mp, P_LAW, delta, n0, n1, n2, cc0 - hh * n0, cc1 - hh * n1, cc2 - hh * n2,
                    px, py, pz, vx, vy, vz, wx, wy, wz, md[MD_V0 + NSEG],
                )
                W0 += c0
                W1 += c1
                W2 += c2
                W3 += c3
                W4 += c4
                W5 += c5
                energy += c8
                da[do + NXM + D_ROD_N] += c9
                da[do + NXM + D_ROD_T] += c10
                if diag:
                    ws[WS_DIAG + G_FROD] = c6 + c7
                    ws[WS_DIAG + G_ROD_DD] = c11
                    ws[WS_DIAG + G_ROD_T] = t

    if diag:
        # angle between the axes and the relative motion of the head (also before capture)
        if not latched:
            cx_ = ay * u2 - az * u1
            cy_ = az * u0 - ax * u2
            cz_ = ax * u1 - ay * u0
            sn = math.sqrt(cx_ * cx_ + cy_ * cy_ + cz_ * cz_)
            ws[WS_DIAG + G_TH] = axis_angle(sn, ax * u0 + ay * u1 + az * u2)[0]
        ws[WS_DIAG + G_VH] = math.sqrt(vh0 * vh0 + vh1 * vh1 + vh2 * vh2)
        ws[WS_DIAG + G_VAX] = vh0 * ax + vh1 * ay + vh2 * az
    return energy, W0, W1, W2, W3, W4, W5


@njit(cache=True, inline="always")
def _fail(mp, md, phase, code, t):
    md[MD_PHASE] = phase
    md[MD_T_FAIL] = t
    md[MD_END] = code
    return code if mp[P_ENDF] > 0.0 else END_NONE


@njit(cache=True, _nrt=False, fastmath=False)
def update(mp, md, aux, ws, t):
    """The phase logic after an accepted step at time t, from the diagnostics of that state
    (left in ws by :func:`wrench` with ``diag``); returns 0 or an END_* code."""
    # md is written only where a value changes: the loop compares md before and after (to
    # re-evaluate the state when it changed), and a load of md right after a store to it waits
    # for the store to leave the store buffer
    phase = int(md[MD_PHASE])
    # onset speeds of the Hunt-Crossley damping, per contact
    for k in range(NSEG + 1):
        dlt = ws[WS_DIAG + G_SEG_D + k] if k < NSEG else ws[WS_DIAG + G_ROD_D]
        ddt = ws[WS_DIAG + G_SEG_DD + k] if k < NSEG else ws[WS_DIAG + G_ROD_DD]
        if dlt > 0.0:
            if md[MD_V0 + k] <= 0.0:
                md[MD_V0 + k] = ddt if ddt > 1e-12 else 1e-12
        elif md[MD_V0 + k] != 0.0:
            md[MD_V0 + k] = 0.0
    if phase >= PHASE_BOUNCED_OFF:
        return END_NONE
    xi = ws[WS_DIAG + G_XI]
    rho = ws[WS_DIAG + G_RHO]
    touching = ws[WS_DIAG + G_PEN_TIP] > 0.0 or ws[WS_DIAG + G_PEN_ROD] > 0.0 or (xi >= -mp[P_PW] and xi <= 0.0)
    if phase == PHASE_FREE:
        if touching:
            md[MD_PHASE] = PHASE_CONTACT
            md[MD_CONTACT_EVER] = 1.0
            md[MD_T_CONTACT] = t
            phase = PHASE_CONTACT
    if phase == PHASE_CONTACT or phase == PHASE_FREE:
        if (xi >= 0.0 and rho <= mp[P_LTOL] and ws[WS_DIAG + G_VH] <= mp[P_LVMAX] and ws[WS_DIAG + G_PEN_TIP] <= 0.0):
            md[MD_LATCHED] = 1.0
            md[MD_PHASE] = PHASE_CAPTURED
            md[MD_T_CAPTURE] = t
            for i in range(3):
                md[MD_HC + i] = ws[WS_DIAG + G_HS + i]
            return END_NONE
        if md[MD_CONTACT_EVER] > 0.0 and xi < mp[P_XIM] - mp[P_RT] - mp[P_ESC] and ws[WS_DIAG + G_VAX] < 0.0:
            if rho <= mp[P_RM]:
                return _fail(mp, md, PHASE_BOUNCED_OFF, END_BOUNCED_OFF, t)
            return _fail(mp, md, PHASE_ESCAPED, END_ESCAPED, t)
        if md[MD_CONTACT_EVER] > 0.0 and mp[P_TMAX] > 0.0 and t - md[MD_T_CONTACT] > mp[P_TMAX]:
            return _fail(mp, md, PHASE_STALLED, END_NO_CAPTURE, t)
        return END_NONE
    # latched from here on
    s_b = aux[X_S]
    if s_b > mp[P_SMAX] or s_b < mp[P_SMIN]:
        return _fail(mp, md, PHASE_OUT_OF_STROKE, END_OUT_OF_STROKE, t)
    if phase == PHASE_CAPTURED:
        if aux[X_LAM] >= 1.0:
            md[MD_PHASE] = PHASE_CUSHIONING
            md[MD_T_CUSHION] = t
            phase = PHASE_CUSHIONING
        else:
            return END_NONE
    if mp[P_RET] > 0.0 and md[MD_RETDONE] == 0.0:
        if md[MD_RETRACTING] == 0.0:
            if t >= md[MD_T_CUSHION] + mp[P_RDEL]:
                md[MD_RETRACTING] = 1.0
                md[MD_T_RET0] = t
        elif aux[X_R] >= mp[P_RFIN]:
            md[MD_RETRACTING] = 0.0
            md[MD_RETDONE] = 1.0
            md[MD_T_RET1] = t
    if phase == PHASE_CUSHIONING:
        ready = mp[P_RET] == 0.0 or md[MD_RETDONE] > 0.0
        ok = (
            ready
            and ws[WS_DIAG + G_TH] <= mp[P_ATH]
            and ws[WS_DIAG + G_LAT] <= mp[P_ALAT]
            and ws[WS_DIAG + G_VH] <= mp[P_AV]
            and ws[WS_DIAG + G_WP] <= mp[P_AW]
        )
        if not ok:
            if md[MD_ALIGN_SINCE] != -1.0:
                md[MD_ALIGN_SINCE] = -1.0
        elif md[MD_ALIGN_SINCE] < 0.0:
            md[MD_ALIGN_SINCE] = t
        if ok and t - md[MD_ALIGN_SINCE] >= mp[P_AHOLD] - 1e-12:
            md[MD_PHASE] = PHASE_ALIGNED
            md[MD_T_ALIGNED] = t
            md[MD_END] = END_ALIGNED
            if mp[P_ENDA] > 0.0:
                return END_ALIGNED
    return END_NONE


#: The event functions (:func:`events`), slot by slot.
EVENT_NAMES = (
    "tip_flange", "tip_cone", "tip_bore", "tip_bottom", "rod_rim",
    "tip_flange_release", "tip_cone_release", "tip_bore_release", "tip_bottom_release", "rod_rim_release",
    "pawl_entry", "pawl_exit", "latch", "latch_closed", "stroke_max", "stroke_min",
    "retraction_start", "retraction_end",
)
EV_PAWL = 2 * (NSEG + 1)
EV_LATCH = EV_PAWL + 2
EV_CLOSED = EV_LATCH + 1
EV_STROKE = EV_CLOSED + 1
EV_RETRACT = EV_STROKE + 2
assert len(EVENT_NAMES) == EV_RETRACT + 2 <= NEV


@njit(cache=True, _nrt=False, fastmath=False)
def events(mp, md, aux, ws, t, g):
    """The event functions (:data:`EVENT_NAMES`) from the diagnostics of :func:`wrench` at time t.

    Each contact's penetration (its onset and end; -1 while the tip is outside a segment's region
    or latched) and its unclipped force (the non-adhesive release); the tip centre's axial
    coordinate against the pawl zone's ends; the capture condition's margin (the smallest of
    xi, the radial tolerance minus rho, the latch speed minus the head speed and minus the tip's
    penetration: capture when it turns positive); the latch closure lam - 1 (the latch closed,
    where lam stops rising); the stroke beyond its limits; the retraction's start time and its
    travel against the final one. Slots that do not apply in the current phase are 1.0.
    """
    for i in range(NEV):
        g[i] = 1.0
    phase = int(md[MD_PHASE])
    if phase >= PHASE_BOUNCED_OFF:
        return
    for k in range(NSEG + 1):
        dlt = ws[WS_DIAG + G_SEG_D + k] if k < NSEG else ws[WS_DIAG + G_ROD_D]
        ddt = ws[WS_DIAG + G_SEG_DD + k] if k < NSEG else ws[WS_DIAG + G_ROD_DD]
        g[k] = dlt
        g[NSEG + 1 + k] = contact_laws.release_function(mp, P_LAW, dlt, ddt, md[MD_V0 + k])
    if md[MD_LATCHED] == 0.0:
        xi = ws[WS_DIAG + G_XI]
        if mp[P_PW] > 0.0:
            g[EV_PAWL] = xi + mp[P_PW]
            g[EV_PAWL + 1] = -xi
        g[EV_LATCH] = min(
            min(xi, mp[P_LTOL] - ws[WS_DIAG + G_RHO]),
            min(mp[P_LVMAX] - ws[WS_DIAG + G_VH], -ws[WS_DIAG + G_PEN_TIP]),
        )
        return
    if phase == PHASE_CAPTURED:
        g[EV_CLOSED] = aux[X_LAM] - 1.0
    s_b = aux[X_S]
    g[EV_STROKE] = s_b - mp[P_SMAX]
    g[EV_STROKE + 1] = mp[P_SMIN] - s_b
    if mp[P_RET] > 0.0 and md[MD_RETDONE] == 0.0 and md[MD_T_CUSHION] >= 0.0:
        if md[MD_RETRACTING] == 0.0:
            g[EV_RETRACT] = t - (md[MD_T_CUSHION] + mp[P_RDEL])
        else:
            g[EV_RETRACT + 1] = aux[X_R] - mp[P_RFIN]


@njit(cache=True, _nrt=False, fastmath=False)
def telemetry(mp, md, aux, ws, out_tel):
    """The NTEL telemetry values (:data:`COLUMNS`, unused slots 0) from the diagnostics of an
    evaluation with ``diag``."""
    for i in range(NTEL):
        out_tel[i] = 0.0
    out_tel[0] = md[MD_PHASE]
    out_tel[1] = max(ws[WS_DIAG + G_PEN_TIP], 0.0)
    out_tel[2] = max(ws[WS_DIAG + G_PEN_ROD], 0.0)
    out_tel[3] = ws[WS_DIAG + G_FTIP_N]
    out_tel[4] = ws[WS_DIAG + G_FTIP_T]
    out_tel[5] = ws[WS_DIAG + G_FROD]
    out_tel[6] = ws[WS_DIAG + G_FPAWL]
    out_tel[7] = closure(min(max(aux[X_LAM], 0.0), 1.0))
    out_tel[8] = aux[X_S]
    out_tel[9] = aux[X_R]
    out_tel[10] = ws[WS_DIAG + G_LAT]
    out_tel[11] = ws[WS_DIAG + G_TH]
    out_tel[12] = ws[WS_DIAG + G_FJ]
    out_tel[13] = ws[WS_DIAG + G_XI]
    out_tel[14] = ws[WS_DIAG + G_RHO]
    out_tel[15] = ws[WS_DIAG + G_MB]
    out_tel[16] = ws[WS_DIAG + G_BS]
    out_tel[17] = ws[WS_DIAG + G_BS + 1]
    out_tel[18] = ws[WS_DIAG + G_BS + 2]
    out_tel[19] = ws[WS_DIAG + G_VH]


@njit(cache=True, inline="always")
def wrench(mp, md, aux, pose, ws, daux, diag):
    """The probe/cone's wrench on B (mechanism.interface): pose of B in G as tuples in;
    (U (J), F_B_G (3), M_B_G (3)) out; d aux/dt into daux; with ``diag`` the diagnostics
    :data:`DIAG` into ws. Inlined into its caller; the kernel itself (:func:`probe_cone_terms`)
    is compiled once."""
    p_GB_G, R_GB, v_GB_G, w_GB_G = pose
    q_on_B = mp[P_ON_B] > 0.0
    (px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz) = pose_of_q_in_c_tuples(
        q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G
    )
    for i in range(NAUX):
        daux[i] = 0.0
    # diag as a constant at each call: numba compiles one version for each, the unused branches
    # removed (the stage's version computes no diagnostics)
    if diag:
        u, f0, f1, f2, m0, m1, m2 = probe_cone_terms(
            mp, md, aux, px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz, ws, daux, 0, True
        )
    else:
        u, f0, f1, f2, m0, m1, m2 = probe_cone_terms(
            mp, md, aux, px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz, ws, daux, 0, False
        )
    o0, o1, o2, o3, o4, o5 = wrench_on_b_tuple(q_on_B, R_GB, px, py, pz, f0, f1, f2, m0, m1, m2)
    return u, (o0, o1, o2), (o3, o4, o5)


# ---- set-up (Python) ---------------------------------------------------------------------------


def build(spec: ProbeConeMechanism, p_AG_A, R_AG) -> Built:
    """The compiled constants of a probe/cone spec; ``p_AG_A``, ``R_AG`` locate G on A."""
    to_G, dir_G = frame_maps(p_AG_A, R_AG)
    c, p, la, bu, re, al = spec.cone, spec.probe, spec.latch, spec.buffer, spec.retraction, spec.alignment
    mp = np.zeros(NP)
    on_b = spec.probe_on == "passive"
    mp[P_ON_B] = 1.0 if on_b else 0.0
    a = unit_vector(c.axis, "mechanism.cone.axis")
    u = unit_vector(p.axis, "mechanism.probe.axis")
    if on_b:  # cone on A (-> G), probe on B
        S, a = to_G(c.socket), dir_G(a)
        b, u = np.asarray(p.base, float), u
    else:  # cone on B, probe on A (-> G)
        S = np.asarray(c.socket, float)
        b, u = to_G(p.base), dir_G(u)
    e1 = normal_to(a)
    v1 = normal_to(u)
    v2 = np.cross(u, v1)
    th = math.radians(c.half_angle_deg)
    rb = c.bore_radius
    hc = (c.mouth_radius - rb) / math.tan(th)  # axial length of the conical part
    xit = -c.bore_depth
    xim = xit - hc
    mp[PARAMS.span("socket")] = S
    mp[PARAMS.span("cone_axis")] = a
    mp[PARAMS.span("radial")] = e1
    mp[P_COS] = math.cos(th)
    mp[P_SIN] = math.sin(th)
    mp[P_RM] = c.mouth_radius
    mp[P_XIM] = xim
    mp[P_RF] = c.mouth_radius + c.flange_width
    mp[P_XIT] = xit
    mp[P_RB] = rb
    mp[P_XIB] = p.tip_radius + c.bottom_gap
    mp[P_LC] = hc / math.cos(th)
    mp[PARAMS.span("base")] = b
    mp[PARAMS.span("probe_axis")] = u
    mp[PARAMS.span("lateral_1")] = v1
    mp[PARAMS.span("lateral_2")] = v2
    mp[P_L] = p.length
    mp[P_RT] = p.tip_radius
    mp[P_RR] = p.rod_radius
    mp[P_LROD] = p.length - math.sqrt(p.tip_radius**2 - p.rod_radius**2)
    mp[P_PW] = la.pawl_width
    mp[P_PE] = la.pawl_energy
    mp[P_PC] = la.pawl_damping
    mp[P_LTOL] = la.radial_tolerance
    mp[P_LVMAX] = la.max_speed
    mp[P_LTAU] = la.closing_time
    mp[P_KJ] = la.joint_stiffness
    mp[P_CJ] = la.joint_damping
    mp[P_KA] = bu.axial_stiffness
    mp[P_CA] = bu.axial_damping
    mp[P_SMIN] = bu.stroke_min
    mp[P_SMAX] = bu.stroke_max
    mp[P_KSTOP] = bu.stop_stiffness
    mp[P_KL] = bu.lateral_stiffness
    mp[P_CL] = bu.lateral_damping
    mp[P_KTH] = bu.aligning_stiffness
    mp[P_CTH] = bu.aligning_damping
    mp[P_RET] = 1.0 if re.enabled else 0.0
    mp[P_VR] = re.speed
    mp[P_RFIN] = re.travel
    mp[P_RDEL] = re.delay
    mp[P_ATH] = al.angle_tolerance
    mp[P_ALAT] = al.lateral_tolerance
    mp[P_AV] = al.speed_tolerance
    mp[P_AW] = al.rate_tolerance
    mp[P_AHOLD] = al.hold_time
    mp[P_ENDF] = 1.0 if spec.end_on_failure else 0.0
    mp[P_ENDA] = 1.0 if spec.end_on_aligned else 0.0
    mp[P_ESC] = spec.escape_margin
    mp[P_TMAX] = spec.capture_timeout
    mp[PARAMS.span("law")] = contact_laws.law_block_of(spec.contact)
    md0 = np.zeros(ND)
    for i in MD_TIMES:
        md0[i] = -1.0
    info = {
        "xi_mouth": xim,
        "xi_throat": xit,
        "xi_bottom": mp[P_XIB],
        "cone_depth": -xim,
        "law_block": mp[PARAMS.span("law")].copy(),
    }
    mp.setflags(write=False)
    return Built(ProbeConeParams(mp), md0, np.zeros(NAUX), info)


def _terms_with_diagnostics(args):
    """:func:`probe_cone_terms` compiled for ``args`` followed by the constants ``do = 0`` and
    ``diag = True``: the version a loop's step compiles for its diagnostics (its last two
    arguments typed as those constants), so that the first-touch search shares it rather than
    compiling a third version for run-time values."""
    return _terms_entry(tuple(typeof(a) for a in args) + (types.literal(0), types.literal(True)))


@lru_cache(maxsize=None)
def _terms_entry(sig):
    """:func:`probe_cone_terms`'s entry point for ``sig``, compiled (or loaded) once."""
    probe_cone_terms.compile(sig)
    return probe_cone_terms.get_overload(sig)


def _touch_quantity(built: Built, p_GB_G, R_GB, entry=None) -> float:
    """Largest signed penetration (m) of any probe/cone contact at this pose, at rest (< 0: apart).

    The latch pawls count as a contact: the tip centre's axial distance into their zone.
    ``entry``: the kernel's entry point for these argument types (looked up here if None; the
    touch search passes the one of its first call, so it types its arguments once per search).
    """
    mp = built.params.p
    R = [float(v) for v in np.asarray(R_GB, float).ravel()]
    p = [float(v) for v in p_GB_G]
    if mp[P_ON_B] > 0.0:
        pose = p + R
    else:  # the probe on A: its pose relative to the cone on B
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
        px, py, pz = p
        pose = [-(r00 * px + r10 * py + r20 * pz), -(r01 * px + r11 * py + r21 * pz), -(r02 * px + r12 * py + r22 * pz),
                r00, r10, r20, r01, r11, r21, r02, r12, r22]
    ws = np.zeros(NWS_MECH)
    args = (mp, built.md0.copy(), built.aux0.copy(), *pose, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ws, np.zeros(NAUX))
    (entry or _terms_with_diagnostics(args))(*args, 0, True)
    pawl = ws[WS_DIAG + G_XI] + mp[P_PW]
    return max(ws[WS_DIAG + G_PEN_TIP], ws[WS_DIAG + G_PEN_ROD], pawl)


def touch(built: Built, relative, R_GB: np.ndarray, lateral) -> np.ndarray:
    """p_GB_G at the first touch for the relative initial conditions (docs/mechanism.md): the
    tip-sphere centre offset from the cone axis by ``relative.lateral_offset``, B advanced along
    the cone axis until some contact (tip, rod or latch pawls) begins, found by bisection on the
    kernel's own contact geometry. ``lateral(a_G, yz, path)`` gives the offset vector."""
    mp = built.params.p
    on_b = mp[P_ON_B] > 0.0
    S_C = mp[PARAMS.span("socket")]
    a_C = mp[PARAMS.span("cone_axis")]
    tip_Q = mp[PARAMS.span("base")] + mp[P_L] * mp[PARAMS.span("probe_axis")]
    a_G = a_C if on_b else R_GB @ a_C
    d_perp = lateral(a_G, relative.lateral_offset, "mechanism.cone.axis")

    def pose(xi):
        if on_b:  # tip = p + R tip_B = S + xi a + d
            return S_C + xi * a_G + d_perp - R_GB @ tip_Q
        S_G = tip_Q - xi * a_G - d_perp  # the tip is fixed in G, the cone moves with B
        return S_G - R_GB @ S_C

    step = 0.25 * mp[P_RT]
    xi = mp[P_XIM] - mp[P_RT] - 0.05
    ws = np.zeros(NWS_MECH)
    entry = _terms_with_diagnostics((mp, built.md0.copy(), built.aux0.copy(), *([0.0] * 18), ws, np.zeros(NAUX)))

    def quantity(xi):
        return _touch_quantity(built, pose(xi), R_GB, entry)

    if quantity(xi) > 0.0:
        raise ValueError("initial.relative: the probe already touches the cone in front of its mouth")
    xi_end = mp[P_XIB] + mp[P_RT]
    while True:
        if xi > xi_end:
            raise ValueError("initial.relative: the probe never touches the cone along the approach")
        if quantity(xi + step) > 0.0:
            break
        xi += step
    lo, hi = xi, xi + step
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if quantity(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return pose(lo)


TYPE = MechanismType(
    code=CODE,
    name="probe_cone",
    spec=ProbeConeMechanism,
    params=ProbeConeParams,
    build=build,
    wrench=wrench,
    update=update,
    telemetry=telemetry,
    events=events,
    event_names=EVENT_NAMES,
    dissipation=DISS_NAMES,
    drives=DRIVE_NAMES,
    columns=COLUMNS,
    phases=PHASE_NAMES,
    captured_phases=("captured", "cushioning_aligning", "aligned"),
    failure_phases=("bounced_off", "escaped", "out_of_stroke", "stalled"),
    phase_slot=MD_PHASE,
    event_slots={
        "contact": MD_T_CONTACT,
        "captured": MD_T_CAPTURE,
        "cushioning_aligning": MD_T_CUSHION,
        "retraction_start": MD_T_RET0,
        "retraction_end": MD_T_RET1,
        "aligned": MD_T_ALIGNED,
        "failed": MD_T_FAIL,
    },
    end_reasons=dict(END_NAMES),
    failures=END_FAILURES,
    touch=touch,
    extrema=("buffer_stroke",),
    doc="probe/cone with capture latch, cushioning buffer and retraction",
)
