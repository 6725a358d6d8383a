"""Probe/cone mechanism kernel cost, on states taken along the paper run.

The paper preset is run once step by step; after every step its state x and the mechanism's
discrete state md are kept and sorted by phase: ``free`` (before the first touch),
``contact`` (touched, not yet latched; ``touching`` is the subset with the tip or the rod in
contact) and ``latched`` (captured, cushioning, aligned). For each phase, ns per call (median
over many short repetitions of a compiled loop over the phase's states; ``*_min`` the fastest
repetition) of:

* ``wrench``     the mechanism's wrench alone (mechanism.dispatch.wrench without diagnostics,
  the relative pose precomputed per state),
* ``rhs``        one evaluation of the dynamics with the mechanism (two_body.rhs, the one
  right-hand side: the run loop's RK stages; it evaluates each step's accepted state once more,
  with the mechanism's diagnostics, by two_body.evaluate),
* ``rhs_ext``    the same right-hand side with the sensor's wrench (two_body.Measured) instead:
  the dynamics alone,
* ``update`` / ``telemetry``  dispatch.update and dispatch.telemetry, each after the mechanism's
  wrench with diagnostics (the diagnostics they read; the run loop takes them from its one
  evaluation of the step instead).

There is one right-hand side, so no separate RK-stage variant of it is timed.

And the whole paper run (``sdhs run paper``'s compiled loop, sdhs.loops.ideal.run_ideal, RK4 at
1 ms, one telemetry row per step): us per step and the realtime factor.
``bench/mechanism_baseline.json``, when present, holds an earlier run of this script; the report
prints it beside the current numbers (an earlier run's ``mech_eval``, ``deriv`` and ``deriv_ext``
beside ``wrench``, ``rhs`` and ``rhs_ext``).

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
from sdhs.dynamics import outputs
from sdhs.dynamics.state import AUX, NX
from sdhs.dynamics.two_body import M_RGB, W_PGB, W_VGB, W_WGB, Measured, evaluate_kernel, relative_kinematics, rhs
from sdhs.loops.ideal import run_ideal, simulate
from sdhs.mechanism import dispatch
from sdhs.mechanism import probe_cone
from sdhs.mechanism.slots import NAUX, ND, NTEL
from sdhs.model import build_model, make_data

HERE = Path(__file__).resolve().parent
BASELINE = HERE / "mechanism_baseline.json"
REPEATS = 151
CALLS_PER_REPEAT = 2000
PHASES = ("free", "contact", "touching", "latched")
KERNELS = ("wrench", "rhs", "rhs_ext", "update", "telemetry")
#: the names bench/mechanism_baseline.json gives these measurements
BASELINE_NAMES = {"wrench": "mech_eval", "rhs": "deriv", "rhs_ext": "deriv_ext"}


@njit(cache=True, fastmath=False)
def _poses(dyn, bp, X, ws, wm, P, R, V, W):
    """The relative pose (p_GB_G, R_GB row-major, v_GB_G, w_GB_G) of every state X[i] into P, R, V, W."""
    for i in range(X.shape[0]):
        relative_kinematics(dyn, bp, X[i], ws, wm)
        for j in range(3):
            P[i, j] = ws[W_PGB + j]
            V[i, j] = ws[W_VGB + j]
            W[i, j] = ws[W_WGB + j]
            for k in range(3):
                R[i, 3 * j + k] = wm[M_RGB, j, k]


# The loops copy each state's md and aux into fixed arrays (element by element) rather than
# passing row views: a view costs a reference count round trip, which would be measured with
# the kernel. The pose is passed as the mechanism interface takes it, as tuples of scalars.


@njit(cache=True, inline="always")
def _load(i, MD, AUX_, md, aux):
    for j in range(md.shape[0]):
        md[j] = MD[i, j]
    for j in range(aux.shape[0]):
        aux[j] = AUX_[i, j]


@njit(cache=True, inline="always")
def _pose(i, P, R, V, W):
    return (
        (P[i, 0], P[i, 1], P[i, 2]),
        (R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4], R[i, 5], R[i, 6], R[i, 7], R[i, 8]),
        (V[i, 0], V[i, 1], V[i, 2]),
        (W[i, 0], W[i, 1], W[i, 2]),
    )


@njit(cache=True, fastmath=False)
def _loop_wrench(mech, MD, AUX_, P, R, V, W, md, aux, ws, daux, n_calls):
    s = 0.0
    m = P.shape[0]
    for c in range(n_calls):
        i = c % m
        _load(i, MD, AUX_, md, aux)
        u, F, M = dispatch.wrench(mech, md, aux, _pose(i, P, R, V, W), ws, daux, False)
        s += u + F[0] + F[1] + F[2] + M[0] + M[1] + M[2]
    return s


@njit(cache=True, fastmath=False)
def _loop_update(mech, MD, AUX_, P, R, V, W, md, aux, ws, daux, n_calls):
    s = 0
    m = P.shape[0]
    for c in range(n_calls):
        i = c % m
        _load(i, MD, AUX_, md, aux)
        dispatch.wrench(mech, md, aux, _pose(i, P, R, V, W), ws, daux, True)
        s += dispatch.update(mech, md, aux, ws, 1.0)
    return s


@njit(cache=True, fastmath=False)
def _loop_telemetry(mech, MD, AUX_, P, R, V, W, md, aux, ws, daux, tel, n_calls):
    s = 0.0
    m = P.shape[0]
    for c in range(n_calls):
        i = c % m
        _load(i, MD, AUX_, md, aux)
        dispatch.wrench(mech, md, aux, _pose(i, P, R, V, W), ws, daux, True)
        dispatch.telemetry(mech, md, aux, ws, tel)
        s += tel[0]
    return s


@njit(cache=True, fastmath=False)
def _loop_rhs(dyn, bp, src, MD, X, md, x, dx, mws, n_calls):
    s = 0.0
    m = X.shape[0]
    for c in range(n_calls):
        i = c % m
        for j in range(md.shape[0]):
            md[j] = MD[i, j]
        for j in range(x.shape[0]):
            x[j] = X[i, j]
        s += rhs(dyn, bp, src, x, md, dx, mws)
    return s


def paper_states(m):
    """(X, MD, phase) after every step of the paper run: x (n, NX), md (n, ND), phase names (n,)."""
    d = make_data(m)
    rec = np.zeros((0, outputs.NCOL))  # no row is recorded
    dx = np.zeros(NX)
    tel = np.zeros(NTEL)
    xs, mds, names = [], [], []
    for k in range(m.n_steps):
        done, code = simulate(m, d, k, 1, rec)
        if code != 0:
            break
        xs.append(d.x.copy())
        mds.append(d.md.copy())
        phase = int(d.md[probe_cone.MD_PHASE])
        if phase == probe_cone.PHASE_FREE:
            names.append("free")
        elif phase == probe_cone.PHASE_CONTACT:
            evaluate_kernel(m.dynamics, m.body, m.mech, d.x, d.md, dx, d.ws, d.wm, d.mws)
            dispatch.telemetry(m.mech, d.md, d.x[AUX : AUX + NAUX], d.mws, tel)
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


def phase_costs(m, X, MD) -> dict:
    """ns per call of each kernel on the states X (with their md)."""
    mech, dyn, bp = m.mech, m.dynamics, m.body
    n = X.shape[0]
    P, R, V, W = np.zeros((n, 3)), np.zeros((n, 9)), np.zeros((n, 3)), np.zeros((n, 3))
    d = make_data(m)
    _poses(dyn, bp, X, d.ws, d.wm, P, R, V, W)
    AUXc = np.ascontiguousarray(X[:, AUX : AUX + NAUX])
    MDc = np.ascontiguousarray(MD)
    md, aux, daux, tel = np.zeros(ND), np.zeros(NAUX), np.zeros(NAUX), np.zeros(NTEL)
    x, dx = np.zeros(NX), np.zeros(NX)
    ext = Measured(np.zeros(6))
    A = (mech, MDc, AUXc, P, R, V, W, md, aux, d.mws, daux)
    N = CALLS_PER_REPEAT
    loops = {
        "wrench": lambda c: _loop_wrench(*A, c),
        "rhs": lambda c: _loop_rhs(dyn, bp, mech, MDc, X, md, x, dx, d.mws, c),
        "rhs_ext": lambda c: _loop_rhs(dyn, bp, ext, MDc, X, md, x, dx, d.mws, c),
        "update": lambda c: _loop_update(*A, c),
        "telemetry": lambda c: _loop_telemetry(*A, tel, c),
    }
    r = {"states": int(n)}
    for name, fn in loops.items():
        r[name], r[name + "_min"] = _timed_ns(fn, N)
    return r


def paper_run(m, repeats=21) -> dict:
    """The whole paper run (compiled loop, telemetry every step): us per step, median and min of repeats."""
    run_ideal(m)  # warm
    walls = []
    steps = 0
    for _ in range(repeats):
        r = run_ideal(m)
        walls.append(r.wall_s)
        steps = r.steps
    us = 1e6 * statistics.median(walls) / steps
    us_min = 1e6 * min(walls) / steps
    return {"us_per_step": us, "us_per_step_min": us_min, "realtime_factor": m.dt * 1e6 / us,
            "realtime_factor_best": m.dt * 1e6 / us_min, "steps": int(steps)}


def run() -> dict:
    m = build_model(load_scenario("paper"))
    X, MD, names = paper_states(m)
    phases = {}
    for ph in PHASES:
        sel = names == ph
        if ph == "contact":
            sel = (names == "contact") | (names == "touching")
        if ph == "latched":
            sel = names == "latched"
        phases[ph] = phase_costs(m, np.ascontiguousarray(X[sel]), MD[sel])
    r = {"phases": phases, "paper_run": paper_run(m)}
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
            bph = base["phases"][ph] if base else {}
            b = bph.get(k, bph.get(BASELINE_NAMES.get(k, k)))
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
