"""The fixed-step executive: one loop, three pacing modes, counted overruns and skipped ticks.

Usage::

    ex = Executive(ExecutiveConfig(period_ns=1_000_000, pacing="realtime"), n_ticks=60_000)
    summary = ex.run(step)          # step(k) -> None, k = tick index
    ex.record.wake_latency_ns       # per-tick int64 arrays (see TickRecord)

Tick ``k`` is released at the absolute time ``t0 + k * period_ns`` (integer ns of
CLOCK_MONOTONIC); deadlines never drift, whatever a step costs. What the caller sees
(docs/realtime.md has the long form):

* ``step(k)`` is called once per tick that runs, with increasing ``k``. Consecutive calls
  normally differ by 1; after an overrun that spans whole periods the index *jumps*: the
  skipped ticks are never run and the next call gets the index of the slot that the clock
  is in, so ``(k - k_prev) * period_ns`` is the time that passed. A caller that integrates
  must use that gap (or treat a jump as a fault); the executive never hides it.
* An overrun is a tick whose step ends after the next tick's release time. With
  ``late = end - release(k + 1) > 0`` the ticks ``k+1 .. k+s`` with ``s = late // period``
  are skipped (their whole slot has gone) and tick ``k + s + 1`` runs at once, late by
  ``late - s * period``. A step that takes 1.5 periods: 1 overrun, 0 skipped, the next tick
  starts half a period late. A step of 3.1 periods: 1 overrun, 2 skipped.
* A wake-up that comes a whole period or more after its release (the thread was not
  scheduled) skips ticks in the same way, without an overrun.
* Overrun policy: ``halt`` stops after the ``max_overruns``-th overrun (default: the first);
  ``continue`` goes on through ``max_overruns`` overruns and stops at the next one
  (``max_overruns=None``: never stops for overruns). The overrunning tick has run; no tick
  after it runs. ``summary["halt_reason"]`` says why the run ended.

Inside the loop nothing is logged or printed and no container objects are created: the
bookkeeping goes into preallocated int64 arrays, the garbage collector is frozen and
disabled for the loop and restored after it. Telemetry for other threads or processes is
the caller's to hand over (e.g. a preallocated ring buffer written by ``step``).
"""

from __future__ import annotations

import gc
import queue
import socket
import threading
import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from sdhs.realtime.os_tuning import OsTuning, apply_os_tuning, restore_os_tuning
from sdhs.realtime.timing import DEFAULT_SPIN_MARGIN_NS, latency_histogram, latency_stats, make_hybrid_wait


class Pacing(str, Enum):
    """How ticks are released."""

    REALTIME = "realtime"  #: tick k at t0 + k * period (absolute deadlines)
    AFAP = "afap"  #: as fast as possible: the next tick starts when the step returns
    LOCKSTEP = "lockstep"  #: the next tick starts when an external "go" arrives


class OverrunPolicy(str, Enum):
    """What an overrun does to the run (``ExecutiveConfig.max_overruns`` sets the count)."""

    HALT = "halt"  #: stop after the max_overruns-th overrun (default 1)
    CONTINUE = "continue"  #: tolerate max_overruns overruns (None: all), stop at the next


class HaltReason(str, Enum):
    """Why a run ended (``summary["halt_reason"]``): every tick ran, the overrun limit, no
    lockstep "go" within ``lockstep_timeout_ns``, :meth:`Executive.request_stop`, or an
    exception from the step."""

    COMPLETED = "completed"
    OVERRUN_LIMIT = "overrun_limit"
    LOCKSTEP_TIMEOUT = "lockstep_timeout"
    STOP_REQUESTED = "stop_requested"
    EXCEPTION = "exception"


#: Value of per-tick arrays for ticks that did not run.
NOT_RUN = -1

_NEVER = 1 << 62


@dataclass(frozen=True)
class ExecutiveConfig:
    """Constants of a run.

    * ``period_ns``       step period (1 ms default)
    * ``pacing``          "realtime" | "afap" | "lockstep"
    * ``spin_margin_ns``  hybrid wait: sleep until ``deadline - spin_margin_ns``, then spin
      (0 = sleep only; None = min(200 us, period / 4)); at most half the period, so the
      thread always sleeps most of it
    * ``overrun_policy``  "halt" | "continue"; ``max_overruns`` as described in the module doc
    * ``lockstep_timeout_ns`` longest wait for one "go"; the run halts on a timeout
    * ``start_delay_ns``  realtime: tick 0 is released this long after ``run()`` starts
      (None: one period)
    * ``start_at_ns``     realtime: tick 0 is released at this absolute CLOCK_MONOTONIC time
      (overrides ``start_delay_ns``; for several processes that keep fixed phases to each other)
    * ``freeze_gc``       gc.collect() + gc.freeze() before the loop, gc.unfreeze() after
    * ``os_tuning``       affinity / SCHED_FIFO / mlockall for the loop's thread (default:
      nothing); applied at the start of ``run()`` and undone at its end
    """

    period_ns: int = 1_000_000
    pacing: Pacing = Pacing.REALTIME
    spin_margin_ns: int | None = None
    overrun_policy: OverrunPolicy = OverrunPolicy.CONTINUE
    max_overruns: int | None = None
    lockstep_timeout_ns: int = 1_000_000_000
    start_delay_ns: int | None = None
    start_at_ns: int | None = None
    freeze_gc: bool = True
    os_tuning: OsTuning = field(default_factory=OsTuning)

    def __post_init__(self):
        try:
            object.__setattr__(self, "pacing", Pacing(self.pacing))
        except ValueError:
            raise ValueError(
                f"executive.pacing: must be one of {[p.value for p in Pacing]} (got {self.pacing!r})"
            ) from None
        try:
            object.__setattr__(self, "overrun_policy", OverrunPolicy(self.overrun_policy))
        except ValueError:
            raise ValueError(
                f"executive.overrun_policy: must be one of {[p.value for p in OverrunPolicy]} (got {self.overrun_policy!r})"
            ) from None
        if not isinstance(self.period_ns, (int, np.integer)) or self.period_ns <= 0:
            raise ValueError(f"executive.period_ns: must be a positive integer (got {self.period_ns!r})")
        if self.spin_margin_ns is None:
            object.__setattr__(self, "spin_margin_ns", min(DEFAULT_SPIN_MARGIN_NS, int(self.period_ns) // 4))
        if self.spin_margin_ns < 0 or 2 * self.spin_margin_ns > self.period_ns:
            raise ValueError(
                f"executive.spin_margin_ns: must be in 0..period_ns/2 = {self.period_ns // 2} (got {self.spin_margin_ns})"
            )
        if self.max_overruns is not None and self.max_overruns < 0:
            raise ValueError(f"executive.max_overruns: must be >= 0 or None (got {self.max_overruns})")
        if self.overrun_policy is OverrunPolicy.HALT and self.max_overruns == 0:
            raise ValueError("executive.max_overruns: must be >= 1 with overrun_policy 'halt' (0 would halt before any overrun)")
        if self.lockstep_timeout_ns <= 0:
            raise ValueError(f"executive.lockstep_timeout_ns: must be > 0 (got {self.lockstep_timeout_ns})")
        if self.start_delay_ns is not None and self.start_delay_ns < 0:
            raise ValueError(f"executive.start_delay_ns: must be >= 0 (got {self.start_delay_ns})")

    @property
    def halt_at_overrun(self) -> int:
        """The overrun count at which the run stops (a huge number for 'never')."""
        if self.overrun_policy is OverrunPolicy.HALT:
            return 1 if self.max_overruns is None else int(self.max_overruns)
        return _NEVER if self.max_overruns is None else int(self.max_overruns) + 1


@dataclass
class TickRecord:
    """Per-tick bookkeeping, int64 arrays of length ``n_ticks`` (ns unless said otherwise).

    * ``start_ns``         step start relative to t0 (t0 = release time of tick 0)
    * ``wake_latency_ns``  step start - release time (realtime pacing; 0 in the other modes)
    * ``compute_ns``       step end - step start (wall time: includes any time the thread
      was descheduled during the step)
    * ``cpu_ns``           CPU time of the loop's thread during the step (the step's own
      compute, without preemption)
    * ``wait_ns``          time spent waiting before the step (sleep + spin, or for the "go")
    * ``overrun``          1 if the step ended after the next tick's release time
    * ``skipped``          1 if the tick was skipped (its slot passed before it could start)

    ``start_ns`` and ``wake_latency_ns`` of tick k are written before ``step(k)`` is called,
    so a step can publish its own wake latency (and the previous tick's compute time).
    Ticks that did not run hold :data:`NOT_RUN` (-1) in the time arrays, so the latency
    statistics of ticks that ran never exceed a period; :meth:`release_latency_ns` gives
    the lateness of every release, skipped ones included.
    """

    start_ns: np.ndarray
    wake_latency_ns: np.ndarray
    compute_ns: np.ndarray
    wait_ns: np.ndarray
    overrun: np.ndarray
    skipped: np.ndarray
    cpu_ns: np.ndarray

    @classmethod
    def allocate(cls, n_ticks: int) -> "TickRecord":
        return cls(*(np.empty(n_ticks, dtype=np.int64) for _ in range(7)))

    def reset(self) -> None:
        """Mark every tick as not run: the time arrays to :data:`NOT_RUN`, overrun and skipped to 0."""
        for a in (self.start_ns, self.wake_latency_ns, self.compute_ns, self.wait_ns, self.cpu_ns):
            a.fill(NOT_RUN)
        self.overrun.fill(0)
        self.skipped.fill(0)

    @property
    def ran(self) -> np.ndarray:
        """Boolean mask of the ticks whose step ran (to its end)."""
        return self.compute_ns >= 0

    def release_latency_ns(self, period_ns: int) -> np.ndarray:
        """Lateness of every release up to the last tick that ran, skipped ticks included.

        For a tick that ran: its wake latency. For a skipped tick j: the start of the next
        tick that ran minus j's release time (>= one period). This is what a cyclictest-style
        measurement (every release counted, none skipped) reports for the same wake-ups.
        Realtime pacing only (elsewhere there are no release times).
        """
        ran = self.ran
        n = ran.size
        idx = np.arange(n)
        nxt = np.where(ran, idx, n)
        nxt = np.minimum.accumulate(nxt[::-1])[::-1]
        ok = nxt < n
        return self.start_ns[nxt[ok]] - idx[ok] * int(period_ns)


# ---- lockstep "go" sources ----------------------------------------------------------------


def go_from_queue(q) -> callable:
    """go(timeout_s) -> bool from a queue.Queue-like object: one item = one tick."""

    def go(timeout_s: float) -> bool:
        try:
            q.get(True, timeout_s)
        except queue.Empty:
            return False
        return True

    return go


def go_from_socket(sock: socket.socket, bufsize: int = 64) -> callable:
    """go(timeout_s) -> bool from a bound UDP socket: one datagram = one tick (content ignored)."""
    buf = bytearray(bufsize)

    def go(timeout_s: float) -> bool:
        sock.settimeout(timeout_s)
        try:
            sock.recv_into(buf)
        except (socket.timeout, BlockingIOError):
            return False
        return True

    return go


def go_from_event(event: threading.Event) -> callable:
    """go(timeout_s) -> bool from a threading.Event: each set() releases one tick (cleared on use)."""

    def go(timeout_s: float) -> bool:
        if event.wait(timeout_s):
            event.clear()
            return True
        return False

    return go


def as_go(obj) -> callable:
    """Normalise a lockstep go source: a callable(timeout_s) -> bool, a Queue, a socket or an Event."""
    if isinstance(obj, threading.Event):
        return go_from_event(obj)
    if isinstance(obj, socket.socket):
        return go_from_socket(obj)
    if hasattr(obj, "get") and hasattr(obj, "put"):
        return go_from_queue(obj)
    if callable(obj):
        return obj
    raise ValueError(f"executive.go: expected a callable(timeout_s) -> bool, a Queue, a socket or an Event (got {type(obj).__name__})")


# ---- the executive ------------------------------------------------------------------------


class Executive:
    """Runs ``step(k)`` for ``k`` in ``0 .. n_ticks-1`` under one pacing mode.

    ``clock_ns`` and ``wait_until_ns`` can be replaced (tests drive the executive with a
    simulated clock); by default they are ``time.monotonic_ns`` and the hybrid
    sleep-then-spin wait with ``config.spin_margin_ns``. ``go`` is the lockstep release
    source (see :func:`as_go`). The per-tick arrays are allocated here, once.
    """

    def __init__(self, config: ExecutiveConfig, n_ticks: int, *, go=None, clock_ns=None, wait_until_ns=None):
        if int(n_ticks) <= 0:
            raise ValueError(f"executive.n_ticks: must be > 0 (got {n_ticks})")
        self.config = config
        self.n_ticks = int(n_ticks)
        self.record = TickRecord.allocate(self.n_ticks)
        self.record.reset()
        self._clock = clock_ns if clock_ns is not None else time.monotonic_ns
        self._wait = (
            wait_until_ns if wait_until_ns is not None else make_hybrid_wait(config.spin_margin_ns, clock_ns=self._clock)
        )
        if config.pacing is Pacing.LOCKSTEP:
            if go is None:
                raise ValueError("executive.go: lockstep pacing needs a go source")
            self._go = as_go(go)
        else:
            self._go = None
        self._stop = False
        self.summary: dict | None = None
        #: Release time of tick 0 (CLOCK_MONOTONIC ns) of the current/last run; tick k is
        #: released at ``t0_ns + k * period_ns``. Set before the first step runs.
        self.t0_ns: int | None = None

    def request_stop(self) -> None:
        """Ask the loop to stop before its next tick (safe from another thread)."""
        self._stop = True

    # -- loops: everything they touch is a local; no containers are created per tick --

    def _loop_realtime(self, step, t0: int) -> tuple:
        clock = self._clock
        wait = self._wait
        P = self.config.period_ns
        n = self.n_ticks
        halt_at = self.config.halt_at_overrun
        rec = self.record
        start_a, lat_a, comp_a, wait_a = rec.start_ns, rec.wake_latency_ns, rec.compute_ns, rec.wait_ns
        ovr_a, skp_a, cpu_a = rec.overrun, rec.skipped, rec.cpu_ns
        cpu = time.thread_time_ns
        overruns = 0
        skipped = 0
        skip_events = 0
        reason = HaltReason.COMPLETED
        k = 0
        while k < n:
            if self._stop:
                reason = HaltReason.STOP_REQUESTED
                break
            deadline = t0 + k * P
            before = clock()
            wait(deadline)
            w = clock()
            late = w - deadline
            if late >= P:
                s = late // P
                skip_events += 1
                if k + s >= n:
                    s = n - k
                skp_a[k : k + s] = 1
                skipped += s
                k += s
                if k >= n:
                    break
                deadline += s * P
                late -= s * P
            start_a[k] = w - t0
            lat_a[k] = late
            c0 = cpu()
            step(k)
            c1 = cpu()
            e = clock()
            comp_a[k] = e - w
            cpu_a[k] = c1 - c0
            wait_a[k] = w - before
            k += 1
            if e > deadline + P:
                ovr_a[k - 1] = 1
                overruns += 1
                if overruns >= halt_at:
                    reason = HaltReason.OVERRUN_LIMIT
                    break
        return reason, overruns, skipped, skip_events

    def _loop_afap(self, step, t0: int) -> tuple:
        clock = self._clock
        n = self.n_ticks
        rec = self.record
        start_a, lat_a, comp_a, wait_a, cpu_a = rec.start_ns, rec.wake_latency_ns, rec.compute_ns, rec.wait_ns, rec.cpu_ns
        cpu = time.thread_time_ns
        reason = HaltReason.COMPLETED
        k = 0
        while k < n:
            if self._stop:
                reason = HaltReason.STOP_REQUESTED
                break
            w = clock()
            start_a[k] = w - t0
            lat_a[k] = 0
            c0 = cpu()
            step(k)
            c1 = cpu()
            e = clock()
            comp_a[k] = e - w
            cpu_a[k] = c1 - c0
            wait_a[k] = 0
            k += 1
        return reason, 0, 0, 0

    def _loop_lockstep(self, step, t0: int) -> tuple:
        clock = self._clock
        go = self._go
        timeout_s = self.config.lockstep_timeout_ns * 1e-9
        n = self.n_ticks
        rec = self.record
        start_a, lat_a, comp_a, wait_a, cpu_a = rec.start_ns, rec.wake_latency_ns, rec.compute_ns, rec.wait_ns, rec.cpu_ns
        cpu = time.thread_time_ns
        reason = HaltReason.COMPLETED
        k = 0
        while k < n:
            if self._stop:
                reason = HaltReason.STOP_REQUESTED
                break
            before = clock()
            if not go(timeout_s):
                reason = HaltReason.LOCKSTEP_TIMEOUT
                break
            w = clock()
            start_a[k] = w - t0
            lat_a[k] = 0
            c0 = cpu()
            step(k)
            c1 = cpu()
            e = clock()
            comp_a[k] = e - w
            cpu_a[k] = c1 - c0
            wait_a[k] = w - before
            k += 1
        return reason, 0, 0, 0

    # -- public entry point --

    def run(self, step) -> dict:
        """Run the loop; return (and keep in ``self.summary``) the summary dict.

        ``step(k) -> None`` is the caller's prepared per-tick work. An exception from it
        ends the run (``halt_reason = "exception"``), the GC and OS state are restored and
        the exception propagates.
        """
        cfg = self.config
        self.record.reset()
        self._stop = False
        os_report = apply_os_tuning(cfg.os_tuning) if cfg.os_tuning.requested else {"requested": False}
        gc_was_enabled = gc.isenabled()
        frozen = 0
        if cfg.freeze_gc:
            gc.collect()
            gc.freeze()
            frozen = gc.get_freeze_count()
        gc.disable()
        loop = {Pacing.REALTIME: self._loop_realtime, Pacing.AFAP: self._loop_afap, Pacing.LOCKSTEP: self._loop_lockstep}[
            cfg.pacing
        ]
        delay = cfg.period_ns if cfg.start_delay_ns is None else cfg.start_delay_ns
        result = (HaltReason.EXCEPTION, 0, 0, 0)
        tracked0 = gc.get_count()[0]
        t0 = self._clock() + (delay if cfg.pacing is Pacing.REALTIME else 0)
        if cfg.pacing is Pacing.REALTIME and cfg.start_at_ns is not None:
            t0 = int(cfg.start_at_ns)
        self.t0_ns = t0
        t_end = t0
        try:
            result = loop(step, t0)
        finally:
            t_end = self._clock()
            tracked_delta = gc.get_count()[0] - tracked0
            if gc_was_enabled:
                gc.enable()
            if cfg.freeze_gc:
                gc.unfreeze()
            restore_errors = restore_os_tuning(os_report) if cfg.os_tuning.requested else {}
            self.summary = self._summarise(result, t_end - t0, os_report, restore_errors, frozen, tracked_delta)
        return self.summary

    def _summarise(self, result, elapsed_ns, os_report, restore_errors, frozen, tracked_delta) -> dict:
        reason, _overruns, _skipped, skip_events = result
        rec = self.record
        ran = rec.ran
        ran_idx = np.flatnonzero(ran)
        lat = rec.wake_latency_ns[ran]
        return {
            "pacing": self.config.pacing.value,
            "period_ns": int(self.config.period_ns),
            "n_ticks": self.n_ticks,
            "ticks_run": int(ran.sum()),
            "ticks_skipped": int(rec.skipped.sum()),
            "skip_events": int(skip_events),
            "overruns": int(rec.overrun.sum()),
            "halt_reason": reason.value,
            "halted": reason is not HaltReason.COMPLETED,
            "last_tick": int(ran_idx[-1]) if ran_idx.size else None,
            "elapsed_ns": int(elapsed_ns),
            "wake_latency_ns": latency_stats(lat),
            "release_latency_ns": latency_stats(
                rec.release_latency_ns(self.config.period_ns) if self.config.pacing is Pacing.REALTIME else lat
            ),
            "compute_ns": latency_stats(rec.compute_ns[ran]),
            "cpu_ns": latency_stats(rec.cpu_ns[ran]),
            "overruns_by_compute": int((rec.overrun.astype(bool) & (rec.cpu_ns > self.config.period_ns)).sum()),
            "wait_ns": latency_stats(rec.wait_ns[ran]),
            "wake_latency_hist": latency_histogram(lat),
            "overrun_policy": self.config.overrun_policy.value,
            "max_overruns": self.config.max_overruns,
            "os_tuning": os_report,
            "os_restore_errors": restore_errors,
            "gc": {"frozen_objects": int(frozen), "disabled_in_loop": True, "tracked_object_delta": int(tracked_delta)},
        }


def run_fixed_step(step, n_ticks: int, config: ExecutiveConfig | None = None, **kwargs) -> tuple[dict, TickRecord]:
    """One-shot helper: build an :class:`Executive`, run ``step``, return (summary, record)."""
    ex = Executive(config or ExecutiveConfig(), n_ticks, **kwargs)
    summary = ex.run(step)
    return summary, ex.record
