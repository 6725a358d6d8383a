"""The run spine: System -> compiled simulation -> results folder."""

from __future__ import annotations

import gc
import json
import os
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from sdhs.config.loader import scenario_yaml
from sdhs.dynamics import layout as L
from sdhs.dynamics import outputs as O
from sdhs.loops.ideal import END_NONFINITE, END_OK, NLOGW, fault_in, record_rows, simulate
from sdhs.mechanism.kernel import ND
from sdhs.system import System

CHUNK_STEPS = 2000  #: steps per compiled call between progress updates (the HIL loop)
LOG_STEPS = 1000  #: steps per chunk of the ideal loop (its rows are written while the next chunk runs)
TAIL_STEPS = 50  #: the ideal loop's last chunks at most twice this
N_LOGS = 2  #: chunk logs: the rows of one chunk are written while the next one is stepped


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
    log = _Log(1, 1)
    simulate(s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0, 0, s.dt, 1, *log.arrays(), *w.stepping())
    record_rows(s.model, s.bp, s.mech.mtype, s.mech.mp, s.dt, 1, *log.arrays(), 0, 0, row, *w.recording())


class _Log:
    """One chunk's log (sdhs.loops.ideal.simulate fills it, record_rows reads it): room for
    n_log recorded states and n_steps + 1 discrete states."""

    def __init__(self, n_log: int, n_steps: int):
        self.x = np.zeros((n_log, L.NX))
        self.w = np.zeros((n_log, NLOGW))
        self.k = np.zeros(n_log, dtype=np.int64)
        self.md = np.zeros((n_steps + 1, ND))
        self.md_at = np.zeros(n_steps + 1, dtype=np.int64)

    def arrays(self):
        return self.x, self.w, self.k, self.md, self.md_at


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
    2 LOG_STEPS. A chunk's rows are written while the next chunk is stepped, and take about a
    third of its time: halving keeps that so to the end, and the last chunk's rows, the only ones
    not written while steps run, are few."""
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

    __slots__ = ("fn", "args", "claim", "done", "error")

    def __init__(self, fn, args):
        self.fn, self.args = fn, args
        self.claim = threading.Lock()
        self.done = threading.Event()
        self.error: BaseException | None = None

    def run_if_unclaimed(self, scratch) -> bool:
        """Run fn(*args, scratch) unless it is claimed; True if run here."""
        if not self.claim.acquire(blocking=False):
            return False
        try:
            self.fn(*self.args, scratch)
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
    """The thread that writes an ideal run's rows (it runs :class:`_Job` calls in order)."""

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
    mapped, the two chunk logs, the scratch, the compiled kernels loaded and the row thread
    started. Made during start-up (:func:`prepare_ideal`), used once by :func:`run_ideal`.

    Mapping the 9 MB of a 12 s run's telemetry is not free: a fresh page costs a fault, which
    on the 2-core VM of docs/performance.md took 2-6 ms for the paper run. The row thread maps
    them while this thread loads the kernels, so that start-up does not grow by it and the
    steps do not pay it."""

    def __init__(self, system: System):
        s = self.system = system
        re = s.scenario.run.record_every
        self.rec = np.zeros((s.n_steps // re + 1, O.NCOL))
        self.logs = tuple(_Log(LOG_STEPS // re + 1, LOG_STEPS) for _ in range(N_LOGS))
        self.w = O.Workspace()  # the stepping's scratch
        self.wr = (O.Workspace(), O.Workspace())  # the rows' scratch: this thread's, the row thread's
        self.rows = _RowThread(self.wr[1]) if cpu_split() is not None else None
        faulted = self.rows.submit(self._fault_in_all) if self.rows is not None else None
        load_kernels(s)
        if faulted is None:
            self._fault_in_all(None)
        else:
            faulted.finish(None)

    def _fault_in_all(self, _scratch):
        fault_in(self.rec)
        for log in self.logs:
            for a in log.arrays():
                a.fill(0)

    def close(self):
        if self.rows is not None:
            self.rows.close()
            self.rows = None


def prepare_ideal(system: System) -> IdealRun:
    """Start-up of an ideal run (:class:`IdealRun`); the command line calls it before it stops
    its start-up clock."""
    return IdealRun(system)


def run_ideal(system: System, progress: Callable[[int, int], None] | None = None,
              prepared: IdealRun | None = None) -> RunResult:
    """Run the ideal (full-digital) loop of a system; progress(steps_done, n_steps) between chunks.

    The steps run in chunks (sdhs.loops.ideal.simulate, :func:`_chunks`). With two CPUs the
    telemetry rows of each chunk are written (record_rows) on the row thread while the next chunk
    is stepped, through two logs used in turn; when the row thread has not begun a chunk's rows by
    the time its log is needed again, this thread writes them (:class:`_Job`). Both kernels run
    without the GIL, and the garbage collector is off during the steps. The two threads are kept
    apart for the run: this thread on the CPU it runs on, the row thread on the others (left
    alone, the scheduler tends to wake the row thread on the stepping thread's CPU, and the two
    then share it); this thread's CPU set is restored afterwards. ``wall_s`` covers both
    kernels, from the first step to the last row written. ``prepared``: the run's start-up made
    beforehand (:func:`prepare_ideal`), else made here.
    """
    s = system
    pr = prepared if prepared is not None else IdealRun(s)
    assert pr.system is s
    re = s.scenario.run.record_every
    rec = pr.rec
    w, wr, logs, rows = pr.w, pr.wr, pr.logs, pr.rows
    x = s.x0.copy()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    O.fill_row(s.model, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, 0.0, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, rec[0])

    def rows_of(log: _Log, n_log: int, n_md: int, scratch: O.Workspace):
        record_rows(s.model, s.bp, s.mech.mtype, s.mech.mp, s.dt, re, *log.arrays(), n_log, n_md, rec, *scratch.recording())

    mask = None
    split = cpu_split() if rows is not None else None
    if split is not None:
        try:  # an optimisation only: a refused request leaves both threads where they are
            mask = os.sched_getaffinity(0)
            os.sched_setaffinity(rows.tid, split[1])
            os.sched_setaffinity(0, split[0])
        except OSError:
            pass
    k = 0
    chunk = 0
    code = END_OK
    pending: deque[_Job] = deque()  # submitted row jobs, oldest first
    gc_was_on = gc.isenabled()
    gc.disable()  # a collection holds the GIL for milliseconds, and the row thread waits for it
    try:
        t0 = time.perf_counter()
        for n in _chunks(s.n_steps):
            while len(pending) >= N_LOGS:
                pending.popleft().finish(wr[0])  # the log this chunk uses is free again
            log = logs[chunk % N_LOGS]
            done, code, n_log, n_md = simulate(
                s.model, s.integ, s.bp, s.mech.mtype, s.mech.mp, md, x, ext, k, n, s.dt, re, *log.arrays(), *w.stepping()
            )
            k += done
            chunk += 1
            if rows is not None:
                pending.append(rows.submit(rows_of, log, n_log, n_md))
            else:
                rows_of(log, n_log, n_md, wr[0])
            if progress is not None:
                progress(k, s.n_steps)
            if code != END_OK:
                break
        # the newest first: the row thread works through them oldest first, so the two meet
        for job in reversed(pending):
            job.finish(wr[0])
        wall = time.perf_counter() - t0
    finally:
        if gc_was_on:
            gc.enable()
        pr.close()
        if mask is not None:
            try:
                os.sched_setaffinity(0, mask)
            except OSError:
                pass
    n_used = k // re + 1 + (1 if (code != END_OK and k % re) else 0)
    cols = O.column_names(s.mech.diss_names, s.mech.tel_names)
    return RunResult(
        s, cols, rec[:n_used], k, code, end_reason(code, s.mech.info.get("end_reasons")), wall, {"md": md, "x": x}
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
