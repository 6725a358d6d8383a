"""Operating-system tuning for the realtime thread: CPU affinity, SCHED_FIFO, mlockall, timer slack.

Nothing is applied unless asked for (:class:`OsTuning` defaults request nothing). Each item is
tried on its own; what the OS refuses is reported, not raised, so a run on a laptop or in CI
goes on and says what it could not get:

    report = apply_os_tuning(OsTuning(cpus=(1,), fifo_priority=80, mlockall=True))
    report["sched_fifo"] -> {"requested": 80, "applied": True, "error": None, "previous": [0, 0]}
    ...
    restore_os_tuning(report)   # back to the previous affinity, policy, no memory lock

Affinity and scheduling policy apply to the calling *thread* (Linux pid 0), so apply and
restore from the thread that runs the loop. ``mlockall`` is process-wide.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from dataclasses import dataclass

MCL_CURRENT = 1
MCL_FUTURE = 2
MCL_ONFAULT = 4  #: Linux >= 4.4: lock each page when it is first touched, not all at once
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30

_CPU_DMA_LATENCY_PATH = "/dev/cpu_dma_latency"
_RT_RUNTIME_PATH = "/proc/sys/kernel/sched_rt_runtime_us"
_RT_PERIOD_PATH = "/proc/sys/kernel/sched_rt_period_us"


@dataclass(frozen=True)
class OsTuning:
    """What to ask of the OS. ``None`` / ``False`` means: leave it alone.

    * ``cpus``          CPU indices for ``sched_setaffinity`` (e.g. ``(1,)``)
    * ``fifo_priority`` 1..99 for ``SCHED_FIFO`` (keep it below the kernel's own threads, e.g. 80)
    * ``mlockall``      lock current and future pages (``MCL_CURRENT | MCL_FUTURE``): none of
      the loop's memory can be paged out (a page fault from disk stalls a tick for milliseconds)
    * ``mlock_on_fault`` with ``mlockall``: ``| MCL_ONFAULT``, lock the pages that are in memory
      and each further one when it is touched, instead of reading the whole address space in
      first (slow with numba's and LLVM's libraries mapped)
    * ``timer_slack_ns`` ``prctl(PR_SET_TIMERSLACK)`` for SCHED_OTHER sleeps (1 = tightest)
    * ``cpu_dma_latency_us`` hold ``/dev/cpu_dma_latency`` at this value (0: no deep C-states)
      for the run, as cyclictest does
    """

    cpus: tuple[int, ...] | None = None
    fifo_priority: int | None = None
    mlockall: bool = False
    mlock_on_fault: bool = False
    timer_slack_ns: int | None = None
    cpu_dma_latency_us: int | None = None

    def __post_init__(self):
        if self.cpus is not None:
            cpus = tuple(int(c) for c in self.cpus)
            if not cpus or any(c < 0 for c in cpus):
                raise ValueError(f"os_tuning.cpus: must be a non-empty list of CPU indices >= 0 (got {self.cpus!r})")
            object.__setattr__(self, "cpus", cpus)
        if self.fifo_priority is not None and not (1 <= int(self.fifo_priority) <= 99):
            raise ValueError(f"os_tuning.fifo_priority: must be in 1..99 (got {self.fifo_priority})")
        if self.timer_slack_ns is not None and int(self.timer_slack_ns) < 1:
            raise ValueError(f"os_tuning.timer_slack_ns: must be >= 1 (got {self.timer_slack_ns})")
        if self.cpu_dma_latency_us is not None and int(self.cpu_dma_latency_us) < 0:
            raise ValueError(f"os_tuning.cpu_dma_latency_us: must be >= 0 (got {self.cpu_dma_latency_us})")

    @property
    def requested(self) -> bool:
        return (
            self.cpus is not None
            or self.fifo_priority is not None
            or self.mlockall
            or self.timer_slack_ns is not None
            or self.cpu_dma_latency_us is not None
        )


def _libc():
    name = ctypes.util.find_library("c")
    return ctypes.CDLL(name, use_errno=True)


def _errno_text(err: int) -> str:
    return f"{os.strerror(err)} (errno {err})"


def rt_throttling() -> dict:
    """The kernel's RT throttling budget: ``runtime_us`` of every ``period_us`` (-1 = off)."""
    out = {"runtime_us": None, "period_us": None}
    for key, path in (("runtime_us", _RT_RUNTIME_PATH), ("period_us", _RT_PERIOD_PATH)):
        try:
            with open(path) as f:
                out[key] = int(f.read().strip())
        except (OSError, ValueError):
            pass
    return out


def _item(requested) -> dict:
    return {"requested": requested, "applied": False, "error": None, "previous": None}


def apply_os_tuning(tuning: OsTuning) -> dict:
    """Apply what ``tuning`` asks for; return a report (plain dict, JSON-ready) of each item.

    Items not requested are reported with ``requested = None/False`` and ``applied = False``.
    """
    report = {
        "affinity": _item(list(tuning.cpus) if tuning.cpus is not None else None),
        "sched_fifo": _item(tuning.fifo_priority),
        "mlockall": _item(bool(tuning.mlockall)),
        "timer_slack": _item(tuning.timer_slack_ns),
        "cpu_dma_latency": _item(tuning.cpu_dma_latency_us),
        "rt_throttling": rt_throttling(),
    }

    if tuning.cpus is not None:
        r = report["affinity"]
        try:
            r["previous"] = sorted(os.sched_getaffinity(0))
            os.sched_setaffinity(0, tuning.cpus)
            r["applied"] = True
        except (OSError, AttributeError, ValueError) as e:
            r["error"] = f"sched_setaffinity refused: {e}"

    if tuning.fifo_priority is not None:
        r = report["sched_fifo"]
        try:
            r["previous"] = [os.sched_getscheduler(0), os.sched_getparam(0).sched_priority]
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(tuning.fifo_priority)))
            r["applied"] = True
        except (OSError, AttributeError) as e:
            r["error"] = f"sched_setscheduler(SCHED_FIFO) refused: {e}"

    if tuning.mlockall:
        r = report["mlockall"]
        try:
            libc = _libc()
            flags = MCL_CURRENT | MCL_FUTURE | (MCL_ONFAULT if tuning.mlock_on_fault else 0)
            r["flags"] = "MCL_CURRENT|MCL_FUTURE" + ("|MCL_ONFAULT" if tuning.mlock_on_fault else "")
            if libc.mlockall(flags) == 0:
                r["applied"] = True
            else:
                r["error"] = f"mlockall refused: {_errno_text(ctypes.get_errno())}"
        except (OSError, AttributeError) as e:
            r["error"] = f"mlockall unavailable: {e}"

    if tuning.timer_slack_ns is not None:
        r = report["timer_slack"]
        try:
            libc = _libc()
            r["previous"] = int(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))
            if libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(int(tuning.timer_slack_ns)), 0, 0, 0) == 0:
                r["applied"] = True
            else:
                r["error"] = f"prctl(PR_SET_TIMERSLACK) refused: {_errno_text(ctypes.get_errno())}"
        except (OSError, AttributeError) as e:
            r["error"] = f"prctl unavailable: {e}"

    if tuning.cpu_dma_latency_us is not None:
        r = report["cpu_dma_latency"]
        try:
            fd = os.open(_CPU_DMA_LATENCY_PATH, os.O_WRONLY)
            try:
                os.write(fd, int(tuning.cpu_dma_latency_us).to_bytes(4, sys.byteorder, signed=True))
            except OSError:
                os.close(fd)
                raise
            r["fd"] = fd  # the request holds while the file stays open
            r["applied"] = True
        except OSError as e:
            r["error"] = f"{_CPU_DMA_LATENCY_PATH} refused: {e}"

    return report


def restore_os_tuning(report: dict) -> dict:
    """Undo what :func:`apply_os_tuning` applied (from the same thread); returns errors per item.

    Items undone get ``restored = True`` in ``report`` (``applied`` keeps saying what was applied).
    """
    errors: dict = {}
    r = report.get("sched_fifo", {})
    if r.get("applied") and not r.get("restored"):
        try:
            policy, prio = r["previous"]
            os.sched_setscheduler(0, policy, os.sched_param(prio))
            r["restored"] = True
        except OSError as e:
            errors["sched_fifo"] = str(e)
    r = report.get("affinity", {})
    if r.get("applied") and not r.get("restored"):
        try:
            os.sched_setaffinity(0, r["previous"])
            r["restored"] = True
        except OSError as e:
            errors["affinity"] = str(e)
    r = report.get("mlockall", {})
    if r.get("applied") and not r.get("restored"):
        libc = _libc()
        if libc.munlockall() == 0:
            r["restored"] = True
        else:
            errors["mlockall"] = _errno_text(ctypes.get_errno())
    r = report.get("timer_slack", {})
    if r.get("applied") and not r.get("restored"):
        libc = _libc()
        if libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(int(r["previous"])), 0, 0, 0) == 0:
            r["restored"] = True
        else:
            errors["timer_slack"] = _errno_text(ctypes.get_errno())
    r = report.get("cpu_dma_latency", {})
    if r.get("applied") and not r.get("restored"):
        try:
            os.close(r.pop("fd"))
            r["restored"] = True
        except (OSError, KeyError) as e:
            errors["cpu_dma_latency"] = str(e)
    return errors


def current_thread_state() -> dict:
    """Scheduling policy, priority and affinity of the calling thread (for reports and tests)."""
    return {
        "policy": os.sched_getscheduler(0),
        "priority": os.sched_getparam(0).sched_priority,
        "cpus": sorted(os.sched_getaffinity(0)),
    }
