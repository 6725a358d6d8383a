"""The dynamics calculation unit (DCU): the measured wrench in, the virtual bodies advanced, the
platform location q out. Pure compiled kernels on (Model, Data); one :func:`dcu_tick` per tick.

Per tick: before the trigger the virtual bodies follow the trajectory planner (the plate's pose
and twist of this tick, so the trigger at first touch is bumpless); the first sensor sample with
|F| >= ``hil.trigger_force`` starts the DCU; from then on the sample (after force correction, if
chosen) is moved to both centroids, the dynamics advance one step (:func:`dcu_step`) and the
location q of eq. 14 and the plate's twist go to the SCU. The energy observer's power is
:func:`loop_power`, its integration :func:`observe`; with ``hil.passivity: controller`` the
time-domain passivity controller (:func:`passivity_control`) adds, in each tick, the damping
that removes the energy the observer has seen the loop create. docs/hil.md has the loop and the
controller's equations; the realtime DCU process is :mod:`sdhs.distributed.dcu`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sdhs.dynamics import bodies
from sdhs.dynamics.integrators import step
from sdhs.dynamics.outputs import location_q, plate_twist
from sdhs.dynamics.state import NBODY, XA_Q, XA_V, XB_P, XB_Q, XB_V, XB_W
from sdhs.dynamics.two_body import (
    W_PGB,
    W_RGB,
    W_VGB,
    W_WGB,
    Measured,
    relative_kinematics,
    rhs,
    sensor_to_body,
)
from sdhs.math.rotations import R_to_quat, cardan_yzx_to_R, quat_mul
from sdhs.model.model import (
    COMP_FORCE_CORRECTION,
    DST_ACTIVE,
    DST_ALPHA_PC,
    DST_ALPHA_PC_MAX,
    DST_E_PC,
    DST_F_PC,
    DST_IN_CONTACT,
    DST_P_PC,
    DST_PC_LIMITED,
    DST_PC_TICKS,
    DST_T_TRIGGER,
    HP_COMP,
    HP_KCORR,
    HP_LIMITS,
    HP_PASSIVITY,
    HP_QAG,
    HP_TRIGGER,
    PASSIVITY_CONTROLLER,
    PASSIVITY_OFF,
    RUNAWAY_KEYS,
)


@njit(cache=True, _nrt=False, fastmath=False)
def dcu_start(m, d, q, tw):
    """Bumpless start: the DCU's bodies put where the plate is (location q (6,), twist (6,)),
    zero total momentum.

    A at N's origin, not rotating, q_NA = identity; B relative to it from the plate pose
    (R_GB = R_GP, p_GB_G = p_GP_G - R_GB p_BP_B) and twist. Writes d.x (exact layout).
    """
    bp = m.body
    x = d.x
    for i in range(NBODY):
        x[i] = 0.0
    R_GB = d.wm[0]
    cardan_yzx_to_R(q[3], q[4], q[5], R_GB)
    p = bodies.P_BP_B
    # p_GB_G, v_GB_G (w x r term), w_GB_G
    rx = R_GB[0, 0] * bp[p] + R_GB[0, 1] * bp[p + 1] + R_GB[0, 2] * bp[p + 2]
    ry = R_GB[1, 0] * bp[p] + R_GB[1, 1] * bp[p + 1] + R_GB[1, 2] * bp[p + 2]
    rz = R_GB[2, 0] * bp[p] + R_GB[2, 1] * bp[p + 1] + R_GB[2, 2] * bp[p + 2]
    wx, wy, wz = tw[3], tw[4], tw[5]
    pab0 = q[0] - rx + bp[bodies.P_AG_G]
    pab1 = q[1] - ry + bp[bodies.P_AG_G + 1]
    pab2 = q[2] - rz + bp[bodies.P_AG_G + 2]
    v0 = tw[0] - (wy * rz - wz * ry)
    v1 = tw[1] - (wz * rx - wx * rz)
    v2 = tw[2] - (wx * ry - wy * rx)
    # N = A's axes at the start (q_NA = 1): vectors in G -> N with R_NG = R_AG
    ra = bodies.R_AG
    mA, mB = bp[bodies.M_A], bp[bodies.M_B]
    fB = mA / (mA + mB)
    fA = -mB / (mA + mB)
    for i in range(3):
        pN = bp[ra + 3 * i] * pab0 + bp[ra + 3 * i + 1] * pab1 + bp[ra + 3 * i + 2] * pab2
        vN = bp[ra + 3 * i] * v0 + bp[ra + 3 * i + 1] * v1 + bp[ra + 3 * i + 2] * v2
        x[XB_P + i] = pN
        x[XA_V + i] = fA * vN
        x[XB_V + i] = fB * vN
    x[XA_Q] = 1.0
    # q_NB = q_NA q_AG q_GB = q_AG q_GB
    q_GB = d.out[0:4]
    R_to_quat(R_GB, q_GB)
    quat_mul(m.hil[HP_QAG : HP_QAG + 4], q_GB, x[XB_Q : XB_Q + 4])
    # w_NB_B = R_BG w_GB_G
    for i in range(3):
        x[XB_W + i] = R_GB[0, i] * wx + R_GB[1, i] * wy + R_GB[2, i] * wz


@njit(cache=True, _nrt=False, fastmath=False)
def dcu_step(m, d, w_S, out_q):
    """The DCU's step: the wrench ``w_S`` (6,) = (F_S_S, M_S_S) that the mechanism exerts on B,
    measured at the sensor origin S in S (N, N m), held over the step, moved to both centroids
    (F_A = -F_B; M_A = -M_B - p_AB x F_B); d.x advanced by m.dt; ``out_q`` (6,) = the platform
    location q = (p_GP_G (m), Phi (rad)) after the step (eq. 14); the state's kinematics are left
    in d.ws/d.wm. Allocation-free. Returns False if the state became non-finite (the caller goes
    to a safe state)."""
    src = Measured(w_S)
    rhs(m.dynamics, m.body, src, d.x, d.md, d.kbuf[0], d.mws)
    finite = step(m.dynamics, m.integrator, m.dt, m.body, src, d.x, d.md, d.kbuf, d.xt, d.mws)
    relative_kinematics(m.dynamics, m.body, d.x, d.ws, d.wm)
    location_q(m.dynamics, m.body, d.ws, d.wm, d.x, out_q)
    return finite


@njit(cache=True, _nrt=False, fastmath=False)
def force_correction(m, d, w_meas, out_w):
    """out_w = w_meas + the wrench of -K (pose_dcu - pose_actual), moved to S (in S).

    d.ws/d.wm hold the DCU's relative kinematics; the pose error is that of the plate (the DCU's
    against the actual pose d.rig_p, d.rig_R); K = ``hil.compensation.stiffness``.
    """
    bp = m.body
    ws = d.ws
    rig_p = d.rig_p
    rig_R = d.rig_R
    g = W_RGB
    p = bodies.P_BP_B
    # translational error of the plate (G) and rotational error (small angle, G)
    dp0 = ws[W_PGB] + (ws[g + 0] * bp[p] + ws[g + 1] * bp[p + 1] + ws[g + 2] * bp[p + 2]) - rig_p[0]
    dp1 = ws[W_PGB + 1] + (ws[g + 3] * bp[p] + ws[g + 4] * bp[p + 1] + ws[g + 5] * bp[p + 2]) - rig_p[1]
    dp2 = ws[W_PGB + 2] + (ws[g + 6] * bp[p] + ws[g + 7] * bp[p + 1] + ws[g + 8] * bp[p + 2]) - rig_p[2]
    # R_err = R_GB_dcu R_GP_act^T ~ I + [th]x
    e = d.out
    for i in range(3):
        for j in range(3):
            e[3 * i + j] = ws[g + 3 * i] * rig_R[j, 0] + ws[g + 3 * i + 1] * rig_R[j, 1] + ws[g + 3 * i + 2] * rig_R[j, 2]
    th0 = 0.5 * (e[7] - e[5])
    th1 = 0.5 * (e[2] - e[6])
    th2 = 0.5 * (e[3] - e[1])
    hp = m.hil
    k = HP_KCORR
    Fx, Fy, Fz = -hp[k] * dp0, -hp[k + 1] * dp1, -hp[k + 2] * dp2
    Mx, My, Mz = -hp[k + 3] * th0, -hp[k + 4] * th1, -hp[k + 5] * th2
    # to S: force in S = R_SB R_BG F; moment about S: the correction acts at the plate centre P
    # (a pure stiffness of the plate pose), so M_S = R_SB R_BG (M + (p_P - p_S) x F)
    px = bp[bodies.P_BP_B] - bp[bodies.P_BS_B]
    py = bp[bodies.P_BP_B + 1] - bp[bodies.P_BS_B + 1]
    pz = bp[bodies.P_BP_B + 2] - bp[bodies.P_BS_B + 2]
    fb0 = ws[g + 0] * Fx + ws[g + 3] * Fy + ws[g + 6] * Fz
    fb1 = ws[g + 1] * Fx + ws[g + 4] * Fy + ws[g + 7] * Fz
    fb2 = ws[g + 2] * Fx + ws[g + 5] * Fy + ws[g + 8] * Fz
    mb0 = ws[g + 0] * Mx + ws[g + 3] * My + ws[g + 6] * Mz + (py * fb2 - pz * fb1)
    mb1 = ws[g + 1] * Mx + ws[g + 4] * My + ws[g + 7] * Mz + (pz * fb0 - px * fb2)
    mb2 = ws[g + 2] * Mx + ws[g + 5] * My + ws[g + 8] * Mz + (px * fb1 - py * fb0)
    rs = bodies.R_BS
    for i in range(3):
        out_w[i] = w_meas[i] + bp[rs + i] * fb0 + bp[rs + 3 + i] * fb1 + bp[rs + 6 + i] * fb2
        out_w[3 + i] = w_meas[3 + i] + bp[rs + i] * mb0 + bp[rs + 3 + i] * mb1 + bp[rs + 6 + i] * mb2


@njit(cache=True, _nrt=False, fastmath=False)
def passivity_control(m, d, f_meas):
    """The time-domain passivity controller (Ryu, Kwon and Hannaford 2004), series form at the
    port to the virtual bodies: if the loop has created energy (``d.e_loop[0]`` = E > 0, the
    observer's sum through t_k), a damper alpha at the sensor origin S, F_pc = -alpha v_S (v_S:
    S's velocity relative to G in the DCU, from d.x), dissipates it in this tick:
    alpha = E / (dt |v_S|^2), bounded by |F_pc| = alpha |v_S| <= ``f_meas`` = |F_meas| (N). The
    removed energy alpha |v_S|^2 dt (= E unless bounded) is taken from d.e_loop and added to
    E_pc; F_pc (in S, no moment about S) is added to d.w_used. This tick's alpha, power
    -alpha |v_S|^2 and F_pc, the running maximum and the counts are in d.dst (DCU_STATE).
    Nothing changes while E <= 0, before contact (F_meas = 0) or at rest (v_S = 0)."""
    dst = d.dst
    dst[DST_ALPHA_PC] = 0.0
    dst[DST_P_PC] = 0.0
    for i in range(3):
        dst[DST_F_PC + i] = 0.0
    e = d.e_loop[0]
    if not (e > 0.0 and f_meas > 0.0):
        return
    relative_kinematics(m.dynamics, m.body, d.x, d.ws, d.wm)
    bp = m.body
    ws = d.ws
    g = W_RGB
    p = bodies.P_BS_B
    # r = R_GB p_BS_B; v_S = v_GB_G + w_GB_G x r (G)
    rx = ws[g + 0] * bp[p] + ws[g + 1] * bp[p + 1] + ws[g + 2] * bp[p + 2]
    ry = ws[g + 3] * bp[p] + ws[g + 4] * bp[p + 1] + ws[g + 5] * bp[p + 2]
    rz = ws[g + 6] * bp[p] + ws[g + 7] * bp[p + 1] + ws[g + 8] * bp[p + 2]
    wx, wy, wz = ws[W_WGB], ws[W_WGB + 1], ws[W_WGB + 2]
    vx = ws[W_VGB] + (wy * rz - wz * ry)
    vy = ws[W_VGB + 1] + (wz * rx - wx * rz)
    vz = ws[W_VGB + 2] + (wx * ry - wy * rx)
    v2 = vx * vx + vy * vy + vz * vz
    if not v2 > 0.0:
        return
    dt = m.dt
    alpha = e / (dt * v2)
    removed = e
    alpha_max = f_meas / math.sqrt(v2)
    if alpha > alpha_max:
        alpha = alpha_max
        removed = alpha * v2 * dt
        dst[DST_PC_LIMITED] += 1.0
    # F_pc in G -> B (R_BG = R_GB^T) -> S (R_SB = R_BS^T)
    Fx, Fy, Fz = -alpha * vx, -alpha * vy, -alpha * vz
    fb0 = ws[g + 0] * Fx + ws[g + 3] * Fy + ws[g + 6] * Fz
    fb1 = ws[g + 1] * Fx + ws[g + 4] * Fy + ws[g + 7] * Fz
    fb2 = ws[g + 2] * Fx + ws[g + 5] * Fy + ws[g + 8] * Fz
    rs = bodies.R_BS
    for i in range(3):
        fs = bp[rs + i] * fb0 + bp[rs + 3 + i] * fb1 + bp[rs + 6 + i] * fb2
        dst[DST_F_PC + i] = fs
        d.w_used[i] += fs
    d.e_loop[0] = e - removed
    dst[DST_E_PC] += removed
    dst[DST_ALPHA_PC] = alpha
    dst[DST_P_PC] = -alpha * v2
    if alpha > dst[DST_ALPHA_PC_MAX]:
        dst[DST_ALPHA_PC_MAX] = alpha
    dst[DST_PC_TICKS] += 1.0


@njit(cache=True, _nrt=False, fastmath=False)
def dcu_tick(m, d, k, t):
    """One DCU tick k at time t (s): d.w_meas (6,) the sensor sample in; d.q, d.twist (6,) the
    location and the plate twist out; d.w_used (6,) the wrench applied (after force correction);
    d.dst the trigger state (and the passivity controller's, which adds its force to d.w_used and
    takes the energy it removes from d.e_loop). Before the trigger the bodies follow the planner
    (m.plan_q[k], m.plan_twist[k], the last entry past its end). Returns True if the DCU is active."""
    dst = d.dst
    w_meas = d.w_meas
    hp = m.hil
    kp = k if k < m.plan_q.shape[0] else m.plan_q.shape[0] - 1
    f = math.sqrt(w_meas[0] ** 2 + w_meas[1] ** 2 + w_meas[2] ** 2)
    in_contact = f >= hp[HP_TRIGGER]
    dst[DST_IN_CONTACT] = 1.0 if in_contact else 0.0
    if dst[DST_ACTIVE] == 0.0:
        dcu_start(m, d, m.plan_q[kp], m.plan_twist[kp])
        if in_contact:
            dst[DST_ACTIVE] = 1.0
            dst[DST_T_TRIGGER] = t
        else:
            for i in range(6):
                d.q[i] = m.plan_q[kp, i]
                d.twist[i] = m.plan_twist[kp, i]
                d.w_used[i] = w_meas[i]
            return False
    if hp[HP_COMP] == COMP_FORCE_CORRECTION and in_contact:
        relative_kinematics(m.dynamics, m.body, d.x, d.ws, d.wm)
        force_correction(m, d, w_meas, d.w_used)
    else:
        for i in range(6):
            d.w_used[i] = w_meas[i]
    if hp[HP_PASSIVITY] == PASSIVITY_CONTROLLER:
        passivity_control(m, d, f)
    dcu_step(m, d, d.w_used, d.q)
    plate_twist(m.body, d.ws, d.twist)
    return True


@njit(cache=True, _nrt=False, fastmath=False)
def loop_power(m, d, rel):
    """The power the wrench the DCU applied (d.w_used, at the sensor in S; without the passivity
    controller's force, whose power is booked where it acts) delivers through the loop's error:
    moved to B, times the virtual minus the actual relative twist of B (d.ws: the DCU's
    kinematics after its step; ``rel`` (12,): the rig's relative state, v_GB_G at [3:6], w_GB_G
    at [6:9]). The energy observer ``E_loop`` integrates it (docs/hil.md)."""
    ws = d.ws
    g = W_RGB
    R = (ws[g], ws[g + 1], ws[g + 2], ws[g + 3], ws[g + 4], ws[g + 5], ws[g + 6], ws[g + 7], ws[g + 8])
    w = d.w_used
    if d.dst[DST_ALPHA_PC] > 0.0:
        fp = DST_F_PC
        dst = d.dst
        F, M = sensor_to_body(m.body, R, (w[0] - dst[fp], w[1] - dst[fp + 1], w[2] - dst[fp + 2], w[3], w[4], w[5]))
    else:
        F, M = sensor_to_body(m.body, R, w)
    dp = 0.0
    for i in range(3):
        dp += F[i] * (ws[W_VGB + i] - rel[3 + i]) + M[i] * (ws[W_WGB + i] - rel[6 + i])
    return dp


@njit(cache=True, _nrt=False, fastmath=False)
def observe(m, d, rel):
    """The energy observer's step at the end of a tick: d.e_loop[0] += :func:`loop_power` * dt
    (``rel`` as there); nothing with ``hil.passivity: off``."""
    if m.hil[HP_PASSIVITY] != PASSIVITY_OFF:
        d.e_loop[0] += loop_power(m, d, rel) * m.dt


#: the runaway limits' words and units (RUNAWAY_KEYS order)
RUNAWAY_WORDS = (("compression", "N"), ("tension", "N"), ("shear", "N"), ("bending", "N m"), ("torsion", "N m"),
                 ("E_loop", "J"))


@njit(cache=True, _nrt=False, fastmath=False)
def runaway_load(w_S, e_loop, i):
    """Value i (RUNAWAY_KEYS order) of the measured wrench ``w_S`` (6,) = (F_S_S, M_S_S) at S in S
    and the loop's energy ``e_loop`` (J): compression -F_x, tension F_x (each >= 0), shear
    |F_y, F_z|, bending |M_y, M_z|, torsion |M_x|, E_loop (sdhs.campaign.outcome.interface_loads)."""
    if i == 0:
        return -w_S[0] if w_S[0] < 0.0 else 0.0
    if i == 1:
        return w_S[0] if w_S[0] > 0.0 else 0.0
    if i == 2:
        return math.sqrt(w_S[1] * w_S[1] + w_S[2] * w_S[2])
    if i == 3:
        return math.sqrt(w_S[4] * w_S[4] + w_S[5] * w_S[5])
    if i == 4:
        return abs(w_S[3])
    return e_loop


@njit(cache=True, _nrt=False, fastmath=False)
def runaway_check(m, w_S, e_loop):
    """0, or 1 + the index (RUNAWAY_KEYS order) of the first of the Model's runaway limits
    (m.hil[HP_LIMITS:], inf = off) that the measured wrench ``w_S`` (6,) or the loop's energy
    ``e_loop`` (J) exceeds. A non-finite value is no runaway (the sensor check's fault)."""
    for i in range(6):
        if runaway_load(w_S, e_loop, i) > m.hil[HP_LIMITS + i]:
            return i + 1
    return 0


def describe_runaway(m, code: int, w_S, e_loop: float) -> dict:
    """What :func:`runaway_check`'s ``code`` (> 0) found, in words and numbers: {limit (the scenario
    key), value, bound, unit, reason ("compression 812 N > hil.limits.compression_N 800 N")}."""
    i = int(code) - 1
    word, unit = RUNAWAY_WORDS[i]
    value = float(runaway_load(np.ascontiguousarray(w_S, dtype=np.float64), float(e_loop), i))
    bound = float(m.hil[HP_LIMITS + i])
    key = f"hil.limits.{RUNAWAY_KEYS[i]}"
    return {"limit": key, "value": value, "bound": bound, "unit": unit,
            "reason": f"runaway: {word} {value:.4g} {unit} > {key} {bound:.4g} {unit}"}
