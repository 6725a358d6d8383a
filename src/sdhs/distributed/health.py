"""The columns every realtime unit adds to its rows: its loop's timing and its links' counters.

Each unit's recorded and published row ends with

* ``wake_latency_ns``  this tick's start minus its release time (0 in lockstep / afap)
* ``compute_ns``       wall time of the previous tick's step (includes preemption)
* ``cpu_ns``           CPU time of the previous tick's step (the unit's own compute)
* ``overruns``         overruns so far (ticks that ended after the next release)
* ``ticks_skipped``    ticks the executive skipped so far
* ``link_<name>_<counter>`` for each link the unit receives, with the counters of
  :data:`LINK_COUNTERS` (:class:`sdhs.net.sequence.SequenceTracker`)

so that the monitor (docs/monitor.md) shows every unit's timing and link health live, and the
recording holds them per tick. The values are read from the executive's per-tick record
(:class:`sdhs.realtime.executive.TickRecord`) and the trackers' integer attributes: a few
assignments per tick, nothing allocated.
"""

from __future__ import annotations

from sdhs.net.sequence import health_columns


class UnitHealth:
    """Fills a unit's health columns into its row. ``receivers``: objects with a ``tracker``
    (:class:`sdhs.net.sequence.SequenceTracker`), in the order of ``link_names``."""

    def __init__(self, link_names, receivers):
        self.columns = health_columns(link_names)
        self.trackers = [r.tracker for r in receivers]
        self.record = None
        self.overruns = 0
        self.skipped = 0
        self._last_k = -1

    def bind(self, executive) -> None:
        """Read timing from this executive's record (call before ``executive.run``)."""
        self.record = executive.record

    def fill(self, row, i0: int, k: int) -> None:
        """Write the columns into ``row[i0:]`` in tick ``k`` (called from the unit's step)."""
        rec = self.record
        last = self._last_k
        if rec is not None:
            row[i0] = rec.wake_latency_ns[k]
            if last >= 0:
                row[i0 + 1] = rec.compute_ns[last]
                row[i0 + 2] = rec.cpu_ns[last]
                self.overruns += int(rec.overrun[last])
            self.skipped += k - last - 1
        row[i0 + 3] = self.overruns
        row[i0 + 4] = self.skipped
        self._last_k = k
        i = i0 + 5
        for tr in self.trackers:
            row[i] = tr.received
            row[i + 1] = tr.accepted
            row[i + 2] = tr.lost
            row[i + 3] = tr.duplicated
            row[i + 4] = tr.late
            row[i + 5] = tr.stale_count
            row[i + 6] = tr.rejected_total
            i += 7
