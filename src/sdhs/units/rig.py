"""The docking simulator ("rig"), simulated: platform (servo model, or an ideal delay line) ->
actual legs -> forward kinematics -> actual plate pose and twist -> the mechanism on that pose ->
the true wrench at the sensor -> the sensor model -> the next sample. Pure compiled kernels on
(Model, Data); one :func:`rig_tick` per tick (the realtime rig process:
:mod:`sdhs.distributed.rig`). In the lab the real platform, mechanism and sensor replace it.
"""

from __future__ import annotations

from numba import njit

from sdhs.dynamics import bodies
from sdhs.dynamics.two_body import wrench_to_sensor
from sdhs.mechanism import dispatch as mechanism
from sdhs.mechanism.slots import NAUX, NDISS, NTEL, NXM
from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.model.model import (
    HP_DELAY,
    HP_IDEAL,
    NRING,
    RIG_DELAY_HEAD,
    RIG_END,
    RIG_FK,
    RIG_LEGDOT,
    RIG_LEGS,
    RIG_RING,
    RIG_SENSOR,
    RIG_SERVO,
    RIG_STORED,
    RIG_TWIST,
    RIG_W_G,
    RIG_W_S,
    RWS_INFO,
    RWS_K,
    RWS_L,
    RWS_PWS,
    RWS_REL,
)
from sdhs.platform.kinematics import NWS, fk_solve, leg_jacobian, solve6
from sdhs.platform.servo import SS_V, servo_step
from sdhs.sensor.ft_sensor import sensor_step


@njit(cache=True, _nrt=False, fastmath=False)
def plate_to_relative(bp, p_GP_G, R_GP, tw, out):
    """B's relative state from the plate's pose and twist (R_GB = R_GP, P rides on B):
    out[0:3] p_GB_G, [3:6] v_GB_G, [6:9] w_GB_G, [9:12] R_GB p_BP_B."""
    p = bodies.P_BP_B
    for i in range(3):
        out[9 + i] = R_GP[i, 0] * bp[p] + R_GP[i, 1] * bp[p + 1] + R_GP[i, 2] * bp[p + 2]
        out[i] = p_GP_G[i] - out[9 + i]
        out[6 + i] = tw[3 + i]
    wx, wy, wz = tw[3], tw[4], tw[5]
    rx, ry, rz = out[9], out[10], out[11]
    out[3] = tw[0] - (wy * rz - wz * ry)
    out[4] = tw[1] - (wz * rx - wx * rz)
    out[5] = tw[2] - (wx * ry - wy * rx)


@njit(cache=True, inline="always")
def _pose(rel, R):
    """B's pose relative to G as the mechanism kernels take it, from the rig's rel (12,) and R_GB (3, 3)."""
    return (
        (rel[0], rel[1], rel[2]),
        (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]),
        (rel[3], rel[4], rel[5]),
        (rel[6], rel[7], rel[8]),
    )


@njit(cache=True, _nrt=False, fastmath=False)
def _mech_wrench(m, d, aux, pose, daux, diag):
    u, F, M = mechanism.wrench(m.mech, d.md, aux, pose, d.mws, daux, diag)
    wG = d.rig[RIG_W_G : RIG_W_G + 6]
    for i in range(3):
        wG[i] = F[i]
        wG[3 + i] = M[i]
    return u


@njit(cache=True, _nrt=False, fastmath=False)
def rig_tick(m, d, legs_cmd, rates_cmd, t_next):
    """One tick of the docking simulator with the leg commands ``legs_cmd`` (6,) m and rates
    ``rates_cmd`` (6,) m/s held over it, ending at ``t_next`` (s): the legs move (d.rig), the plate
    pose follows (d.rig_p, d.rig_R, FK warm-started from the last), the mechanism's states d.aux
    advance over the tick at that pose (RK4, the pose held), its events update d.md, and the
    sensor's sample of the true wrench goes to d.w_meas (6,).

    Returns 0, or a code > 0 that ends the run: the mechanism's end codes, or 100 + FK status when
    the forward kinematics fails (sdhs.loops.result).
    """
    dt = m.dt
    rig = d.rig
    rws = d.rws
    legs = rig[RIG_LEGS : RIG_LEGS + 6]
    legdot = rig[RIG_LEGDOT : RIG_LEGDOT + 6]
    if m.hil[HP_IDEAL] != 0.0:
        nd = int(m.hil[HP_DELAY])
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
        rig[RIG_SERVO] = servo_step(m.servo, d.servo_state, legs_cmd, legs)
        for i in range(6):
            legdot[i] = d.servo_state[SS_V + i]
    pws = rws[RWS_PWS : RWS_PWS + NWS]
    info = rws[RWS_INFO : RWS_INFO + 3]
    st = fk_solve(m.geo, legs, d.rig_p, d.rig_R, m.fk, pws, info)
    rig[RIG_FK] = st
    if st != 0:
        return 100 + st
    leg_jacobian(m.geo, d.rig_p, d.rig_R, rws[RWS_L : RWS_L + 6], d.rig_J)
    tw = rig[RIG_TWIST : RIG_TWIST + 6]
    if not solve6(d.rig_J, legdot, d.rig_M, tw):
        return 100 + 2
    rel = rws[RWS_REL : RWS_REL + 12]
    plate_to_relative(m.body, d.rig_p, d.rig_R, tw, rel)
    pose = _pose(rel, d.rig_R)
    # the mechanism's own states over the tick, pose held at the actual one (RK4)
    aux = d.aux
    k1 = rws[RWS_K : RWS_K + NAUX]
    k2 = rws[RWS_K + NAUX : RWS_K + 2 * NAUX]
    k3 = rws[RWS_K + 2 * NAUX : RWS_K + 3 * NAUX]
    k4 = rws[RWS_K + 3 * NAUX : RWS_K + 4 * NAUX]
    at = rws[RWS_K + 4 * NAUX : RWS_K + 5 * NAUX]
    _mech_wrench(m, d, aux, pose, k1, False)
    for i in range(NAUX):
        at[i] = aux[i] + 0.5 * dt * k1[i]
    _mech_wrench(m, d, at, pose, k2, False)
    for i in range(NAUX):
        at[i] = aux[i] + 0.5 * dt * k2[i]
    _mech_wrench(m, d, at, pose, k3, False)
    for i in range(NAUX):
        at[i] = aux[i] + dt * k3[i]
    _mech_wrench(m, d, at, pose, k4, False)
    for i in range(NAUX):
        aux[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    rig[RIG_STORED] = _mech_wrench(m, d, aux, pose, k1, False)
    # the events, from this state's diagnostics (an evaluation with them, its wrench not kept)
    mechanism.wrench(m.mech, d.md, aux, pose, d.mws, rws[RWS_K + NAUX : RWS_K + 2 * NAUX], True)
    code = mechanism.update(m.mech, d.md, aux, d.mws, t_next)
    rig[RIG_END] = code
    # true wrench at the sensor, in S
    wG = rig[RIG_W_G : RIG_W_G + 6]
    R9 = d.out
    for i in range(3):
        for j in range(3):
            R9[3 * i + j] = d.rig_R[i, j]
    wrench_to_sensor(m.body, R9, 0, wG[0], wG[1], wG[2], wG[3], wG[4], wG[5], rig, RIG_W_S)
    wS = rig[RIG_W_S : RIG_W_S + 6]
    rig[RIG_SENSOR] = sensor_step(m.sensor, d.sensor_state, d.rng, wS, d.w_meas)
    return code


@njit(cache=True, _nrt=False, fastmath=False)
def rig_telemetry(m, d, out_tel):
    """The mechanism's NTEL telemetry values (its type's columns) at the rig's actual pose, with
    its discrete state after this tick's events."""
    rel = d.rws[RWS_REL : RWS_REL + 12]
    mechanism.wrench(m.mech, d.md, d.aux, _pose(rel, d.rig_R), d.mws, d.rws[RWS_K + NAUX : RWS_K + 2 * NAUX], True)
    mechanism.telemetry(m.mech, d.md, d.aux, d.mws, out_tel)


@njit(cache=True, _nrt=False, fastmath=False)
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


NRIG_HEAD = 5  #: the rig row's head: k, t, code, platform_state, platform_fault_bits (sdhs.distributed.rig)


@njit(cache=True, _nrt=False, fastmath=False)
def rig_row(m, d, row, k, t, code, state, fault_bits, e2e_ns, with_tel, legs_cmd, tel):
    """The rig's row up to its health columns (sdhs.distributed.rig.rig_record_columns): head, the
    mechanism's dissipation accumulators and stored energy, its telemetry (``with_tel``; else
    zeros), actual and applied legs, the true wrench at the sensor, the actual plate pose (p,
    Cardan YZX), servo and sensor flags, the end-to-end delay. Returns the index after it."""
    rig = d.rig
    row[0] = k
    row[1] = t
    row[2] = code
    row[3] = state
    row[4] = fault_bits
    i = NRIG_HEAD
    for j in range(NDISS):
        row[i + j] = d.aux[NXM + j]
    i += NDISS
    row[i] = rig[RIG_STORED]
    i += 1
    if with_tel:
        rig_telemetry(m, d, tel)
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
        row[i + j] = d.rig_p[j]
    R_to_cardan_yzx(d.rig_R, row[i + 3 : i + 6])
    row[i + 6] = rig[RIG_SERVO]
    row[i + 7] = rig[RIG_SENSOR]
    row[i + 8] = e2e_ns
    return i + 9
