"""The three units' per-tick kernels: DCU, SCU and the docking simulator ("rig").

One tick of each, in the loop's order (docs/hil.md)::

    measured wrench (sensor sample of the last tick)
      -> dcu_tick: trigger at first touch (bumpless, from the planner's pose), wrench at both
         centroids -> dynamics -> location q and the plate twist
      -> scu_tick: (prediction compensation) q -> pose -> IK -> limiter -> leg commands and rates
      -> rig_tick: platform (servo model or ideal) -> actual legs -> FK -> actual pose and twist
         -> mechanism on the actual pose -> wrench at the sensor -> sensor model -> next sample

The in-process HIL loop (:mod:`sdhs.loops.hil`) calls them in sequence inside compiled code;
the distributed units call one each per tick. All are numba-compiled and allocation-free.

Arrays:

* ``hp`` (NHP) HIL constants (HP_*), built by :func:`sdhs.loops.hil.build_hil`
* ``dst`` (NDST) DCU discrete state (DST_*): triggered flag, trigger time, last twist
* ``rig`` (NRIG) rig state (RIG_*): actual legs and their rates, actual twist, true wrench
* ``rig_p`` (3,), ``rig_R`` (3, 3): the actual plate pose (FK's warm start)
"""

from __future__ import annotations

import math

from numba import njit

from sdhs.dynamics import layout as L
from sdhs.dynamics.dcu import dcu_step
from sdhs.dynamics.outputs import location_q
from sdhs.dynamics.two_body import W_F, W_PGB, W_RGB, W_VGB, W_WGB, relative_kinematics, sensor_to_body_wrench, wrench_to_sensor
from sdhs.math.rotations import R_to_cardan_yzx, R_to_quat, cardan_yzx_to_R, quat_mul
from sdhs.mechanism.kernel import NAUX, NDISS, NTEL, NXM, mech_eval, mech_telemetry, mech_update
from sdhs.platform.kinematics import fk_solve, leg_jacobian, solve6
from sdhs.platform.leg_commands import location_to_leg_commands
from sdhs.platform.servo import SS_V, servo_step
from sdhs.sensor.ft_sensor import sensor_step

# ---- hp layout
HP_IDEAL = 0  #: 1: ideal platform (legs follow the commands after HP_DELAY steps)
HP_DELAY = 1  #: ideal platform's transport delay (steps)
HP_TRIGGER = 2  #: trigger force (N)
HP_COMP = 3  #: compensation method (COMP_*)
HP_HORIZON = 4  #: prediction horizon (s)
HP_KCORR = 5  #: [5:11] force-correction stiffness (N/m x3, N m/rad x3)
HP_DT = 11
HP_QAG = 12  #: [12:16] q_AG (for the bumpless start of the DCU)
NHP = 16

COMP_NONE = 0
COMP_PREDICTION = 1
COMP_FORCE_CORRECTION = 2
COMPENSATIONS = {"none": COMP_NONE, "prediction": COMP_PREDICTION, "force_correction": COMP_FORCE_CORRECTION}

# ---- dst layout
DST_ACTIVE = 0  #: 1 once the DCU has been triggered
DST_T_TRIGGER = 1
DST_TW_PREV = 2  #: [2:8] last tick's plate twist (for the prediction's acceleration)
DST_IN_CONTACT = 8
NDST = 9

# ---- rig layout
RIG_LEGS = 0  #: [0:6] actual legs (m)
RIG_LEGDOT = 6  #: [6:12] actual leg rates (m/s)
RIG_TWIST = 12  #: [12:18] actual plate twist (v_P_G, w_GP_G)
RIG_W_S = 18  #: [18:24] true wrench at the sensor, in S (F_S_S, M_S_S)
RIG_W_G = 24  #: [24:30] true wrench on B, in G, moment about B's centroid
RIG_STORED = 30  #: mechanism's stored energy (J)
RIG_FK = 31  #: FK status of the last tick
RIG_SERVO = 32  #: servo flags of the last tick
RIG_SENSOR = 33  #: sensor flags of the last tick
RIG_END = 34  #: mechanism end code of the last tick
RIG_DELAY_HEAD = 35  #: ring head of the ideal platform's delay line
RIG_RING = 36  #: [36 : 36 + 12 * (NRING)] delay line of (legs, rates)
NRING = 64
NRIG = RIG_RING + 12 * NRING

# ---- rig scratch (rws, length NRWS): platform kernels and aux RK4
RWS_PWS = 0  #: [0:160] platform scratch (kinematics NWS)
RWS_J = 160  #: [160:196] Jacobian (6, 6) as flat
RWS_M = 196  #: [196:238] solve6 scratch (6, 7)
RWS_L = 238  #: [238:244] lengths
RWS_INFO = 244  #: [244:247] FK info
RWS_K = 248  #: [248 : 248 + 5 NAUX] aux RK4 stages and the stage state
RWS_REL = RWS_K + 5 * NAUX  #: [+0:3] p_GB_G, [3:6] v_GB_G, [6:9] w_GB_G, [9:12] r_BP_G
NRWS = RWS_REL + 16


@njit(cache=True)
def plate_to_relative(bp, p_GP_G, R_GP, tw, out):
    """B's relative pose from the plate's (R_GB = R_GP): out[0:3] p_GB_G, [3:6] v_GB_G, [6:9] w_GB_G, [9:12] R_GB p_BP_B."""
    for i in range(3):
        out[9 + i] = R_GP[i, 0] * bp[L.P_BP_B] + R_GP[i, 1] * bp[L.P_BP_B + 1] + R_GP[i, 2] * bp[L.P_BP_B + 2]
        out[i] = p_GP_G[i] - out[9 + i]
        out[6 + i] = tw[3 + i]
    wx, wy, wz = tw[3], tw[4], tw[5]
    rx, ry, rz = out[9], out[10], out[11]
    out[3] = tw[0] - (wy * rz - wz * ry)
    out[4] = tw[1] - (wz * rx - wx * rz)
    out[5] = tw[2] - (wx * ry - wy * rx)


@njit(cache=True)
def plate_twist(bp, ws, out_tw):
    """The plate's twist (v_P_G, w_GP_G) from the relative kinematics in ws (after relative_kinematics)."""
    g = W_RGB
    for i in range(3):
        r = ws[g + 3 * i] * bp[L.P_BP_B] + ws[g + 3 * i + 1] * bp[L.P_BP_B + 1] + ws[g + 3 * i + 2] * bp[L.P_BP_B + 2]
        ws[30 + i] = r  # temporaries: W_RNA slots are free after the caller is done with them
    wx, wy, wz = ws[W_WGB], ws[W_WGB + 1], ws[W_WGB + 2]
    rx, ry, rz = ws[30], ws[31], ws[32]
    out_tw[0] = ws[W_VGB] + wy * rz - wz * ry
    out_tw[1] = ws[W_VGB + 1] + wz * rx - wx * rz
    out_tw[2] = ws[W_VGB + 2] + wx * ry - wy * rx
    out_tw[3] = wx
    out_tw[4] = wy
    out_tw[5] = wz


@njit(cache=True)
def dcu_start(bp, hp, x, q, tw, mA, mB, wm, ws):
    """Bumpless start: the DCU's bodies put where the plate is (q, twist), zero total momentum.

    A at N's origin, not rotating, q_NA = identity; B relative to it from the plate pose
    (R_GB = R_GP, p_GB_G = p_GP_G - R_GB p_BP_B) and twist.
    """
    for i in range(L.NBODY):
        x[i] = 0.0
    R_GB = wm[0]
    cardan_yzx_to_R(q[3], q[4], q[5], R_GB)
    # p_GB_G, v_GB_G (w x r term), w_GB_G
    rx = R_GB[0, 0] * bp[L.P_BP_B] + R_GB[0, 1] * bp[L.P_BP_B + 1] + R_GB[0, 2] * bp[L.P_BP_B + 2]
    ry = R_GB[1, 0] * bp[L.P_BP_B] + R_GB[1, 1] * bp[L.P_BP_B + 1] + R_GB[1, 2] * bp[L.P_BP_B + 2]
    rz = R_GB[2, 0] * bp[L.P_BP_B] + R_GB[2, 1] * bp[L.P_BP_B + 1] + R_GB[2, 2] * bp[L.P_BP_B + 2]
    wx, wy, wz = tw[3], tw[4], tw[5]
    pab0 = q[0] - rx + bp[L.P_AG_G]
    pab1 = q[1] - ry + bp[L.P_AG_G + 1]
    pab2 = q[2] - rz + bp[L.P_AG_G + 2]
    v0 = tw[0] - (wy * rz - wz * ry)
    v1 = tw[1] - (wz * rx - wx * rz)
    v2 = tw[2] - (wx * ry - wy * rx)
    # N = A's axes at the start (q_NA = 1): vectors in G -> N with R_NG = R_AG
    ra = L.R_AG
    fB = mA / (mA + mB)
    fA = -mB / (mA + mB)
    for i in range(3):
        pN = bp[ra + 3 * i] * pab0 + bp[ra + 3 * i + 1] * pab1 + bp[ra + 3 * i + 2] * pab2
        vN = bp[ra + 3 * i] * v0 + bp[ra + 3 * i + 1] * v1 + bp[ra + 3 * i + 2] * v2
        x[L.XB_P + i] = pN
        x[L.XA_V + i] = fA * vN
        x[L.XB_V + i] = fB * vN
    x[L.XA_Q] = 1.0
    # q_NB = q_NA q_AG q_GB = q_AG q_GB
    qgb = ws[72:76]
    R_to_quat(R_GB, qgb)
    quat_mul(hp[HP_QAG : HP_QAG + 4], qgb, x[L.XB_Q : L.XB_Q + 4])
    # w_NB_B = R_BG w_GB_G
    for i in range(3):
        x[L.XB_W + i] = R_GB[0, i] * wx + R_GB[1, i] * wy + R_GB[2, i] * wz


@njit(cache=True)
def dcu_tick(model, integ, bp, hp, dst, x, w_meas, w_corr, q_plan, tw_plan, rig_p, rig_R, t, kbuf, xt, ws, wm, mws, out_q, out_tw):
    """One DCU tick. Before the trigger the bodies follow the planner (q_plan, tw_plan: the
    plate's location and twist this tick), so the trigger at first touch is bumpless.

    ``w_meas`` (6,) the sensor sample (F_S_S, M_S_S); ``w_corr`` (6,) the wrench actually used
    (after force correction, written here); ``rig_p``, ``rig_R`` the actual plate pose (used by
    force correction only). Returns True if the DCU is active.
    """
    f = math.sqrt(w_meas[0] ** 2 + w_meas[1] ** 2 + w_meas[2] ** 2)
    in_contact = f >= hp[HP_TRIGGER]
    dst[DST_IN_CONTACT] = 1.0 if in_contact else 0.0
    if dst[DST_ACTIVE] == 0.0:
        dcu_start(bp, hp, x, q_plan, tw_plan, bp[L.M_A], bp[L.M_B], wm, ws)
        if in_contact:
            dst[DST_ACTIVE] = 1.0
            dst[DST_T_TRIGGER] = t
        else:
            for i in range(6):
                out_q[i] = q_plan[i]
                out_tw[i] = tw_plan[i]
                w_corr[i] = w_meas[i]
            return False
    if hp[HP_COMP] == COMP_FORCE_CORRECTION and in_contact:
        relative_kinematics(model, bp, x, ws, wm)
        force_correction(bp, hp, ws, wm, rig_p, rig_R, w_meas, w_corr)
    else:
        for i in range(6):
            w_corr[i] = w_meas[i]
    dcu_step(model, integ, bp, x, w_corr, hp[HP_DT], kbuf, xt, ws, wm, mws, out_q)
    relative_kinematics(model, bp, x, ws, wm)
    plate_twist(bp, ws, out_tw)
    return True


@njit(cache=True)
def force_correction(bp, hp, ws, wm, rig_p, rig_R, w_meas, out_w):
    """out_w = w_meas + the wrench of -K (pose_dcu - pose_actual), moved to S (in S).

    ``ws``/``wm`` hold the DCU's relative kinematics; the pose error is that of the plate.
    """
    g = W_RGB
    # translational error of the plate (G) and rotational error (small angle, G)
    dp = ws[66:69]
    for i in range(3):
        r = ws[g + 3 * i] * bp[L.P_BP_B] + ws[g + 3 * i + 1] * bp[L.P_BP_B + 1] + ws[g + 3 * i + 2] * bp[L.P_BP_B + 2]
        dp[i] = ws[W_PGB + i] + r - rig_p[i]
    # R_err = R_GB_dcu R_GP_act^T ~ I + [th]x
    e = ws[69:78]
    for i in range(3):
        for j in range(3):
            e[3 * i + j] = ws[g + 3 * i] * rig_R[j, 0] + ws[g + 3 * i + 1] * rig_R[j, 1] + ws[g + 3 * i + 2] * rig_R[j, 2]
    th0 = 0.5 * (e[7] - e[5])
    th1 = 0.5 * (e[2] - e[6])
    th2 = 0.5 * (e[3] - e[1])
    k = HP_KCORR
    Fx, Fy, Fz = -hp[k] * dp[0], -hp[k + 1] * dp[1], -hp[k + 2] * dp[2]
    Mx, My, Mz = -hp[k + 3] * th0, -hp[k + 4] * th1, -hp[k + 5] * th2
    # to S: force in S = R_SB R_BG F; moment about S: the correction acts at the plate centre P
    # (a pure stiffness of the plate pose), so M_S = R_SB R_BG (M + (p_P - p_S) x F)
    px = bp[L.P_BP_B] - bp[L.P_BS_B]
    py = bp[L.P_BP_B + 1] - bp[L.P_BS_B + 1]
    pz = bp[L.P_BP_B + 2] - bp[L.P_BS_B + 2]
    fb0 = ws[g + 0] * Fx + ws[g + 3] * Fy + ws[g + 6] * Fz
    fb1 = ws[g + 1] * Fx + ws[g + 4] * Fy + ws[g + 7] * Fz
    fb2 = ws[g + 2] * Fx + ws[g + 5] * Fy + ws[g + 8] * Fz
    mb0 = ws[g + 0] * Mx + ws[g + 3] * My + ws[g + 6] * Mz + (py * fb2 - pz * fb1)
    mb1 = ws[g + 1] * Mx + ws[g + 4] * My + ws[g + 7] * Mz + (pz * fb0 - px * fb2)
    mb2 = ws[g + 2] * Mx + ws[g + 5] * My + ws[g + 8] * Mz + (px * fb1 - py * fb0)
    rs = L.R_BS
    for i in range(3):
        out_w[i] = w_meas[i] + bp[rs + i] * fb0 + bp[rs + 3 + i] * fb1 + bp[rs + 6 + i] * fb2
        out_w[3 + i] = w_meas[3 + i] + bp[rs + i] * mb0 + bp[rs + 3 + i] * mb1 + bp[rs + 6 + i] * mb2


@njit(cache=True)
def predict_location(hp, q, tw, tw_prev, pm, out_q):
    """out_q: the location the plate will have HP_HORIZON later (2nd-order extrapolation of q, twist).

    ``pm`` (2, 3, 3) scratch.
    """
    h = hp[HP_HORIZON]
    dt = hp[HP_DT]
    R = pm[0]
    Rn = pm[1]
    cardan_yzx_to_R(q[3], q[4], q[5], R)
    for i in range(3):
        a = (tw[i] - tw_prev[i]) / dt
        out_q[i] = q[i] + tw[i] * h + 0.5 * a * h * h
    # rotation: R <- exp([th]x) R, th = w h + 1/2 w' h^2 (in G)
    t0 = tw[3] * h + 0.5 * (tw[3] - tw_prev[3]) / dt * h * h
    t1 = tw[4] * h + 0.5 * (tw[4] - tw_prev[4]) / dt * h * h
    t2 = tw[5] * h + 0.5 * (tw[5] - tw_prev[5]) / dt * h * h
    ang = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    if ang < 1e-12:
        for i in range(3):
            out_q[3 + i] = q[3 + i]
        return
    k0, k1, k2 = t0 / ang, t1 / ang, t2 / ang
    c, s = math.cos(ang), math.sin(ang)
    C = 1.0 - c
    E = pm[1]
    E00, E01, E02 = c + k0 * k0 * C, k0 * k1 * C - k2 * s, k0 * k2 * C + k1 * s
    E10, E11, E12 = k1 * k0 * C + k2 * s, c + k1 * k1 * C, k1 * k2 * C - k0 * s
    E20, E21, E22 = k2 * k0 * C - k1 * s, k2 * k1 * C + k0 * s, c + k2 * k2 * C
    for j in range(3):
        r0, r1, r2 = R[0, j], R[1, j], R[2, j]
        E[0, j] = E00 * r0 + E01 * r1 + E02 * r2
        E[1, j] = E10 * r0 + E11 * r1 + E12 * r2
        E[2, j] = E20 * r0 + E21 * r1 + E22 * r2
    R_to_cardan_yzx(E, out_q[3:6])


@njit(cache=True)
def scu_tick(hp, geo, lim, q, tw, tw_prev, lim_state, pws, pm, q_cmd, legs_cmd, rates_cmd, rep):
    """q (6,), twist (6,) -> (compensated) commanded location q_cmd -> limited legs and leg-rate feed-forward.

    ``pws`` scratch (>= 74), ``pm`` (2, 3, 3) scratch. Returns the limiter's flags.
    """
    if hp[HP_COMP] == COMP_PREDICTION and hp[HP_HORIZON] > 0.0:
        predict_location(hp, q, tw, tw_prev, pm, q_cmd)
    else:
        for i in range(6):
            q_cmd[i] = q[i]
    flags = location_to_leg_commands(geo, lim, q_cmd, lim_state, pws, legs_cmd, rep)
    # leg rates = J(q_cmd) twist
    R = pm[0]
    cardan_yzx_to_R(q_cmd[3], q_cmd[4], q_cmd[5], R)
    Jf = pws[32:68].reshape((6, 6))
    leg_jacobian(geo, q_cmd[0:3], R, pws[68:74], Jf)
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += Jf[i, j] * tw[j]
        rates_cmd[i] = s
    return flags


@njit(cache=True)
def _mech_wrench(mtype, mp, md, aux, rel, R, mws, out_w, out_daux):
    return mech_eval(mtype, mp, md, aux, rel[0:3], R, rel[3:6], rel[6:9], mws, out_w, out_daux)


@njit(cache=True)
def rig_tick(hp, bp, geo, sp, fko, servo_state, rig, rig_p, rig_R, legs_cmd, rates_cmd,
             mtype, mp, md, aux, mws, rws, ssp, sss, rng, t_next, out_w_meas):
    """One tick of the docking simulator: platform -> FK -> mechanism -> sensor.

    Returns 0, or a code > 0 that ends the run: the mechanism's END_* codes, or 100 + FK status
    when the forward kinematics fails.
    """
    dt = hp[HP_DT]
    legs = rig[RIG_LEGS : RIG_LEGS + 6]
    legdot = rig[RIG_LEGDOT : RIG_LEGDOT + 6]
    if hp[HP_IDEAL] != 0.0:
        nd = int(hp[HP_DELAY])
        head = int(rig[RIG_DELAY_HEAD])
        base = RIG_RING + 12 * head
        for i in range(6):
            rig[base + i] = legs_cmd[i]
            rig[base + 6 + i] = rates_cmd[i]
        src = RIG_RING + 12 * ((head - nd) % NRING)
        for i in range(6):
            legs[i] = rig[src + i]
            legdot[i] = rig[src + 6 + i]
        rig[RIG_DELAY_HEAD] = (head + 1) % NRING
        rig[RIG_SERVO] = 0.0
    else:
        rig[RIG_SERVO] = servo_step(sp, servo_state, legs_cmd, legs)
        for i in range(6):
            legdot[i] = servo_state[SS_V + i]
    pws = rws[RWS_PWS : RWS_PWS + 160]
    info = rws[RWS_INFO : RWS_INFO + 3]
    st = fk_solve(geo, legs, rig_p, rig_R, fko, pws, info)
    rig[RIG_FK] = st
    if st != 0:
        return 100 + st
    J = rws[RWS_J : RWS_J + 36].reshape((6, 6))
    M = rws[RWS_M : RWS_M + 42].reshape((6, 7))
    leg_jacobian(geo, rig_p, rig_R, rws[RWS_L : RWS_L + 6], J)
    tw = rig[RIG_TWIST : RIG_TWIST + 6]
    if not solve6(J, legdot, M, tw):
        return 100 + 2
    rel = rws[RWS_REL : RWS_REL + 12]
    plate_to_relative(bp, rig_p, rig_R, tw, rel)
    # the mechanism's own states over the tick, pose held at the actual one (RK4)
    k1 = rws[RWS_K : RWS_K + NAUX]
    k2 = rws[RWS_K + NAUX : RWS_K + 2 * NAUX]
    k3 = rws[RWS_K + 2 * NAUX : RWS_K + 3 * NAUX]
    k4 = rws[RWS_K + 3 * NAUX : RWS_K + 4 * NAUX]
    at = rws[RWS_K + 4 * NAUX : RWS_K + 5 * NAUX]
    wG = rig[RIG_W_G : RIG_W_G + 6]
    _mech_wrench(mtype, mp, md, aux, rel, rig_R, mws, wG, k1)
    for i in range(NAUX):
        at[i] = aux[i] + 0.5 * dt * k1[i]
    _mech_wrench(mtype, mp, md, at, rel, rig_R, mws, wG, k2)
    for i in range(NAUX):
        at[i] = aux[i] + 0.5 * dt * k2[i]
    _mech_wrench(mtype, mp, md, at, rel, rig_R, mws, wG, k3)
    for i in range(NAUX):
        at[i] = aux[i] + dt * k3[i]
    _mech_wrench(mtype, mp, md, at, rel, rig_R, mws, wG, k4)
    for i in range(NAUX):
        aux[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    rig[RIG_STORED] = _mech_wrench(mtype, mp, md, aux, rel, rig_R, mws, wG, k1)
    code = mech_update(mtype, mp, md, aux, rel[0:3], rig_R, rel[3:6], rel[6:9], mws, t_next)
    rig[RIG_END] = code
    # true wrench at the sensor, in S
    wrench_to_sensor(bp, rig_R.ravel(), 0, wG[0], wG[1], wG[2], wG[3], wG[4], wG[5], rig, RIG_W_S)
    wS = rig[RIG_W_S : RIG_W_S + 6]
    rig[RIG_SENSOR] = sensor_step(ssp, sss, rng, wS, out_w_meas)
    return code


@njit(cache=True, _nrt=False)
def loop_power(bp, ws, w_corr, rel):
    """The power the wrench the DCU applied (``w_corr``, at the sensor in S) delivers through the
    loop's error: moved to B (into ``ws``), times the virtual minus the actual relative twist of
    B (``ws``: the DCU's kinematics at t_{k+1}; ``rel``: the rig's relative state). The energy
    observer ``E_loop`` integrates it (docs/hil.md)."""
    sensor_to_body_wrench(bp, ws, w_corr)
    dp = 0.0
    for i in range(3):
        dp += ws[W_F + i] * (ws[W_VGB + i] - rel[3 + i]) + ws[W_F + 3 + i] * (ws[W_WGB + i] - rel[6 + i])
    return dp


@njit(cache=True, _nrt=False)
def check_legs(legs, prev, lo, hi, step_lim):
    """The platform's check of six leg lengths: -1 if every leg is within [lo, hi] and (for
    ``step_lim`` >= 0) within ``step_lim`` of ``prev``; else 2 i for leg i outside the stroke,
    2 i + 1 for leg i stepping too far (the first failing leg; NaN fails the stroke)."""
    for i in range(6):
        if not (lo <= legs[i] <= hi):
            return 2 * i
        if step_lim >= 0.0 and abs(legs[i] - prev[i]) > step_lim:
            return 2 * i + 1
    return -1


NRIG_HEAD = 5  #: the rig row's head: k, t, code, platform_state, platform_fault_bits (units/rig.py)


@njit(cache=True, _nrt=False)
def rig_row(row, k, t, code, state, fault_bits, e2e_ns, with_tel, mtype, mp, md, aux, rig, rig_p, rig_R, rws, mws,
            legs_cmd, tel):
    """The rig's row up to its health columns (sdhs.units.rig.rig_record_columns): head, the
    mechanism's dissipation accumulators and stored energy, its telemetry (``with_tel``; else
    zeros), actual and applied legs, the true wrench at the sensor, the actual plate pose (p,
    Cardan YZX), servo and sensor flags, the end-to-end delay. Returns the index after it."""
    row[0] = k
    row[1] = t
    row[2] = code
    row[3] = state
    row[4] = fault_bits
    i = NRIG_HEAD
    for j in range(NDISS):
        row[i + j] = aux[NXM + j]
    i += NDISS
    row[i] = rig[RIG_STORED]
    i += 1
    if with_tel:
        rel = rws[RWS_REL : RWS_REL + 12]
        mech_telemetry(mtype, mp, md, aux, rel[0:3], rig_R, rel[3:6], rel[6:9], mws, tel)
    else:
        for j in range(NTEL):
            tel[j] = 0.0
    for j in range(NTEL):
        row[i + j] = tel[j]
    i += NTEL
    for j in range(6):
        row[i + j] = rig[RIG_LEGS + j]
        row[i + 6 + j] = rig[RIG_LEGDOT + j]
        row[i + 12 + j] = legs_cmd[j]
        row[i + 18 + j] = rig[RIG_W_S + j]
    i += 24
    for j in range(3):
        row[i + j] = rig_p[j]
    R_to_cardan_yzx(rig_R, row[i + 3 : i + 6])
    row[i + 6] = rig[RIG_SERVO]
    row[i + 7] = rig[RIG_SENSOR]
    row[i + 8] = e2e_ns
    return i + 9
