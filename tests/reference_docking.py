"""Plain NumPy/SciPy reference of the paper scenario's model: the exact two-body Newton-Euler
dynamics with the probe/cone docking mechanism between the bodies (obviously correct, slow).

Written from docs/dynamics.md and docs/mechanism.md, with 3-vectors, 3x3 matrices and scipy's
Rotation; it calls no sdhs kernel. From a built Model it reads only the parameter arrays (body,
mech.p) through the index constants of their layouts. Configuration: the paper preset's, the
probe on B and the cone on A (so the cone's geometry is stored in G), either contact law with
friction, pawls, latch, joint, buffer with end stops, aligning torsion and retraction.

Used by tests/test_reference_docking.py to check the compiled kernels (two_body.evaluate_kernel,
mechanism.dispatch.update, outputs.record_row), and by bench/bench_paper.py as the right-hand side, event
update and telemetry that someone integrating this model with scipy would write.

State ``y`` (state.NX,): the EXACT body layout of sdhs.dynamics.state (p_NA_N, v_NA_N, q_NA,
w_NA_A, p_NB_N, v_NB_N, q_NB, w_NB_B; quaternions scalar first), then aux: [0] buffer stroke s,
[1] d1, [2] d2 (lateral deflections), [3] latch progress lam, [4] retraction travel r (m, m, m,
-, m), then from aux[NXM] on the energy (J) each element has taken out (probe_cone.DISS_NAMES).
``md`` (ND,): the discrete state (probe_cone.MD_*), changed only by :func:`update`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sdhs.dynamics import bodies as BD
from sdhs.dynamics import state
from sdhs.mechanism import contact_laws as CL
from sdhs.mechanism import probe_cone as PC
from sdhs.mechanism.slots import (
    D_DRIVES,
    END_ALIGNED,
    END_BOUNCED_OFF,
    END_ESCAPED,
    END_NO_CAPTURE,
    END_NONE,
    END_OUT_OF_STROKE,
    NAUX,
    NXM,
)

A_P, A_V, A_Q, A_W = (slice(o, o + n) for o, n in ((state.XA_P, 3), (state.XA_V, 3), (state.XA_Q, 4), (state.XA_W, 3)))
B_P, B_V, B_Q, B_W = (slice(o, o + n) for o, n in ((state.XB_P, 3), (state.XB_V, 3), (state.XB_Q, 4), (state.XB_W, 3)))
AUX = slice(state.AUX, state.AUX + NAUX)

NCONTACT = PC.NSEG + 1  #: the tip against the four wall segments (flange, cone, bore, bottom), the rod against the rim


def _xyz(name):
    return [f"{name}_{c}" for c in "xyz"]


#: the base telemetry columns of :func:`base_row`, in order (docs/telemetry.md)
BASE_COLUMNS = (
    ["t"]
    + _xyz("p_NA_N") + _xyz("v_NA_N") + [f"q_NA_{c}" for c in "wxyz"] + _xyz("w_NA_A")
    + _xyz("p_NB_N") + _xyz("v_NB_N") + [f"q_NB_{c}" for c in "wxyz"] + _xyz("w_NB_B")
    + _xyz("p_AB_G") + _xyz("v_AB_G") + ["phi_alpha", "phi_beta", "phi_gamma"] + _xyz("w_AB_B")
    + _xyz("p_GP_G") + _xyz("F_B_G") + _xyz("M_B_G") + _xyz("F_S_S") + _xyz("M_S_S")
    + ["E_kin", "E_stored", "E_diss", "E_total"] + _xyz("P_N") + _xyz("L_N")
)  # fmt: skip


def _vec(a, i, n=3):
    return np.array(a[i : i + n], dtype=float)


def _mat(a, i):
    return np.array(a[i : i + 9], dtype=float).reshape(3, 3)


def _unit(v):
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class DockingRef:
    """The constants of the model, named (SI units). Vectors of the cone are in G, of the probe in B."""

    # bodies
    m_A: float
    m_B: float
    J_A: np.ndarray  #: (3, 3) about A's centroid, in A
    J_B: np.ndarray  #: (3, 3) about B's centroid, in B
    p_AG_A: np.ndarray
    R_AG: np.ndarray
    p_BP_B: np.ndarray
    p_BS_B: np.ndarray
    R_BS: np.ndarray
    # cone (in G): socket S, axis a (mouth -> socket), e1 normal to a; meridian polyline (xi, rho)
    S_G: np.ndarray
    a_G: np.ndarray
    e1_G: np.ndarray
    R_m: float  #: mouth radius
    xi_m: float  #: the mouth plane's xi
    walls: np.ndarray  #: (5, 2) vertices flange edge, mouth rim, throat, bore/bottom corner, bottom centre
    # probe (in B)
    b_B: np.ndarray
    u_B: np.ndarray
    v1_B: np.ndarray
    v2_B: np.ndarray
    length: float  #: base -> tip centre at full extension
    r_tip: float
    r_rod: float
    rod_length: float  #: base -> where the rod meets the tip sphere
    # contact law (tip and rod): Kelvin-Voigt (k delta + c delta') or Hunt-Crossley (k delta^n (1 + a/v0 delta'))
    hunt_crossley: bool
    k: float
    n: float
    c: float
    a_hc: float
    v_floor: float
    mu: float
    eps: float
    # latch
    pawl_width: float
    pawl_energy: float
    pawl_damping: float
    latch_tolerance: float
    latch_max_speed: float
    closing_time: float
    k_joint: float
    c_joint: float
    # buffer
    k_axial: float
    c_axial: float
    stroke_min: float
    stroke_max: float
    k_stop: float
    k_lateral: float
    c_lateral: float
    k_align: float
    c_align: float
    # retraction
    retraction: bool
    v_retract: float
    r_final: float
    retract_delay: float
    # aligned state
    tol_angle: float
    tol_lateral: float
    tol_speed: float
    tol_rate: float
    hold_time: float
    # ends
    end_on_failure: bool
    end_on_aligned: bool
    escape_margin: float
    capture_timeout: float

    @classmethod
    def of(cls, m, mp=None) -> "DockingRef":
        """From a built Model (``sdhs.build_model``); ``mp`` replaces its mechanism constants (``m.mech.p``)."""
        return cls.from_arrays(m.body, m.mech.p if mp is None else mp)

    @classmethod
    def from_arrays(cls, bp, mp) -> "DockingRef":
        if mp[PC.P_ON_B] <= 0.0:
            raise ValueError("the reference models the probe on B only")
        theta = math.atan2(mp[PC.P_SIN], mp[PC.P_COS])  # cone half-angle
        R_m, r_b, xi_t = mp[PC.P_RM], mp[PC.P_RB], mp[PC.P_XIT]
        xi_m = xi_t - (R_m - r_b) / math.tan(theta)
        xi_b = mp[PC.P_XIB]
        walls = np.array([(xi_m, mp[PC.P_RF]), (xi_m, R_m), (xi_t, r_b), (xi_b, r_b), (xi_b, 0.0)])
        law = PC.P_LAW
        r_t, r_r = mp[PC.P_RT], mp[PC.P_RR]
        return cls(
            m_A=bp[BD.M_A], m_B=bp[BD.M_B], J_A=_mat(bp, BD.J_A), J_B=_mat(bp, BD.J_B),
            p_AG_A=_vec(bp, BD.P_AG_A), R_AG=_mat(bp, BD.R_AG), p_BP_B=_vec(bp, BD.P_BP_B),
            p_BS_B=_vec(bp, BD.P_BS_B), R_BS=_mat(bp, BD.R_BS),
            S_G=_vec(mp, PC.P_SOCKET), a_G=_unit(_vec(mp, PC.P_AXIS)), e1_G=_vec(mp, PC.P_E1), R_m=R_m, xi_m=xi_m,
            walls=walls,
            b_B=_vec(mp, PC.P_BASE), u_B=_vec(mp, PC.P_U), v1_B=_vec(mp, PC.P_V1), v2_B=_vec(mp, PC.P_V2),
            length=mp[PC.P_L], r_tip=r_t, r_rod=r_r, rod_length=mp[PC.P_L] - math.sqrt(r_t * r_t - r_r * r_r),
            hunt_crossley=mp[law + CL.CL_LAW] == CL.LAW_HUNT_CROSSLEY, k=mp[law + CL.CL_K], n=mp[law + CL.CL_N],
            c=mp[law + CL.CL_C], a_hc=mp[law + CL.CL_A], v_floor=mp[law + CL.CL_VFLOOR],
            mu=mp[law + CL.CL_MU], eps=mp[law + CL.CL_EPS],
            pawl_width=mp[PC.P_PW], pawl_energy=mp[PC.P_PE], pawl_damping=mp[PC.P_PC],
            latch_tolerance=mp[PC.P_LTOL], latch_max_speed=mp[PC.P_LVMAX], closing_time=mp[PC.P_LTAU],
            k_joint=mp[PC.P_KJ], c_joint=mp[PC.P_CJ],
            k_axial=mp[PC.P_KA], c_axial=mp[PC.P_CA], stroke_min=mp[PC.P_SMIN], stroke_max=mp[PC.P_SMAX],
            k_stop=mp[PC.P_KSTOP], k_lateral=mp[PC.P_KL], c_lateral=mp[PC.P_CL],
            k_align=mp[PC.P_KTH], c_align=mp[PC.P_CTH],
            retraction=mp[PC.P_RET] > 0.0, v_retract=mp[PC.P_VR], r_final=mp[PC.P_RFIN], retract_delay=mp[PC.P_RDEL],
            tol_angle=mp[PC.P_ATH], tol_lateral=mp[PC.P_ALAT], tol_speed=mp[PC.P_AV], tol_rate=mp[PC.P_AW],
            hold_time=mp[PC.P_AHOLD],
            end_on_failure=mp[PC.P_ENDF] > 0.0, end_on_aligned=mp[PC.P_ENDA] > 0.0,
            escape_margin=mp[PC.P_ESC], capture_timeout=mp[PC.P_TMAX],
        )  # fmt: skip


# ---- rigid-body kinematics -------------------------------------------------------------------


def _rot(q) -> Rotation:
    return Rotation.from_quat(q, scalar_first=True)  # normalises q


def quat_rate(q, w):
    """dq/dt = 1/2 q (x) (0, w) (Hamilton product, scalar first), w in the rotated frame."""
    return 0.5 * np.concatenate([[-(q[1:] @ w)], q[0] * w + np.cross(q[1:], w)])


def kinematics(y, ref: DockingRef) -> dict:
    """B relative to A from the inertial states (docs/dynamics.md): p_AB_G, v_AB_G (its rate seen in
    G), R_GB, w_GB_G, p_GB_G (B's centroid from G's origin), and the rotations R_NA, R_NB, R_NG."""
    R_NA, R_NB = _rot(y[A_Q]).as_matrix(), _rot(y[B_Q]).as_matrix()
    R_NG = R_NA @ ref.R_AG
    R_GB = R_NG.T @ R_NB
    w_NA_G = ref.R_AG.T @ y[A_W]  # G is fixed to A
    p_AB_G = R_NG.T @ (y[B_P] - y[A_P])
    # d/dt (R_GN p_AB_N) = R_GN v_AB_N - w_NG_G x (R_GN p_AB_N)
    v_AB_G = R_NG.T @ (y[B_V] - y[A_V]) - np.cross(w_NA_G, p_AB_G)
    w_GB_G = R_GB @ y[B_W] - w_NA_G
    p_GB_G = p_AB_G - ref.R_AG.T @ ref.p_AG_A
    return dict(R_NA=R_NA, R_NB=R_NB, R_NG=R_NG, R_GB=R_GB, p_AB_G=p_AB_G, v_AB_G=v_AB_G, w_GB_G=w_GB_G, p_GB_G=p_GB_G)


# ---- contact law -----------------------------------------------------------------------------


def normal_force(ref, delta, delta_dot, v0):
    """(F_n, U, P): the never-adhesive normal force, its spring's energy and the dissipated power."""
    if ref.hunt_crossley:
        f_spring = ref.k * delta**ref.n
        U = f_spring * delta / (ref.n + 1.0)
        v_ref = max(v0 if v0 > 0.0 else delta_dot, ref.v_floor)  # the onset speed, recorded by update
        f = f_spring * (1.0 + ref.a_hc / v_ref * delta_dot)
    else:
        f_spring = ref.k * delta
        U = 0.5 * ref.k * delta * delta
        f = f_spring + ref.c * delta_dot
    F_n = max(f, 0.0)
    return F_n, U, (F_n - f_spring) * delta_dot


def point_contact(ref, delta, n, c, pose, v0):
    """One contact pushing B along the unit normal n (in G) at the point c (in G).

    Returns (F, U, P_normal, P_friction, delta_dot, F_n, |F_t|), F the force on B (normal and
    regularised Coulomb friction on the slip of B's material point at c relative to A)."""
    p, _, v, w = pose
    v_c = v + np.cross(w, c - p)
    v_n = v_c @ n
    F_n, U, P_n = normal_force(ref, delta, -v_n, v0)
    v_t = v_c - v_n * n
    F_t, P_t = np.zeros(3), 0.0
    if ref.mu > 0.0 and F_n > 0.0:
        g = ref.mu * F_n / math.sqrt(v_t @ v_t + ref.eps**2)
        F_t, P_t = -g * v_t, g * (v_t @ v_t)
    return F_n * n + F_t, U, P_n, P_t, -v_n, F_n, np.linalg.norm(F_t)


# ---- cone geometry ---------------------------------------------------------------------------


def wall_distance(ref, k, X):
    """(d, n) of the tip centre X = (xi, rho) from wall segment k of the meridian polyline, or None
    if X is outside the segment's region or more than a tip radius behind it.

    Segment k runs from vertex k to k + 1; its free-side normal is its direction turned by -90 deg
    (the solid lies outside the polyline). The flange, the cone and the bore own their first vertex
    (the flange's outer edge, the mouth rim, the throat: convex edges), whose region lies before
    the segment's start and past the previous segment's end (the flange's edge: before the flange
    and on its free side); there d is the distance to the vertex. The bore/bottom corner is
    concave: both walls push.
    """
    V0, V1 = ref.walls[k], ref.walls[k + 1]
    t = V1 - V0
    length = np.linalg.norm(t)
    t = t / length
    n = np.array([t[1], -t[0]])
    e = X - V0
    tau = (e @ t) / length
    if 0.0 <= tau <= 1.0:
        d = e @ n
    elif k < 3 and tau < 0.0:
        if k == 0:
            in_front = e @ n > 0.0  # the flange's outer edge: on the free side of the flange
        else:
            P0, P1 = ref.walls[k - 1], ref.walls[k]
            in_front = (X - P0) @ (P1 - P0) / ((P1 - P0) @ (P1 - P0)) > 1.0  # past the previous segment
        d = np.linalg.norm(e)
        if not in_front or d == 0.0:
            return None
        n = e / d
    else:
        return None
    if d < -ref.r_tip:
        return None
    return d, n


def rod_rim_closest(ref, b, u):
    """Closest points of the rod's axis b + t L_rod u (t in [0, 1]) and the mouth rim circle, by
    alternating projections (9 rounds from the rod's crossing of the mouth plane), as the model
    defines them (docs/mechanism.md). Returns (t, P on the axis, C on the rim), all in G."""
    a = ref.a_G
    M = ref.S_G + ref.xi_m * a  # centre of the mouth
    d = ref.rod_length * u
    t = ((M - b) @ a) / (d @ a) if abs(d @ a) > 1e-12 else 0.5
    t = min(max(t, 0.0), 1.0)
    P = C = None
    for _ in range(9):
        P = b + t * d
        q = (P - M) - ((P - M) @ a) * a
        q_n = np.linalg.norm(q)
        C = M + ref.R_m * (q / q_n if q_n >= 1e-12 else ref.e1_G)
        t = min(max(((C - b) @ d) / (d @ d), 0.0), 1.0)
    return t, P, C


def closure(lam):
    """The jaws' grip f(lam) = 10 lam^3 - 15 lam^4 + 6 lam^5 and its derivative."""
    return 10 * lam**3 - 15 * lam**4 + 6 * lam**5, 30 * lam**2 * (1 - lam) ** 2


# ---- the mechanism ---------------------------------------------------------------------------


def probe_cone(ref, pose, aux, md):
    """The probe/cone mechanism at B's pose (p_GB_G, R_GB, v_GB_G, w_GB_G) relative to G.

    Returns (U, F_B_G, M_B_G, daux, diag): the stored energy (J), the wrench on B (in G, moment
    about B's centroid), d aux/dt (NAUX,) and the diagnostics :func:`update` needs.
    """
    p, R, v, w = pose
    a = ref.a_G
    u, e1, e2 = R @ ref.u_B, R @ ref.v1_B, R @ ref.v2_B
    b = p + R @ ref.b_B
    s, d1, d2, lam, r = aux[PC.X_S], aux[PC.X_D1], aux[PC.X_D2], aux[PC.X_LAM], aux[PC.X_R]
    r_dot = ref.v_retract if md[PC.MD_RETRACTING] > 0.0 else 0.0
    H = b + (ref.length - r - s) * u + d1 * e1 + d2 * e2  # head (tip-sphere) centre
    v_H0 = v + np.cross(w, H - p)  # velocity of B's material point at H, relative to A
    h = H - ref.S_G
    xi = h @ a
    rho_v = h - xi * a
    rho = np.linalg.norm(rho_v)

    F, M, U = np.zeros(3), np.zeros(3), 0.0
    daux = np.zeros(NAUX)
    diss = daux[NXM:]
    pen = np.full(NCONTACT, -np.inf)  # penetration of each contact (-inf: no contact geometry)
    pen_rate = np.zeros(NCONTACT)

    def push(f, at):
        nonlocal F, M
        F = F + f
        M = M + np.cross(at - p, f)

    latched = md[PC.MD_LATCHED] > 0.0
    diag = {}
    if not latched:
        # tip sphere against the walls: a 2-D distance in the meridian plane through H
        r_hat = rho_v / rho if rho > 1e-12 else ref.e1_G
        for k in range(PC.NSEG):
            hit = wall_distance(ref, k, np.array([xi, rho]))
            if hit is None:
                continue
            d, n2 = hit
            pen[k] = delta = ref.r_tip - d
            if delta > 0.0:
                n = n2[0] * a + n2[1] * r_hat
                c = H - (ref.r_tip - 0.5 * delta) * n  # the middle of the overlap
                f, Uk, Pn, Pt, pen_rate[k], *_ = point_contact(ref, delta, n, c, pose, md[PC.MD_V0 + k])
                push(f, c)
                U += Uk
                diss[PC.D_TIP_N] += Pn
                diss[PC.D_TIP_T] += Pt
        # latch pawls: U = E_p sin^2(pi (xi + w_p) / w_p) on -w_p <= xi <= 0, and a damper on xi'
        wp = ref.pawl_width
        if wp > 0.0 and -wp <= xi <= 0.0:
            ph = math.pi * (xi + wp) / wp
            xi_dot = v_H0 @ a
            U += ref.pawl_energy * math.sin(ph) ** 2
            push((-ref.pawl_energy * math.pi / wp * math.sin(2 * ph) - ref.pawl_damping * xi_dot) * a, H)
            diss[PC.D_PAWL] += ref.pawl_damping * xi_dot**2
        v_H = v_H0
        diag.update(theta=math.atan2(np.linalg.norm(np.cross(a, u)), a @ u))
    else:
        lc = min(max(lam, 0.0), 1.0)
        f_lam, df = closure(lc)
        lam_dot = 1.0 / ref.closing_time if md[PC.MD_T_CUSHION] < 0.0 else 0.0  # rises until the latch is recorded closed
        f_dot = df * lam_dot
        # joint (stiffness f k_j, damping f c_j) holding H at S + hc, in series with the buffer
        k_j, c_j = f_lam * ref.k_joint, f_lam * ref.c_joint
        e_j = h - md[PC.MD_HC : PC.MD_HC + 3]
        if s > ref.stroke_max:
            F_stop, U_stop = ref.k_stop * (s - ref.stroke_max), 0.5 * ref.k_stop * (s - ref.stroke_max) ** 2
        elif s < ref.stroke_min:
            F_stop, U_stop = ref.k_stop * (s - ref.stroke_min), 0.5 * ref.k_stop * (s - ref.stroke_min) ** 2
        else:
            F_stop, U_stop = 0.0, 0.0
        # the massless head's balance along u and across it, with H' = v_H0 - (r' + s') u + d1' e1 + d2' e2:
        # the joint's force on the head, -k_j e_j - c_j H', against the buffer's,
        # (k_a s + c_a s' + F_stop) u - (k_l d + c_l d')
        s_dot = (k_j * (e_j @ u) + c_j * (v_H0 @ u - r_dot) - ref.k_axial * s - F_stop) / (c_j + ref.c_axial)
        d_dot = np.array([
            (-k_j * (e_j @ e) - c_j * (v_H0 @ e) - ref.k_lateral * dk) / (c_j + ref.c_lateral)
            for e, dk in ((e1, d1), (e2, d2))
        ])  # fmt: skip
        v_H = v_H0 - (r_dot + s_dot) * u + d_dot[0] * e1 + d_dot[1] * e2
        F_j = -k_j * e_j - c_j * v_H
        push(F_j, H)
        U += 0.5 * k_j * (e_j @ e_j) + 0.5 * ref.k_axial * s * s + U_stop + 0.5 * ref.k_lateral * (d1 * d1 + d2 * d2)
        diss[PC.D_JOINT] += c_j * (v_H @ v_H)
        diss[PC.D_BUFFER] += ref.c_axial * s_dot**2 + ref.c_lateral * (d_dot @ d_dot)
        diss[PC.D_DRIVE] -= (ref.k_axial * s + ref.c_axial * s_dot + F_stop) * r_dot  # the motor's work in
        # aligning torsion spring-damper on the angle between u and a: -f k_th theta n - f c_th w_perp
        axu = np.cross(a, u)
        theta = math.atan2(np.linalg.norm(axu), a @ u)
        n_th = axu / np.linalg.norm(axu) if np.linalg.norm(axu) > 1e-15 else axu
        w_perp = w - (w @ u) * u
        M_al = -f_lam * ref.k_align * theta * n_th - f_lam * ref.c_align * w_perp
        M = M + M_al
        U += 0.5 * f_lam * ref.k_align * theta**2
        diss[PC.D_BEND] += f_lam * ref.c_align * (w_perp @ w_perp)
        # the closing jaws stiffen both springs: their work in dU/df df/dt (>= 0)
        diss[PC.D_LATCH] += 0.5 * (ref.k_joint * (e_j @ e_j) + ref.k_align * theta**2) * f_dot
        daux[PC.X_S], daux[PC.X_D1], daux[PC.X_D2], daux[PC.X_LAM], daux[PC.X_R] = s_dot, *d_dot, lam_dot, r_dot
        diag.update(theta=theta, lateral=math.hypot(d1, d2), w_perp=np.linalg.norm(w_perp), F_joint=F_j, M_align=M_al)

    # rod (capsule axis b -> b + L_rod u) against the mouth rim, counted strictly inside the capsule
    t_rod, P, C = rod_rim_closest(ref, b, u)
    dist = np.linalg.norm(P - C)
    if 0.0 < t_rod < 1.0 and dist > 1e-12:
        pen[PC.NSEG] = delta = ref.r_rod - dist
        if delta > 0.0:
            n = (P - C) / dist
            c = C - 0.5 * delta * n
            f, Uk, Pn, Pt, pen_rate[PC.NSEG], *_ = point_contact(ref, delta, n, c, pose, md[PC.MD_V0 + PC.NSEG])
            push(f, c)
            U += Uk
            diss[PC.D_ROD_N] += Pn
            diss[PC.D_ROD_T] += Pt

    diag.update(
        xi=xi, rho=rho, h=h, head=H, probe_base=b - ref.S_G, v_head=v_H,
        pen=pen, pen_rate=pen_rate, pen_tip=pen[: PC.NSEG].max(), pen_rod=pen[PC.NSEG],
    )
    return U, F, M, daux, diag


# ---- the model -------------------------------------------------------------------------------


def rhs(y, md, ref: DockingRef):
    """(dy/dt (NX,), stored energy (J), diagnostics) of the exact two-body model with the mechanism.

    Each body X: m_X dv_NX_N = F_X_N, dq_NX = 1/2 q_NX (x) (0, w_NX_X),
    J_X dw_NX_X = M_X_X - w_NX_X x J_X w_NX_X; the mechanism's wrench on B (F_B, M_B about B's
    centroid) acts on A as F_A = -F_B, M_A = -M_B - p_AB x F_B.
    """
    kin = kinematics(y, ref)
    pose = (kin["p_GB_G"], kin["R_GB"], kin["v_AB_G"], kin["w_GB_G"])
    U, F_B_G, M_B_G, daux, diag = probe_cone(ref, pose, y[AUX], md)
    R_NA, R_NB, R_NG = kin["R_NA"], kin["R_NB"], kin["R_NG"]
    F_B_N, M_B_N = R_NG @ F_B_G, R_NG @ M_B_G
    M_A_N = -M_B_N - np.cross(y[B_P] - y[A_P], F_B_N)
    M_A_A, M_B_B = R_NA.T @ M_A_N, R_NB.T @ M_B_N
    w_A, w_B = y[A_W], y[B_W]
    dy = np.zeros(state.NX)
    dy[A_P], dy[B_P] = y[A_V], y[B_V]
    dy[A_V], dy[B_V] = -F_B_N / ref.m_A, F_B_N / ref.m_B
    dy[A_Q], dy[B_Q] = quat_rate(y[A_Q], w_A), quat_rate(y[B_Q], w_B)
    dy[A_W] = np.linalg.solve(ref.J_A, M_A_A - np.cross(w_A, ref.J_A @ w_A))
    dy[B_W] = np.linalg.solve(ref.J_B, M_B_B - np.cross(w_B, ref.J_B @ w_B))
    dy[AUX] = daux
    diag.update(kin, F_B_G=F_B_G, M_B_G=M_B_G)
    return dy, U, diag


def _fail(ref, md, phase, code, t):
    md[PC.MD_PHASE], md[PC.MD_T_FAIL], md[PC.MD_END] = phase, t, code
    return code if ref.end_on_failure else END_NONE


def update(y, md, t, ref: DockingRef, diag=None) -> int:
    """The mechanism's discrete events at the accepted state y at time t (docs/mechanism.md, "Phases
    and end codes"): changes md in place, returns 0 or an END_* code. ``diag``: :func:`rhs`'s
    diagnostics of (y, md), if already computed."""
    if diag is None:
        diag = rhs(y, md, ref)[2]
    aux = y[AUX]
    # each contact's onset speed (Hunt-Crossley damping), kept while it lasts
    for k in range(NCONTACT):
        i = PC.MD_V0 + k
        if diag["pen"][k] > 0.0:
            if md[i] <= 0.0:
                md[i] = max(diag["pen_rate"][k], 1e-12)
        else:
            md[i] = 0.0
    phase = int(md[PC.MD_PHASE])
    if phase >= PC.PHASE_BOUNCED_OFF:
        return END_NONE
    xi, rho = diag["xi"], diag["rho"]
    v_head = np.linalg.norm(diag["v_head"])
    if phase == PC.PHASE_FREE:
        if diag["pen_tip"] > 0.0 or diag["pen_rod"] > 0.0 or -ref.pawl_width <= xi <= 0.0:
            md[PC.MD_PHASE], md[PC.MD_CONTACT_EVER], md[PC.MD_T_CONTACT] = PC.PHASE_CONTACT, 1.0, t
            phase = PC.PHASE_CONTACT
    if phase in (PC.PHASE_FREE, PC.PHASE_CONTACT):
        # capture: past the pawls, near the axis, slow, touching no wall
        if xi >= 0.0 and rho <= ref.latch_tolerance and v_head <= ref.latch_max_speed and diag["pen_tip"] <= 0.0:
            md[PC.MD_LATCHED], md[PC.MD_PHASE], md[PC.MD_T_CAPTURE] = 1.0, PC.PHASE_CAPTURED, t
            md[PC.MD_HC : PC.MD_HC + 3] = diag["h"]
            return END_NONE
        contact_ever = md[PC.MD_CONTACT_EVER] > 0.0
        if contact_ever and xi < ref.xi_m - ref.r_tip - ref.escape_margin and diag["v_head"] @ ref.a_G < 0.0:
            if rho <= ref.R_m:
                return _fail(ref, md, PC.PHASE_BOUNCED_OFF, END_BOUNCED_OFF, t)
            return _fail(ref, md, PC.PHASE_ESCAPED, END_ESCAPED, t)
        if contact_ever and ref.capture_timeout > 0.0 and t - md[PC.MD_T_CONTACT] > ref.capture_timeout:
            return _fail(ref, md, PC.PHASE_STALLED, END_NO_CAPTURE, t)
        return END_NONE
    # latched
    if not ref.stroke_min <= aux[PC.X_S] <= ref.stroke_max:
        return _fail(ref, md, PC.PHASE_OUT_OF_STROKE, END_OUT_OF_STROKE, t)
    if phase == PC.PHASE_CAPTURED:
        if aux[PC.X_LAM] < 1.0:
            return END_NONE
        md[PC.MD_PHASE], md[PC.MD_T_CUSHION] = PC.PHASE_CUSHIONING, t
        phase = PC.PHASE_CUSHIONING
    if ref.retraction and md[PC.MD_RETDONE] == 0.0:
        if md[PC.MD_RETRACTING] == 0.0:
            if t >= md[PC.MD_T_CUSHION] + ref.retract_delay:
                md[PC.MD_RETRACTING], md[PC.MD_T_RET0] = 1.0, t
        elif aux[PC.X_R] >= ref.r_final:
            md[PC.MD_RETRACTING], md[PC.MD_RETDONE], md[PC.MD_T_RET1] = 0.0, 1.0, t
    if phase == PC.PHASE_CUSHIONING:
        ok = (
            (not ref.retraction or md[PC.MD_RETDONE] > 0.0)
            and diag["theta"] <= ref.tol_angle
            and diag["lateral"] <= ref.tol_lateral
            and v_head <= ref.tol_speed
            and diag["w_perp"] <= ref.tol_rate
        )
        if not ok:
            md[PC.MD_ALIGN_SINCE] = -1.0
        elif md[PC.MD_ALIGN_SINCE] < 0.0:
            md[PC.MD_ALIGN_SINCE] = t
        if ok and t - md[PC.MD_ALIGN_SINCE] >= ref.hold_time - 1e-12:
            md[PC.MD_PHASE], md[PC.MD_T_ALIGNED], md[PC.MD_END] = PC.PHASE_ALIGNED, t, END_ALIGNED
            if ref.end_on_aligned:
                return END_ALIGNED
    return END_NONE


def base_row(y, md, t, ref: DockingRef, evaluated=None) -> np.ndarray:
    """The base telemetry row (len(BASE_COLUMNS),) of the state y at time t. ``evaluated``:
    :func:`rhs`'s result for (y, md), if already computed."""
    _, U, g = rhs(y, md, ref) if evaluated is None else evaluated
    R_GB, R_NA, R_NB = g["R_GB"], g["R_NA"], g["R_NB"]
    # Cardan angles of R_GB = Ry(beta) Rz(gamma) Rx(alpha): scipy's intrinsic 'YZX' (beta, gamma, alpha)
    rot_GB = (_rot(y[A_Q]) * Rotation.from_matrix(ref.R_AG)).inv() * _rot(y[B_Q])
    beta, gamma, alpha = rot_GB.as_euler("YZX")
    w_AB_B = y[B_W] - R_NB.T @ R_NA @ y[A_W]  # the paper's eq. 12
    p_GP_G = R_GB @ ref.p_BP_B + g["p_GB_G"]  # eq. 14
    F_B_B, M_B_B = R_GB.T @ g["F_B_G"], R_GB.T @ g["M_B_G"]
    F_S_S = ref.R_BS.T @ F_B_B
    M_S_S = ref.R_BS.T @ (M_B_B - np.cross(ref.p_BS_B, F_B_B))  # the moment about the sensor origin
    m_A, m_B, J_A, J_B = ref.m_A, ref.m_B, ref.J_A, ref.J_B
    E_kin = 0.5 * (m_A * y[A_V] @ y[A_V] + y[A_W] @ J_A @ y[A_W] + m_B * y[B_V] @ y[B_V] + y[B_W] @ J_B @ y[B_W])
    E_diss = y[state.AUX + NXM : state.AUX + NXM + D_DRIVES].sum()
    W_in = y[state.AUX + NXM + D_DRIVES : state.AUX + NAUX].sum()
    P_N = m_A * y[A_V] + m_B * y[B_V]
    L_N = (m_A * np.cross(y[A_P], y[A_V]) + R_NA @ J_A @ y[A_W]
           + m_B * np.cross(y[B_P], y[B_V]) + R_NB @ J_B @ y[B_W])  # fmt: skip
    return np.concatenate([
        [t], y[: state.NBODY], g["p_AB_G"], g["v_AB_G"], [alpha, beta, gamma], w_AB_B, p_GP_G,
        g["F_B_G"], g["M_B_G"], F_S_S, M_S_S, [E_kin, U, E_diss, E_kin + U + E_diss - W_in], P_N, L_N,
    ])  # fmt: skip
