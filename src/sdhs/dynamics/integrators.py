"""Fixed-step integrators of the docking dynamics (compiled, allocation-free).

* ``RK4``: the classical 4th-order Runge-Kutta method, the realtime default (4 wrench
  evaluations per step).
* ``RK6``: Butcher's 7-stage 6th-order explicit method (J. C. Butcher, *Numerical Methods for
  Ordinary Differential Equations*, 2008, sec. 324; rational coefficients), for offline accuracy
  checks: its error at 1 ms is orders of magnitude below RK4's, so the difference of the two
  runs estimates RK4's error.

The wrench is re-evaluated at every stage (the mechanism sees the stage state). For the DCU
(``mtype = EXTERNAL``) the measured wrench in S is held constant over the step (zero-order hold
of the sensor sample). Quaternions are renormalised after the step.

The first stage of both methods is f at the step's initial state: :func:`integrate_step`
evaluates it, :func:`integrate_step_k1` takes it from a caller that has already evaluated that
state (the ideal loop does, for the events and the telemetry row). The other stages use
:func:`sdhs.dynamics.two_body.deriv_stage` (the same f, without filling the scratch ws with the
stage's kinematics, which nobody reads): after a step, ws holds no defined kinematics unless the
caller recomputes them (every loop does).
"""

from __future__ import annotations

from numba import njit

from sdhs.dynamics import layout as L
from sdhs.math.fp import FAST
from sdhs.dynamics.two_body import all_finite, deriv, deriv_stage, normalize_state

NSTAGE_MAX = 7


@njit(cache=True, inline="always")
def _rk4(model, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws):
    """RK4 stages 2-4 and the update; the first stage k1 = f(x) is in kbuf[0]."""
    n = x.shape[0]
    k1 = kbuf[0]
    k2 = kbuf[1]
    k3 = kbuf[2]
    k4 = kbuf[3]
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k2)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k3)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k4)
    h6 = dt / 6.0
    for i in range(n):
        x[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, inline="always")
def _rk6(model, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws):
    """RK6 stages 2-7 and the update; the first stage k1 = f(x) is in kbuf[0]."""
    n = x.shape[0]
    a1 = 1.0 / 3.0
    a20, a21 = 0.0, 2.0 / 3.0
    a30, a31, a32 = 1.0 / 12.0, 1.0 / 3.0, -1.0 / 12.0
    a40, a41, a42, a43 = -1.0 / 16.0, 9.0 / 8.0, -3.0 / 16.0, -3.0 / 8.0
    a50, a51, a52, a53, a54 = 0.0, 9.0 / 8.0, -3.0 / 8.0, -3.0 / 4.0, 0.5
    a60, a61, a62, a63, a64, a65 = 9.0 / 44.0, -9.0 / 11.0, 63.0 / 44.0, 18.0 / 11.0, 0.0, -16.0 / 11.0
    k = kbuf
    for i in range(n):
        xt[i] = x[i] + dt * a1 * k[0, i]
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k[1])
    for i in range(n):
        xt[i] = x[i] + dt * (a20 * k[0, i] + a21 * k[1, i])
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k[2])
    for i in range(n):
        xt[i] = x[i] + dt * (a30 * k[0, i] + a31 * k[1, i] + a32 * k[2, i])
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k[3])
    for i in range(n):
        xt[i] = x[i] + dt * (a40 * k[0, i] + a41 * k[1, i] + a42 * k[2, i] + a43 * k[3, i])
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k[4])
    for i in range(n):
        xt[i] = x[i] + dt * (a50 * k[0, i] + a51 * k[1, i] + a52 * k[2, i] + a53 * k[3, i] + a54 * k[4, i])
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k[5])
    for i in range(n):
        xt[i] = x[i] + dt * (
            a60 * k[0, i] + a61 * k[1, i] + a62 * k[2, i] + a63 * k[3, i] + a64 * k[4, i] + a65 * k[5, i]
        )
    deriv_stage(model, bp, mtype, mp, md, xt, ext, ws, wm, mws, k[6])
    b0, b2, b3, b4, b5, b6 = 11.0 / 120.0, 27.0 / 40.0, 27.0 / 40.0, -4.0 / 15.0, -4.0 / 15.0, 11.0 / 120.0
    for i in range(n):
        x[i] += dt * (b0 * k[0, i] + b2 * k[2, i] + b3 * k[3, i] + b4 * k[4, i] + b5 * k[5, i] + b6 * k[6, i])


@njit(cache=True, _nrt=False)
def integrate_step(model, integ, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws):
    """Advance x by one step dt in place with the chosen integrator, then renormalise; returns
    True if the new state is finite (as :func:`integrate_step_k1`)."""
    deriv(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
    return integrate_step_k1(model, integ, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws)


@njit(cache=True, _nrt=False, fastmath=FAST)
def integrate_step_k1(model, integ, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws):
    """:func:`integrate_step` with the first stage f(x) already in kbuf[0].

    Both methods start with f at the step's initial state, which the ideal loop has already
    evaluated (for the mechanism's events and the telemetry row of that state, with the same md):
    it passes it on instead of evaluating it twice.

    Returns True if the new state is finite (no NaN or infinity). The state is checked before its
    quaternions are renormalised, while the vector stores of the update are still the latest
    writes of x: a check after the renormalisation's scalar stores would load them before they
    have left the store buffer, a stall of about 8 ns a step. The renormalisation keeps a finite
    state finite when the norms it divides by are finite and not zero (checked as well).
    """
    if integ == L.RK6:
        _rk6(model, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws)
    else:
        _rk4(model, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws)
    finite = all_finite(x)
    n = normalize_state(model, x)
    return finite and n > 1e-300 and n < 1e300
