"""`sdhs run paper`: start-up vs simulation wall time, realtime factor, vs a scipy solve_ivp version.

The solve_ivp version integrates the same equations (the compiled wrench and dynamics kernel
called from Python as its right-hand side, the mechanism's discrete events applied at each
accepted step) with RK45 at rtol 1e-6 over the same span: it shows what an adaptive
general-purpose integrator driven from Python costs on this stiff, event-rich problem. Its
kernels are loaded (first calls) before its clock starts, as `sdhs run` loads its compiled loop
before the clock of its steps; it is timed 5 times and the median taken.

The --loop hil run is made once before the measured one, so that a cold compile cache (after an
edit of the kernels) is not measured.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _sdhs_run(extra=()):
    sdhs = str(Path(sys.executable).parent / "sdhs")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sdhs, "run", "paper", "--out", tmp, "-q", *extra], check=True, capture_output=True)
        wall = time.perf_counter() - t0
        s = json.loads((Path(tmp) / "summary.json").read_text())
    return wall, s


def solve_ivp_version(duration: float) -> tuple[float, int, int]:
    """(wall time s, accepted steps, right-hand side evaluations) of the solve_ivp version."""
    from scipy.integrate import solve_ivp

    from sdhs import build_system, load_scenario
    from sdhs.dynamics import layout as L
    from sdhs.dynamics.outputs import Workspace
    from sdhs.dynamics.two_body import M_RGB, W_PGB, W_VGB, W_WGB, deriv, relative_kinematics
    from sdhs.mechanism.kernel import NAUX, mech_update

    s = build_system(load_scenario("paper", [f"run.duration={duration}"]))
    w = Workspace()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    dx = np.zeros(L.NX)

    nfev = [0]

    def f(t, y):
        nfev[0] += 1
        deriv(s.model, s.bp, s.mech.mtype, s.mech.mp, md, y, ext, w.ws, w.wm, w.mws, dx)
        return dx.copy()

    def accept(t, y, md):
        relative_kinematics(s.model, s.bp, y, w.ws, w.wm)
        mech_update(s.mech.mtype, s.mech.mp, md, y[L.AUX : L.AUX + NAUX], w.ws[W_PGB : W_PGB + 3], w.wm[M_RGB],
                    w.ws[W_VGB : W_VGB + 3], w.ws[W_WGB : W_WGB + 3], w.mws, t)

    f(0.0, s.x0.copy())  # load the kernels (first calls) before the clock
    accept(0.0, s.x0.copy(), md.copy())
    nfev[0] = 0
    steps = 0
    t0 = time.perf_counter()
    solver = solve_ivp.__globals__["METHODS"]["RK45"](f, 0.0, s.x0.copy(), duration, rtol=1e-6, atol=1e-9, max_step=0.01)
    while solver.status == "running":
        solver.step()
        steps += 1
        accept(solver.t, np.ascontiguousarray(solver.y), md)
    return time.perf_counter() - t0, steps, nfev[0]


def run() -> dict:
    _sdhs_run()  # warm the compile cache
    walls, sims, startups = [], [], []
    for _ in range(5):
        wall, s = _sdhs_run()
        walls.append(wall)
        sims.append(s["wall_time_s"])
        startups.append(s["startup_s"])
    sim = statistics.median(sims)
    dur = s["duration_s"]
    ivps = [solve_ivp_version(dur) for _ in range(5)]
    ivp = statistics.median(v[0] for v in ivps)
    _sdhs_run(["--loop", "hil"])  # warm its compile cache
    _, h = _sdhs_run(["--loop", "hil"])
    return {
        "duration_s": dur,
        "command_wall_s": statistics.median(walls),
        "startup_s": statistics.median(startups),
        "simulation_wall_s": sim,
        "realtime_factor": dur / sim,
        "us_per_step": 1e6 * sim / s["steps"],
        "solve_ivp_wall_s": ivp,
        "solve_ivp_over_ours": ivp / sim,
        "solve_ivp_steps": ivps[0][1],
        "solve_ivp_rhs_evals": ivps[0][2],
        "steps": s["steps"],
        "hil_realtime_factor": h["realtime_factor"],
        "hil_us_per_step": h["us_per_step"],
    }


def report(r: dict) -> str:
    return "\n".join([
        f"sdhs run paper ({r['duration_s']:g} s simulated), medians of 5",
        f"  whole command          {r['command_wall_s']:8.3f} s  (start-up {r['startup_s']:.3f} s, report and files the rest)",
        f"  simulation proper      {r['simulation_wall_s']:8.3f} s  = {r['realtime_factor']:.0f}x realtime, {r['us_per_step']:.2f} us/step",
        f"  scipy solve_ivp RK45   {r['solve_ivp_wall_s']:8.3f} s  ratio {r['solve_ivp_over_ours']:.1f}x  (median of 5; "
        f"{r['solve_ivp_steps']} steps, {r['solve_ivp_rhs_evals']} wrench evaluations against {r['steps']} and {4 * r['steps']})",
        f"  --loop hil             {r['hil_realtime_factor']:.0f}x realtime, {r['hil_us_per_step']:.2f} us/step",
    ])


if __name__ == "__main__":
    print(report(run()))
