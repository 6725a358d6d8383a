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

Capture (mech_update): the tip centre at ``xi >= 0`` within the radial tolerance, slower than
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
mech_update), pulling the craft together.

``aux``: [0] s  [1] d1  [2] d2  [3] lam  [4] r  (m, m, m, -, m);
dissipation slots NXM + (see DISS_NAMES).

Cost (bench/bench_mechanism.py): the kernel works on scalars (pose in, wrench out), computes
the diagnostics only for mech_update / mech_telemetry, and skips the contact geometry where a
cheap bound shows there is no contact (the tip in front of the mouth plane; the rod away from
the rim). A contact's penetration diagnostic is then <= 0 like any other non-contact's: only its
sign is used (its value carries no meaning).
"""

from __future__ import annotations

import math

from numba import njit

from sdhs.math.fp import FAST
from sdhs.mechanism import contact_laws as CL
from sdhs.mechanism.slots import (
    END_ALIGNED,
    END_BOUNCED_OFF,
    END_ESCAPED,
    END_NO_CAPTURE,
    END_NONE,
    END_OUT_OF_STROKE,
    NXM,
    WS_DIAG,
    WS_P,
    WS_R,
    WS_V,
    WS_W,
    WS_WQ,
)

# ---- mp layout ------------------------------------------------------------------------------
P_ON_B = 0  #: 1 if the probe is on B
P_S = 1  #: socket point S in C (3)
P_A = 4  #: cone axis a in C (3, unit, mouth -> socket)
P_E1 = 7  #: a unit vector normal to a in C (radial direction when the tip is on the axis)
P_COS = 10  #: cos(half-angle)
P_SIN = 11  #: sin(half-angle)
P_RM = 12  #: mouth radius R_m
P_XIM = 13  #: xi of the mouth plane (< 0)
P_RF = 14  #: flange outer radius R_f
P_XIT = 15  #: xi of the throat
P_RB = 16  #: bore radius r_b
P_XIB = 17  #: xi of the bottom face
P_LC = 18  #: length of the cone's generator (mouth rim -> throat)
P_B = 19  #: probe base b in Q (3)
P_U = 22  #: probe axis u in Q (3)
P_V1 = 25  #: lateral axis v1 in Q (3)
P_V2 = 28  #: lateral axis v2 = u x v1 in Q (3)
P_L = 31  #: base -> tip centre, extended (m)
P_RT = 32  #: tip radius
P_RR = 33  #: rod radius
P_LROD = 34  #: rod capsule length (to where the rod meets the tip sphere)
P_PW = 35  #: pawl zone width w_p
P_PE = 36  #: pawl energy barrier E_p (J)
P_PC = 37  #: pawl damping (N s/m)
P_LTOL = 38  #: latch radial tolerance (m)
P_LVMAX = 39  #: latch maximum relative speed of the tip (m/s)
P_LTAU = 40  #: latch closing time (s)
P_KJ = 41  #: joint stiffness (N/m)
P_CJ = 42  #: joint damping (N s/m)
P_KA = 43  #: axial buffer stiffness (N/m)
P_CA = 44  #: axial buffer damping (N s/m)
P_SMIN = 45  #: stroke of the extension stop (m, <= 0)
P_SMAX = 46  #: stroke of the compression stop (m, > 0)
P_KSTOP = 47  #: end-stop stiffness (N/m)
P_KL = 48  #: lateral buffer stiffness (N/m)
P_CL = 49  #: lateral buffer damping (N s/m)
P_KTH = 50  #: aligning torsion stiffness (N m/rad)
P_CTH = 51  #: aligning torsion damping (N m s/rad)
P_RET = 52  #: 1 if the retraction is enabled
P_VR = 53  #: retraction speed (m/s)
P_RFIN = 54  #: final retraction travel (m)
P_RDEL = 55  #: retraction start delay after the latch has closed (s)
P_ATH = 56  #: aligned: angle tolerance (rad)
P_ALAT = 57  #: aligned: lateral deflection tolerance (m)
P_AV = 58  #: aligned: head relative speed tolerance (m/s)
P_AW = 59  #: aligned: relative bending rate tolerance (rad/s)
P_AHOLD = 60  #: aligned: how long the tolerances must hold (s)
P_ENDF = 61  #: 1: failures end the run
P_ENDA = 62  #: 1: reaching "aligned" ends the run
P_ESC = 63  #: escape margin in front of the mouth (m)
P_TMAX = 64  #: capture timeout after the first contact (s, 0: none)
P_LAW = 65  #: contact law block (tip and rod)
NP = P_LAW + CL.NCL

# ---- md layout ------------------------------------------------------------------------------
MD_PHASE = 0
MD_LATCHED = 1
MD_RETRACTING = 2
MD_RETDONE = 3
MD_CONTACT_EVER = 4
MD_T_CONTACT = 5
MD_T_CAPTURE = 6
MD_T_CUSHION = 7
MD_T_RET0 = 8
MD_T_RET1 = 9
MD_T_ALIGNED = 10
MD_T_FAIL = 11
MD_ALIGN_SINCE = 12
MD_END = 13
MD_V0 = 14  #: [14:18] onset speeds of the tip contacts (flange, cone, bore, bottom), [18] rod
MD_HC = 19  #: [19:22] H - S at capture, in C: where the latch jaws hold the head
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

# ---- aux layout -----------------------------------------------------------------------------
X_S = 0
X_D1 = 1
X_D2 = 2
X_LAM = 3
X_R = 4

D_TIP_N = 0
D_TIP_T = 1
D_ROD_N = 2
D_ROD_T = 3
D_PAWL = 4
D_JOINT = 5
D_BUFFER = 6
D_BEND = 7
D_LATCH = 8
D_DRIVE = 9
DISS_NAMES = (
    "tip_normal", "tip_friction", "rod_normal", "rod_friction", "pawl_damper", "joint_damper",
    "buffer_dampers", "aligning_damper", "latch_closing", "retraction_drive",
)

# ---- diagnostics in ws[WS_DIAG + i] ---------------------------------------------------------
G_PEN_TIP = 0
G_PEN_ROD = 1
G_FTIP_N = 2
G_FTIP_T = 3
G_FROD = 4
G_FPAWL = 5
G_FJ = 6
G_MB = 7
G_XI = 8
G_RHO = 9
G_TH = 10
G_LAT = 11
G_VH = 12
G_WP = 13
G_VAX = 14
G_SEG_D = 15  #: [15:19] penetration per tip segment
G_ROD_D = 19
G_SEG_DD = 20  #: [20:24] penetration rate per tip segment
G_ROD_DD = 24
G_ROD_T = 25  #: rod contact parameter along the capsule (0..1), -1 if none
G_HS = 26  #: [26:29] H - S in C
G_BS = 29  #: [29:32] b - S in C (probe base relative to the socket)
NSEG = 4

TEL_NAMES = (
    "phase", "tip_penetration", "rod_penetration", "F_tip_normal", "F_tip_friction", "F_rod_normal",
    "F_pawl", "latch_closure", "buffer_stroke", "retraction", "lateral_deflection", "axis_angle",
    "F_joint", "tip_xi", "tip_rho", "M_aligning", "probe_base_x", "probe_base_y", "probe_base_z", "tip_speed",
)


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
    ax, ay, az = mp[P_A], mp[P_A + 1], mp[P_A + 2]
    xim = mp[P_XIM]
    rm = mp[P_RM]
    mx = mp[P_S] + xim * ax
    my = mp[P_S + 1] + xim * ay
    mz = mp[P_S + 2] + xim * az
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
    (the next term is below 6e-19 of the sum there, so the result is atan2's to rounding, about
    4x cheaper: the aligned probe's case at every RK stage); else from atan2.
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
    ax, ay, az = mp[P_A], mp[P_A + 1], mp[P_A + 2]
    lr = mp[P_LROD]
    reach = mp[P_RR] + BOUND_MARGIN
    lim = mp[P_RM] - reach
    # both ends relative to the mouth centre
    mx = b0 - mp[P_S] - mp[P_XIM] * ax
    my = b1 - mp[P_S + 1] - mp[P_XIM] * ay
    mz = b2 - mp[P_S + 2] - mp[P_XIM] * az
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
    ``da[do:do+NAUX]`` (as probe_cone_core does into out_daux). With ``diag`` it also writes the
    diagnostics ws[WS_DIAG + G_*]; without, they are not computed (mech_eval does not need them).
    ``do`` and ``diag`` are constants at each call, so numba compiles one version per call site
    with the unused branches removed. Compiled without reference counting (kernel.py says why).
    """
    W0 = 0.0
    W1 = 0.0
    W2 = 0.0
    W3 = 0.0
    W4 = 0.0
    W5 = 0.0
    if diag:
        for i in range(32):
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
    b0 = px + R0 * mp[P_B] + R1 * mp[P_B + 1] + R2 * mp[P_B + 2]
    b1 = py + R3 * mp[P_B] + R4 * mp[P_B + 1] + R5 * mp[P_B + 2]
    b2 = pz + R6 * mp[P_B] + R7 * mp[P_B + 1] + R8 * mp[P_B + 2]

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
    ax, ay, az = mp[P_A], mp[P_A + 1], mp[P_A + 2]
    hx, hy, hz = h0 - mp[P_S], h1 - mp[P_S + 1], h2 - mp[P_S + 2]
    xi = hx * ax + hy * ay + hz * az
    if diag:
        rdx, rdy, rdz = hx - xi * ax, hy - xi * ay, hz - xi * az
        ws[WS_DIAG + G_XI] = xi
        ws[WS_DIAG + G_RHO] = math.sqrt(rdx * rdx + rdy * rdy + rdz * rdz)
        ws[WS_DIAG + G_HS] = hx
        ws[WS_DIAG + G_HS + 1] = hy
        ws[WS_DIAG + G_HS + 2] = hz
        ws[WS_DIAG + G_BS] = b0 - mp[P_S]
        ws[WS_DIAG + G_BS + 1] = b1 - mp[P_S + 1]
        ws[WS_DIAG + G_BS + 2] = b2 - mp[P_S + 2]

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
                    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11 = CL.point_contact_terms(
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
        lam_dot = 1.0 / mp[P_LTAU] if aux[X_LAM] < 1.0 else 0.0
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
        da[do + NXM + D_DRIVE] += (ka * s_b + ca * s_dot + fstop) * r_dot
        # the closing jaws stiffen the joint and the aligning spring: -dU/dlam lam_dot (<= 0)
        da[do + NXM + D_LATCH] -= 0.5 * mp[P_KJ] * e2 * flam_dot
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
        da[do + NXM + D_LATCH] -= 0.5 * mp[P_KTH] * th * th * flam_dot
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
                c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11 = CL.point_contact_terms(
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


@njit(cache=True, _nrt=False)
def probe_cone_core(mp, md, aux, ws, out_daux):
    """Wrench on Q into ws[WS_WQ:+6] (in C, about Q's origin), d aux/dt; returns stored energy (J).

    Reads Q's pose and twist relative to C from ws (slots.py) and writes the diagnostics
    ws[WS_DIAG + G_*] that mech_update and mech_telemetry use (a contact's penetration
    diagnostic is <= 0 when it is not in contact; its value then carries no meaning).
    """
    u, f0, f1, f2, m0, m1, m2 = probe_cone_terms(
        mp, md, aux, ws[WS_P], ws[WS_P + 1], ws[WS_P + 2],
        ws[WS_R], ws[WS_R + 1], ws[WS_R + 2], ws[WS_R + 3], ws[WS_R + 4], ws[WS_R + 5],
        ws[WS_R + 6], ws[WS_R + 7], ws[WS_R + 8],
        ws[WS_V], ws[WS_V + 1], ws[WS_V + 2], ws[WS_W], ws[WS_W + 1], ws[WS_W + 2],
        ws, out_daux, 0, True,
    )
    ws[WS_WQ] = f0
    ws[WS_WQ + 1] = f1
    ws[WS_WQ + 2] = f2
    ws[WS_WQ + 3] = m0
    ws[WS_WQ + 4] = m1
    ws[WS_WQ + 5] = m2
    return u


@njit(cache=True, inline="always")
def _fail(mp, md, phase, code, t):
    md[MD_PHASE] = phase
    md[MD_T_FAIL] = t
    md[MD_END] = code
    return code if mp[P_ENDF] > 0.0 else END_NONE


@njit(cache=True, inline="always")
def probe_cone_update(mp, md, aux, ws, t):
    """Phase logic after an accepted step at time t (ws holds probe_cone_core's diagnostics)."""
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


@njit(cache=True, inline="always")
def probe_cone_telemetry(mp, md, aux, ws, out_tel):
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
