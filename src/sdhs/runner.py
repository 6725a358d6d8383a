"""The run spine: System -> compiled simulation -> results folder."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from sdhs.config.loader import scenario_yaml
from sdhs.dynamics import outputs as O
from sdhs.loops.ideal import END_NONFINITE, END_OK, simulate
from sdhs.system import System

CHUNK_STEPS = 2000  #: steps per compiled call between progress updates


@dataclass
class RunResult:
    system: System
    columns: list[str]
    data: np.ndarray  #: (n_rows, n_cols) telemetry, one row per recorded step
    steps: int
    end_code: int
    end_reason: str
    wall_s: float  #: wall time of the simulation proper (compiled loop)
    extra: dict = field(default_factory=dict)

    def col(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]


def failure_of(r: "RunResult", summary: dict) -> str | None:
    """Why the run failed its requirements (exit code 1), or None."""
    from sdhs.mechanism.kernel import END_FAILURES

    if r.end_code == END_NONFINITE:
        return r.end_reason
    if r.end_code in END_FAILURES:
        return f"docking failed: {r.end_reason} at t = {r.steps * r.system.dt:.3f} s"
    if r.system.scenario.run.require_capture and not summary.get("mechanism", {}).get("captured", False):
        return f"no capture within {r.steps * r.system.dt:.3f} s (run.require_capture is set)"
    return None


def end_reason(code: int, mech_reasons: dict | None = None) -> str:
    if code == END_OK:
        return "completed"
    if code == END_NONFINITE:
        return "state became non-finite (NaN/inf): check parameters and step"
    return (mech_reasons or {}).get(code, f"mechanism event {code}")


def load_kernels(system: System) -> None:
    """Have the ideal loop's compiled kernels ready (loaded from numba's on-disk cache, or
    compiled) without advancing anything.

    The first call of a compiled function in a process loads its machine code from the cache
    (about 17 ms for the loop). That is start-up, not simulation: the command line calls this
    before it stops its start-up clock, and :func:`run_ideal` before it starts its wall clock
    (a few microseconds once loaded), so that ``wall_s`` measures the steps alone.
    """
    s = system
    w = O.Workspace()
    x = s.x0.copy()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    row = np.zeros((1, O.NCOL))
    O.fill_row(s.model, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0.0, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, row[0])
    simulate(s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0, 0, s.dt, 1, row, *w.args())


def run_ideal(system: System, progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run the ideal (full-digital) loop of a system; progress(steps_done, n_steps) between chunks."""
    s = system
    load_kernels(s)
    re = s.scenario.run.record_every
    n_rows = s.n_steps // re + 1
    rec = np.zeros((n_rows, O.NCOL))
    x = s.x0.copy()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    w = O.Workspace()
    O.fill_row(s.model, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0.0, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, rec[0])
    k = 0
    code = END_OK
    t0 = time.perf_counter()
    while k < s.n_steps:
        n = min(CHUNK_STEPS, s.n_steps - k)
        done, code = simulate(
            s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, k, n, s.dt, re, rec, *w.args()
        )
        k += done
        if progress is not None:
            progress(k, s.n_steps)
        if code != END_OK:
            break
    wall = time.perf_counter() - t0
    n_used = k // re + 1 + (1 if (code != END_OK and k % re) else 0)
    cols = O.column_names(s.mech.diss_names, s.mech.tel_names)
    return RunResult(
        s, cols, rec[:n_used], k, code, end_reason(code, s.mech.info.get("end_reasons")), wall, {"md": md, "x": x}
    )


def _vec(a) -> list[float]:
    return [float(v) for v in a]


def summarize(r: RunResult, startup_s: float | None = None) -> dict:
    s = r.system
    first, last = r.data[0], r.data[-1]
    c = r.columns.index
    e0_kin, e0_st = float(first[c("E_kin")]), float(first[c("E_stored")])
    e1_kin, e1_st = float(last[c("E_kin")]), float(last[c("E_stored")])
    diss = {}
    for i, name in enumerate(s.mech.diss_names):
        diss[name] = float(last[O.C_DISS + i] - first[O.C_DISS + i])
    e_in = e0_kin + e0_st
    residual = e_in - (e1_kin + e1_st + sum(diss.values()))
    P0, P1 = first[O.C_PN : O.C_PN + 3], last[O.C_PN : O.C_PN + 3]
    L0, L1 = first[O.C_PN + 3 : O.C_PN + 6], last[O.C_PN + 3 : O.C_PN + 6]
    # linear momentum drift relative to the sum of the bodies' momentum magnitudes at t0
    vA, vB = first[c("v_NA_N_x") : c("v_NA_N_x") + 3], first[c("v_NB_N_x") : c("v_NB_N_x") + 3]
    p_scale = max(s.bp[0] * np.linalg.norm(vA) + s.bp[1] * np.linalg.norm(vB), 1e-300)
    l_scale = max(np.linalg.norm(L0), 1e-300)
    t_sim = r.steps * s.dt
    out = {
        "name": s.scenario.name,
        "loop": "ideal",
        "model": s.scenario.run.model,
        "integrator": s.scenario.run.integrator,
        "step_s": s.dt,
        "duration_s": t_sim,
        "steps": r.steps,
        "rows": int(r.data.shape[0]),
        "end": {"code": int(r.end_code), "reason": r.end_reason, "completed": r.end_code == END_OK},
        "wall_time_s": r.wall_s,
        "realtime_factor": t_sim / r.wall_s if r.wall_s > 0 else None,
        "us_per_step": 1e6 * r.wall_s / r.steps if r.steps else None,
        "energy": {
            "initial_kinetic_J": e0_kin,
            "initial_stored_J": e0_st,
            "final_kinetic_J": e1_kin,
            "final_stored_J": e1_st,
            "dissipated_J": diss,
            "residual_J": residual,
            "residual_rel": residual / e_in if e_in > 0 else None,
        },
        "momentum": {
            "P_N_initial": _vec(P0),
            "P_N_final": _vec(P1),
            "L_N_initial": _vec(L0),
            "L_N_final": _vec(L1),
            "P_drift_rel": float(np.linalg.norm(P1 - P0) / p_scale),
            "L_drift_rel": float(np.linalg.norm(L1 - L0) / l_scale),
        },
    }
    from sdhs.analysis.docking import docking_summary

    out["mechanism"] = docking_summary(s.mech, r.extra["md"], r.columns, r.data, r.end_code)
    if startup_s is not None:
        out["startup_s"] = startup_s
    return out


def write_results(r: RunResult, out_dir: Path, summary: dict) -> dict[str, Path]:
    """Write scenario.yaml (resolved), telemetry.parquet, summary.json into out_dir."""
    from sdhs.telemetry.parquet import write_telemetry

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "scenario": out_dir / "scenario.yaml",
        "telemetry": out_dir / "telemetry.parquet",
        "summary": out_dir / "summary.json",
    }
    paths["scenario"].write_text(scenario_yaml(r.system.scenario))
    write_telemetry(paths["telemetry"], r.columns, r.data, {"scenario": r.system.scenario.name})
    paths["summary"].write_text(json.dumps(summary, indent=2) + "\n")
    return paths
