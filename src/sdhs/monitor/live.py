"""Live view of the telemetry stream: a reader thread, and the state the web clients read.

Data path, and why nothing in it can hold up the loop or the reader::

    units --UDP (non-blocking sendto)--> StreamReader thread --lock, O(1) per datagram--> LiveState
    LiveState --snapshot(cursor), 20 per second per client--> websocket task --> browser

* The publishers never wait for the monitor: they ``sendto`` without blocking and drop on a full
  socket buffer (sdhs.telemetry.stream). The monitor sends them nothing but the subscription
  leases of the stream protocol.
* The reader thread only receives: per datagram it decodes, counts and writes the latest row
  into a fixed slot, and every ``history_period_s`` of the publisher's clock one row of the chart columns
  into a fixed-size ring. It never waits on a browser.
* Each browser has its own cursor into the ring. A client's task asks for "everything since my
  cursor" at the push rate; a slow browser makes only its own task wait, and when it falls
  further behind than the ring (or ``max_points`` rows) the rows in between are skipped. So the
  memory per client is one cursor, and nothing queues up anywhere.
"""

from __future__ import annotations

import collections
import math
import threading
import time

import numpy as np

from sdhs.monitor import columns as monitor_columns

HISTORY_PERIOD_S = 0.01  #: one chart row per source every 10 ms of the publisher's clock (100 Hz)
HISTORY_CAPACITY = 6000  #: rows per source (60 s at 100 Hz)
MAX_POINTS = 2000  #: rows of one source per message (20 s at 100 Hz)
MAX_FAULTS = 1000
MAX_EVENTS = 200


class _Source:
    """What the monitor knows of one publishing source (its latest row, its decimated history)."""

    def __init__(self, source: int, capacity: int):
        self.source = source
        self.name = monitor_columns.SOURCE_NAMES.get(source, f"source {source}")
        self.columns: list[str] | None = None
        self.columns_ref = None
        self.col_index: dict[str, int] = {}
        self.meta: dict = {}
        self.version = 0
        self.capacity = capacity
        self.latest: tuple | None = None
        self.latest_recv_ns = 0
        self.latest_t_send_ns = 0
        self.origin_delay_ns: int | None = None
        self.transit_ns = 0
        self.transit_max_ns = 0
        self.frames = 0
        self.frames_unknown_schema = 0
        self._rate_t0 = 0
        self._rate_n = 0
        self.rate_hz = 0.0
        self._window_transit_max = 0
        self.chart_names: list[str] = []
        self.chart_idx: list[int] = []
        self.time_idx: int | None = None
        self.ring_t = np.zeros(capacity)
        self.ring_v = np.zeros((capacity, 0))
        self.ring_n = 0
        self.last_kept_ns = -(1 << 62)
        self.first_t_send_ns: int | None = None

    def set_columns(self, columns: list[str], meta: dict) -> None:
        self.columns_ref = columns
        self.columns = list(columns)
        self.col_index = {c: i for i, c in enumerate(self.columns)}
        self.meta = dict(meta or {})
        self.version += 1
        self.chart_names = [c for c in self.columns if c in monitor_columns.CHART_COLUMNS]
        self.chart_idx = [self.col_index[c] for c in self.chart_names]
        self.time_idx = self.columns.index(monitor_columns.TIME) if monitor_columns.TIME in self.columns else None
        self.ring_v = np.zeros((self.capacity, len(self.chart_idx)))
        self.ring_n = 0
        self.last_kept_ns = -(1 << 62)
        self.latest = None

    def sim_time(self, values, t_send_ns: int) -> float:
        if self.time_idx is not None:
            return values[self.time_idx]
        if self.first_t_send_ns is None:
            self.first_t_send_ns = t_send_ns
        return (t_send_ns - self.first_t_send_ns) * 1e-9


class LiveState:
    """Thread-safe aggregate of the stream: one writer (the reader thread), any number of readers.

    ``ingest_frame`` / ``ingest_event`` are called by the reader; ``snapshot(cursor)`` by each
    client's task. Times: ``recv_ns`` and the frames' ``t_send_ns`` are CLOCK_MONOTONIC ns of
    this host (comparable with the publishers' on one host).
    """

    def __init__(
        self,
        history_period_s: float = HISTORY_PERIOD_S,
        capacity: int = HISTORY_CAPACITY,
        max_points: int = MAX_POINTS,
        clock=time.monotonic_ns,
        publishers: list[tuple[str, int]] | None = None,
        scenario: dict | None = None,
    ):
        self.lock = threading.Lock()
        self.history_period_ns = int(history_period_s * 1e9)
        self.capacity = int(capacity)
        self.max_points = int(max_points)
        self.clock = clock
        self.t0_ns = clock()
        self.publishers = [f"{h}:{p}" for h, p in (publishers or [])]
        self.scenario = scenario
        self.sources: dict[int, _Source] = {}
        self.trackers: dict = {}  # source -> SequenceTracker (the subscriber's, read-only here)
        self.faults: collections.deque = collections.deque(maxlen=MAX_FAULTS)
        self.fault_n = 0
        self.events: collections.deque = collections.deque(maxlen=MAX_EVENTS)
        self.event_n = 0
        self.layout_version = 0  # bumps when a source appears or changes its columns
        self.rejected = 0
        self._view = None
        self._view_key = None

    # ---- writer side (reader thread) -------------------------------------------------------

    def _source(self, source: int) -> _Source:
        s = self.sources.get(source)
        if s is None:
            s = self.sources[source] = _Source(source, self.capacity)
            self.layout_version += 1
        return s

    def ingest_frame(self, source: int, columns, frame, recv_ns: int, meta: dict | None = None) -> None:
        """One telemetry frame (sdhs.net.packets.Frame) with its schema's ``columns`` (None if unknown yet)."""
        with self.lock:
            s = self._source(source)
            s.frames += 1
            if columns is None or len(columns) != len(frame.values):
                s.frames_unknown_schema += 1
                return
            if columns is not s.columns_ref:
                if s.columns != columns:
                    s.set_columns(columns, meta or {})
                    self.layout_version += 1
                else:
                    s.columns_ref = columns  # the same names, re-sent in a new schema datagram
            values = frame.values
            s.latest = values
            s.latest_recv_ns = recv_ns
            s.latest_t_send_ns = frame.t_send_ns
            s.transit_ns = recv_ns - frame.t_send_ns
            if s.transit_ns > s._window_transit_max:
                s._window_transit_max = s.transit_ns
            s.origin_delay_ns = frame.t_send_ns - frame.t_origin_ns if frame.t_origin_ns else None
            s._rate_n += 1
            if recv_ns - s._rate_t0 >= 1_000_000_000:
                dt = recv_ns - s._rate_t0
                s.rate_hz = s._rate_n * 1e9 / dt if s._rate_t0 else 0.0
                s.transit_max_ns = s._window_transit_max
                s._window_transit_max = 0
                s._rate_t0 = recv_ns
                s._rate_n = 0
            # decimate on the publisher's clock: a reader that was held up and then receives a
            # burst still keeps one row per period of the unit's time, without gaps
            t_send = frame.t_send_ns
            if t_send - s.last_kept_ns >= self.history_period_ns or t_send < s.last_kept_ns:
                s.last_kept_ns = t_send
                k = s.ring_n % s.capacity
                s.ring_t[k] = s.sim_time(values, frame.t_send_ns)
                row = s.ring_v[k]
                for j, i in enumerate(s.chart_idx):
                    row[j] = values[i]
                s.ring_n += 1

    def ingest_event(self, source: int, severity: int, payload: dict, recv_ns: int) -> None:
        with self.lock:
            s = self.sources.get(source)
            t_fallback = None
            if s is not None and s.latest is not None:
                t_fallback = s.sim_time(s.latest, s.latest_t_send_ns)
            if t_fallback is None:
                t_fallback = (recv_ns - self.t0_ns) * 1e-9
            entry = {"n": self.event_n, "source": monitor_columns.SOURCE_NAMES.get(source, str(source)), "severity": int(severity), "payload": payload}
            self.events.append(entry)
            self.event_n += 1
            fault = monitor_columns.fault_from_event(payload, source, severity, t_fallback)
            if fault is not None:
                fault["n"] = self.fault_n
                self.faults.append(fault)
                self.fault_n += 1

    # ---- reader side (client tasks) --------------------------------------------------------

    def new_cursor(self) -> dict:
        return {"layout": -1, "rows": {}, "fault": max(0, self.fault_n - MAX_FAULTS), "event": max(0, self.event_n - MAX_EVENTS)}

    def hello(self) -> dict:
        """The layout message: sources, their columns and meta, signal map, names, geometry."""
        with self.lock:
            return self._hello_locked()

    def _signals(self) -> dict[str, int]:
        signals: dict[str, int] = {}
        for src in sorted(self.sources):
            s = self.sources[src]
            for c in s.columns or ():
                signals.setdefault(c, src)
        return signals

    def _platform_view(self, signals):
        from sdhs.monitor.platform_view import PlatformView

        src = signals.get(monitor_columns.PLATE_POSITION[0])
        meta = self.sources[src].meta if src is not None else {}
        key = (src, id(meta))
        if self._view is None or self._view_key != key:
            self._view = PlatformView.from_documents(meta, self.scenario)
            self._view_key = key
        return self._view

    def _hello_locked(self) -> dict:
        signals = self._signals()
        metas = [self.sources[s].meta for s in sorted(self.sources)]
        phase_src = signals.get(monitor_columns.PHASE)
        return {
            "type": "hello",
            "mode": "live",
            "publishers": self.publishers,
            "sources": {
                str(src): {"name": s.name, "columns": s.columns or [], "meta": s.meta, "version": s.version}
                for src, s in sorted(self.sources.items())
            },
            "signals": {k: str(v) for k, v in signals.items()},
            "stroke": monitor_columns.leg_stroke_limits(*metas, self.scenario or {}),
            "phase_names": list(monitor_columns.phase_names(self.sources[phase_src].meta if phase_src is not None else None)),
            "captured_phases": list(monitor_columns.captured_phases(self.sources[phase_src].meta if phase_src is not None else None)),
            "failure_phases": list(monitor_columns.failure_phases(self.sources[phase_src].meta if phase_src is not None else None)),
            "platform_state_names": list(monitor_columns.platform_state_names()),
            "fault_bits": {str(k): v for k, v in monitor_columns.fault_bit_names().items()},
            "platform": self._platform_view(signals).static(),
        }

    def snapshot(self, cursor: dict) -> list[dict]:
        """Messages for one client since its ``cursor`` (updated in place): a hello if the
        layout changed, then one update with the latest values and the new history rows."""
        now = self.clock()
        out = []
        with self.lock:
            if cursor["layout"] != self.layout_version:
                out.append(self._hello_locked())
                cursor["layout"] = self.layout_version
                cursor["rows"] = {}
            signals = self._signals()
            series = {}
            status = {}
            latest = {}
            for src, s in sorted(self.sources.items()):
                key = str(src)
                sent = cursor["rows"].get(src, (s.version, 0))
                start = sent[1] if sent[0] == s.version else 0
                start = max(start, s.ring_n - s.capacity, s.ring_n - self.max_points)
                if s.ring_n > start and s.chart_names:
                    idx = np.arange(start, s.ring_n) % s.capacity
                    tv = s.ring_t[idx]
                    block = s.ring_v[idx]
                    series[key] = {
                        "t": monitor_columns.finite_or_none(tv.tolist()),
                        "cols": {name: monitor_columns.finite_or_none(block[:, j].tolist()) for j, name in enumerate(s.chart_names)},
                    }
                cursor["rows"][src] = (s.version, s.ring_n)
                tr = self.trackers.get(src)
                status[key] = {
                    "name": s.name,
                    "frames": s.frames,
                    "unknown_schema": s.frames_unknown_schema,
                    "rate_hz": s.rate_hz,
                    "age_ms": (now - s.latest_recv_ns) * 1e-6 if s.latest_recv_ns else None,
                    "transit_us": s.transit_ns * 1e-3 if s.latest_recv_ns else None,
                    "transit_max_us": s.transit_max_ns * 1e-3 if s.latest_recv_ns else None,
                    "origin_delay_us": s.origin_delay_ns * 1e-3 if s.origin_delay_ns is not None else None,
                    "link": tr.as_dict() if tr is not None else None,
                }
                if s.latest is not None:
                    latest[key] = monitor_columns.finite_or_none(s.latest)
            values = {}
            for name, src in signals.items():
                s = self.sources[src]
                if s.latest is not None:
                    v = s.latest[s.col_index[name]]
                    values[name] = v if isinstance(v, float) and math.isfinite(v) else None
            faults = [f for f in self.faults if f["n"] >= cursor["fault"]]
            cursor["fault"] = self.fault_n
            events = [e for e in self.events if e["n"] >= cursor["event"]]
            cursor["event"] = self.event_n
            view = self._platform_view(signals)
        pose = None
        p = [values.get(c) for c in monitor_columns.PLATE_POSITION]
        phi = [values.get(c) for c in monitor_columns.CARDAN]
        if all(v is not None for v in p + phi):
            pose = view.pose(p, phi)
        out.append(
            {
                "type": "update",
                "uptime_s": (now - self.t0_ns) * 1e-9,
                "values": values,
                "latest": latest,
                "series": series,
                "status": status,
                "faults": faults,
                "events": events,
                "pose": pose,
            }
        )
        return out

    def status(self) -> dict:
        """A short JSON-ready summary (served at /status.json)."""
        with self.lock:
            return {
                "mode": "live",
                "uptime_s": (self.clock() - self.t0_ns) * 1e-9,
                "publishers": self.publishers,
                "sources": {
                    str(src): {
                        "name": s.name,
                        "frames": s.frames,
                        "columns": len(s.columns or ()),
                        "history_rows": s.ring_n,
                        "link": self.trackers[src].as_dict() if src in self.trackers else None,
                    }
                    for src, s in sorted(self.sources.items())
                },
                "faults": self.fault_n,
                "events": self.event_n,
                "rejected": self.rejected,
            }


class StreamReader:
    """Subscribes to the publishers and feeds a :class:`LiveState` from a daemon thread.

    ``bind_host``: the local address of the subscriber socket (127.0.0.1 unless a publisher
    lives on another host). Every wait is bounded (0.1 s), so ``stop()`` returns promptly.
    """

    def __init__(self, state: LiveState, publishers: list[tuple[str, int]], bind_host: str = "127.0.0.1"):
        from sdhs.telemetry.stream import Subscriber

        self.state = state
        self.sub = Subscriber(publishers, host=bind_host)
        state.trackers = self.sub.trackers
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sdhs-monitor-stream", daemon=True)

    def start(self) -> "StreamReader":
        self._thread.start()
        return self

    def _run(self) -> None:
        state = self.state
        clock = time.monotonic_ns
        sub = self.sub
        while not self._stop.is_set():
            try:
                for item in sub.receive(timeout_s=0.1, max_packets=5000):
                    now = clock()
                    if item[0] == "frame":
                        _, src, cols, frame = item
                        state.ingest_frame(src, cols, frame, now, sub.meta.get(src))
                    else:
                        _, src, sev, payload = item
                        state.ingest_event(src, sev, payload, now)
                    if self._stop.is_set():
                        break
                state.rejected = sub.rejected
            except OSError:
                if self._stop.is_set():
                    break
                time.sleep(0.05)

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the reader thread (waiting at most ``timeout_s``, s) and close the subscriber."""
        self._stop.set()
        self._thread.join(timeout_s)
        self.sub.close()
