"""Probe/cone mechanism kernel cost, on states taken along the paper run.

The paper preset is run once step by step; after every step its state x and the mechanism's
discrete state md are kept and sorted by phase: ``free`` (before the first touch),
``contact`` (touched, not yet latched; ``touching`` is the subset with the tip or the rod in
contact) and ``latched`` (captured, cushioning, aligned). For each phase, ns per call (median
over many short repetitions of a compiled loop over the phase's states; ``*_min`` the fastest
repetition) of:

* ``mech_eval``  the mechanism's wrench alone (the relative pose precomputed per state),
* ``deriv``      one wrench evaluation of the dynamics with the mechanism, through the scratch
  arrays (the general path; the run loop evaluates each step's accepted state once, with the
  mechanism's diagnostics, and its other three RK stages with deriv_stage),
* ``deriv_stage`` the same evaluation as an RK stage computes it (for the exact model with the
  probe/cone on scalars, the same numbers), timed in a loop compiled without reference counting
  like the integrator that calls it,
* ``deriv_ext``  the same dynamics with the external (sensor) wrench instead: the dynamics alone,
* ``update`` / ``telemetry``  mech_update and mech_telemetry, each re-running the mechanism's eval
  for its diagnostics (the run loop reads them from its one evaluation of the step instead).

And the whole paper run (``sdhs run paper``'s compiled loop, RK4 at 1 ms, one telemetry row per
step): us per step and the realtime factor. ``bench/mechanism_baseline.json``, when present,
holds an earlier run of this script; the report prints it beside the current numbers.

Run: python bench/bench_mechanism.py [--save-baseline]    (run() returns the numbers as a dict)
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

from sdhs.config.loader import load_scenario
from sdhs.dynamics import layout as L
from sdhs.dynamics import outputs as O
from sdhs.dynamics.two_body import EXTERNAL, M_RGB, W_PGB, W_VGB, W_WGB, deriv, deriv_stage, relative_kinematics
from sdhs.loops.ideal import simulate
from sdhs.mechanism import kernel as K
from sdhs.mechanism import probe_cone as PC
from sdhs.runner import run_ideal
from sdhs.system import build_system

HERE = Path(__file__).resolve().parent
BASELINE = HERE / "mechanism_baseline.json"
REPEATS = 151
CALLS_PER_REPEAT = 2000
PHASES = ("free", "contact", "touching", "latched")
KERNELS = ("mech_eval", "deriv", "deriv_stage", "deriv_ext", "update", "telemetry")


@njit(cache=True)
def _poses(model, bp, X, ws, wm, P, R, V, W):
    """The relative pose (p_GB_G, R_GB, v_GB_G, w_GB_G) of every state X[i] into P, R, V, W."""
    for i in range(X.shape[0]):
        relative_kinematics(model, bp, X[i], ws, wm)
        for j in range(3):
            P[i, j] = ws[W_PGB + j]
            V[i, j] = ws[W_VGB + j]
            W[i, j] = ws[W_WGB + j]
            for k in range(3):
                R[i, j, k] = wm[M_RGB, j, k]


# The loops copy each state into fixed arrays (element by element) rather than passing row
# views: a view costs a reference count round trip, which would be measured with the kernel.


@njit(cache=True, inline="always")
def _load(i, MD, AUX, P, R, V, W, md, aux, p, r, v, w):
    for j in range(md.shape[0]):
        md[j] = MD[i, j]
    for j in range(aux.shape[0]):
        aux[j] = AUX[i, j]
    for j in range(3):
        p[j] = P[i, j]
        v[j] = V[i, j]
        w[j] = W[i, j]
        for k in range(3):
            r[j, k] = R[i, j, k]


@njit(cache=True)
def _loop_eval(mtype, mp, MD, AUX, P, R, V, W, md, aux, p, r, v, w, ws, out_w, out_daux, n_calls):
    s = 0.0
    m = P.shape[0]
    for c in range(n_calls):
        _load(c % m, MD, AUX, P, R, V, W, md, aux, p, r, v, w)
        s += K.mech_eval(mtype, mp, md, aux, p, r, v, w, ws, out_w, out_daux)
    return s


@njit(cache=True)
def _loop_update(mtype, mp, MD, AUX, P, R, V, W, md, aux, p, r, v, w, ws, n_calls):
    s = 0
    m = P.shape[0]
    for c in range(n_calls):
        _load(c % m, MD, AUX, P, R, V, W, md, aux, p, r, v, w)
        s += K.mech_update(mtype, mp, md, aux, p, r, v, w, ws, 1.0)
    return s


@njit(cache=True)
def _loop_telemetry(mtype, mp, MD, AUX, P, R, V, W, md, aux, p, r, v, w, ws, tel, n_calls):
    s = 0.0
    m = P.shape[0]
    for c in range(n_calls):
        _load(c % m, MD, AUX, P, R, V, W, md, aux, p, r, v, w)
        K.mech_telemetry(mtype, mp, md, aux, p, r, v, w, ws, tel)
        s += tel[0]
    return s


@njit(cache=True)
def _loop_deriv(model, bp, mtype, mp, MD, X, md, x, ext, ws, wm, mws, dx, n_calls):
    s = 0.0
    m = X.shape[0]
    for c in range(n_calls):
        i = c % m
        for j in range(md.shape[0]):
            md[j] = MD[i, j]
        for j in range(x.shape[0]):
            x[j] = X[i, j]
        s += deriv(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx)
    return s


@njit(cache=True, _nrt=False)  # as the integrator calls it (its callers are compiled so too)
def _loop_deriv_stage(model, bp, mtype, mp, MD, X, md, x, ext, ws, wm, mws, dx, n_calls):
    s = 0.0
    m = X.shape[0]
    for c in range(n_calls):
        i = c % m
        for j in range(md.shape[0]):
            md[j] = MD[i, j]
        for j in range(x.shape[0]):
            x[j] = X[i, j]
        s += deriv_stage(model, bp, mtype, mp, md, x, ext, ws, wm, mws, dx)
    return s


def paper_states(system):
    """(X, MD, phase) after every step of the paper run: x (n, NX), md (n, ND), phase names (n,)."""
    s = system
    x = s.x0.copy()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    w = O.Workspace()
    log = (np.zeros((1, L.NX)), np.zeros(1, dtype=np.int64), np.zeros((2, K.ND)), np.zeros(2, dtype=np.int64))
    tel = np.zeros(K.NTEL)
    xs, mds, names = [], [], []
    for k in range(s.n_steps):
        # rec_every larger than the run: nothing is logged but a step that ends the run
        done, code, _, _ = simulate(s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, k, 1, s.dt,
                                 s.n_steps + 1, *log, *w.stepping())
        if code != 0:
            break
        xs.append(x.copy())
        mds.append(md.copy())
        phase = int(md[PC.MD_PHASE])
        if phase == PC.PHASE_FREE:
            names.append("free")
        elif phase == PC.PHASE_CONTACT:
            relative_kinematics(s.model, s.bp, x, w.ws, w.wm)
            K.mech_telemetry(s.mech.mtype, s.mech.mp, md, x[L.AUX:], w.ws[W_PGB:W_PGB + 3], w.wm[M_RGB],
                             w.ws[W_VGB:W_VGB + 3], w.ws[W_WGB:W_WGB + 3], w.mws, tel)
            names.append("touching" if tel[1] > 0.0 or tel[2] > 0.0 else "contact")
        else:
            names.append("latched")
    return np.array(xs), np.array(mds), np.array(names)


def _timed_ns(fn, n_calls, repeats=REPEATS):
    """(median, min) ns per call over many short repetitions (robust against other load)."""
    fn(min(n_calls, 200))  # compile / warm
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn(n_calls)
        samples.append((time.perf_counter_ns() - t0) / n_calls)
    return statistics.median(samples), min(samples)


def phase_costs(system, X, MD) -> dict:
    """ns per call of each kernel on the states X (with their md)."""
    s = system
    mp, mtype = s.mech.mp, s.mech.mtype
    n = X.shape[0]
    P, R, V, W = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    w = O.Workspace()
    _poses(s.model, s.bp, X, w.ws, w.wm, P, R, V, W)
    AUX = np.ascontiguousarray(X[:, L.AUX:L.AUX + K.NAUX])
    MDc = np.ascontiguousarray(MD)
    out_w, out_daux, tel = np.zeros(6), np.zeros(K.NAUX), np.zeros(K.NTEL)
    st = (np.zeros(K.ND), np.zeros(K.NAUX), np.zeros(3), np.zeros((3, 3)), np.zeros(3), np.zeros(3))
    md, x, dx, ext = np.zeros(K.ND), np.zeros(L.NX), np.zeros(L.NX), np.zeros(6)
    A = (mp, MDc, AUX, P, R, V, W, *st, w.mws)
    N = CALLS_PER_REPEAT
    loops = {
        "mech_eval": lambda c: _loop_eval(mtype, *A, out_w, out_daux, c),
        "deriv": lambda c: _loop_deriv(s.model, s.bp, mtype, mp, MDc, X, md, x, ext, w.ws, w.wm, w.mws, dx, c),
        "deriv_stage": lambda c: _loop_deriv_stage(s.model, s.bp, mtype, mp, MDc, X, md, x, ext, w.ws, w.wm, w.mws, dx, c),
        "deriv_ext": lambda c: _loop_deriv(s.model, s.bp, EXTERNAL, mp, MDc, X, md, x, ext, w.ws, w.wm, w.mws, dx, c),
        "update": lambda c: _loop_update(mtype, *A, c),
        "telemetry": lambda c: _loop_telemetry(mtype, *A, tel, c),
    }
    r = {"states": int(n)}
    for name, fn in loops.items():
        r[name], r[name + "_min"] = _timed_ns(fn, N)
    return r


def paper_run(system, repeats=21) -> dict:
    """The whole paper run (compiled loop, telemetry every step): us per step, median and min of repeats."""
    run_ideal(system)  # warm
    walls = []
    steps = 0
    for _ in range(repeats):
        r = run_ideal(system)
        walls.append(r.wall_s)
        steps = r.steps
    us = 1e6 * statistics.median(walls) / steps
    us_min = 1e6 * min(walls) / steps
    return {"us_per_step": us, "us_per_step_min": us_min, "realtime_factor": system.dt * 1e6 / us,
            "realtime_factor_best": system.dt * 1e6 / us_min, "steps": int(steps)}


def run() -> dict:
    system = build_system(load_scenario("paper"))
    X, MD, names = paper_states(system)
    phases = {}
    for ph in PHASES:
        sel = names == ph
        if ph == "contact":
            sel = (names == "contact") | (names == "touching")
        if ph == "latched":
            sel = names == "latched"
        phases[ph] = phase_costs(system, np.ascontiguousarray(X[sel]), MD[sel])
    r = {"phases": phases, "paper_run": paper_run(system)}
    if BASELINE.exists():
        r["baseline"] = json.loads(BASELINE.read_text())
    return r


def report(r: dict) -> str:
    base = r.get("baseline")
    lines = ["Probe/cone mechanism on the paper run's states, median ns per call"
             + ("   (now / baseline)" if base else "")]
    head = f"  {'phase':<9} {'states':>6}" + "".join(f" {k:>17}" for k in KERNELS)
    lines.append(head)
    for ph in PHASES:
        c = r["phases"][ph]
        row = f"  {ph:<9} {c['states']:>6}"
        for k in KERNELS:
            b = base["phases"][ph].get(k) if base else None
            if b is not None:
                row += f" {c[k]:7.0f} /{b:6.0f}  "
            else:
                row += f" {c[k]:15.0f}  "
        lines.append(row)
    pr = r["paper_run"]
    lines.append(f"  paper run (RK4, 1 ms, telemetry every step): {pr['us_per_step']:.3f} us/step (best {pr['us_per_step_min']:.3f}), "
                 f"{pr['realtime_factor']:.0f}x realtime")
    if base:
        bp = base["paper_run"]
        lines.append(f"  baseline:                                    {bp['us_per_step']:.3f} us/step (best {bp['us_per_step_min']:.3f}), "
                     f"{bp['realtime_factor']:.0f}x realtime")
        lines.append(f"  speed-up: median {bp['us_per_step'] / pr['us_per_step']:.2f}x, best {bp['us_per_step_min'] / pr['us_per_step_min']:.2f}x"
                     "  (on a shared machine the best run is the one least slowed by other load)")
    return "\n".join(lines)


if __name__ == "__main__":
    res = run()
    if "--save-baseline" in sys.argv[1:]:
        res.pop("baseline", None)
        BASELINE.write_text(json.dumps(res, indent=2) + "\n")
    print(report(res))
