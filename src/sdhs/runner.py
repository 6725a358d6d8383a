"""The run spine: System -> compiled simulation -> results folder."""

from __future__ import annotations

import gc
import json
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from sdhs.config.loader import scenario_yaml
from sdhs.dynamics import layout as L
from sdhs.dynamics import outputs as O
from sdhs.loops.ideal import (
    CTL_PUMPING,
    END_NONFINITE,
    END_OK,
    drain,
    fault_in,
    free_log,
    new_ctl,
    publish,
    row_pump,
    simulate,
    stop_pump,
)
from sdhs.mechanism.kernel import ND
from sdhs.system import System

CHUNK_STEPS = 2000  #: steps per compiled call between progress updates (the HIL loop)
LOG_STEPS = 1000  #: steps per chunk of the ideal loop (its rows are written while the next chunk runs)
TAIL_STEPS = 16  #: the ideal loop's last chunks at most twice this
N_LOGS = 4  #: chunk logs: the rows of a chunk are written while the next ones are stepped
ROW_BLOCK = 32  #: log entries whose rows a thread claims at a time (about 8 us of rows)
PUMP_IDLE_SPINS = 1 << 28  #: the row pump's longest wait for work (CPU pauses: ~3 s on the VM of docs/performance.md)
WAIT_SPINS = 1 << 28  #: the stepping thread's longest wait for the pump's rows
WARM_STEPS = 100  #: steps start-up takes on a copy of the initial state (about 50 us)
PUMP_START_S = 0.5  #: start-up's longest wait for the row pump to begin (the run goes on without)


@dataclass
class RunResult:
    system: System
    columns: list[str]
    data: np.ndarray  #: (n_rows, n_cols) telemetry, one row per recorded step
    steps: int
    end_code: int
    end_reason: str
    wall_s: float  #: wall time of the simulation proper (compiled loop)
    extra: dict = field(default_factory=dict)

    def col(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]


def failure_of(r: "RunResult", summary: dict) -> str | None:
    """Why the run failed its requirements (exit code 1), or None."""
    from sdhs.mechanism.kernel import END_FAILURES

    if r.end_code == END_NONFINITE:
        return r.end_reason
    if r.end_code in END_FAILURES:
        return f"docking failed: {r.end_reason} at t = {r.steps * r.system.dt:.3f} s"
    if r.system.scenario.run.require_capture and not summary.get("mechanism", {}).get("captured", False):
        return f"no capture within {r.steps * r.system.dt:.3f} s (run.require_capture is set)"
    return None


def end_reason(code: int, mech_reasons: dict | None = None) -> str:
    if code == END_OK:
        return "completed"
    if code == END_NONFINITE:
        return "state became non-finite (NaN/inf): check parameters and step"
    return (mech_reasons or {}).get(code, f"mechanism event {code}")


def load_kernels(system: System) -> None:
    """Have the ideal loop's compiled kernels ready (loaded from numba's on-disk cache, or
    compiled) without advancing anything.

    The first call of a compiled function in a process loads its machine code from the cache
    (about 17 ms for the loop). That is start-up, not simulation: the command line calls this
    before it stops its start-up clock, and :func:`run_ideal` before it starts its wall clock
    (a few microseconds once loaded), so that ``wall_s`` measures the steps alone.
    """
    s = system
    w = O.Workspace()
    x = s.x0.copy()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    row = np.zeros((1, O.NCOL))
    O.fill_row(s.model, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0.0, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, row[0])
    logs = _Logs(1, 1, 1)
    simulate(s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0, 0, s.dt, 1, *logs.arrays(0), *w.stepping())
    rows = (s.model, s.bp, s.mech.mtype, s.mech.mp, s.dt, 1, *logs.arrays(), row, *w.recording())
    ctl = new_ctl(1, ROW_BLOCK)
    free_log(ctl, 1, *rows)
    publish(ctl, 0, 0, 0, 1)
    drain(ctl, 1, *rows)
    stop_pump(ctl)
    row_pump(ctl, 1, *rows)


class _Logs:
    """The chunk logs (sdhs.loops.ideal.simulate fills one, record_rows reads it), stacked: room
    for n_log recorded states and n_steps + 1 discrete states in each."""

    def __init__(self, n_logs: int, n_log: int, n_steps: int):
        self.x = np.zeros((n_logs, n_log, L.NX))
        self.k = np.zeros((n_logs, n_log), dtype=np.int64)
        self.md = np.zeros((n_logs, n_steps + 1, ND))
        self.md_at = np.zeros((n_logs, n_steps + 1), dtype=np.int64)

    def arrays(self, j: int | None = None):
        """Log j's arrays (x, k, md, md_at); all logs' (stacked) without j."""
        a = (self.x, self.k, self.md, self.md_at)
        return a if j is None else tuple(v[j] for v in a)


def _current_cpu() -> int | None:
    """The CPU the calling thread runs on now (Linux), or None."""
    try:
        return int(Path("/proc/thread-self/stat").read_text().rsplit(")", 1)[1].split()[36])
    except (OSError, IndexError, ValueError):
        return None


def cpu_split() -> tuple[set[int], set[int]] | None:
    """(the stepping thread's CPU, the row thread's CPUs) for an ideal run: the CPU this thread
    runs on now, and every other CPU this process may use; None with fewer than two (or where
    threads have no CPU affinity)."""
    try:
        cpus = os.sched_getaffinity(0)
    except AttributeError:  # not Linux: rows written between the chunks
        return None
    if len(cpus) < 2:
        return None
    here = _current_cpu()
    if here not in cpus:
        here = min(cpus)
    return {here}, cpus - {here}


def _chunks(n_steps: int):
    """Chunk lengths of a run: LOG_STEPS each, then halving down to TAIL_STEPS over the last
    2 LOG_STEPS. A chunk's rows are written while the next chunks are stepped and take about
    0.6 of their stepping time; halving keeps the last chunk's rows, the only ones not written
    while steps run (both threads share them), few."""
    left = n_steps
    while left > 0:
        if left >= 2 * LOG_STEPS:
            n = LOG_STEPS
        elif left > 2 * TAIL_STEPS:
            n = left // 2
        else:
            n = left
        yield n
        left -= n


class _Job:
    """A call that the row thread or the caller runs, whichever claims it first."""

    __slots__ = ("fn", "args", "claim", "done", "error", "result")

    def __init__(self, fn, args):
        self.fn, self.args = fn, args
        self.claim = threading.Lock()
        self.done = threading.Event()
        self.error: BaseException | None = None
        self.result = None

    def run_if_unclaimed(self, scratch) -> bool:
        """Run fn(*args, scratch) unless it is claimed; True if run here."""
        if not self.claim.acquire(blocking=False):
            return False
        try:
            self.result = self.fn(*self.args, scratch)
        except BaseException as e:  # handed to finish()'s caller
            self.error = e
        finally:
            self.done.set()
        return True

    def finish(self, scratch) -> None:
        """The call done: run here (with this thread's scratch) if the row thread has not begun
        it (it may be waiting for a CPU), else wait for it; its exception is raised here."""
        if not self.run_if_unclaimed(scratch):
            self.done.wait()
        if self.error is not None:
            raise self.error


class _RowThread:
    """The ideal run's second thread: it runs :class:`_Job` calls in order (the telemetry
    buffer's page faults, then the row pump)."""

    def __init__(self, scratch):
        self.scratch = scratch  #: passed to each call it runs
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.tid = 0
        started = threading.Event()
        self._t = threading.Thread(target=self._loop, args=(started,), name="sdhs-rows", daemon=True)
        self._t.start()
        started.wait()

    def _loop(self, started: threading.Event) -> None:
        self.tid = threading.get_native_id()
        started.set()
        while True:
            job = self._q.get()
            if job is None:
                return
            job.run_if_unclaimed(self.scratch)

    def submit(self, fn, *args) -> _Job:
        job = _Job(fn, args)
        self._q.put(job)
        return job

    def close(self) -> None:
        self._q.put(None)
        self._t.join(timeout=10.0)


class IdealRun:
    """What an ideal run needs before its first step: the telemetry buffer with its pages
    mapped, the chunk logs, the scratch, the compiled kernels loaded and, with two CPUs, the row
    thread running the row pump (sdhs.loops.ideal.row_pump) on a CPU of its own. Made during
    start-up (:func:`prepare_ideal`), used once by :func:`run_ideal`.

    Mapping the 9 MB of a 12 s run's telemetry is not free: a fresh page costs a fault, which
    on the 2-core VM of docs/performance.md took 2-6 ms for the paper run. The row thread maps
    them while this thread loads the kernels, so that start-up does not grow by it and the
    steps do not pay it.

    The two threads are kept apart from here to the run's end: this thread on the CPU it runs
    on, the row thread on the others (the pump waits for work without sleeping, so the two must
    not share a CPU; left alone, the scheduler tends to put both on one). Where that request is
    refused, or with one CPU, there is no pump and the rows are written between the chunks.
    This thread's CPU set is restored by :meth:`close`."""

    def __init__(self, system: System):
        s = self.system = system
        re = s.scenario.run.record_every
        self.rec = np.zeros((s.n_steps // re + 1, O.NCOL))
        self.logs = _Logs(N_LOGS, LOG_STEPS // re + 1, LOG_STEPS)
        self.ctl = new_ctl(N_LOGS, ROW_BLOCK)
        self.w = O.Workspace()  # the stepping's scratch
        self.wr = (O.Workspace(), O.Workspace())  # the rows' scratch: this thread's, the row thread's
        self.rows: _RowThread | None = None
        self.pump: _Job | None = None
        self._mask: set[int] | None = None
        split = cpu_split()
        if split is not None:
            self.rows = _RowThread(self.wr[1])
            try:
                mask = os.sched_getaffinity(0)
                os.sched_setaffinity(self.rows.tid, split[1])
                os.sched_setaffinity(0, split[0])
                self._mask = mask
            except OSError:  # no CPU of its own for the pump: rows between the chunks
                self.rows.close()
                self.rows = None
        faulted = self.rows.submit(self._fault_in_all) if self.rows is not None else None
        load_kernels(s)
        self._warm_up()
        if faulted is None:
            self._fault_in_all(None)
        else:
            faulted.finish(None)
            self.pump = self.rows.submit(self._pump)
            # start-up, not the run, waits for the row thread to wake (40 us to a few ms here)
            deadline = time.perf_counter() + PUMP_START_S
            while self.ctl[CTL_PUMPING] == 0 and not self.pump.done.is_set() and time.perf_counter() < deadline:
                time.sleep(1e-4)

    def _warm_up(self):
        """WARM_STEPS steps from a copy of the initial state, with the run's own scratch: a
        process's first steps run from cold caches (code, branch history, scratch)."""
        s = self.system
        if WARM_STEPS <= 0:
            return
        logs = _Logs(1, WARM_STEPS + 1, WARM_STEPS)
        simulate(s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, s.mech.md0.copy(), s.x0.copy(), np.zeros(6), 0,
                 WARM_STEPS, s.dt, 1, *logs.arrays(0), *self.w.stepping())

    def _fault_in_all(self, _scratch):
        fault_in(self.rec)
        for a in self.logs.arrays():
            a.fill(0)

    def _pump(self, scratch: O.Workspace) -> int:
        s = self.system
        return row_pump(self.ctl, PUMP_IDLE_SPINS, s.model, s.bp, s.mech.mtype, s.mech.mp, s.dt,
                        s.scenario.run.record_every, *self.logs.arrays(), self.rec, *scratch.recording())

    def close(self) -> int:
        """Stop the row pump and the row thread, give this thread its CPUs back; returns the
        number of blocks of rows the pump wrote."""
        n = 0
        stop_pump(self.ctl)
        if self.pump is not None:
            self.pump.finish(self.wr[0])  # returns at once if the row thread never began it
            n = self.pump.result or 0
            self.pump = None
        if self.rows is not None:
            self.rows.close()
            self.rows = None
        if self._mask is not None:
            try:
                os.sched_setaffinity(0, self._mask)
            except OSError:
                pass
            self._mask = None
        return n


def prepare_ideal(system: System) -> IdealRun:
    """Start-up of an ideal run (:class:`IdealRun`); the command line calls it before it stops
    its start-up clock. :func:`run_ideal` closes it; one that is not run should be closed
    (:meth:`IdealRun.close`), else its pump spins on the second CPU until PUMP_IDLE_SPINS."""
    return IdealRun(system)


def run_ideal(system: System, progress: Callable[[int, int], None] | None = None,
              prepared: IdealRun | None = None) -> RunResult:
    """Run the ideal (full-digital) loop of a system; progress(steps_done, n_steps) between chunks.

    The steps run in chunks (sdhs.loops.ideal.simulate, :func:`_chunks`), each into a free one
    of the N_LOGS chunk logs, which is then published. The rows of published logs are written
    (record_rows) in blocks by the row pump, when it runs (:class:`IdealRun`), while the next
    chunks are stepped, and by this thread whenever it finds no free log for its next chunk and
    after the last one (sdhs.loops.ideal: free_log, drain). Without the pump, this thread writes
    them all, between the chunks. The kernels run without the GIL, and the garbage collector is
    off during the steps. ``wall_s`` covers both kernels, from the first step to the last row
    written; ``extra["row_blocks_by_row_thread"]`` counts the blocks of rows the pump wrote.
    ``prepared``: the run's start-up made beforehand (:func:`prepare_ideal`), else made here.
    """
    s = system
    pr = prepared if prepared is not None else IdealRun(s)
    assert pr.system is s
    re = s.scenario.run.record_every
    rec, ctl, logs = pr.rec, pr.ctl, pr.logs
    w, here = pr.w, pr.wr[0]
    x = s.x0.copy()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    O.fill_row(s.model, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0.0, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, rec[0])

    rows = (s.model, s.bp, s.mech.mtype, s.mech.mp, s.dt, re, *logs.arrays(), rec, *here.recording())
    k = 0
    chunk = 0
    code = END_OK
    gc_was_on = gc.isenabled()
    gc.disable()  # a collection holds the GIL for milliseconds: it would hold up this thread alone
    try:
        t0 = time.perf_counter()
        for n in _chunks(s.n_steps):
            j = free_log(ctl, WAIT_SPINS, *rows)
            if j < 0:
                raise RuntimeError("ideal loop: no chunk log came free (the row thread stalled)")
            done, code, n_log, n_md = simulate(
                s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, k, n, s.dt, re, *logs.arrays(j), *w.stepping()
            )
            k += done
            publish(ctl, j, chunk, n_log, n_md)
            chunk += 1
            if progress is not None:
                progress(k, s.n_steps)
            if code != END_OK:
                break
        if not drain(ctl, WAIT_SPINS, *rows):
            raise RuntimeError("ideal loop: the row thread did not finish its rows")
        wall = time.perf_counter() - t0
    finally:
        if gc_was_on:
            gc.enable()
        by_pump = pr.close()
    n_used = k // re + 1 + (1 if (code != END_OK and k % re) else 0)
    cols = O.column_names(s.mech.diss_names, s.mech.tel_names)
    return RunResult(
        s, cols, rec[:n_used], k, code, end_reason(code, s.mech.info.get("end_reasons")), wall,
        {"md": md, "x": x, "row_blocks_by_row_thread": by_pump},
    )


def _vec(a) -> list[float]:
    return [float(v) for v in a]


def summarize(r: RunResult, startup_s: float | None = None) -> dict:
    s = r.system
    first, last = r.data[0], r.data[-1]
    c = r.columns.index
    e0_kin, e0_st = float(first[c("E_kin")]), float(first[c("E_stored")])
    e1_kin, e1_st = float(last[c("E_kin")]), float(last[c("E_stored")])
    diss = {}
    for i, name in enumerate(s.mech.diss_names):
        diss[name] = float(last[O.C_DISS + i] - first[O.C_DISS + i])
    e_in = e0_kin + e0_st
    residual = e_in - (e1_kin + e1_st + sum(diss.values()))
    P0, P1 = first[O.C_PN : O.C_PN + 3], last[O.C_PN : O.C_PN + 3]
    L0, L1 = first[O.C_PN + 3 : O.C_PN + 6], last[O.C_PN + 3 : O.C_PN + 6]
    # linear momentum drift relative to the sum of the bodies' momentum magnitudes at t0
    vA, vB = first[c("v_NA_N_x") : c("v_NA_N_x") + 3], first[c("v_NB_N_x") : c("v_NB_N_x") + 3]
    p_scale = max(s.bp[0] * np.linalg.norm(vA) + s.bp[1] * np.linalg.norm(vB), 1e-300)
    l_scale = max(np.linalg.norm(L0), 1e-300)
    t_sim = r.steps * s.dt
    out = {
        "name": s.scenario.name,
        "loop": "ideal",
        "model": s.scenario.run.model,
        "integrator": s.scenario.run.integrator,
        "step_s": s.dt,
        "duration_s": t_sim,
        "steps": r.steps,
        "rows": int(r.data.shape[0]),
        "end": {"code": int(r.end_code), "reason": r.end_reason, "completed": r.end_code == END_OK},
        "wall_time_s": r.wall_s,
        "realtime_factor": t_sim / r.wall_s if r.wall_s > 0 else None,
        "us_per_step": 1e6 * r.wall_s / r.steps if r.steps else None,
        "energy": {
            "initial_kinetic_J": e0_kin,
            "initial_stored_J": e0_st,
            "final_kinetic_J": e1_kin,
            "final_stored_J": e1_st,
            "dissipated_J": diss,
            "residual_J": residual,
            "residual_rel": residual / e_in if e_in > 0 else None,
        },
        "momentum": {
            "P_N_initial": _vec(P0),
            "P_N_final": _vec(P1),
            "L_N_initial": _vec(L0),
            "L_N_final": _vec(L1),
            "P_drift_rel": float(np.linalg.norm(P1 - P0) / p_scale),
            "L_drift_rel": float(np.linalg.norm(L1 - L0) / l_scale),
        },
    }
    from sdhs.analysis.docking import docking_summary

    out["mechanism"] = docking_summary(s.mech, r.extra["md"], r.columns, r.data, r.end_code)
    if startup_s is not None:
        out["startup_s"] = startup_s
    return out


def write_results(r: RunResult, out_dir: Path, summary: dict) -> dict[str, Path]:
    """Write scenario.yaml (resolved), telemetry.parquet, summary.json into out_dir."""
    from sdhs.telemetry.parquet import write_telemetry

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "scenario": out_dir / "scenario.yaml",
        "telemetry": out_dir / "telemetry.parquet",
        "summary": out_dir / "summary.json",
    }
    paths["scenario"].write_text(scenario_yaml(r.system.scenario))
    write_telemetry(paths["telemetry"], r.columns, r.data, {"scenario": r.system.scenario.name})
    paths["summary"].write_text(json.dumps(summary, indent=2) + "\n")
    return paths
