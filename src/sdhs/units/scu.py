"""The servo control unit (SCU): location q -> (delay compensation) -> inverse kinematics ->
limiter -> leg commands and leg-rate feed-forward. Pure compiled kernels on (Model, Data); one
:func:`scu_tick` per tick (the realtime SCU process: :mod:`sdhs.distributed.scu`).
"""

from __future__ import annotations

import math

from numba import njit

from sdhs.dynamics import bodies
from sdhs.layout import Block, Layout
from sdhs.math.rotations import R_to_cardan_yzx, cardan_yzx_to_R
from sdhs.model.model import COMP_PREDICTION, HP_COMP, HP_HORIZON
from sdhs.platform.kinematics import NWS, leg_jacobian
from sdhs.platform.leg_commands import NLCW, location_to_leg_commands

#: the SCU's use of the platform scratch (Data.pws)
SCU_SCRATCH = Layout("units.scu_ws", [
    Block("leg_commands", NLCW, "-", "", "location_to_leg_commands' scratch"),
    Block("lengths", 6, "m", "", "its leg lengths"),
], size=NWS)
SW_L = SCU_SCRATCH.at("lengths")


@njit(cache=True, _nrt=False, fastmath=False)
def predict_location(h, dt, q, tw, tw_prev, pm, out_q):
    """out_q: the location the plate will have ``h`` (s) later, from q (6,) and the twists of
    this tick and the last (6,) (second-order extrapolation; dt (s) the tick). ``pm`` (2, 3, 3)
    scratch."""
    R = pm[0]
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


@njit(cache=True, _nrt=False, fastmath=False)
def scu_tick(m, d, q, tw, tw_prev, compensate):
    """Location q (6,) and twist (6,) (and the last tick's twist) -> d.q_cmd (the location
    commanded, predicted ahead when ``compensate`` and the scenario's compensation is
    ``prediction``) -> d.legs_cmd (6,) limited leg lengths (m) and d.rates_cmd (6,) the leg rates
    J(q_cmd) twist (m/s). The limiter's state is d.lim_state, its report d.rep. Returns the
    limiter's flags."""
    hp = m.hil
    if compensate and hp[HP_COMP] == COMP_PREDICTION and hp[HP_HORIZON] > 0.0:
        predict_location(hp[HP_HORIZON], m.dt, q, tw, tw_prev, d.pm, d.q_cmd)
    else:
        for i in range(6):
            d.q_cmd[i] = q[i]
    q_cmd = d.q_cmd
    flags = location_to_leg_commands(m.geo, m.lim, q_cmd, d.lim_state, d.pws, d.legs_cmd, d.rep)
    # leg rates = J(q_cmd) twist
    R = d.pm[0]
    cardan_yzx_to_R(q_cmd[3], q_cmd[4], q_cmd[5], R)
    Jf = d.scu_J
    leg_jacobian(m.geo, q_cmd[0:3], R, d.pws[SW_L : SW_L + 6], Jf)
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += Jf[i, j] * tw[j]
        d.rates_cmd[i] = s
    return flags


#: the compliant following's parameters (the safe stop's unloading, docs/distributed.md)
ADM_T = 0  #: translational admittance 1 / b_t (m/(N s))
ADM_R = 1  #: rotational admittance 1 / b_r (rad/(N m s))
ADM_VMAX = 2  #: the plate's largest speed (m/s)
ADM_WMAX = 3  #: its largest angular speed (rad/s)
ADM_DRIFT = 4  #: 6 values: a twist added to the compliant one (p_GP_G rate m/s, then w_G rad/s): the retraction
NADM = 10


@njit(cache=True, _nrt=False, fastmath=False)
def comply_location(m, d, w_S, adm, q, tw, q_next):
    """Follow the mechanism compliantly for one tick: the plate twist ``tw`` (6,) (v_GP_G m/s,
    w_G rad/s) = the admittance ``adm`` (NADM,: ADM_*) times the wrench the mechanism exerts on
    the plate, plus the drift ``adm[ADM_DRIFT:]``; q (6,) (p_GP_G, Phi) advanced by it over m.dt.

    ``w_S`` (6,) = (F_S_S, M_S_S), the sensor's wrench on B at S in S. The plate is fixed to B
    (R_GP = R_GB), so the force on the plate in G is R_GP R_BS F_S and its moment about P is
    R_GP (R_BS M_S + (p_BS_B - p_BP_B) x R_BS F_S). A damper admittance (twist = wrench / b) is
    passive: moving the plate along the force it feels lowers that force towards zero at the
    rate k / b of the contact's stiffness k. Each part is limited to its largest speed.
    ``q_next`` (6,) scratch. Allocation-free (d.pm scratch)."""
    bp = m.body
    rs = bodies.R_BS
    fb0 = bp[rs + 0] * w_S[0] + bp[rs + 1] * w_S[1] + bp[rs + 2] * w_S[2]
    fb1 = bp[rs + 3] * w_S[0] + bp[rs + 4] * w_S[1] + bp[rs + 5] * w_S[2]
    fb2 = bp[rs + 6] * w_S[0] + bp[rs + 7] * w_S[1] + bp[rs + 8] * w_S[2]
    mb0 = bp[rs + 0] * w_S[3] + bp[rs + 1] * w_S[4] + bp[rs + 2] * w_S[5]
    mb1 = bp[rs + 3] * w_S[3] + bp[rs + 4] * w_S[4] + bp[rs + 5] * w_S[5]
    mb2 = bp[rs + 6] * w_S[3] + bp[rs + 7] * w_S[4] + bp[rs + 8] * w_S[5]
    rx = bp[bodies.P_BS_B] - bp[bodies.P_BP_B]
    ry = bp[bodies.P_BS_B + 1] - bp[bodies.P_BP_B + 1]
    rz = bp[bodies.P_BS_B + 2] - bp[bodies.P_BP_B + 2]
    mb0 += ry * fb2 - rz * fb1
    mb1 += rz * fb0 - rx * fb2
    mb2 += rx * fb1 - ry * fb0
    R = d.pm[0]
    cardan_yzx_to_R(q[3], q[4], q[5], R)
    vn = 0.0
    wn = 0.0
    for i in range(3):
        tw[i] = adm[ADM_T] * (R[i, 0] * fb0 + R[i, 1] * fb1 + R[i, 2] * fb2)
        tw[3 + i] = adm[ADM_R] * (R[i, 0] * mb0 + R[i, 1] * mb1 + R[i, 2] * mb2)
        vn += tw[i] * tw[i]
        wn += tw[3 + i] * tw[3 + i]
    vn = math.sqrt(vn)
    wn = math.sqrt(wn)
    sv = adm[ADM_VMAX] / vn if vn > adm[ADM_VMAX] else 1.0
    sw = adm[ADM_WMAX] / wn if wn > adm[ADM_WMAX] else 1.0
    for i in range(3):
        tw[i] = tw[i] * sv + adm[ADM_DRIFT + i]
        tw[3 + i] = tw[3 + i] * sw + adm[ADM_DRIFT + 3 + i]
    # q <- q advanced by tw over one tick (the rotation exactly: R <- exp([w dt]x) R)
    predict_location(m.dt, m.dt, q, tw, tw, d.pm, q_next)
    for i in range(6):
        q[i] = q_next[i]
