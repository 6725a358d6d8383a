"""Fixed-step integrators of the docking dynamics (compiled, allocation-free).

* ``RK4``: the classical 4th-order Runge-Kutta method, the realtime default (4 wrench
  evaluations per step).
* ``RK6``: Butcher's 7-stage 6th-order explicit method (J. C. Butcher, *Numerical Methods for
  Ordinary Differential Equations*, 2008, sec. 324; rational coefficients), for offline accuracy
  checks: its error at 1 ms is orders of magnitude below RK4's, so the difference of the two
  runs estimates RK4's error.

The wrench is re-evaluated at every stage (the mechanism sees the stage state). For the DCU
(a :class:`sdhs.dynamics.two_body.Measured` source) the measured wrench in S is held constant
over the step (zero-order hold of the sensor sample). Quaternions are renormalised after the
step.

The first stage of both methods is f at the step's initial state, which every loop has already
evaluated (:func:`sdhs.dynamics.two_body.evaluate`: for the mechanism's events, the telemetry
row or the DCU's location): :func:`step` takes it in ``kbuf[0]``. The other stages use
:func:`sdhs.dynamics.two_body.rhs`.
"""

from __future__ import annotations

from numba import njit

from sdhs.dynamics.state import RK6
from sdhs.dynamics.two_body import all_finite, normalize_state, rhs
from sdhs.math.fp import FAST

NSTAGE_MAX = 7


@njit(cache=True, inline="always")
def _rk4(dyn, bp, src, x, md, dt, kbuf, xt, mws):
    """RK4 stages 2-4 and the update; the first stage k1 = f(x) is in kbuf[0]."""
    n = x.shape[0]
    k1 = kbuf[0]
    k2 = kbuf[1]
    k3 = kbuf[2]
    k4 = kbuf[3]
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    rhs(dyn, bp, src, xt, md, k2, mws)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    rhs(dyn, bp, src, xt, md, k3, mws)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    rhs(dyn, bp, src, xt, md, k4, mws)
    h6 = dt / 6.0
    for i in range(n):
        x[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, inline="always")
def _rk6(dyn, bp, src, x, md, dt, kbuf, xt, mws):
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
    rhs(dyn, bp, src, xt, md, k[1], mws)
    for i in range(n):
        xt[i] = x[i] + dt * (a20 * k[0, i] + a21 * k[1, i])
    rhs(dyn, bp, src, xt, md, k[2], mws)
    for i in range(n):
        xt[i] = x[i] + dt * (a30 * k[0, i] + a31 * k[1, i] + a32 * k[2, i])
    rhs(dyn, bp, src, xt, md, k[3], mws)
    for i in range(n):
        xt[i] = x[i] + dt * (a40 * k[0, i] + a41 * k[1, i] + a42 * k[2, i] + a43 * k[3, i])
    rhs(dyn, bp, src, xt, md, k[4], mws)
    for i in range(n):
        xt[i] = x[i] + dt * (a50 * k[0, i] + a51 * k[1, i] + a52 * k[2, i] + a53 * k[3, i] + a54 * k[4, i])
    rhs(dyn, bp, src, xt, md, k[5], mws)
    for i in range(n):
        xt[i] = x[i] + dt * (
            a60 * k[0, i] + a61 * k[1, i] + a62 * k[2, i] + a63 * k[3, i] + a64 * k[4, i] + a65 * k[5, i]
        )
    rhs(dyn, bp, src, xt, md, k[6], mws)
    b0, b2, b3, b4, b5, b6 = 11.0 / 120.0, 27.0 / 40.0, 27.0 / 40.0, -4.0 / 15.0, -4.0 / 15.0, 11.0 / 120.0
    for i in range(n):
        x[i] += dt * (b0 * k[0, i] + b2 * k[2, i] + b3 * k[3, i] + b4 * k[4, i] + b5 * k[5, i] + b6 * k[6, i])


@njit(cache=True, _nrt=False, fastmath=FAST)
def step(dyn, integ, dt, bp, src, x, md, kbuf, xt, mws):
    """Advance x (NX,) of model ``dyn`` by one step dt (s) in place with the integrator ``integ``
    (RK4 / RK6), the bodies ``bp`` and the wrench source ``src`` (sdhs.dynamics.two_body.rhs), the
    first stage f(x) already in kbuf[0] (NSTAGE_MAX, NX); then renormalise the quaternions. ``xt``
    (NX,) and ``mws`` are scratch. Returns True if the new state is finite (no NaN or infinity).

    The state is checked before its quaternions are renormalised, while the vector stores of the
    update are still the latest writes of x (a check after the renormalisation's scalar stores
    would load them before they have left the store buffer); the renormalisation keeps a finite
    state finite when the norms it divides by are finite and not zero (checked as well).
    """
    if integ == RK6:
        _rk6(dyn, bp, src, x, md, dt, kbuf, xt, mws)
    else:
        _rk4(dyn, bp, src, x, md, dt, kbuf, xt, mws)
    finite = all_finite(x)
    n = normalize_state(dyn, x)
    return finite and n > 1e-300 and n < 1e300
