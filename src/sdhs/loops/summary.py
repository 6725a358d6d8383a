"""A run's summary (summary.json): duration, timing, energy budget, momentum, docking figures of merit."""

from __future__ import annotations

import numpy as np

from sdhs.dynamics import bodies
from sdhs.dynamics import outputs
from sdhs.loops.result import END_NONFINITE, END_OK, RunResult
from sdhs.mechanism import types as mechanism_types
from sdhs.model import scenario_of


def _norm3(cols, name, data):
    i = cols.index(f"{name}_x")
    return np.sqrt((data[:, i : i + 3] ** 2).sum(axis=1))


def settling_time(t: np.ndarray, force: np.ndarray, t_from: float, band: float) -> float | None:
    """Time after t_from from which |force| stays below band until the end (None if never)."""
    after = t >= t_from
    if not after.any():
        return None
    outside = np.nonzero(after & (np.abs(force) > band))[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last + 1 >= t.size:
        return None
    return float(t[last + 1] - t_from)


def docking_summary(kind, md: np.ndarray, columns: list[str], data: np.ndarray, end_code: int) -> dict:
    """The mechanism section of summary.json: peaks for every type; for a type with phases (its
    registry record) the final phase, the events' times, capture, extrema and settling."""
    out: dict = {"type": kind.name}
    t = data[:, columns.index("t")]
    F = _norm3(columns, "F_S_S", data)
    M = _norm3(columns, "M_S_S", data)
    out["peak_force_N"] = float(F.max())
    out["peak_torque_Nm"] = float(M.max())
    out["peak_force_time_s"] = float(t[int(F.argmax())])
    if not kind.phases:
        return out
    times = {}
    for name, slot in kind.event_slots.items():
        v = float(md[slot])
        times[name] = v if v >= 0.0 else None
    phase = int(md[kind.phase_slot])
    out["phase_names"] = list(kind.phases)
    out["final_phase"] = kind.phases[phase]
    out["phase_times"] = times
    out["captured"] = times.get("captured") is not None
    out["capture_time_s"] = times.get("captured")
    out["first_contact_s"] = times.get("contact")
    units = {c.name: c.unit for c in kind.columns}
    for name in kind.extrema:
        if name in columns:
            v = data[:, columns.index(name)]
            out[f"max_{name}_{units[name]}"] = float(v.max())
            out[f"min_{name}_{units[name]}"] = float(v.min())
    if out["captured"]:
        out["settling_time_s"] = settling_time(t, F, times["captured"], band=0.02 * out["peak_force_N"])
        out["settling_band_N"] = 0.02 * out["peak_force_N"]
    else:
        out["settling_time_s"] = None
    out["failure"] = kind.end_reasons.get(end_code) if end_code in kind.failures else None
    return out


def energy_balance(e0_kin: float, e0_st: float, e1_kin: float, e1_st: float, dissipated: dict,
                   work_in: dict) -> dict:
    """summary.json's ``energy``: the run's energy balance (J). ``residual_J`` = initial - final -
    dissipated + work put in by the drives (kinetic and stored; > 0: energy lost that no element
    accounts for, < 0: energy created), ``residual_rel`` = residual / (initial + work in), None
    (printed "n/a") when that is not positive. The report's energy figure draws the same residual,
    E_total(0) - E_total(t)."""
    e_in = e0_kin + e0_st + sum(work_in.values())
    residual = e0_kin + e0_st - (e1_kin + e1_st) - sum(dissipated.values()) + sum(work_in.values())
    return {
        "initial_kinetic_J": e0_kin,
        "initial_stored_J": e0_st,
        "final_kinetic_J": e1_kin,
        "final_stored_J": e1_st,
        "dissipated_J": dissipated,
        "work_in_J": work_in,
        "residual_J": residual,
        "residual_rel": residual / e_in if e_in > 0 else None,
    }


LOG_IN_SUMMARY = 200  #: located events listed in summary.json (the rest are counted)


def events_summary(kind, m, extra: dict) -> dict:
    """The summary's ``events``: whether the loop located the mechanism's events inside the step,
    how many it located, at how many located brackets it restarted a step (``restarts``: events
    at the same instant share one; a bracket whose far end does not show the sign change yet is
    followed by another), per event function (count, first and last time, s) and the
    first LOG_IN_SUMMARY of them in order (``log``: [time s, name])."""
    from sdhs.model.model import EV_COUNT, EV_SUBSTEPS, NLOG

    ev, log = extra.get("ev"), extra.get("ev_log")
    located = bool(m.locate_events) and kind.events is not None and ev is not None
    out: dict = {"located": located, "count": 0, "restarts": 0, "by_name": {}, "log": []}
    if not located:
        return out
    n = int(ev[EV_COUNT])
    kept = min(n, NLOG)
    by_name: dict = {}
    for t, slot in log[:kept]:
        name = kind.event_names[int(slot)] if int(slot) < len(kind.event_names) else f"event_{int(slot)}"
        e = by_name.setdefault(name, {"count": 0, "first_s": float(t), "last_s": float(t)})
        e["count"] += 1
        e["last_s"] = float(t)
    out["count"] = n
    out["restarts"] = int(ev[EV_SUBSTEPS])
    out["by_name"] = by_name
    out["log"] = [[float(t), kind.event_names[int(slot)] if int(slot) < len(kind.event_names) else f"event_{int(slot)}"]
                  for t, slot in log[: min(kept, LOG_IN_SUMMARY)]]
    out["log_complete"] = n <= LOG_IN_SUMMARY
    return out


def _vec(a) -> list[float]:
    return [float(v) for v in a]


def summarize(r: RunResult, startup_s: float | None = None) -> dict:
    """The summary of a run (summary.json; docs/telemetry.md lists its keys)."""
    m = r.model
    spec = scenario_of(m)
    kind = mechanism_types.by_code(m.mech_code)
    c = r.columns.index
    last = r.data[-1]
    # a HIL run's virtual bodies move from the DCU's start (first touch): its energy balance starts there
    i0, started = 0, True
    if "dcu_active" in r.columns:
        active = r.data[:, c("dcu_active")] > 0
        started = bool(active.any())
        i0 = int(np.argmax(active)) if started else r.data.shape[0] - 1
    first = r.data[i0]
    e0_kin, e0_st = float(first[c("E_kin")]), float(first[c("E_stored")])
    e1_kin, e1_st = float(last[c("E_kin")]), float(last[c("E_stored")])
    diss = {}
    for i, name in enumerate(kind.dissipation):
        diss[name] = float(last[outputs.C_DISS + i] - first[outputs.C_DISS + i])
    work = {}
    for j, name in enumerate(kind.drives):
        work[name] = float(last[outputs.C_WIN + j] - first[outputs.C_WIN + j])
    P0, P1 = first[outputs.C_PN : outputs.C_PN + 3], last[outputs.C_PN : outputs.C_PN + 3]
    L0, L1 = first[outputs.C_LN : outputs.C_LN + 3], last[outputs.C_LN : outputs.C_LN + 3]
    # linear momentum drift relative to the sum of the bodies' momentum magnitudes at t0
    vA, vB = first[c("v_NA_N_x") : c("v_NA_N_x") + 3], first[c("v_NB_N_x") : c("v_NB_N_x") + 3]
    p_scale = max(m.body[bodies.M_A] * np.linalg.norm(vA) + m.body[bodies.M_B] * np.linalg.norm(vB), 1e-300)
    l_scale = max(np.linalg.norm(L0), 1e-300)
    t_sim = r.steps * m.dt
    out = {
        "name": spec.name,
        "loop": "ideal",
        "model": spec.run.model,
        "integrator": spec.run.integrator,
        "step_s": m.dt,
        "duration_s": t_sim,
        "steps": r.steps,
        "rows": int(r.data.shape[0]),
        "end": {"code": int(r.end_code), "reason": r.end_reason, "completed": r.end_code == END_OK},
        "wall_time_s": r.wall_s,
        "realtime_factor": t_sim / r.wall_s if r.wall_s > 0 else None,
        "us_per_step": 1e6 * r.wall_s / r.steps if r.steps else None,
        "energy": {**energy_balance(e0_kin, e0_st, e1_kin, e1_st, diss, work), "from_s": float(first[c("t")])},
        "momentum": {
            "P_N_initial": _vec(P0),
            "P_N_final": _vec(P1),
            "L_N_initial": _vec(L0),
            "L_N_final": _vec(L1),
            "P_drift_rel": float(np.linalg.norm(P1 - P0) / p_scale),
            "L_drift_rel": float(np.linalg.norm(L1 - L0) / l_scale),
        },
    }
    if not started:  # the DCU never started: no balance to draw up (null, printed n/a)
        out["energy"].update(residual_J=None, residual_rel=None, from_s=None)
    out["mechanism"] = docking_summary(kind, r.extra["md"], r.columns, r.data, r.end_code)
    out["events"] = events_summary(kind, m, r.extra)
    if startup_s is not None:
        out["startup_s"] = startup_s
    return out


def failure_of(r: RunResult, summary: dict) -> str | None:
    """Why the run failed its requirements (exit code 1), or None."""
    kind = mechanism_types.by_code(r.model.mech_code)
    if r.end_code == END_NONFINITE:
        return r.end_reason
    if r.end_code in kind.failures:
        return f"docking failed: {r.end_reason} at t = {r.steps * r.model.dt:.3f} s"
    if scenario_of(r.model).run.require_capture and not summary.get("mechanism", {}).get("captured", False):
        return f"no capture within {r.steps * r.model.dt:.3f} s (run.require_capture is set)"
    return None
