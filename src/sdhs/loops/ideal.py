"""The ideal (full-digital) loop: the mechanism's wrench applied straight to the virtual bodies.

One compiled kernel, :func:`simulate`, steps the state and records the telemetry rows, in
chunks called from :func:`run_ideal` (so that the caller can show progress between them). Each
accepted state is evaluated once (:func:`sdhs.dynamics.two_body.evaluate`: its kinematics,
wrench, the mechanism's diagnostics and its derivative). That one evaluation gives the
mechanism's events (its type's ``update``), the telemetry row of the state and the first RK
stage of the next step; when the events change the discrete state ``md``, the state is evaluated
again with the new md (the next step and the row see it).

Event location (``run.locate_events``, on by default; docs/dynamics.md, "Events inside the
step"). The mechanism's force law has kinks: a contact's onset and its release, the latch
closing, a buffer reaching its stroke limit, the retraction's start and end. A fixed step that
integrates across one loses the integrator's order there (at 1 ms the restitution of an impact
depends on where its onset falls inside the step). With location on, after each step the
mechanism's event functions (its type's ``events`` kernel: signed quantities whose sign change is
such a kink or a discrete change of ``update``) are compared with their values at the step's
start; if one changed sign, the earliest root inside the step is bracketed by re-integrating
from the step's start to trial times (Illinois' regula falsi with a bisection safeguard, to a
bracket of :data:`T_TOL`), the state is taken at the bracket's upper end (just past the event),
the mechanism's ``update`` is applied there at the located time, and the rest of the step is
integrated from there in the new mode. The output grid stays ``m.dt``; each located event is
counted in the telemetry (``events``, ``t_event``) and logged (``Data.ev_log``, the summary's
``events``).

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
from sdhs.layout import Layout, scalar
from sdhs.loops.result import END_NONFINITE, END_OK, RunResult, end_reason
from sdhs.math.fp import FAST
from sdhs.mechanism import dispatch as mechanism
from sdhs.mechanism import types as mechanism_types
from sdhs.mechanism.slots import NAUX, NEV
from sdhs.model import Data, Model, make_data
from sdhs.model.model import (
    EV_COUNT,
    EV_G0,
    EV_G1,
    EV_GHI,
    EV_GLO,
    EV_GT,
    EV_K0,
    EV_SINCE_ROW,
    EV_SUBSTEPS,
    EV_T_LAST,
    EV_X0,
    EV_XL,
    EV_KL,
    NLOG,
)

CHUNK_STEPS = 2000  #: steps per compiled call between progress updates
WARM_STEPS = 100  #: start-up steps on a copy of the initial state (a process's first steps run from cold caches)
T_TOL = 1e-12  #: s: a located event's bracket
MAX_ITER = 100  #: trial integrations per located event (the safeguard halves the bracket every 3 at least)
MAX_RESTARTS = 16  #: located events per step; beyond them the rest of the step is taken whole

#: The columns the ideal loop adds to the telemetry row, after :data:`sdhs.dynamics.outputs.ROW`
#: (docs/telemetry.md): its located events. The HIL loops sample the mechanism at their tick and
#: have none.
EVENT_ROW = Layout("telemetry.events", [
    scalar("events", "-", "mechanism events located inside the steps since the previous row (0 with run.locate_events off)"),
    scalar("t_event", "s", "time of the last located event (-1 before one)"),
])
EVENT_COLUMNS = EVENT_ROW.columns()
C_EVENTS = outputs.NCOL + EVENT_ROW.at("events")
C_T_EVENT = outputs.NCOL + EVENT_ROW.at("t_event")
NCOL_IDEAL = outputs.NCOL + EVENT_ROW.size  #: the ideal loop's row


@njit(cache=True, inline="always")
def _crossed(a, b):
    """Whether an event function changed sign between values a and b (> 0 against <= 0)."""
    return (a > 0.0) != (b > 0.0)


@njit(cache=True, inline="always")
def _any_crossed(ev, oa, ob):
    for i in range(NEV):
        if _crossed(ev[oa + i], ev[ob + i]):
            return True
    return False


@njit(cache=True, _nrt=False, fastmath=FAST)
def _trial(m, d, ox, ok, tau, t_abs):
    """d.x = the state in ev[ox:] (its derivative in ev[ok:]) advanced by tau (s), evaluated
    (kbuf[0], the diagnostics), its event functions at time t_abs in ev gt. Returns (finite,
    stored energy)."""
    x = d.x
    ev = d.ev
    kbuf = d.kbuf
    for i in range(x.shape[0]):
        x[i] = ev[ox + i]
        kbuf[0, i] = ev[ok + i]
    finite = step(m.dynamics, m.integrator, tau, m.body, m.mech, x, d.md, kbuf, d.xt, d.mws)
    stored = evaluate(m.dynamics, m.body, m.mech, x, d.md, kbuf[0], d.ws, d.wm, d.mws)
    mechanism.events(m.mech, d.md, x[AUX : AUX + NAUX], d.mws, t_abs, ev[EV_GT : EV_GT + NEV])
    return finite, stored


@njit(cache=True, _nrt=False, fastmath=FAST)
def locate(m, d, t0, h):
    """The earliest sign change of the event functions inside the sub-step (t0, t0 + h], whose
    start state is in ev x0/k0, its event functions in ev g0, and their values at its end in
    ev g1 (at least one changed sign). Brackets it by trial integrations from the start
    (Illinois' regula falsi on the earliest of the changed functions' linear roots; a bisection
    whenever three trials have not halved the bracket) to T_TOL. The state past the event is
    then integrated from the bracket's lower end across the bracket (T_TOL), so that no RK stage
    of a step longer than the bracket sees the far side of the kink (a force that jumps at the
    event, as a Kelvin-Voigt damper's at an onset, would otherwise be felt by the last stage of
    the step to the upper end). Leaves d.x there, evaluated (kbuf[0], ws, the diagnostics), its
    event functions in ev ghi. Returns (tau (s) from t0, stored energy there).
    """
    ev = d.ev
    x = d.x
    nx = x.shape[0]
    for i in range(NEV):
        ev[EV_GLO + i] = ev[EV_G0 + i]
        ev[EV_GHI + i] = ev[EV_G1 + i]
    for i in range(nx):
        ev[EV_XL + i] = ev[EV_X0 + i]
        ev[EV_KL + i] = ev[EV_K0 + i]
    lo = 0.0
    hi = h
    wlo = 1.0
    whi = 1.0
    side = 0  # +1: hi moved last, -1: lo moved last
    w3 = h  # the bracket three trials ago
    for it in range(MAX_ITER):
        w = hi - lo
        if w <= T_TOL:
            break
        tau = -1.0
        if it % 3 == 0:
            if it > 0 and w > 0.5 * w3:
                tau = lo + 0.5 * w
            w3 = w
        if tau < 0.0:
            tau = hi
            for i in range(NEV):
                a = ev[EV_GLO + i]
                b = ev[EV_GHI + i]
                if _crossed(a, b):
                    a *= wlo
                    b *= whi
                    ti = lo + w * (a / (a - b))
                    if ti < tau:
                        tau = ti
        lim = 0.25 * T_TOL
        if tau < lo + lim:
            tau = lo + lim
        if tau > hi - lim:
            tau = hi - lim
        finite = _trial(m, d, EV_X0, EV_K0, tau, t0 + tau)[0]
        if (not finite) or _any_crossed(ev, EV_G0, EV_GT):
            hi = tau
            for i in range(NEV):
                ev[EV_GHI + i] = ev[EV_GT + i]
            whi = 1.0
            if side == 1:
                wlo *= 0.5
            side = 1
        else:
            lo = tau
            for i in range(NEV):
                ev[EV_GLO + i] = ev[EV_GT + i]
            for i in range(nx):
                ev[EV_XL + i] = x[i]
                ev[EV_KL + i] = d.kbuf[0, i]
            wlo = 1.0
            if side == -1:
                whi *= 0.5
            side = -1
    stored = _trial(m, d, EV_XL, EV_KL, hi - lo, t0 + hi)[1]
    for i in range(NEV):
        ev[EV_GHI + i] = ev[EV_GT + i]
    return hi, stored


@njit(cache=True, _nrt=False, fastmath=False)
def log_events(ev, ev_log, te):
    """Count and log (time te, slot) the event functions that changed sign between ev g0 and ghi."""
    for i in range(NEV):
        if _crossed(ev[EV_G0 + i], ev[EV_GHI + i]):
            n = int(ev[EV_COUNT])
            if n < NLOG:
                ev_log[n, 0] = te
                ev_log[n, 1] = i
            ev[EV_COUNT] = n + 1
            ev[EV_SINCE_ROW] += 1.0
            ev[EV_T_LAST] = te
    ev[EV_SUBSTEPS] += 1.0


@njit(cache=True, inline="always")
def _event_columns(ev, row):
    """The row's located-event columns; restarts the count since the last row."""
    row[C_EVENTS] = ev[EV_SINCE_ROW]
    row[C_T_EVENT] = ev[EV_T_LAST]
    ev[EV_SINCE_ROW] = 0.0


@njit(cache=True, nogil=True, _nrt=False, fastmath=FAST)
def simulate(m, d, k0, n_steps, rec):
    """Advance d.x from step k0 (time k0 dt, its events applied) by up to n_steps steps of m.dt,
    writing the telemetry row of every ``m.record_every``-th step, and of the step that ends the
    run, into rec (n_rows, NCOL_IDEAL): step k to row k // record_every, or the row after it when k is
    not a multiple (the step that ended a run between two recorded steps); a row beyond rec is
    skipped. With k0 = 0 row 0 (the initial state) is written too. With ``m.locate_events`` the
    mechanism's events are located inside each step (module docstring); a run that a located
    event ends records its row at the event's time. Returns (steps done, end code): END_OK,
    END_NONFINITE or the mechanism's end code (> 0) that stopped the run.
    """
    src = m.mech
    dyn = m.dynamics
    bp = m.body
    x = d.x
    md = d.md
    kbuf = d.kbuf
    xt = d.xt
    ev = d.ev
    nd = md.shape[0]
    nx = x.shape[0]
    re = m.record_every
    dt = m.dt
    locating = m.locate_events != 0
    stored = evaluate(dyn, bp, src, x, md, kbuf[0], d.ws, d.wm, d.mws)
    if locating:
        mechanism.events(src, md, x[AUX : AUX + NAUX], d.mws, k0 * dt, ev[EV_G0 : EV_G0 + NEV])
    if k0 == 0 and rec.shape[0] > 0:
        record_row(dyn, bp, src, x, md, 0.0, stored, d.ws, d.wm, d.mws, d.xi, d.out, rec[0])
        _event_columns(ev, rec[0])
    for j in range(n_steps):
        k = k0 + j + 1
        t = k * dt
        t_state = t
        code = END_OK
        done = 0.0
        restarts = 0
        g1_valid = False
        while True:
            if locating:
                for i in range(nx):
                    ev[EV_X0 + i] = x[i]
                    ev[EV_K0 + i] = kbuf[0, i]
            finite = step(dyn, m.integrator, dt - done, bp, src, x, md, kbuf, xt, d.mws)
            stored = evaluate(dyn, bp, src, x, md, kbuf[0], d.ws, d.wm, d.mws)
            if not (locating and finite and restarts < MAX_RESTARTS):
                break
            t_sub = (k - 1) * dt + done
            mechanism.events(src, md, x[AUX : AUX + NAUX], d.mws, t, ev[EV_G1 : EV_G1 + NEV])
            g1_valid = True
            if not _any_crossed(ev, EV_G0, EV_G1):
                break
            tau, stored = locate(m, d, t_sub, dt - done)
            te = t_sub + tau
            log_events(ev, d.ev_log, te)
            for i in range(nd):
                xt[i] = md[i]
            code = mechanism.update(src, md, x[AUX : AUX + NAUX], d.mws, te)
            changed = False
            for i in range(nd):
                changed = changed | (xt[i] != md[i])
            if changed:
                stored = evaluate(dyn, bp, src, x, md, kbuf[0], d.ws, d.wm, d.mws)
            mechanism.events(src, md, x[AUX : AUX + NAUX], d.mws, te, ev[EV_G0 : EV_G0 + NEV])
            g1_valid = False
            done += tau
            restarts += 1
            if code != END_OK:
                t_state = te
                break
        if code == END_OK:
            if not finite:
                code = END_NONFINITE
            else:
                for i in range(nd):  # md before the events (xt is free between steps)
                    xt[i] = md[i]
                code = mechanism.update(src, md, x[AUX : AUX + NAUX], d.mws, t)
                changed = False
                for i in range(nd):
                    changed = changed | (xt[i] != md[i])
                if changed:
                    stored = evaluate(dyn, bp, src, x, md, kbuf[0], d.ws, d.wm, d.mws)
                if locating:
                    if changed or not g1_valid:
                        mechanism.events(src, md, x[AUX : AUX + NAUX], d.mws, t, ev[EV_G0 : EV_G0 + NEV])
                    else:
                        for i in range(NEV):
                            ev[EV_G0 + i] = ev[EV_G1 + i]
        if k % re == 0 or code != END_OK:
            r = k // re if k % re == 0 else k // re + 1
            if r < rec.shape[0]:
                record_row(dyn, bp, src, x, md, t_state, stored, d.ws, d.wm, d.mws, d.xi, d.out, rec[r])
                _event_columns(ev, rec[r])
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
        self.rec = np.zeros((_rows(m), NCOL_IDEAL))
        self.rec[:] = 0.0  # map the pages now
        warm = make_data(m)
        n_warm = min(WARM_STEPS, m.n_steps)
        simulate(m, warm, 0, n_warm, np.zeros((n_warm // m.record_every + 2, NCOL_IDEAL)))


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
    cols = outputs.column_names(kind.dissipation, kind.telemetry_names, kind.drives) + EVENT_COLUMNS
    extra = {"md": d.md, "x": d.x, "ev": d.ev, "ev_log": d.ev_log}
    return RunResult(m, cols, rec[:n_used], k, code, end_reason(code, kind.end_reasons), wall, extra)
