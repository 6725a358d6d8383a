"""The ideal (full-digital) loop: the mechanism's wrench applied straight to the virtual bodies.

Two compiled kernels share the work of a run, in chunks (so that the caller can show progress
between them):

* :func:`simulate` advances the state and applies the mechanism's events. Each accepted state
  is evaluated once (sdhs.dynamics.two_body.deriv_events: the events, and the first RK stage of
  the next step). Of every step to be recorded it keeps a *log* entry, the step number and the
  state; the discrete state md each time the events change it;
* :func:`record_rows` turns log entries into telemetry rows: it evaluates each logged state
  again, with its md, and records the row from that evaluation (sdhs.dynamics.outputs.fill_row).

A row depends on nothing but its log entry, so the rows of one chunk can be written while the
next chunks are stepped. With two CPUs, :func:`sdhs.runner.run_ideal` keeps :func:`row_pump`
running on a second thread for the whole run. The two threads share the logs through int64
flags (``ctl``, with the atomic operations of :mod:`sdhs.loops.sync`: no GIL, no sleeping
thread to wake), log j's at ``ctl[CTL_SLOT + CTL_STRIDE j:]`` (fields ``F_*``):

* the stepping thread fills a free log (:func:`free_log`) with a chunk and publishes it
  (:func:`publish`);
* the rows of a published log are written in blocks of ctl[CTL_BLOCK] entries, each claimed
  with a compare-and-swap on the log's cursor, by whichever thread claims it: the pump all the
  time, oldest chunk first; the stepping thread when it finds no free log for its next chunk
  (:func:`free_log`) and at the run's end (:func:`drain`). The thread that completes a log's
  last block frees it.

So neither thread waits for the other while there is work, and the run's last rows are shared.
The rows are the same, to the bit, whichever thread writes them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sdhs.dynamics.integrators import integrate_step_k1
from sdhs.dynamics.outputs import record_row
from sdhs.dynamics.two_body import M_RGB, W_PGB, W_VGB, W_WGB, deriv_diag, deriv_events
from sdhs.dynamics import layout as L
from sdhs.loops.sync import compare_swap, load_acquire, spin_pause, store_release
from sdhs.math.fp import FAST
from sdhs.mechanism.kernel import NAUX, ND, mech_update_diag

END_OK = 0
END_NONFINITE = -1  #: the state became NaN/inf (a model or parameter error)

assert ND <= L.NX  # simulate keeps md's copy across the update in xt

# ---- the hand-over of the logs (see the module's docstring)
CTL_STOP = 0  #: != 0: row_pump returns
CTL_BLOCK = 1  #: entries a thread claims at a time (the caller sets it, > 0)
CTL_PUMPING = 2  #: 1 while row_pump runs
CTL_SLOT = 8  #: log j's fields start at CTL_SLOT + CTL_STRIDE * j
CTL_STRIDE = 8  #: one 64-byte cache line per log
F_STATE = 0  #: LOG_FREE or LOG_READY
F_CHUNK = 1  #: the chunk the log holds (chunks count from 0)
F_N = 2  #: its entries
F_NCHG = 3  #: its md entries
F_NEXT = 4  #: (chunk << TAG_SHIFT) + the first entry whose row nobody has begun: the chunk in the
#: claim makes a claim on a log that has since been freed and filled again fail
F_DONE = 5  #: entries whose rows are written
LOG_FREE = 0  #: the log may be filled: its rows are written (or it was never filled)
LOG_READY = 1  #: filled, rows still to write
TAG_SHIFT = 32
ENTRY_MASK = (1 << TAG_SHIFT) - 1


def new_ctl(n_logs: int, block: int):
    """The flags of n_logs logs, all free, rows claimed ``block`` entries at a time."""
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    ctl = np.zeros(CTL_SLOT + CTL_STRIDE * n_logs, dtype=np.int64)
    ctl[CTL_BLOCK] = block
    return ctl


@njit(cache=True, nogil=True, _nrt=False, fastmath=FAST)
def simulate(model, integ, bp, mtype, mp, md, x, ext, k0, n_steps, dt, rec_every, log_x, log_k, chg_md, chg_at,
             kbuf, xt, ws, wm, mws):
    """Advance x from step k0 by up to n_steps of dt; log every rec_every-th step.

    Step k's state (time k dt) is logged when k % rec_every == 0, and so is the step that ends
    the run: k into log_k[n], x into log_x[n]. The discrete state md, which changes at a few
    steps of a run, is logged when it changes: chg_md[0] is md at the chunk's start, and
    chg_md[c] (c >= 1) the md after the events of a step that changed it, valid from log entry
    chg_at[c] on. log_* need room for the chunk's entries, chg_md and chg_at for n_steps + 1.
    Returns (steps done, end code, entries logged, md entries): the end code is END_OK,
    END_NONFINITE or the mechanism's END_* code (> 0) that stopped the run.

    Each accepted state is evaluated once (two_body.deriv_events): that one evaluation gives the
    mechanism's events (mech_update_diag) and the first RK stage of the next step. When the
    events change md the state is evaluated again with the new md (the next step sees the new
    md). So each step costs the integrator's remaining stages plus one evaluation. xt holds a
    copy of md across the update (it is free between steps).
    """
    nd = md.shape[0]
    nx = x.shape[0]
    n_log = 0
    for i in range(nd):
        chg_md[0, i] = md[i]
    chg_at[0] = 0
    n_chg = 1
    deriv_events(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
    for j in range(n_steps):
        k = k0 + j + 1
        finite = integrate_step_k1(model, integ, bp, mtype, mp, md, x, ext, dt, kbuf, xt, ws, wm, mws)
        t = k * dt
        code = END_OK
        if finite and mtype >= 0:
            for i in range(nd):
                xt[i] = md[i]
        deriv_events(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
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
                deriv_events(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
                for i in range(nd):
                    chg_md[n_chg, i] = md[i]
                chg_at[n_chg] = n_log
                n_chg += 1
        if k % rec_every == 0 or code != END_OK:
            for i in range(nx):
                log_x[n_log, i] = x[i]
            log_k[n_log] = k
            n_log += 1
        if code != END_OK:
            return j + 1, code, n_log, n_chg
    return n_steps, END_OK, n_log, n_chg


@njit(cache=True, nogil=True, _nrt=False)
def record_rows(model, bp, mtype, mp, dt, rec_every, log_x, log_k, chg_md, chg_at, i0, i1, n_chg, rec,
                kbuf, xt, ws, wm, mws, xi, out, ext):
    """The telemetry rows of log entries i0 .. i1-1 of :func:`simulate` into rec.

    Entry i (step k = log_k[i]) goes to row k // rec_every, or the row after it when k is not
    a multiple of rec_every (the step that ended a run between two recorded steps). A row beyond
    rec's end is skipped. The row is that of the logged state with the entry's md (the last of
    chg_md[0:n_chg] valid at i), evaluated here (as outputs.fill_row, with this thread's scratch).
    """
    c = 0
    for i in range(i0, i1):
        while c + 1 < n_chg and chg_at[c + 1] <= i:
            c += 1
        k = log_k[i]
        r = k // rec_every if k % rec_every == 0 else k // rec_every + 1
        if r < rec.shape[0]:
            # outputs.fill_row, its two calls made here (one call fewer per row, ~8 % of a row)
            x = log_x[i]
            md = chg_md[c]
            stored = deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[0])
            record_row(model, bp, mtype, mp, md, x, k * dt, stored, ws, wm, mws, xi, out, rec[r])


@njit(cache=True, nogil=True, _nrt=False)
def publish(ctl, j, chunk, n_log, n_chg):
    """Hand log j, just filled with chunk number ``chunk`` (n_log entries, n_chg md entries), to
    the threads that write rows (the caller had it from :func:`free_log`)."""
    o = CTL_SLOT + CTL_STRIDE * j
    ctl[o + F_CHUNK] = chunk
    ctl[o + F_N] = n_log
    ctl[o + F_NCHG] = n_chg
    ctl[o + F_DONE] = 0
    store_release(ctl, o + F_NEXT, chunk << TAG_SHIFT)
    store_release(ctl, o + F_STATE, LOG_READY if n_log > 0 else LOG_FREE)


@njit(cache=True, inline="always")
def _oldest_open(ctl, n_logs):
    """The published log of the oldest chunk with entries nobody has begun, or -1."""
    best = -1
    oldest = 0
    for j in range(n_logs):
        o = CTL_SLOT + CTL_STRIDE * j
        if load_acquire(ctl, o + F_STATE) == LOG_READY:
            if (load_acquire(ctl, o + F_NEXT) & ENTRY_MASK) < ctl[o + F_N] and (best < 0 or ctl[o + F_CHUNK] < oldest):
                best = j
                oldest = ctl[o + F_CHUNK]
    return best


@njit(cache=True, inline="always")
def _write_block(ctl, j, model, bp, mtype, mp, dt, rec_every, logs_x, logs_k, logs_md, logs_at, rec,
                 kbuf, xt, ws, wm, mws, xi, out, ext):
    """Claim the next ctl[CTL_BLOCK] entries of log j and write their rows; the thread that
    writes the log's last rows frees it. Returns 1 if it wrote a block, 0 if all the log's
    entries were claimed already, -1 if the other thread claimed the block first or the log
    holds another chunk now (look again)."""
    o = CTL_SLOT + CTL_STRIDE * j
    cur = load_acquire(ctl, o + F_NEXT)
    n = ctl[o + F_N]  # of cur's chunk, or of a later one (then the swap below fails)
    i0 = cur & ENTRY_MASK
    if i0 >= n:
        return 0
    i1 = min(i0 + ctl[CTL_BLOCK], n)
    if compare_swap(ctl, o + F_NEXT, cur, cur - i0 + i1) != cur:
        return -1
    record_rows(model, bp, mtype, mp, dt, rec_every, logs_x[j], logs_k[j], logs_md[j], logs_at[j], i0, i1,
                ctl[o + F_NCHG], rec, kbuf, xt, ws, wm, mws, xi, out, ext)
    while True:
        d = load_acquire(ctl, o + F_DONE)
        if compare_swap(ctl, o + F_DONE, d, d + (i1 - i0)) == d:
            break
    if d + (i1 - i0) == n:
        store_release(ctl, o + F_STATE, LOG_FREE)
    return 1


@njit(cache=True, inline="always")
def _is_free(ctl, j):
    return load_acquire(ctl, CTL_SLOT + CTL_STRIDE * j + F_STATE) == LOG_FREE


@njit(cache=True, nogil=True, _nrt=False)
def free_log(ctl, max_spins, model, bp, mtype, mp, dt, rec_every, logs_x, logs_k, logs_md, logs_at, rec,
             kbuf, xt, ws, wm, mws, xi, out, ext):
    """A free log for the stepping thread's next chunk: the first free one, else, until one is
    free, rows of the oldest chunk written here. -1 if none came free through max_spins waits
    (spin_pause)."""
    n_logs = logs_x.shape[0]
    spins = 0
    while spins < max_spins:
        for j in range(n_logs):
            if _is_free(ctl, j):
                return j
        j = _oldest_open(ctl, n_logs)
        if j < 0 or _write_block(ctl, j, model, bp, mtype, mp, dt, rec_every, logs_x, logs_k, logs_md, logs_at,
                                 rec, kbuf, xt, ws, wm, mws, xi, out, ext) == 0:
            spin_pause()
            spins += 1
    return -1


@njit(cache=True, nogil=True, _nrt=False)
def drain(ctl, max_spins, model, bp, mtype, mp, dt, rec_every, logs_x, logs_k, logs_md, logs_at, rec,
          kbuf, xt, ws, wm, mws, xi, out, ext):
    """Write rows (oldest chunk first, with the row pump if it runs) until every log is free:
    the run's last rows. False if that took more than max_spins waits."""
    n_logs = logs_x.shape[0]
    spins = 0
    while spins < max_spins:
        j = _oldest_open(ctl, n_logs)
        if j >= 0:
            _write_block(ctl, j, model, bp, mtype, mp, dt, rec_every, logs_x, logs_k, logs_md, logs_at, rec,
                         kbuf, xt, ws, wm, mws, xi, out, ext)
            continue
        free = True
        for i in range(n_logs):
            free = free and _is_free(ctl, i)
        if free:
            return True
        spin_pause()  # the pump writes the last block
        spins += 1
    return False


@njit(cache=True, nogil=True, _nrt=False)
def stop_pump(ctl):
    """Have :func:`row_pump` return (at its next look at the flags)."""
    store_release(ctl, CTL_STOP, 1)


@njit(cache=True, nogil=True, _nrt=False)
def row_pump(ctl, max_idle, model, bp, mtype, mp, dt, rec_every, logs_x, logs_k, logs_md, logs_at, rec,
             kbuf, xt, ws, wm, mws, xi, out, ext):
    """Write the rows of the logs the stepping thread publishes, oldest chunk first, in blocks of
    ctl[CTL_BLOCK] entries, until ctl[CTL_STOP] is set or max_idle waits (spin_pause) in a row found
    nothing to do. logs_*: the logs stacked (log j is logs_x[j], ...). Returns the number of
    blocks it wrote. ctl[CTL_PUMPING] is 1 while it runs. It waits without sleeping: the caller
    runs it on a CPU of its own."""
    n_logs = logs_x.shape[0]
    blocks = 0
    idle = 0
    store_release(ctl, CTL_PUMPING, 1)
    while load_acquire(ctl, CTL_STOP) == 0 and idle < max_idle:
        j = _oldest_open(ctl, n_logs)
        got = 0
        if j >= 0:
            got = _write_block(ctl, j, model, bp, mtype, mp, dt, rec_every, logs_x, logs_k, logs_md, logs_at,
                               rec, kbuf, xt, ws, wm, mws, xi, out, ext)
        if got > 0:
            blocks += 1
        if got != 0:  # a block written, or one lost to the other thread: look again at once
            idle = 0
        else:
            spin_pause()
            idle += 1
    store_release(ctl, CTL_PUMPING, 0)
    return blocks


@njit(cache=True, nogil=True)
def fault_in(a):
    """Write 0.0 into every 4 KiB page of the C-contiguous float64 array a (already zero): its
    pages are mapped now instead of at their first row."""
    flat = a.reshape(-1)
    for i in range(0, flat.shape[0], 512):
        flat[i] = 0.0
