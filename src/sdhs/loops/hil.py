"""The in-process HIL loop (hil-sim): DCU -> SCU -> platform -> mechanism -> sensor at the loop step.

The same models as the ideal loop, closed the way the lab closes it: the trajectory planner
drives the platform from home to the initial pose of the scenario and on at the approach
velocity; the first sensor reading above ``hil.trigger_force`` starts the DCU from the plate's
pose and twist of that tick (bumpless); from then on the measured wrench drives the virtual
bodies, whose location q drives the platform. The contact is computed on the *actual* plate
pose (servo model, FK). The whole run happens inside :func:`hil_simulate` (compiled), calling
the units' tick kernels of :mod:`sdhs.units.kernels`.

Energy observer: ``E_loop`` integrates the power the measured wrench delivers to the virtual
bodies minus the power the true wrench takes from the moving plate, ``W_meas . twist_virtual -
W_true . twist_actual``: the energy the loop creates (> 0) or destroys (< 0) relative to an
ideal loop (exactly zero there).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from sdhs.dynamics import layout as L
from sdhs.dynamics import outputs as O
from sdhs.dynamics.two_body import EXTERNAL, all_finite
from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.mechanism.kernel import NAUX, NDISS, NTEL, NXM, mech_telemetry
from sdhs.platform.limits import NREP
from sdhs.units import kernels as U

HIL_COLUMNS = (
    [f"p_GP_G_cmd_{a}" for a in "xyz"] + ["phi_cmd_alpha", "phi_cmd_beta", "phi_cmd_gamma"]
    + [f"p_GP_G_act_{a}" for a in "xyz"] + ["phi_act_alpha", "phi_act_beta", "phi_act_gamma"]
    + [f"leg_cmd_{i}" for i in range(6)] + [f"leg_act_{i}" for i in range(6)]
    + [f"F_S_S_true_{a}" for a in "xyz"] + [f"M_S_S_true_{a}" for a in "xyz"]
    + ["E_loop", "dcu_active", "limiter_flags", "servo_flags", "sensor_flags"]
)  # fmt: skip
NHIL = len(HIL_COLUMNS)
C_HIL = O.NCOL
NCOL_HIL = O.NCOL + NHIL
_H = {n: C_HIL + i for i, n in enumerate(HIL_COLUMNS)}
H_QCMD = _H["p_GP_G_cmd_x"]
H_QACT = _H["p_GP_G_act_x"]
H_LCMD = _H["leg_cmd_0"]
H_LACT = _H["leg_act_0"]
H_WTRUE = _H["F_S_S_true_x"]
H_ELOOP = _H["E_loop"]
H_ACTIVE = _H["dcu_active"]
H_FLAGS = _H["limiter_flags"]

END_FK = 100  #: + FK status: the forward kinematics failed
END_NO_CONTACT = 90  #: the approach ran out without a first touch


@njit(cache=True)
def _row(model, bp, mtype, mp, md, aux, x, w_corr, t, rig, rig_p, rig_R, rws, q_cmd, legs_cmd, e_loop, active,
         lflags, kbuf, xt, ws, wm, mws, xi, out, row):
    O.fill_row(model, bp, EXTERNAL, mp, md, x, w_corr, t, kbuf, xt, ws, wm, mws, xi, out, row)
    # the mechanism's energies and own values come from the rig (the real mechanism)
    ediss = 0.0
    for i in range(NDISS):
        row[O.C_DISS + i] = aux[NXM + i]
        ediss += aux[NXM + i]
    row[O.C_EKIN + 1] = rig[U.RIG_STORED]
    row[O.C_EKIN + 2] = ediss
    row[O.C_EKIN + 3] = row[O.C_EKIN] + rig[U.RIG_STORED] + ediss
    rel = rws[U.RWS_REL : U.RWS_REL + 12]
    mech_telemetry(mtype, mp, md, aux, rel[0:3], rig_R, rel[3:6], rel[6:9], mws, row[O.C_TEL : O.C_TEL + NTEL])
    for i in range(6):
        row[H_QCMD + i] = q_cmd[i]
        row[H_LCMD + i] = legs_cmd[i]
        row[H_LACT + i] = rig[U.RIG_LEGS + i]
        row[H_WTRUE + i] = rig[U.RIG_W_S + i]
    for i in range(3):
        row[H_QACT + i] = rig_p[i]
    R_to_cardan_yzx(rig_R, row[H_QACT + 3 : H_QACT + 6])
    row[H_ELOOP] = e_loop
    row[H_ACTIVE] = active
    row[H_FLAGS] = lflags
    row[H_FLAGS + 1] = rig[U.RIG_SERVO]
    row[H_FLAGS + 2] = rig[U.RIG_SENSOR]


@njit(cache=True)
def hil_simulate(model, integ, bp, hp, mtype, mp, md, aux, x, dst, q_plan, tw_plan,
                 geo, lim, lim_state, sp, servo_state, fko, rig, rig_p, rig_R, rws,
                 ssp, sss, rng, w_meas, e_loop_acc, k0, n_steps, dt, rec_every, rec,
                 kbuf, xt, ws, wm, mws, xi, out, pws, pm, st6, rep):
    """Run ticks k0 .. k0+n_steps-1 (tick k: t_k -> t_{k+1}); returns (ticks done, end code).

    Tick k's end state goes to row (k+1) // rec_every when (k+1) % rec_every == 0. ``st6``
    (7, 6) scratch rows: q, twist, last twist, q_cmd, leg commands, leg-rate commands, wrench
    used; ``rep`` (NREP,) the limiter's report; ``e_loop_acc`` (1,) the energy observer.
    """
    q = st6[0]
    tw = st6[1]
    tw_prev = st6[2]
    q_cmd = st6[3]
    legs_cmd = st6[4]
    rates_cmd = st6[5]
    w_corr = st6[6]
    n_plan = q_plan.shape[0]
    for j in range(n_steps):
        k = k0 + j  # this tick starts at t_k and ends at t_{k+1}
        t = k * dt
        kp = k if k < n_plan else n_plan - 1
        active = U.dcu_tick(model, integ, bp, hp, dst, x, w_meas, w_corr, q_plan[kp], tw_plan[kp], rig_p, rig_R,
                            t, kbuf, xt, ws, wm, mws, q, tw)
        if not active and k >= n_plan - 1:
            return j, END_NO_CONTACT
        if not all_finite(x):
            return j, -1
        lflags = U.scu_tick(hp, geo, lim, q, tw, tw_prev, lim_state, pws, pm, q_cmd, legs_cmd, rates_cmd, rep)
        for i in range(6):
            tw_prev[i] = tw[i]
        code = U.rig_tick(hp, bp, geo, sp, fko, servo_state, rig, rig_p, rig_R, legs_cmd, rates_cmd,
                          mtype, mp, md, aux, mws, rws, ssp, sss, rng, t + dt, w_meas)
        if active:
            # energy observer (measurable signals only): the wrench the DCU applied, times the
            # difference of the virtual and the actual relative twist of B (ws holds the DCU's
            # kinematics at t_{k+1} after dcu_tick; rws the rig's)
            e_loop_acc[0] += U.loop_power(bp, ws, w_corr, rws[U.RWS_REL : U.RWS_REL + 12]) * dt
        kk = k + 1
        if kk % rec_every == 0 or code != 0:
            r = kk // rec_every if kk % rec_every == 0 else kk // rec_every + 1
            if r < rec.shape[0]:
                _row(model, bp, mtype, mp, md, aux, x, w_corr, t + dt, rig, rig_p, rig_R, rws, q_cmd, legs_cmd,
                     e_loop_acc[0], 1.0 if active else 0.0, lflags, kbuf, xt, ws, wm, mws, xi, out, rec[r])
        if code != 0:
            return j + 1, code
    return n_steps, 0


# ---- Python driver ---------------------------------------------------------------------------


class HilSetupError(ValueError):
    """The HIL loop cannot be set up from this scenario (message names the field)."""


@dataclass
class HilSetup:
    platform: object
    plan: object
    q_plan: np.ndarray
    tw_plan: np.ndarray
    hp: np.ndarray
    sensor: object
    t_touch: float


def _plate_state(system, x):
    """(q (6,), twist (6,)) of the plate for the system's state x."""
    from sdhs.dynamics.outputs import Workspace

    w = Workspace()
    q = np.zeros(6)
    O.location_q(system.model, system.bp, x, w.ws, w.wm, q)
    tw = np.zeros(6)
    U.plate_twist(system.bp, w.ws, tw)
    return q, tw


def build_hil(system) -> HilSetup:
    """Platform, approach plan (extended at the approach velocity), HIL constants, sensor."""
    from scipy.spatial.transform import Rotation

    from sdhs.math.rotations import cardan_to_R_new
    from sdhs.platform.planner import PlanError, plan_approach

    spec = system.scenario
    h = spec.hil
    dt_ns = int(round(spec.run.step * 1e9))
    try:
        plat = spec.platform.build(dt_ns=dt_ns)
    except ValueError as e:
        raise HilSetupError(str(e)) from None
    q0, tw0 = _plate_state(system, system.x0)
    R0 = cardan_to_R_new(q0[3:])
    try:
        plan = plan_approach(plat, q0[:3], R0, tw0, h.approach_time, cruise_time=h.cruise_time)
    except PlanError as e:
        raise HilSetupError(f"hil.approach: the initial conditions cannot be reached: {e}") from None
    n_total = system.n_steps + 1
    n_plan = plan.q.shape[0]
    extra = max(0, n_total - n_plan)
    q_plan = np.zeros((n_plan + extra, 6))
    tw_plan = np.zeros((n_plan + extra, 6))
    q_plan[:n_plan] = plan.q
    tw_plan[:n_plan] = plan.twist
    if extra:
        t = (np.arange(1, extra + 1) * spec.run.step)[:, None]
        v, w = plan.twist[-1, :3], plan.twist[-1, 3:]
        q_plan[n_plan:, :3] = plan.p_GP_G[-1] + v * t
        Rs = Rotation.from_rotvec(w * t) * Rotation.from_matrix(plan.R_GP[-1])
        b, g, a = Rs.as_euler("YZX").T
        q_plan[n_plan:, 3], q_plan[n_plan:, 4], q_plan[n_plan:, 5] = a, b, g
        tw_plan[n_plan:] = plan.twist[-1]
    sensor = spec.sensor.build(spec.run.step)
    hp = np.zeros(U.NHP)
    hp[U.HP_IDEAL] = 1.0 if h.platform_model == "ideal" else 0.0
    hp[U.HP_DELAY] = round(h.delay_ms * 1e-3 / spec.run.step)
    if hp[U.HP_DELAY] >= U.NRING:
        raise HilSetupError(f"hil.delay_ms: at most {(U.NRING - 1) * spec.run.step * 1e3:g} ms (got {h.delay_ms})")
    hp[U.HP_TRIGGER] = h.trigger_force
    hp[U.HP_COMP] = U.COMPENSATIONS[h.compensation.method]
    hp[U.HP_HORIZON] = (h.compensation.horizon_ms * 1e-3) if h.compensation.horizon_ms is not None else known_delay_s(system, plat, sensor)
    hp[U.HP_KCORR : U.HP_KCORR + 6] = h.compensation.stiffness
    if h.compensation.method == "force_correction" and not any(h.compensation.stiffness):
        raise HilSetupError("hil.compensation.stiffness: force_correction needs the estimated contact stiffness (6 values)")
    hp[U.HP_DT] = spec.run.step
    hp[U.HP_QAG : U.HP_QAG + 4] = spec.active.static_frame.q_AG
    return HilSetup(plat, plan, q_plan, tw_plan, hp, sensor, h.approach_time)


def known_delay_s(system, plat, sensor) -> float:
    """The loop's delay as the SCU can know it: one tick, the platform's transport delay and
    low-frequency lag (2 zeta / w_n of the servo, or the ideal platform's delay), the sensor's delay."""
    spec = system.scenario
    dt = spec.run.step
    if spec.hil.platform_model == "ideal":
        plat_delay = round(spec.hil.delay_ms * 1e-3 / dt) * dt
    else:
        sv = plat.servo
        plat_delay = sv.delay_s + 2.0 * sv.damping_ratio / sv.natural_frequency
    return dt + plat_delay + sensor.delay_steps * dt


def run_hil(system, progress=None):
    """Run the HIL loop of a system; a RunResult like the ideal loop's, with the HIL columns."""
    from sdhs.runner import CHUNK_STEPS, RunResult, end_reason

    hs = build_hil(system)
    plat = hs.platform
    s = system
    re = s.scenario.run.record_every
    n_rows = s.n_steps // re + 1
    rec = np.zeros((n_rows, NCOL_HIL))
    x = np.zeros(L.NX)
    x[L.AUX :] = s.mech.aux0
    dst = np.zeros(U.NDST)
    rs = new_rig_state(s, hs)
    aux, md, rig, rig_p, rig_R, rws = rs.aux, rs.md, rs.rig, rs.rig_p, rs.rig_R, rs.rws
    servo_state, sss, rng, w_meas = rs.servo_state, rs.sss, rs.rng, rs.w_meas
    lim_state = plat.new_limiter_state()
    e_loop = np.zeros(1)
    w = O.Workspace()
    pws = np.zeros(160)
    pm = np.zeros((2, 3, 3))
    st6 = np.zeros((7, 6))
    rep = np.zeros(NREP)
    U.dcu_start(s.bp, hs.hp, x, hs.q_plan[0], hs.tw_plan[0], s.bp[L.M_A], s.bp[L.M_B], w.wm, w.ws)
    st6[3] = hs.q_plan[0]
    st6[4] = plat.home_legs
    _row(s.model, s.bp, s.mech.mtype, s.mech.mp, md, aux, x, w_meas, 0.0, rig, rig_p, rig_R, rws, st6[3], st6[4],
         0.0, 0.0, 0.0, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, rec[0])
    k = 0
    code = 0
    args = (s.model, s.integ, s.bp, hs.hp, s.mech.mtype, s.mech.mp, md, aux, x, dst, hs.q_plan, hs.tw_plan,
            plat.geo, plat.lim, lim_state, plat.sp, servo_state, plat.fko, rig, rig_p, rig_R, rws,
            hs.sensor.sp, sss, rng, w_meas, e_loop)
    hil_simulate(*args, 0, 0, s.dt, re, rec, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, pws, pm, st6, rep)  # load: start-up, not simulation
    t0 = time.perf_counter()
    while k < s.n_steps:
        n = min(CHUNK_STEPS, s.n_steps - k)
        done, code = hil_simulate(
            s.model, s.integ, s.bp, hs.hp, s.mech.mtype, s.mech.mp, md, aux, x, dst, hs.q_plan, hs.tw_plan,
            plat.geo, plat.lim, lim_state, plat.sp, servo_state, plat.fko, rig, rig_p, rig_R, rws,
            hs.sensor.sp, sss, rng, w_meas, e_loop, k, n, s.dt, re, rec,
            w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, pws, pm, st6, rep,
        )
        k += done
        if progress is not None:
            progress(k, s.n_steps)
        if code != 0:
            break
    wall = time.perf_counter() - t0
    n_used = k // re + 1 + (1 if (code != 0 and k % re) else 0)
    cols = O.column_names(s.mech.diss_names, s.mech.tel_names) + list(HIL_COLUMNS)
    reasons = dict(s.mech.info.get("end_reasons", {}))
    reasons[END_NO_CONTACT] = "no first touch: the approach ran out without contact"
    for st_code, text in {1: "not converged", 2: "singular", 3: "no descent", 4: "bad input"}.items():
        reasons[END_FK + st_code] = f"platform forward kinematics failed ({text})"
    res = RunResult(s, cols, rec[:n_used], k, code, end_reason(code, reasons), wall,
                    {"md": md, "x": x, "aux": aux, "dst": dst, "hil": hs, "e_loop": float(e_loop[0])})
    return res


def hil_summary(r) -> dict:
    """The HIL part of summary.json: trigger, energy observer, tracking, limiter activity."""
    hs = r.extra["hil"]
    dst = r.extra["dst"]
    c = r.columns.index
    d = r.data
    t = d[:, c("t")]
    active = d[:, c("dcu_active")] > 0
    out = {
        "platform_model": r.system.scenario.hil.platform_model,
        "compensation": r.system.scenario.hil.compensation.method,
        "prediction_horizon_s": float(hs.hp[U.HP_HORIZON]),
        "approach_time_s": hs.t_touch,
        "triggered": bool(dst[U.DST_ACTIVE]),
        "trigger_time_s": float(dst[U.DST_T_TRIGGER]) if dst[U.DST_ACTIVE] else None,
        "E_loop_J": float(r.extra["e_loop"]),
    }
    if active.any():
        i0 = int(np.argmax(active))
        e = d[:, c("E_total")]
        out["energy_created_J"] = float(e[-1] - e[i0])
        cmd = d[:, [c(f"leg_cmd_{i}") for i in range(6)]]
        act = d[:, [c(f"leg_act_{i}") for i in range(6)]]
        err = (cmd - act)[active]
        out["leg_tracking_rms_m"] = float(np.sqrt((err**2).mean()))
        out["leg_tracking_max_m"] = float(np.abs(err).max())
        # per contact: episodes of true force > 1 N after the trigger
        f = np.linalg.norm(d[:, [c(f"F_S_S_true_{a}") for a in "xyz"]], axis=1)
        on = (f > 1.0) & active
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        el = d[:, c("E_loop")]
        contacts = []
        for a, b in zip(edges[::2], edges[1::2]):
            b = min(b, len(t) - 1)
            contacts.append({"t_start_s": float(t[a]), "t_end_s": float(t[b]), "E_loop_J": float(el[b] - el[max(a - 1, 0)])})
        out["contacts"] = contacts[:50]
    lim = d[:, c("limiter_flags")]
    out["limiter_active_steps"] = int((lim != 0).sum())
    out["servo_saturated_steps"] = int((d[:, c("servo_flags")] != 0).sum())
    out["sensor_saturated_steps"] = int((d[:, c("sensor_flags")] != 0).sum())
    plat = hs.platform
    out["stroke_min_m"] = float(plat.limits.length_min)
    out["stroke_max_m"] = float(plat.limits.length_max)
    return out


@dataclass
class RigState:
    """The docking simulator's state at home, at rest (shared by the in-process loop and `sdhs rig`)."""

    aux: np.ndarray
    md: np.ndarray
    rig: np.ndarray
    rig_p: np.ndarray
    rig_R: np.ndarray
    rws: np.ndarray
    servo_state: np.ndarray
    sss: np.ndarray
    rng: object
    w_meas: np.ndarray


def new_rig_state(system, hs: HilSetup) -> RigState:
    from sdhs.sensor.ft_sensor import sensor_init

    plat = hs.platform
    rig = np.zeros(U.NRIG)
    rig[U.RIG_LEGS : U.RIG_LEGS + 6] = plat.home_legs
    for j in range(U.NRING):
        rig[U.RIG_RING + 12 * j : U.RIG_RING + 12 * j + 6] = plat.home_legs
    rig_p = np.array(plat.home_p_GP_G, dtype=float)
    rig_R = np.array(plat.home_R_GP, dtype=float)
    rws = np.zeros(U.NRWS)
    U.plate_to_relative(system.bp, rig_p, rig_R, np.zeros(6), rws[U.RWS_REL : U.RWS_REL + 12])
    return RigState(
        system.mech.aux0.copy(), system.mech.md0.copy(), rig, rig_p, rig_R, rws, plat.new_servo_state(),
        sensor_init(hs.sensor), hs.sensor.make_rng(), np.zeros(6),
    )
