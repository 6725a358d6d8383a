"""Faults of the distributed HIL: the fault log of a unit and the injected faults (``--fault``).

:class:`FaultLog`: every fault with time, source and reason, for summary.json and the telemetry
events (severity 2); alarms likewise (severity 1). :func:`parse_faults` reads ``--fault``
arguments (:func:`fault_arg` writes one back, :func:`describe_fault` says it in words);
:class:`SendFaults` applies the location link's loss, outage, duplicate, reorder and corrupt
faults to a unit's sending; :class:`DelayLine` the extra latency of ``delay`` and ``jitter``
(datagrams held back and sent when due); :class:`Stalls` the blocking pauses of ``stall``.
"""

from __future__ import annotations

import heapq
import math
import random
import time

SEVERITY_FAULT = 2
SEVERITY_ALARM = 1

#: the links a delay or jitter kind applies to: the loop's two links into the computing units,
#: the rig's samples to the DCU and the DCU's locations to the SCU (docs/distributed.md)
LINK_KINDS = {
    "delay": ("sample", "location"), "delay-sample": ("sample",), "delay-location": ("location",),
    "jitter": ("sample", "location"), "jitter-sample": ("sample",), "jitter-location": ("location",),
}
#: the unit a stall kind pauses
STALL_UNITS = {"stall": "dcu", "stall-scu": "scu"}
MAX_EXTRA_MS = 1000.0  #: the largest delay, jitter or stall accepted (ms)

_FRACTION = ("packet-loss", "duplicate", "reorder", "corrupt")
_AT = ("nan-sample", "kill-dcu", "saturate")
#: each kind's form, as the error messages and ``--help`` give it
FORMS = {
    **{k: f"{k}=F (a fraction 0..1, e.g. {k}=0.1)" for k in _FRACTION},
    "outage": "outage=S@T (no location sent for S > 0 s from T >= 0 s, e.g. outage=0.1@0.5)",
    **{k: f"{k}@T (from T >= 0 s, e.g. {k}@0.5)" for k in _AT},
    **{k: f"{k}=MS@T[:S] (MS > 0 ms extra latency on each datagram sent from T >= 0 s, for S > 0 s or to the end; "
          f"MS <= {MAX_EXTRA_MS:g}; e.g. {k}=20@2:1)" for k in LINK_KINDS if k.startswith("delay")},
    **{k: f"{k}=MS[@T[:S]] (each datagram up to MS > 0 ms later, uniformly at random, seeded; from T >= 0 s, "
          f"for S > 0 s or to the end; MS <= {MAX_EXTRA_MS:g}; e.g. {k}=3)" for k in LINK_KINDS if k.startswith("jitter")},
    **{k: f"{k}=MS@T (the {u.upper()} does not run for MS > 0 ms from its tick at T >= 0 s; MS <= {MAX_EXTRA_MS:g}; "
          f"e.g. {k}=30@4)" for k, u in STALL_UNITS.items()},
}


class FaultLog:
    """Faults of one unit: [{t, source, reason}], also published as telemetry events; and
    alarms (a limit exceeded that does not stop the run, e.g. the end-to-end delay, or an
    injected fault taking effect)."""

    def __init__(self, source: str, publisher=None):
        self.source = source
        self.publisher = publisher
        self.faults: list[dict] = []
        self.alarms: list[dict] = []

    def alarm(self, t: float, reason: str) -> None:
        """Log an alarm at time t (s) and publish it (severity 1)."""
        self._log(self.alarms, "alarm", SEVERITY_ALARM, t, reason)

    def add(self, t: float, reason: str) -> None:
        """Log a fault at time t (s) and publish it (severity 2)."""
        self._log(self.faults, "fault", SEVERITY_FAULT, t, reason)

    def _log(self, entries: list, kind: str, severity: int, t: float, reason: str) -> None:
        entries.append({"t": float(t), "source": self.source, "reason": reason})
        if self.publisher is not None:
            self.publisher.event({"kind": kind, "t": float(t), "reason": f"{self.source}: {reason}"}, severity=severity)


def parse_faults(items: list[str]) -> list[dict]:
    """'KIND[=VALUE][@T_S[:S]]' -> [{kind, value, t}]; ValueError naming the bad item and its form.

    The delay and jitter kinds add ``duration`` (S in s, None: to the end) and ``links`` (the
    links they apply to, :data:`LINK_KINDS`); the stall kinds add ``unit`` (:data:`STALL_UNITS`).
    ``value`` is in the kind's unit: a fraction, seconds (outage) or milliseconds (delay, jitter, stall)."""
    return [_parse_one(it) for it in items]


def _parse_one(it: str) -> dict:
    s = str(it).strip()
    head, at, when = s.partition("@")
    kind, eq, vs = head.partition("=")
    if kind not in FORMS:
        raise ValueError(f"--fault {it}: unknown kind {kind!r} (one of {', '.join(sorted(FORMS))})")

    def bad(detail: str):
        return ValueError(f"--fault {it}: {detail}; the form is {FORMS[kind]}")

    def number(text: str, what: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise bad(f"{what} must be a number") from None
        if not math.isfinite(v):
            raise bad(f"{what} must be finite")
        return v

    ts, colon, ds = when.partition(":") if kind in LINK_KINDS else (when, "", "")
    t = number(ts, "the time after @") if at else None
    if t is not None and not t >= 0:
        raise bad("the time must be >= 0 s")
    duration = number(ds, "the duration after :") if colon else None
    if duration is not None and not duration > 0:
        raise bad("the duration must be > 0 s")
    value = number(vs, "the value after =") if eq else None
    if kind in _FRACTION:
        if value is None or not 0 <= value <= 1:
            raise bad(f"{kind} needs a fraction 0..1")
        if at:
            raise bad(f"{kind} takes no time")
    elif kind == "outage":
        if value is None or not value > 0:
            raise bad("outage needs a duration S > 0 s")
        if t is None:
            raise bad("outage needs a time")
    elif kind in _AT:
        if t is None:
            raise bad(f"{kind} needs a time")
        if eq:
            raise bad(f"{kind} takes no value")
    else:  # delay, jitter, stall: MS
        if value is None or not 0 < value <= MAX_EXTRA_MS:
            raise bad(f"{kind} needs MS > 0 and <= {MAX_EXTRA_MS:g} ms")
        if t is None and not kind.startswith("jitter"):
            raise bad(f"{kind} needs a time")
    f = {"kind": kind, "value": value, "t": t}
    if kind in LINK_KINDS:
        f["duration"] = duration
        f["links"] = list(LINK_KINDS[kind])
    elif kind in STALL_UNITS:
        f["unit"] = STALL_UNITS[kind]
    return f


def fault_arg(f: dict) -> str:
    """The ``--fault`` argument of a parsed fault (:func:`parse_faults` reads it back to ``f``)."""
    text = f["kind"]
    if f.get("value") is not None:
        text += f"={float(f['value'])!r}"
    if f.get("t") is not None:
        text += f"@{float(f['t'])!r}"
        if f.get("duration") is not None:
            text += f":{float(f['duration'])!r}"
    return text


def _links_text(links) -> str:
    return "the sample and location links" if len(links) == 2 else f"the {links[0]} link"


def describe_fault(f: dict) -> str:
    """A parsed fault in words, e.g. 'delay 20 ms on the sample link from 2 s for 1 s' (the
    text of its alarm when it takes effect, after 'injected: ')."""
    k, v, t = f["kind"], f.get("value"), f.get("t")
    if k in LINK_KINDS:
        when = f" from {t or 0.0:g} s" + (f" for {f['duration']:g} s" if f.get("duration") is not None else "")
        what = f"delay {v:g} ms" if k.startswith("delay") else f"jitter up to {v:g} ms"
        return f"{what} on {_links_text(f['links'])}{when}"
    if k in STALL_UNITS:
        return f"stall of the {f['unit'].upper()} for {v:g} ms at {t:g} s"
    if k in _FRACTION:
        verb = {"packet-loss": "lost", "duplicate": "sent twice", "reorder": "held back one datagram",
                "corrupt": "with one byte flipped"}[k]
        return f"{k}: a fraction {v:g} of the locations {verb}"
    if k == "outage":
        return f"outage of the location link for {v:g} s at {t:g} s"
    return {"nan-sample": f"NaN sensor samples from {t:g} s", "saturate": f"saturated sensor samples from {t:g} s",
            "kill-dcu": f"DCU process killed at {t:g} s"}[k]


class SendFaults:
    """Fault injection on one unit's sending side (deterministic: seeded)."""

    def __init__(self, faults: list[dict], seed: int = 12345):

        self.rng = random.Random(seed)
        self.loss = sum(f["value"] for f in faults if f["kind"] == "packet-loss")
        self.dup = sum(f["value"] for f in faults if f["kind"] == "duplicate")
        self.reorder = sum(f["value"] for f in faults if f["kind"] == "reorder")
        self.corrupt = sum(f["value"] for f in faults if f["kind"] == "corrupt")
        self.outages = [(f["t"], f["t"] + f["value"]) for f in faults if f["kind"] == "outage"]
        self.dropped = 0
        self.duplicated = 0
        self.reordered = 0
        self.corrupted = 0
        self._held: bytes | None = None
        self._release: bytes | None = None

    def copies(self, t: float, buf: bytearray, n: int) -> int:
        """How many copies of this datagram to send (0 = drop or hold back); may corrupt buf in place.

        ``reorder``: a datagram held back is sent right after the next one that goes out
        (:meth:`released`), so it arrives after a newer sequence number."""
        for a, b in self.outages:
            if a <= t < b:
                self.dropped += 1
                return 0
        if self.loss and self.rng.random() < self.loss:
            self.dropped += 1
            return 0
        if self._held is not None:
            self._release, self._held = self._held, None
        elif self.reorder and self.rng.random() < self.reorder:
            self._held = bytes(buf[:n])
            self.reordered += 1
            return 0
        if self.corrupt and self.rng.random() < self.corrupt:
            buf[n // 2] ^= 0xFF
            self.corrupted += 1
        if self.dup and self.rng.random() < self.dup:
            self.duplicated += 1
            return 2
        return 1

    def released(self) -> bytes | None:
        """The held-back datagram to send now, after the one just sent (reorder), or None."""
        out, self._release = self._release, None
        return out

    def stats(self) -> dict:
        """The counts of datagrams dropped, duplicated, reordered and corrupted."""
        return {"dropped": self.dropped, "duplicated": self.duplicated, "reordered": self.reordered, "corrupted": self.corrupted}


class DelayLine:
    """The extra latency of one link (``delay``, ``jitter``): datagrams held back in a bounded
    pool of buffers and sent when due, by the sending unit's own tick (no thread, no sleep).

    A datagram handed over at sim time ``t`` (s) and clock ``now`` (ns) is due at
    ``max(now + delay, tail) + jitter``: ``delay`` is the sum of the delay windows
    ``[T, T + S)`` that hold ``t``, ``tail`` the due time of the datagram held before it for a
    delay (a queue: a delay keeps the order, also when it ends), ``jitter`` a uniform draw in
    [0, MS) of the jitter windows holding ``t`` (seeded :class:`random.Random`; jitter may
    reorder, as a network does). :meth:`release` sends what is due, never earlier: called each
    tick, a datagram goes out up to one period after its due time. The datagrams keep their
    stamps (``t_send_ns``): to the receiver they are older, as through a slow network.

    The pool holds ``2 x (largest extra latency / period) + 16`` datagrams; one more is dropped
    and counted (``overflow``). Windows start with an alarm in ``log`` ("injected: delay 20 ms
    on the sample link from 2 s for 1 s"). ``sock.sendto`` errors are ignored, as the units do.
    """

    def __init__(self, link: str, faults: list[dict], size: int, period_ns: int, sock, seed: int = 12345,
                 log: FaultLog | None = None, clock=time.monotonic_ns):
        mine = [f for f in faults if f["kind"] in LINK_KINDS and link in f["links"]]
        self.link = link
        self.sock = sock
        self.size = int(size)
        self.clock = clock
        self.log = log
        self.rng = random.Random(seed)

        def window(f):  # [T, T + S) in s, less 1 ns: a tick's time k * dt may fall just short of T
            t0 = float(f["t"] or 0.0) - 1e-9
            return t0, (t0 + f["duration"]) if f.get("duration") is not None else math.inf, int(round(f["value"] * 1e6))

        self.delays = [window(f) for f in mine if f["kind"].startswith("delay")]
        self.jitters = [window(f) for f in mine if f["kind"].startswith("jitter")]
        self.active = bool(mine)
        self._announce = sorted(((float(f["t"] or 0.0) - 1e-9, "injected: " + describe_fault(dict(f, links=[link]))) for f in mine),
                                key=lambda a: a[0])
        self._ai = 0
        extra = sum(w[2] for w in self.delays) + sum(w[2] for w in self.jitters)
        self.capacity = 2 * int(math.ceil(extra / max(int(period_ns), 1))) + 16 if mine else 0
        self._slots = [bytearray(self.size) for _ in range(self.capacity)]
        self._lens = [0] * self.capacity
        self._free = list(range(self.capacity - 1, -1, -1))
        self._heap: list[tuple] = []  # (due_ns, order, slot, t_hold_ns, addr)
        self._order = 0
        self.tail_ns = 0
        self.delayed = 0
        self.released_n = 0
        self.flushed = 0
        self.overflow = 0
        self.held_max = 0
        self.extra_max_ns = 0
        self.extra_sum_ns = 0

    def send(self, buf, addr, t: float, now: int) -> None:
        """Hand one datagram (``buf``, at most ``size`` bytes) for ``addr`` over at sim time ``t``
        (s), clock ``now`` (ns): sent at once, or held (copied) until it is due."""
        if not self.active:
            self._sendto(buf, addr)
            return
        if self._ai < len(self._announce) and t >= self._announce[self._ai][0]:
            while self._ai < len(self._announce) and t >= self._announce[self._ai][0]:
                if self.log is not None:
                    self.log.alarm(t, self._announce[self._ai][1])
                self._ai += 1
        d = 0
        for a, b, ns in self.delays:
            if a <= t < b:
                d += ns
        base = now + d
        if base < self.tail_ns:
            base = self.tail_ns  # behind a datagram held for a delay: the queue keeps the order
        due = base
        for a, b, ns in self.jitters:
            if a <= t < b:
                due += int(self.rng.random() * ns)
        if due <= now:
            self._sendto(buf, addr)
            return
        if not self._free:
            self.overflow += 1
            return
        if base > now:
            self.tail_ns = base
        i = self._free.pop()
        n = len(buf)
        self._slots[i][:n] = buf
        self._lens[i] = n
        heapq.heappush(self._heap, (due, self._order, i, now, addr))
        self._order += 1
        self.delayed += 1
        if len(self._heap) > self.held_max:
            self.held_max = len(self._heap)

    def release(self, now: int) -> int:
        """Send every held datagram due by ``now`` (ns), earliest first; returns how many."""
        h = self._heap
        n = 0
        while h and h[0][0] <= now:
            self._out(heapq.heappop(h), now)
            n += 1
        return n

    def flush(self, now: int | None = None) -> int:
        """Send every held datagram at once, earliest due first (the end of a run); returns how many."""
        now = self.clock() if now is None else now
        n = 0
        while self._heap:
            self._out(heapq.heappop(self._heap), now)
            n += 1
        self.flushed += n
        return n

    def held(self) -> int:
        """How many datagrams are held now."""
        return len(self._heap)

    def _out(self, item, now: int) -> None:
        _, _, i, t_hold, addr = item
        n = self._lens[i]
        self._sendto(self._slots[i] if n == self.size else memoryview(self._slots[i])[:n], addr)
        self._free.append(i)
        self.released_n += 1
        extra = now - t_hold
        self.extra_sum_ns += extra
        if extra > self.extra_max_ns:
            self.extra_max_ns = extra

    def _sendto(self, buf, addr) -> None:
        try:
            self.sock.sendto(buf, addr)
        except OSError:
            pass

    def stats(self) -> dict:
        """Datagrams held back (``delayed``), sent when due, sent at once at the end (``flushed``),
        dropped for a full pool (``overflow``), the most held at once, and the extra latency
        applied (ms: largest and mean, over the datagrams sent)."""
        return {"delayed": self.delayed, "delay_released": self.released_n, "delay_flushed": self.flushed,
                "delay_overflow": self.overflow, "delay_held_max": self.held_max, "delay_pool": self.capacity,
                "delay_max_ms": self.extra_max_ns * 1e-6,
                "delay_mean_ms": self.extra_sum_ns * 1e-6 / self.released_n if self.released_n else 0.0}


class Stalls:
    """The injected stalls of one unit (``stall=MS@T``: the DCU, ``stall-scu``: the SCU): at its
    first tick at or after T the unit's process blocks for MS (``sleep``, a real pause of its
    loop thread), so the other units' watchdogs and its own executive (overruns, skipped ticks)
    see a host stall. Each is logged as an alarm when it begins; :attr:`applied` lists them
    (tick time, MS, the pause measured)."""

    def __init__(self, faults: list[dict], unit: str, dt: float, log: FaultLog | None = None,
                 sleep=time.sleep, clock=time.monotonic_ns):
        mine = sorted((f for f in faults if f["kind"] in STALL_UNITS and f["unit"] == unit), key=lambda f: f["t"])
        self._pending = [(int(math.ceil(f["t"] / dt - 1e-9)), float(f["value"]), describe_fault(f)) for f in mine]
        self.dt = dt
        self.log = log
        self.sleep = sleep
        self.clock = clock
        self.applied: list[dict] = []
        self.next_k = self._pending[0][0] if self._pending else math.inf

    def check(self, k: int) -> None:
        """Call at the start of tick k's step: blocks for the stalls due by tick k."""
        if k < self.next_k:
            return
        while self._pending and k >= self._pending[0][0]:
            _, ms, text = self._pending.pop(0)
            t = k * self.dt
            if self.log is not None:
                self.log.alarm(t, "injected: " + text)
            c0 = self.clock()
            self.sleep(ms * 1e-3)
            self.applied.append({"t_s": t, "ms": ms, "paused_ms": (self.clock() - c0) * 1e-6})
        self.next_k = self._pending[0][0] if self._pending else math.inf
