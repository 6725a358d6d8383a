"""The ideal (full-digital) loop: the mechanism's wrench applied straight to the virtual bodies.

Two compiled kernels share the work of a run, in chunks (so that the caller can show progress
between them):

* :func:`simulate` advances the state and applies the mechanism's events. Each accepted state
  is evaluated once; of every step to be recorded it keeps a *log* entry: the step number, the
  state and what that evaluation left for the row (the relative kinematics and wrench in ws,
  the mechanism's diagnostics, the stored energy); the discrete state md each time the events
  change it;
* :func:`record_rows` turns log entries into telemetry rows (sdhs.dynamics.outputs.record_row
  from the logged evaluation).

A row depends on nothing but its log entry, so the rows of one chunk can be written while the
next chunk is stepped: both kernels release the GIL, and :func:`sdhs.runner.run_ideal` runs
them on two threads. The rows are the same, to the bit, as rows written inside the stepping
loop from its own evaluation of the state.
"""

from __future__ import annotations

from numba import njit

from sdhs.dynamics.integrators import integrate_step_k1
from sdhs.dynamics.outputs import record_row
from sdhs.dynamics.two_body import M_RGB, W_PGB, W_RGB, W_VGB, W_WGB, all_finite, deriv_diag
from sdhs.dynamics import layout as L
from sdhs.math.fp import FAST
from sdhs.mechanism.kernel import NAUX, ND, mech_update_diag
from sdhs.mechanism.slots import WS_DAUX, WS_DIAG

NDIAG = WS_DAUX - WS_DIAG  #: the mechanism's diagnostics region, mws[WS_DIAG : WS_DAUX]
NLOGW = L.NWS_DYN + NDIAG + 1  #: a log entry's evaluation: ws, the diagnostics, the stored energy

END_OK = 0
END_NONFINITE = -1  #: the state became NaN/inf (a model or parameter error)

assert ND <= L.NX  # simulate keeps md's copy across the update in xt


@njit(cache=True, nogil=True, _nrt=False, fastmath=FAST)
def simulate(model, integ, bp, mtype, mp, md, x, ext, k0, n_steps, dt, rec_every, log_x, log_w, log_k, chg_md,
             chg_at, kbuf, xt, ws, wm, mws):
    """Advance x from step k0 by up to n_steps of dt; log every rec_every-th step.

    Step k's state (time k dt) is logged when k % rec_every == 0, and so is the step that ends
    the run: k into log_k[n], x into log_x[n], and into log_w[n] the evaluation of x that the
    row is made from (ws[0:NWS_DYN], the diagnostics, the stored energy; see record_rows). The
    discrete state md, which changes at a few steps of a run, is logged when it changes:
    chg_md[0] is md at the chunk's start, and chg_md[c] (c >= 1) the md after the events of a
    step that changed it, valid from log entry chg_at[c] on. log_* need room for the chunk's
    entries, chg_md and chg_at for n_steps + 1. Returns (steps done, end code, entries logged,
    md entries): the end code is END_OK, END_NONFINITE or the mechanism's END_* code (> 0) that
    stopped the run.

    Each accepted state is evaluated once (two_body.deriv_diag): that one evaluation gives the
    mechanism's events (mech_update_diag), the logged values of the row and the first RK stage
    of the next step. When the events change md the state is evaluated again with the new md
    (the row and the next step see the new md). So each step costs the integrator's remaining
    stages plus one evaluation. xt holds a copy of md across the update (it is free between
    steps).
    """
    nd = md.shape[0]
    nx = x.shape[0]
    nws = ws.shape[0]
    n_log = 0
    for i in range(nd):
        chg_md[0, i] = md[i]
    chg_at[0] = 0
    n_chg = 1
    stored = deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
    for j in range(n_steps):
        k = k0 + j + 1
        integrate_step_k1(model, integ, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws)
        t = k * dt
        code = END_OK
        finite = all_finite(x)
        if finite and mtype >= 0:
            for i in range(nd):
                xt[i] = md[i]
        stored = deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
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
                stored = deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
                for i in range(nd):
                    chg_md[n_chg, i] = md[i]
                chg_at[n_chg] = n_log
                n_chg += 1
        if k % rec_every == 0 or code != END_OK:
            for i in range(nx):
                log_x[n_log, i] = x[i]
            for i in range(nws):
                log_w[n_log, i] = ws[i]
            for i in range(NDIAG):
                log_w[n_log, nws + i] = mws[WS_DIAG + i]
            log_w[n_log, nws + NDIAG] = stored
            log_k[n_log] = k
            n_log += 1
        if code != END_OK:
            return j + 1, code, n_log, n_chg
    return n_steps, END_OK, n_log, n_chg


@njit(cache=True, nogil=True, _nrt=False)
def record_rows(model, bp, mtype, mp, dt, rec_every, log_x, log_w, log_k, chg_md, chg_at, n_log, n_chg, rec,
                ws, wm, mws, xi, out):
    """The telemetry rows of log entries 0 .. n_log-1 of :func:`simulate` into rec.

    Entry i (step k = log_k[i]) goes to row k // rec_every, or the row after it when k is not
    a multiple of rec_every (the step that ended a run between two recorded steps). A row beyond
    rec's end is skipped. The entry's evaluation is put back into this thread's ws, wm and mws,
    and the row recorded from it (record_row) with the entry's md (the last of chg_md[0:n_chg]
    valid at i), as the stepping loop would record it.
    """
    nws = ws.shape[0]
    c = 0
    for i in range(n_log):
        while c + 1 < n_chg and chg_at[c + 1] <= i:
            c += 1
        k = log_k[i]
        r = k // rec_every if k % rec_every == 0 else k // rec_every + 1
        if r < rec.shape[0]:
            for j in range(nws):
                ws[j] = log_w[i, j]
            for a in range(3):
                for b in range(3):
                    wm[M_RGB, a, b] = ws[W_RGB + 3 * a + b]
            for j in range(NDIAG):
                mws[WS_DIAG + j] = log_w[i, nws + j]
            record_row(model, bp, mtype, mp, chg_md[c], log_x[i], k * dt, log_w[i, nws + NDIAG], ws, wm, mws, xi, out, rec[r])


@njit(cache=True, nogil=True)
def fault_in(a):
    """Write 0.0 into every 4 KiB page of the C-contiguous float64 array a (already zero): its
    pages are mapped now instead of at their first row."""
    flat = a.reshape(-1)
    for i in range(0, flat.shape[0], 512):
        flat[i] = 0.0
