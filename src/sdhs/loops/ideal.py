"""The ideal (full-digital) loop: the mechanism's wrench applied straight to the virtual bodies.

The whole run happens inside :func:`simulate` (compiled), in chunks so that the caller can
show progress between them.
"""

from __future__ import annotations

from numba import njit

from sdhs.dynamics.integrators import integrate_step_k1
from sdhs.dynamics.outputs import record_row
from sdhs.dynamics.two_body import M_RGB, W_PGB, W_VGB, W_WGB, all_finite, deriv_diag
from sdhs.dynamics import layout as L
from sdhs.mechanism.kernel import NAUX, ND, mech_update_diag

END_OK = 0
END_NONFINITE = -1  #: the state became NaN/inf (a model or parameter error)

assert ND <= L.NX  # simulate keeps md's copy across the update in xt


@njit(cache=True, inline="always")
def _eval_accepted(model, bp, mtype, mp, md, x, ext, kbuf, ws, wm, mws):
    """f at the accepted state x with md, into kbuf[0] (the next step's first stage), leaving the
    relative kinematics and the wrench in ws/wm and the mechanism's diagnostics in mws; returns
    the stored energy."""
    return deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])


@njit(cache=True, _nrt=False)
def simulate(model, integ, bp, mtype, mp, md, x, ext, k0, n_steps, dt, rec_every, rec, kbuf, xt, ws, wm, mws, xi, out):
    """Advance x from step k0 by up to n_steps of dt, recording every rec_every-th step.

    Step k's state (time k dt) goes to row k // rec_every of rec when k % rec_every == 0
    (the caller records step 0 before the first call). Returns (steps done, end code): the end
    code is END_OK, END_NONFINITE or the mechanism's END_* code (> 0) that stopped the run;
    the step that ended the run is recorded.

    Each accepted state is evaluated once (:func:`_eval_accepted`): that one evaluation gives the
    mechanism's events (mech_update_diag), the telemetry row (record_row) and the first RK stage
    of the next step. When the events change md the state is evaluated again with the new md
    (the row and the next step see the new md, as they would through separate evaluations). So
    each step costs the integrator's remaining stages plus one evaluation, and the results are
    the same, to the bit, as evaluating f, the events and the row separately. xt holds a copy
    of md across the update (it is free between steps).
    """
    nd = md.shape[0]
    stored = _eval_accepted(model, bp, mtype, mp, md, x, ext, kbuf, ws, wm, mws)
    for j in range(n_steps):
        k = k0 + j + 1
        integrate_step_k1(model, integ, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws)
        t = k * dt
        code = END_OK
        finite = all_finite(x)
        if finite and mtype >= 0:
            for i in range(nd):
                xt[i] = md[i]
        stored = _eval_accepted(model, bp, mtype, mp, md, x, ext, kbuf, ws, wm, mws)
        if not finite:
            code = END_NONFINITE
        elif mtype >= 0:
            code = mech_update_diag(
                mtype,
                mp,
                md,
                x[L.AUX : L.AUX + NAUX],
                ws[W_PGB : W_PGB + 3],
                wm[M_RGB],
                ws[W_VGB : W_VGB + 3],
                ws[W_WGB : W_WGB + 3],
                mws,
                t,
            )
            changed = False
            for i in range(nd):
                changed = changed | (xt[i] != md[i])
            if changed:
                stored = _eval_accepted(model, bp, mtype, mp, md, x, ext, kbuf, ws, wm, mws)
        if k % rec_every == 0 or code != END_OK:
            r = k // rec_every if k % rec_every == 0 else k // rec_every + 1
            if r < rec.shape[0]:
                record_row(model, bp, mtype, mp, md, x, t, stored, ws, wm, mws, xi, out, rec[r])
        if code != END_OK:
            return j + 1, code
    return n_steps, END_OK
