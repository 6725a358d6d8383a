"""`sdhs run paper`: start-up vs simulation wall time, realtime factor, against scipy solve_ivp
versions of the same hybrid model and job.

sdhs: `sdhs run paper` as a subprocess (12 s simulated, RK4 at 1 ms, the mechanism's update and a
telemetry row at every step), timed PAIRS (11) times, medians; its summary gives the start-up and
the simulation proper (``wall_time_s``).

The solve_ivp versions do the same job the way scipy is used for a hybrid model. scipy's RK45
solver object is stepped adaptively with its dense output; for every grid time t_k = k dt inside
an accepted step (sdhs applies the mechanism's update at each t_k and records a row there) the
driver evaluates y(t_k), runs the update on it with its diagnostic evaluation, and records the
base telemetry row at t_k. When the update changed the discrete state md (15 times in the paper
case: contact onsets and ends, capture, latch closed, retraction start and end, the aligned
check), the solver is restarted at t_k from y(t_k) with the new md, so that no step integrates
across a change of md. Two right-hand sides, each timed 5 times (medians), from the solver's
creation to the last row:

* (a) "NumPy reference": ``rhs``, ``update`` and ``base_row`` of tests/reference_docking.py,
  plain NumPy/SciPy: what someone writes with scipy without sdhs.
* (b) "compiled kernels": sdhs's kernels called from Python as the ideal loop
  (sdhs.loops.ideal.simulate) calls them each step: two_body.rhs_kernel as the right-hand side;
  at each grid time two_body.evaluate_kernel (the state with the mechanism's diagnostics),
  mechanism.dispatch.update on that evaluation (the state evaluated again if it changed md) and
  outputs.record_row from the evaluation: the cost of the driver itself. The kernels are loaded
  (first calls) before the clock, as `sdhs run` loads its loop before its clock.

Accuracy, on the paper's Fig. 7 quantities p_AB_G_x, p_AB_G_y (m), phi_beta (rad), F_S_S_x (N):
the largest absolute difference over the common 1 ms grid, 0-12 s, from two references:

* "fine": `sdhs run paper` with RK6 at 0.25 ms (its events sampled every 0.25 ms);
* "1 ms events": the same hybrid model (events sampled on the 1 ms grid) integrated by the
  driver above with DOP853 at rtol 1e-12, atol 1e-14 and the compiled kernels.

Against the fine reference every run that samples its events at 1 ms has the same error, that of
the sampling (the retraction's start and stop, seen up to 2 ms later than at 0.25 ms, move
F_S_S_x by about 260 N), whatever its integrator. The second reference measures the integration
error. The paper case's first touch falls on a grid time in exact arithmetic (a 5 mm gap at
0.1 m/s: 0.05 s), so round-off decides whether a run sees it at 0.05 s or at 0.051 s; that
changes the recorded onset speed (the Hunt-Crossley damping's v0: 0.05 or 0.04998 m/s) and the
run by about 5e-6 m in p_AB_G_x and 1.7 N in F_S_S_x. Both are solutions of the hybrid model. The
1 ms-event solution is therefore computed at each of the tolerances 1e-12, 3e-12, 1e-11, 1e-13
(atol 1e-2 rtol), which see the first touch at 0.05 s or at 0.051 s, and each run is compared with
the first of them that sees it when the run does; the report gives how far those that see it at
the same time are apart (their convergence: within about 3e-11 m and 1e-5 N) and every run's
event times (the NumPy reference, with its own round-off, sees the first touch at 0.051 s). (The
latch closing, 20 ms after the capture, is another such grid time; it moves only the "latched"
time, not the retraction's start, and the runs by less than 1e-8 m.)

RK45 at rtol 1e-8, atol 1e-12 (on the states in SI units) is as accurate as sdhs's RK4 at 1 ms:
below it in all four quantities (measured: RK4 5.9e-7 m, 1.7e-8 m, 1.8e-8 rad, 0.017 N; RK45
3.5e-9 m, 1.2e-9 m, 2.4e-9 rad, 5.7e-4 N). At rtol 1e-7 (atol 1e-11) it is up to 3x and at 1e-6
(atol 1e-9) up to 10x less accurate than RK4. Its wall time hardly depends on rtol (with the
compiled kernels 0.19 s at 1e-6, 0.22 s at 1e-8): the work at the 12000 grid times dominates.

Event location (``run.locate_events``, on by default). The runs above sample the mechanism's
events on the 1 ms grid, as `sdhs run paper --set run.locate_events=false` does; with location
on, sdhs finds each event inside its step and restarts the step there (sdhs.loops.ideal). The
bench times both in PAIRS (11) interleaved pairs, the order swapped from one pair to the next,
and gives the cost of location as the ratio of their median simulation wall times (on this
shared 2-core VM one command's simulation time varies by up to 2x from one command to the next,
and 5 pairs did not settle the ratio). It gives the accuracy of the located 1 ms run against the
fine reference with located events as well ("closer": the grid run's error from the grid-event
fine reference over the located run's from the located one). The solve_ivp versions do the
grid-event job and are compared with the grid-event run.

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

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 5
PAIRS = 11  #: located and grid `sdhs run paper` commands, interleaved (the location's cost)
RTOL, ATOL = 1e-8, 1e-12  #: RK45's tolerances: the accuracy of sdhs's RK4 at 1 ms (module docstring)
MS_EVENTS_RTOL = (1e-12, 3e-12, 1e-11, 1e-13)  #: DOP853 tolerances tried for the 1 ms-event solution
FIG7 = ("p_AB_G_x", "p_AB_G_y", "phi_beta", "F_S_S_x")
FINE = ["--set", "run.integrator=rk6", "--set", "run.step=0.00025"]
GRID = ["--set", "run.locate_events=false"]  #: the events sampled on the step's grid (no location)


def _sdhs_run(extra=(), columns=()):
    """(command wall time s, summary, {column: values} of the telemetry) of `sdhs run paper`."""
    sdhs = str(Path(sys.executable).parent / "sdhs")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        done = subprocess.run([sdhs, "run", "paper", "--out", tmp, "-q", *extra], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"sdhs run paper {' '.join(extra)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
        wall = time.perf_counter() - t0
        s = json.loads((Path(tmp) / "summary.json").read_text())
        tel = {}
        if columns:
            import pyarrow.parquet as pq

            table = pq.read_table(Path(tmp) / "telemetry.parquet", columns=["t", *columns])
            tel = {c: table.column(c).to_numpy() for c in ("t", *columns)}
    return wall, s, tel


# ---- the solve_ivp versions ------------------------------------------------------------------


class ReferenceModel:
    """(a): the plain NumPy/SciPy model of tests/reference_docking.py."""

    def __init__(self, m):
        if str(ROOT / "tests") not in sys.path:
            sys.path.insert(0, str(ROOT / "tests"))
        import reference_docking

        self.R = reference_docking
        self.ref = reference_docking.DockingRef.of(m)
        self.md = m.md0.copy()

    def rhs(self, t, y):
        return self.R.rhs(y, self.md, self.ref)[0]

    def event(self, t, y):
        """The update at t (md changed in place) and the row recorded after it: (end code, base row)."""
        R, md = self.R, self.md
        ev = R.rhs(y, md, self.ref)
        before = md.copy()
        code = R.update(y, md, t, self.ref, diag=ev[2])
        if not np.array_equal(md, before):
            ev = R.rhs(y, md, self.ref)
        return code, R.base_row(y, md, t, self.ref, evaluated=ev)

    def row(self, t, y):
        return self.R.base_row(y, self.md, t, self.ref)


class KernelModel:
    """(b): sdhs's compiled kernels called from Python, one Model and its Data."""

    def __init__(self, m):
        from sdhs.dynamics import outputs
        from sdhs.dynamics import two_body
        from sdhs.dynamics.state import AUX, NX
        from sdhs.mechanism import dispatch
        from sdhs.mechanism.slots import NAUX
        from sdhs.model import make_data

        self.m, self.outputs, self.two_body, self.dispatch = m, outputs, two_body, dispatch
        self.d = make_data(m)
        self.md = self.d.md
        self.aux = slice(AUX, AUX + NAUX)
        self.nx = NX
        self.dx = np.zeros(NX)  # the evaluations' derivative (not used)
        self.full_row = np.zeros(outputs.NCOL)

    def rhs(self, t, y):
        m, d = self.m, self.d
        dy = np.empty(self.nx)
        self.two_body.rhs_kernel(m.dynamics, m.body, m.mech, y, self.md, dy, d.mws)
        return dy

    def _evaluate(self, y):
        m, d = self.m, self.d
        return self.two_body.evaluate_kernel(m.dynamics, m.body, m.mech, y, self.md, self.dx, d.ws, d.wm, d.mws)

    def _record(self, t, y, stored):
        m, d = self.m, self.d
        self.outputs.record_row(m.dynamics, m.body, m.mech, y, self.md, t, stored, d.ws, d.wm, d.mws, d.xi, d.out,
                          self.full_row)  # fmt: skip
        return self.full_row[: self.outputs.NBASE]

    def event(self, t, y):
        md = self.md
        stored = self._evaluate(y)
        before = md.copy()
        code = self.dispatch.update(self.m.mech, md, y[self.aux], self.d.mws, t)
        if not np.array_equal(md, before):  # as the loop: the row sees the new md
            stored = self._evaluate(y)
        return code, self._record(t, y, stored)

    def row(self, t, y):
        return self._record(t, y, self._evaluate(y))


def drive(model, m, method, rtol, atol):
    """The hybrid run with a scipy solver object (module docstring). Returns (wall time s, accepted
    steps, the solver's rhs evaluations, restarts, base rows (n_steps + 1, NBASE), final md)."""
    nfev = 0

    def fun(t, y):
        nonlocal nfev
        nfev += 1
        return model.rhs(t, y)

    n, dt = m.n_steps, m.dt
    t_end = n * dt
    t0 = time.perf_counter()
    rows = [model.row(0.0, m.x0.copy()).copy()]
    solver = method(fun, 0.0, m.x0.copy(), t_end, rtol=rtol, atol=atol)
    steps = restarts = 0
    k, code = 1, 0
    while k <= n and code == 0:
        solver.step()
        if solver.status == "failed":
            raise RuntimeError(f"{method.__name__} failed at t = {solver.t}: {solver.message}")
        steps += 1
        y_of = solver.dense_output()
        while k <= n and k * dt <= solver.t:
            t_k = k * dt
            y_k = y_of(t_k)
            before = model.md.copy()
            code, row = model.event(t_k, y_k)
            rows.append(row.copy())
            k += 1
            if code != 0:
                break
            if not np.array_equal(model.md, before):  # the rest of this step was integrated with the old md
                solver = method(fun, t_k, y_k, t_end, rtol=rtol, atol=atol)
                restarts += 1
                break
    return time.perf_counter() - t0, steps, nfev, restarts, np.array(rows), model.md


def _load_kernels(m):
    """First calls of the compiled kernels the driver uses (loads them from numba's cache)."""
    k = KernelModel(m)
    k.rhs(0.0, m.x0.copy())
    k.event(m.dt, m.x0.copy())


def _columns(rows):
    from sdhs.dynamics.outputs import BASE_COLUMNS

    return {c: rows[:, BASE_COLUMNS.index(c)] for c in ("t", *FIG7)}


def _on_ms_grid(tel, step):
    """The 1 ms grid rows (0..12 s) of a telemetry recorded every `step` s."""
    every = int(round(1e-3 / step))
    out = {c: v[::every] for c, v in tel.items()}
    assert np.allclose(out["t"], 1e-3 * np.arange(len(out["t"])), atol=1e-9)
    return out


def _errors(run, ref):
    """Largest |run - ref| over the common 1 ms grid, per Fig. 7 quantity."""
    assert len(run["t"]) == len(ref["t"]) and np.allclose(run["t"], ref["t"], atol=1e-9)
    return {c: float(np.abs(run[c] - ref[c]).max()) for c in FIG7}


def _event_times(md):
    """The grid times (s) of the mechanism's events in a final md (-1: not reached)."""
    from sdhs.mechanism import probe_cone

    slots = {"contact": probe_cone.MD_T_CONTACT, "capture": probe_cone.MD_T_CAPTURE, "latched": probe_cone.MD_T_CUSHION,
             "retraction_start": probe_cone.MD_T_RET0, "retraction_end": probe_cone.MD_T_RET1, "aligned": probe_cone.MD_T_ALIGNED}  # fmt: skip
    return {k: round(float(md[i]), 6) for k, i in slots.items()}


def _ms_event_solutions(m):
    """{first-touch time: {"rtol", "events", "fig7", "spread"}}: the 1 ms-event solution at the first
    tolerance of MS_EVENTS_RTOL that sees the first touch at that grid time; "spread": the largest
    differences from it of the others that see it there (None if there is none)."""
    from scipy.integrate import DOP853

    sols = {}
    for rtol in MS_EVENTS_RTOL:
        _, _, _, _, rows, md = drive(KernelModel(m), m, DOP853, rtol, 1e-2 * rtol)
        ev, fig7 = _event_times(md), _columns(rows)
        sol = sols.setdefault(ev["contact"], {"rtol": rtol, "events": ev, "fig7": fig7, "spread": None})
        if sol["fig7"] is not fig7:
            e = _errors(fig7, sol["fig7"])
            sol["spread"] = e if sol["spread"] is None else {c: max(e[c], sol["spread"][c]) for c in FIG7}
    return sols


def solve_ivp_version(model_class, m, repeats):
    """Median wall time, the counts and the results of `repeats` runs of the driver with RK45 at (RTOL, ATOL)."""
    from scipy.integrate import RK45

    runs = [drive(model_class(m), m, RK45, RTOL, ATOL) for _ in range(repeats)]
    _, steps, nfev, restarts, rows, md = runs[0]  # the runs are the same but for their wall times
    return {
        "wall_s": statistics.median(r[0] for r in runs),
        "walls_s": [r[0] for r in runs],
        "steps": steps,
        "rhs_evals": nfev,
        "restarts": restarts,
        "events": _event_times(md),
        "fig7": _columns(rows),
    }


def _phase_events(s):
    pt = s["mechanism"]["phase_times"]
    return {k: round(float(pt[name]), 6) for k, name in (
        ("contact", "contact"), ("capture", "captured"), ("latched", "cushioning_aligning"),
        ("retraction_start", "retraction_start"), ("retraction_end", "retraction_end"), ("aligned", "aligned"),
    )}  # fmt: skip


def run() -> dict:
    from sdhs import build_model, load_scenario

    _sdhs_run()  # warm the compile cache
    walls, sims, startups, sims_grid = [], [], [], []
    for i in range(PAIRS):  # located and grid runs interleaved (ABBA), so that both see the same machine
        if i % 2:
            _, s_grid, tel_grid = _sdhs_run(GRID, FIG7)
            sims_grid.append(s_grid["wall_time_s"])
        wall, s, tel = _sdhs_run(columns=FIG7)
        walls.append(wall)
        sims.append(s["wall_time_s"])
        startups.append(s["startup_s"])
        if not i % 2:
            _, s_grid, tel_grid = _sdhs_run(GRID, FIG7)
            sims_grid.append(s_grid["wall_time_s"])
    sim = statistics.median(sims)
    sim_grid = statistics.median(sims_grid)
    dur = s["duration_s"]
    ours = _on_ms_grid(tel, s["step_s"])
    ours_events = _phase_events(s)
    grid = _on_ms_grid(tel_grid, s_grid["step_s"])
    grid_events = _phase_events(s_grid)
    _, s_fine, tel_fine = _sdhs_run(FINE, FIG7)
    fine = _on_ms_grid(tel_fine, s_fine["step_s"])
    _, s_fine_grid, tel_fine_grid = _sdhs_run(FINE + GRID, FIG7)
    fine_grid = _on_ms_grid(tel_fine_grid, s_fine_grid["step_s"])

    model = build_model(load_scenario("paper"))
    assert model.n_steps == s["steps"] and model.dt == s["step_s"]
    _load_kernels(model)
    ms_events = _ms_event_solutions(model)

    def accuracy(fig7, events, fine_ref=fine_grid):
        out = {"fine": _errors(fig7, fine_ref), "1ms_events": None, "1ms_events_rtol": None}
        sol = ms_events.get(events["contact"])
        if sol is not None:
            out["1ms_events"], out["1ms_events_rtol"] = _errors(fig7, sol["fig7"]), sol["rtol"]
        return out

    ivp = {}
    for name, model_class in (("compiled", KernelModel), ("numpy", ReferenceModel)):
        v = solve_ivp_version(model_class, model, REPEATS)
        v["error"] = accuracy(v.pop("fig7"), v["events"])
        v["over_ours"] = v["wall_s"] / sim_grid
        ivp[name] = v

    located = _errors(ours, fine)
    error_grid = accuracy(grid, grid_events)
    _sdhs_run(["--loop", "hil"])  # warm its compile cache
    _, h, _ = _sdhs_run(["--loop", "hil"])
    return {
        "repeats": REPEATS,
        "pairs": PAIRS,
        "duration_s": dur,
        "command_wall_s": statistics.median(walls),
        "startup_s": statistics.median(startups),
        "simulation_wall_s": sim,
        "simulation_walls_s": sims,
        "realtime_factor": dur / sim,
        "us_per_step": 1e6 * sim / s["steps"],
        "grid_simulation_wall_s": sim_grid,
        "grid_simulation_walls_s": sims_grid,
        "grid_realtime_factor": dur / sim_grid,
        "location_cost": sim / sim_grid - 1.0,
        "events_located": s["events"]["count"],
        "steps": s["steps"],
        "rhs_evals": 4 * s["steps"],
        "events": ours_events,
        "grid_events": grid_events,
        "fine_events": _phase_events(s_fine),
        "error_located": located,
        "error": error_grid,
        "closer": {c: error_grid["fine"][c] / located[c] for c in FIG7},
        "solve_ivp_rtol": RTOL,
        "solve_ivp_atol": ATOL,
        "solve_ivp": ivp,
        "ms_event_solutions": {str(c): {k: v for k, v in sol.items() if k != "fig7"} for c, sol in ms_events.items()},
        "hil_realtime_factor": h["realtime_factor"],
        "hil_us_per_step": h["us_per_step"],
    }


NAMES = {"numpy": "solve_ivp, NumPy reference", "compiled": "solve_ivp, compiled kernels"}


def report(r: dict) -> str:
    n = r["repeats"]

    def err(e):
        return " ".join(f"{e[c]:9.2e}" for c in FIG7)

    def events(ev):
        return ", ".join(f"{k} {v:g}" for k, v in ev.items())

    lines = [
        f"sdhs run paper ({r['duration_s']:g} s simulated), medians of {r['pairs']} (located and grid interleaved)",
        f"  whole command          {r['command_wall_s']:8.3f} s  (start-up {r['startup_s']:.3f} s, "
        "report and files the rest)",
        f"  simulation proper      {r['simulation_wall_s']:8.3f} s  = {r['realtime_factor']:.0f}x realtime, "
        f"{r['us_per_step']:.2f} us/step ({r['events_located']} events located)",
        f"  without event location {r['grid_simulation_wall_s']:8.3f} s  = {r['grid_realtime_factor']:.0f}x realtime"
        f" (run.locate_events=false): location costs {100 * r['location_cost']:+.1f} %",
        f"  --loop hil             {r['hil_realtime_factor']:.0f}x realtime, {r['hil_us_per_step']:.2f} us/step",
        "",
        f"the same hybrid job with scipy: RK45 solver object (rtol {r['solve_ivp_rtol']:g}, "
        f"atol {r['solve_ivp_atol']:g}), its dense output at each 1 ms grid time,",
        "the mechanism's update (with its evaluation) and the base telemetry row there, a restart where the update"
        f" changed md; wall time median of {n}",
        f"  {'':28s}{'wall s':>8s} {'/ sdhs':>7s} {'steps':>6s} {'rhs evals':>9s} {'restarts':>8s}",
        f"  {'sdhs RK4 1 ms, grid events':28s}{r['grid_simulation_wall_s']:8.3f} {1.0:6.1f}x {r['steps']:6d} "
        f"{r['rhs_evals']:9d} {'-':>8s}",
    ]
    for key in ("numpy", "compiled"):
        v = r["solve_ivp"][key]
        lines.append(f"  {NAMES[key]:28s}{v['wall_s']:8.3f} {v['over_ours']:6.1f}x {v['steps']:6d} {v['rhs_evals']:9d} "
                     f"{v['restarts']:8d}")  # fmt: skip
    lines += [
        "  (rhs evals: the integrator's. The solve_ivp versions evaluate the model again at each of the 12000 grid"
        " times, for the update and the row)",
        "",
        "accuracy: largest |difference| over the 1 ms grid, 0-12 s, from the fine reference (sdhs RK6 at 0.25 ms)"
        " and from the 1 ms-event solution (DOP853) that sees the first touch when the run does",
        f"  {'':28s}{'from':16s}" + " ".join(f"{c:>9s}" for c in FIG7),
    ]
    lines.append(f"  {'sdhs RK4 1 ms, located':28s}{'fine, located':16s}{err(r['error_located'])}")
    lines.append(f"  {'  closer than on the grid':28s}{'':16s}" + " ".join(f"{r['closer'][c]:8.0f}x" for c in FIG7))
    lines.append("  (below: the events sampled on the step's grid, run.locate_events=false, as the fine reference)")
    runs = [("sdhs RK4 1 ms, grid events", r["error"], r["grid_events"])]
    runs += [(NAMES[k], r["solve_ivp"][k]["error"], r["solve_ivp"][k]["events"]) for k in ("numpy", "compiled")]
    for label, e, ev in runs:
        lines.append(f"  {label:28s}{'fine':16s}{err(e['fine'])}")
        if e["1ms_events"] is None:
            lines.append(f"  {'':28s}(no 1 ms-event solution sees the first touch at {ev['contact']:g} s)")
        else:
            lines.append(f"  {'':28s}{'1 ms, rtol %g' % e['1ms_events_rtol']:16s}{err(e['1ms_events'])}")
    for contact, sol in r["ms_event_solutions"].items():
        if sol["spread"] is not None:
            lines.append(f"  (the 1 ms-event solutions that see the first touch at {contact} s agree within"
                         f" {err(sol['spread']).strip()})")  # fmt: skip
    lines += ["event times (s):", f"  {'sdhs RK4 1 ms, located':28s}{events(r['events'])}",
              f"  {'sdhs RK6 0.25 ms, located':28s}{events(r['fine_events'])}",
              f"  {'sdhs RK4 1 ms, grid events':28s}{events(r['grid_events'])}"]
    for key in ("numpy", "compiled"):
        lines.append(f"  {NAMES[key]:28s}{events(r['solve_ivp'][key]['events'])}")
    for sol in r["ms_event_solutions"].values():
        lines.append(f"  {'1 ms-event, rtol %g' % sol['rtol']:28s}{events(sol['events'])}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(run()))
