"""The DCU's per-step function: measured sensor wrench in, dynamics advanced, location q out.

This is the one step the realtime DCU calls every tick (and the in-process HIL loop calls
inside its compiled loop). It is allocation-free: every array is passed in.

    dcu_step(model, integ, bp, x, wrench_S, dt, kbuf, xt, ws, wm, mws, out_q)

* ``model``, ``integ``: :data:`sdhs.dynamics.layout.EXACT` / ``PAPER``, ``RK4`` / ``RK6``
* ``bp`` (NBP,): body parameters; ``x`` (NX,): the state, advanced in place by ``dt`` (s)
* ``wrench_S`` (6,): ``(F_S_S, M_S_S)``, the wrench the mechanism exerts on B measured at the
  sensor origin S in S (N, N m), held constant over the step; the DCU moves it to both
  centroids (F_A = -F_B; M_A = -M_B - p_AB x F_B)
* ``out_q`` (6,): the platform location q = (p_GP_G (m), Phi = (alpha, beta, gamma) (rad)) after
  the step (eq. 14)
* scratch: ``kbuf`` (7, NX), ``xt`` (NX,), ``ws`` (NWS_DYN,), ``wm`` (NWM, 3, 3), ``mws`` (NWS,)
  (:class:`sdhs.dynamics.outputs.Workspace` holds a set)

Returns False if the state became non-finite (the caller goes to a safe state).
"""

from __future__ import annotations

from numba import njit

from sdhs.dynamics.integrators import integrate_step
from sdhs.dynamics.outputs import location_q
from sdhs.dynamics.two_body import EXTERNAL



@njit(cache=True, _nrt=False)
def dcu_step(model, integ, bp, x, wrench_S, dt, kbuf, xt, ws, wm, mws, out_q):
    finite = integrate_step(model, integ, bp, EXTERNAL, bp, bp, x, wrench_S, dt, kbuf, xt, ws, wm, mws)
    location_q(model, bp, x, ws, wm, out_q)
    return finite
