"""The ideal (full-digital) loop: the mechanism's wrench applied straight to the virtual bodies.

One compiled kernel, :func:`simulate`, steps the state and records the telemetry rows, in
chunks called from :func:`run_ideal` (so that the caller can show progress between them). Each
accepted state is evaluated once (:func:`sdhs.dynamics.two_body.evaluate`: its kinematics,
wrench, the mechanism's diagnostics and its derivative). That one evaluation gives the
mechanism's events (its type's ``update``), the telemetry row of the state and the first RK
stage of the next step; when the events change the discrete state ``md``, the state is evaluated
again with the new md (the next step and the row see it).

The loop runs on the calling thread alone: with a second thread for the rows, the run would
depend on how the OS schedules two threads (docs/design.md).
"""

from __future__ import annotations

import gc
import time
from typing import Callable

import numpy as np
from numba import njit

from sdhs.dynamics import outputs
from sdhs.dynamics.integrators import step
from sdhs.dynamics.outputs import record_row
from sdhs.dynamics.state import AUX
from sdhs.dynamics.two_body import evaluate
from sdhs.loops.result import END_NONFINITE, END_OK, RunResult, end_reason
from sdhs.math.fp import FAST
from sdhs.mechanism import dispatch as mechanism
from sdhs.mechanism import types as mechanism_types
from sdhs.mechanism.slots import NAUX
from sdhs.model import Data, Model, make_data

CHUNK_STEPS = 2000  #: steps per compiled call between progress updates
WARM_STEPS = 100  #: start-up steps on a copy of the initial state (a process's first steps run from cold caches)


@njit(cache=True, nogil=True, _nrt=False, fastmath=FAST)
def simulate(m, d, k0, n_steps, rec):
    """Advance d.x from step k0 (time k0 dt, its events applied) by up to n_steps steps of m.dt,
    writing the telemetry row of every ``m.record_every``-th step, and of the step that ends the
    run, into rec (n_rows, NCOL): step k to row k // record_every, or the row after it when k is
    not a multiple (the step that ended a run between two recorded steps); a row beyond rec is
    skipped. With k0 = 0 row 0 (the initial state) is written too. Returns (steps done, end
    code): END_OK, END_NONFINITE or the mechanism's end code (> 0) that stopped the run.
    """
    src = m.mech
    dyn = m.dynamics
    bp = m.body
    x = d.x
    md = d.md
    kbuf = d.kbuf
    xt = d.xt
    nd = md.shape[0]
    re = m.record_every
    stored = evaluate(dyn, bp, src, x, md, kbuf[0], d.ws, d.wm, d.mws)
    if k0 == 0 and rec.shape[0] > 0:
        record_row(dyn, bp, src, x, md, 0.0, stored, d.ws, d.wm, d.mws, d.xi, d.out, rec[0])
    for j in range(n_steps):
        k = k0 + j + 1
        finite = step(dyn, m.integrator, m.dt, bp, src, x, md, kbuf, xt, d.mws)
        t = k * m.dt
        code = END_OK
        for i in range(nd):  # md before the events (xt is free between steps)
            xt[i] = md[i]
        stored = evaluate(dyn, bp, src, x, md, kbuf[0], d.ws, d.wm, d.mws)
        if not finite:
            code = END_NONFINITE
        else:
            code = mechanism.update(src, md, x[AUX : AUX + NAUX], d.mws, t)
            changed = False
            for i in range(nd):
                changed = changed | (xt[i] != md[i])
            if changed:
                stored = evaluate(dyn, bp, src, x, md, kbuf[0], d.ws, d.wm, d.mws)
        if k % re == 0 or code != END_OK:
            r = k // re if k % re == 0 else k // re + 1
            if r < rec.shape[0]:
                record_row(dyn, bp, src, x, md, t, stored, d.ws, d.wm, d.mws, d.xi, d.out, rec[r])
        if code != END_OK:
            return j + 1, code
    return n_steps, END_OK


def _rows(m: Model) -> int:
    return m.n_steps // m.record_every + 1


class IdealRun:
    """What an ideal run needs before its first step, made during start-up (:func:`prepare_ideal`):
    the Data, the telemetry buffer with its pages mapped (writing a fresh page costs a page
    fault), the compiled kernel loaded from numba's cache (or compiled) and run WARM_STEPS steps
    on a copy of the initial state (a process's first steps run from cold caches: code, branch
    history, scratch)."""

    def __init__(self, m: Model, d: Data | None = None):
        self.model = m
        self.data = make_data(m) if d is None else d
        self.rec = np.zeros((_rows(m), outputs.NCOL))
        self.rec[:] = 0.0  # map the pages now
        warm = make_data(m)
        n_warm = min(WARM_STEPS, m.n_steps)
        simulate(m, warm, 0, n_warm, np.zeros((n_warm // m.record_every + 2, outputs.NCOL)))


def prepare_ideal(m: Model, d: Data | None = None) -> IdealRun:
    """Start-up of an ideal run (:class:`IdealRun`); the command line calls it before it stops
    its start-up clock, so that ``wall_s`` measures the steps alone."""
    return IdealRun(m, d)


def run_ideal(m: Model, progress: Callable[[int, int], None] | None = None, prepared: IdealRun | None = None) -> RunResult:
    """Run the ideal (full-digital) loop of a Model; progress(steps_done, n_steps) between chunks.

    The steps run in chunks of CHUNK_STEPS (:func:`simulate`) without the GIL and with the
    garbage collector off (a collection would hold the loop for milliseconds). ``wall_s`` covers
    the chunks from the first step to the last row. ``prepared``: the run's start-up made
    beforehand (:func:`prepare_ideal`), else made here. The Data's state is left at the run's end
    (``extra``: ``md``, ``x``).
    """
    pr = prepared if prepared is not None else IdealRun(m)
    assert pr.model is m, "prepare_ideal was given another Model"
    d, rec = pr.data, pr.rec
    k = 0
    code = END_OK
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        while True:
            n = min(CHUNK_STEPS, m.n_steps - k)
            done, code = simulate(m, d, k, n, rec)
            k += done
            if progress is not None:
                progress(k, m.n_steps)
            if code != END_OK or k >= m.n_steps:
                break
        wall = time.perf_counter() - t0
    finally:
        if gc_was_on:
            gc.enable()
    re = m.record_every
    n_used = k // re + 1 + (1 if (code != END_OK and k % re) else 0)
    kind = mechanism_types.by_code(m.mech_code)
    cols = outputs.column_names(kind.dissipation, kind.telemetry_names, kind.drives)
    return RunResult(m, cols, rec[:n_used], k, code, end_reason(code, kind.end_reasons), wall, {"md": d.md, "x": d.x})
