"""The in-process HIL loop (hil-sim): DCU -> SCU -> platform -> mechanism -> sensor at the loop step.

The same models as the ideal loop, closed the way the lab closes it: the trajectory planner
drives the platform from home to the initial pose of the scenario and on at the approach
velocity; the first sensor reading above ``hil.trigger_force`` starts the DCU from the plate's
pose and twist of that tick (bumpless); from then on the measured wrench drives the virtual
bodies, whose location q drives the platform. The contact is computed on the *actual* plate
pose (servo model, FK). The whole run happens inside :func:`hil_simulate` (compiled), calling
the units' tick kernels (:mod:`sdhs.units`) on one Model and one Data.

Energy observer: ``E_loop`` integrates the power the measured wrench delivers to the virtual
bodies minus the power the true wrench takes from the moving plate, ``W_meas . twist_virtual -
W_true . twist_actual``: the energy the loop creates (> 0) or destroys (< 0) relative to an
ideal loop (exactly zero there).

The HIL loops sample the contact at their tick, as the hardware does.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from sdhs.dynamics import outputs
from sdhs.dynamics.integrators import NSTAGE_MAX
from sdhs.dynamics.two_body import Measured, all_finite, evaluate
from sdhs.layout import Block, Layout, scalar
from sdhs.loops.result import END_NO_CONTACT, END_NONFINITE, END_RUNAWAY, RunResult, end_reason
from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.mechanism import types as mechanism_types
from sdhs.mechanism.slots import D_DRIVES, NDISS, NTEL, NXM
from sdhs.model import Data, Model, ModelError, has_hil, make_data, platform_of, scenario_of
from sdhs.model.model import (
    DST_ACTIVE,
    DST_ALPHA_PC,
    DST_ALPHA_PC_MAX,
    DST_E_PC,
    DST_F_PC,
    DST_P_PC,
    DST_PC_LIMITED,
    DST_PC_TICKS,
    DST_T_TRIGGER,
    HP_APPROACH,
    HP_HORIZON,
    RIG_LEGS,
    RIG_SENSOR,
    RIG_SERVO,
    RIG_STORED,
    RIG_W_S,
    RWS_REL,
)
from sdhs.units.dcu import dcu_start, dcu_tick, describe_runaway, observe, runaway_check
from sdhs.units.rig import rig_telemetry, rig_tick
from sdhs.units.scu import scu_tick

CHUNK_STEPS = 2000  #: ticks per compiled call between progress updates

#: The columns the HIL loops add to the telemetry row, after the ideal loop's (docs/telemetry.md)
HIL_ROW = Layout("telemetry.hil", [
    Block("p_GP_G_cmd", 3, "m", "G", "the location the SCU commanded (after compensation)", ("x", "y", "z")),
    Block("phi_cmd", 3, "rad", "", "its Cardan angles", ("alpha", "beta", "gamma")),
    Block("p_GP_G_act", 3, "m", "G", "the actual plate position (forward kinematics)", ("x", "y", "z")),
    Block("phi_act", 3, "rad", "", "its Cardan angles", ("alpha", "beta", "gamma")),
    Block("leg_cmd", 6, "m", "", "leg length commands"),
    Block("leg_act", 6, "m", "", "actual leg lengths"),
    Block("F_S_S_true", 3, "N", "S", "the true force at the sensor (before the sensor model)", ("x", "y", "z")),
    Block("M_S_S_true", 3, "N m", "S", "the true moment at the sensor", ("x", "y", "z")),
    scalar("E_loop", "J", "energy the loop has created (> 0) or destroyed (docs/hil.md)"),
    scalar("dcu_active", "-", "1 once the DCU has been triggered"),
    scalar("limiter_flags", "-", "the SCU limiter's flags (sdhs.platform.limits)"),
    scalar("servo_flags", "-", "the servo model's flags"),
    scalar("sensor_flags", "-", "the sensor model's saturation flags"),
    # the passivity controller (hil.passivity: controller; zeros otherwise), docs/hil.md
    scalar("E_pc", "J", "energy the passivity controller has removed so far (>= 0, never decreases)"),
    scalar("alpha_pc", "N s/m", "the controller's damping in this tick (0: not acting)"),
    scalar("P_pc", "W", "the power of its force on the virtual bodies in this tick, -alpha |v_S|^2 (<= 0)"),
    Block("F_pc_S", 3, "N", "S", "the controller's force at the sensor origin, in S (included in F_S_S)", ("x", "y", "z")),
])
HIL_COLUMNS = HIL_ROW.columns()
NHIL = HIL_ROW.size
C_HIL = outputs.NCOL
NCOL_HIL = outputs.NCOL + NHIL
H_QCMD = C_HIL + HIL_ROW.at("p_GP_G_cmd")
H_QACT = C_HIL + HIL_ROW.at("p_GP_G_act")
H_LCMD = C_HIL + HIL_ROW.at("leg_cmd")
H_LACT = C_HIL + HIL_ROW.at("leg_act")
H_WTRUE = C_HIL + HIL_ROW.at("F_S_S_true")
H_ELOOP = C_HIL + HIL_ROW.at("E_loop")
H_ACTIVE = C_HIL + HIL_ROW.at("dcu_active")
H_FLAGS = C_HIL + HIL_ROW.at("limiter_flags")
H_EPC = C_HIL + HIL_ROW.at("E_pc")


class HilSetupError(ModelError):
    """The HIL loop cannot be set up from this scenario (message names the field)."""


@njit(cache=True, _nrt=False, fastmath=False)
def hil_row(m, d, t, active, lflags, row):
    """The HIL loop's telemetry row (NCOL_HIL,) at time t: the DCU's virtual bodies with the wrench
    it used (their telemetry columns), the mechanism's energies and own values from the rig (the
    real mechanism), the commands, the actual platform, the true wrench, the observer and flags."""
    src = Measured(d.w_used)
    stored = evaluate(m.dynamics, m.body, src, d.x, d.md, d.kbuf[NSTAGE_MAX - 1], d.ws, d.wm, d.mws)
    outputs.record_row(m.dynamics, m.body, src, d.x, d.md, t, stored, d.ws, d.wm, d.mws, d.xi, d.out, row)
    rig = d.rig
    ediss = 0.0
    for i in range(D_DRIVES):
        row[outputs.C_DISS + i] = d.aux[NXM + i]
        ediss += d.aux[NXM + i]
    win = 0.0
    for i in range(D_DRIVES, NDISS):
        row[outputs.C_DISS + i] = d.aux[NXM + i]
        win += d.aux[NXM + i]
    row[outputs.C_ESTORED] = rig[RIG_STORED]
    row[outputs.C_EDISS] = ediss
    row[outputs.C_ETOTAL] = row[outputs.C_EKIN] + rig[RIG_STORED] + ediss - win
    rig_telemetry(m, d, row[outputs.C_TEL : outputs.C_TEL + NTEL])
    for i in range(6):
        row[H_QCMD + i] = d.q_cmd[i]
        row[H_LCMD + i] = d.legs_cmd[i]
        row[H_LACT + i] = rig[RIG_LEGS + i]
        row[H_WTRUE + i] = rig[RIG_W_S + i]
    for i in range(3):
        row[H_QACT + i] = d.rig_p[i]
    R_to_cardan_yzx(d.rig_R, row[H_QACT + 3 : H_QACT + 6])
    row[H_ELOOP] = d.e_loop[0]
    row[H_ACTIVE] = 1.0 if active else 0.0
    row[H_FLAGS] = lflags
    row[H_FLAGS + 1] = rig[RIG_SERVO]
    row[H_FLAGS + 2] = rig[RIG_SENSOR]
    dst = d.dst
    row[H_EPC] = dst[DST_E_PC]
    row[H_EPC + 1] = dst[DST_ALPHA_PC]
    row[H_EPC + 2] = dst[DST_P_PC]
    for i in range(3):
        row[H_EPC + 3 + i] = dst[DST_F_PC + i]


@njit(cache=True, _nrt=False, fastmath=False)
def hil_simulate(m, d, k0, n_steps, rec):
    """Run ticks k0 .. k0+n_steps-1 (tick k: t_k -> t_{k+1}); returns (ticks done, end code).

    Tick k's end state goes to row (k+1) // record_every when (k+1) % record_every == 0 (and the
    tick that ends the run to the row after its last recorded one)."""
    dt = m.dt
    re = m.record_every
    n_plan = m.plan_q.shape[0]
    rel = d.rws[RWS_REL : RWS_REL + 12]
    for j in range(n_steps):
        k = k0 + j  # this tick starts at t_k and ends at t_{k+1}
        t = k * dt
        if d.dst[DST_ACTIVE] != 0.0:
            # runaway detection on the sample the DCU is about to use and the energy so far (the
            # distributed DCU checks the same values in its tick k)
            rc = runaway_check(m, d.w_meas, d.e_loop[0])
            if rc != 0:
                return j, END_RUNAWAY + rc
        active = dcu_tick(m, d, k, t)
        if not active and k >= n_plan - 1:
            return j, END_NO_CONTACT
        if not all_finite(d.x):
            return j, END_NONFINITE
        lflags = scu_tick(m, d, d.q, d.twist, d.twist_prev, True)
        for i in range(6):
            d.twist_prev[i] = d.twist[i]
        code = rig_tick(m, d, d.legs_cmd, d.rates_cmd, t + dt)
        if active:
            # energy observer (measurable signals only): the wrench the DCU applied, times the
            # difference of the virtual and the actual relative twist of B (d.ws holds the DCU's
            # kinematics at t_{k+1} after dcu_tick; rel the rig's); none with hil.passivity: off
            observe(m, d, rel)
        kk = k + 1
        if kk % re == 0 or code != 0:
            r = kk // re if kk % re == 0 else kk // re + 1
            if r < rec.shape[0]:
                hil_row(m, d, t + dt, active, lflags, rec[r])
        if code != 0:
            return j + 1, code
    return n_steps, 0


def hil_columns(m: Model) -> list[str]:
    """The HIL telemetry's column names for a Model: the ideal loop's columns of its mechanism
    type, then :data:`HIL_COLUMNS`."""
    kind = mechanism_types.by_code(m.mech_code)
    return outputs.column_names(kind.dissipation, kind.telemetry_names, kind.drives) + list(HIL_COLUMNS)


def hil_initial(m: Model, d: Data, row) -> None:
    """The HIL loop's start (the DCU's bodies on the planner's first pose, the SCU's command at
    home) and its row 0 (time 0, before the first tick)."""
    dcu_start(m, d, m.plan_q[0], m.plan_twist[0])
    d.q_cmd[:] = m.plan_q[0]
    d.legs_cmd[:] = m.home_legs
    hil_row(m, d, 0.0, False, 0.0, row)


def run_hil(m: Model, progress=None) -> RunResult:
    """Run the in-process HIL loop of a Model built with its HIL parts; a RunResult like the
    ideal loop's, with the HIL columns (:data:`HIL_COLUMNS`)."""
    if not has_hil(m):
        raise HilSetupError("the Model has no approach plan: build it with build_model(scenario, hil=True)")
    d = make_data(m)
    re = m.record_every
    rec = np.zeros((m.n_steps // re + 1, NCOL_HIL))
    hil_initial(m, d, rec[0])
    hil_simulate(m, make_data(m), 0, 0, rec[:0])  # loaded (or compiled): start-up, not simulation
    k = 0
    code = 0
    t0 = time.perf_counter()
    while k < m.n_steps:
        n = min(CHUNK_STEPS, m.n_steps - k)
        done, code = hil_simulate(m, d, k, n, rec)
        k += done
        if progress is not None:
            progress(k, m.n_steps)
        if code != 0:
            break
    wall = time.perf_counter() - t0
    n_used = k // re + 1 + (1 if (code != 0 and k % re) else 0)
    kind = mechanism_types.by_code(m.mech_code)
    extra = {"md": d.md, "x": d.x, "aux": d.aux, "dst": d.dst, "e_loop": float(d.e_loop[0])}
    if END_RUNAWAY < code <= END_RUNAWAY + 6:
        extra["runaway"] = dict(describe_runaway(m, code - END_RUNAWAY, d.w_meas, d.e_loop[0]), t=k * m.dt)
    return RunResult(m, hil_columns(m), rec[:n_used], k, code, end_reason(code, kind.end_reasons), wall, extra)


def passivity_summary(mode: str, dst, e_loop: float, dt: float) -> dict:
    """summary.json's ``hil.passivity``: the mode and, from the DCU's state ``dst`` (DCU_STATE),
    the energy the controller removed (J), its largest damping (N s/m), the time it acted and
    the time its force bound limited it (s); ``E_loop_uncontrolled_J``: E_loop + removed_J, the
    energy the loop created before the controller's dissipation (null with ``off``)."""
    removed = float(dst[DST_E_PC])
    return {
        "mode": mode,
        "removed_J": removed,
        "max_alpha_N_s_per_m": float(dst[DST_ALPHA_PC_MAX]),
        "acting_s": float(dst[DST_PC_TICKS]) * dt,
        "force_limited_s": float(dst[DST_PC_LIMITED]) * dt,
        "E_loop_uncontrolled_J": e_loop + removed if mode != "off" else None,
    }


def hil_summary(r: RunResult) -> dict:
    """The HIL part of summary.json: trigger, energy observer, passivity controller, tracking,
    limiter activity."""
    m = r.model
    spec = scenario_of(m)
    dst = r.extra["dst"]
    observed = spec.hil.passivity != "off"
    c = r.columns.index
    d = r.data
    t = d[:, c("t")]
    active = d[:, c("dcu_active")] > 0
    out = {
        "platform_model": spec.hil.platform_model,
        "compensation": spec.hil.compensation.method,
        "prediction_horizon_s": float(m.hil[HP_HORIZON]),
        "approach_time_s": float(m.hil[HP_APPROACH]),
        "triggered": bool(dst[DST_ACTIVE]),
        "trigger_time_s": float(dst[DST_T_TRIGGER]) if dst[DST_ACTIVE] else None,
        "E_loop_J": float(r.extra["e_loop"]) if observed else None,
        "runaway": r.extra.get("runaway"),  # what stopped the run, if a runaway limit did (docs/hil.md)
        "passivity": passivity_summary(spec.hil.passivity, dst, float(r.extra["e_loop"]), m.dt),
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
            e_contact = float(el[b] - el[max(a - 1, 0)]) if observed else None
            contacts.append({"t_start_s": float(t[a]), "t_end_s": float(t[b]), "E_loop_J": e_contact})
        out["contacts"] = contacts[:50]
    lim = d[:, c("limiter_flags")]
    out["limiter_active_steps"] = int((lim != 0).sum())
    out["servo_saturated_steps"] = int((d[:, c("servo_flags")] != 0).sum())
    out["sensor_saturated_steps"] = int((d[:, c("sensor_flags")] != 0).sum())
    plat = platform_of(m)
    out["stroke_min_m"] = float(plat.limits.length_min)
    out["stroke_max_m"] = float(plat.limits.length_max)
    out["stroke_margin_m"] = float(plat.limits.stroke_margin)
    return out
