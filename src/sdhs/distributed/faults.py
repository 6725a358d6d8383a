"""Faults of the distributed HIL: the fault log of a unit and the injected faults (``--fault``).

:class:`FaultLog`: every fault with time, source and reason, for summary.json and the telemetry
events (severity 2); alarms likewise (severity 1). :func:`parse_faults` reads ``--fault``
arguments; :class:`SendFaults` applies the link faults to a unit's sending.
"""

from __future__ import annotations

import random

SEVERITY_FAULT = 2
SEVERITY_ALARM = 1


class FaultLog:
    """Faults of one unit: [{t, source, reason}], also published as telemetry events; and
    alarms (a limit exceeded that does not stop the run, e.g. the end-to-end delay)."""

    def __init__(self, source: str, publisher=None):
        self.source = source
        self.publisher = publisher
        self.faults: list[dict] = []
        self.alarms: list[dict] = []

    def alarm(self, t: float, reason: str) -> None:
        self._log(self.alarms, "alarm", SEVERITY_ALARM, t, reason)

    def add(self, t: float, reason: str) -> None:
        self._log(self.faults, "fault", SEVERITY_FAULT, t, reason)

    def _log(self, entries: list, kind: str, severity: int, t: float, reason: str) -> None:
        entries.append({"t": float(t), "source": self.source, "reason": reason})
        if self.publisher is not None:
            self.publisher.event({"kind": kind, "t": float(t), "reason": f"{self.source}: {reason}"}, severity=severity)


def parse_faults(items: list[str]) -> list[dict]:
    """'KIND[=VALUE][@T_S]' -> [{kind, value, t}]; ValueError naming the bad item."""
    kinds = {"packet-loss", "outage", "nan-sample", "kill-dcu", "duplicate", "reorder", "corrupt", "saturate"}
    out = []
    for it in items:
        s = it.strip()
        t = None
        if "@" in s:
            s, ts = s.split("@", 1)
            try:
                t = float(ts)
            except ValueError:
                raise ValueError(f"--fault {it}: time after @ must be a number of seconds") from None
            if not t >= 0:
                raise ValueError(f"--fault {it}: time must be >= 0")
        value = None
        if "=" in s:
            s, vs = s.split("=", 1)
            try:
                value = float(vs)
            except ValueError:
                raise ValueError(f"--fault {it}: value must be a number") from None
        if s not in kinds:
            raise ValueError(f"--fault {it}: unknown kind {s!r} (one of {', '.join(sorted(kinds))})")
        if s in ("packet-loss", "duplicate", "reorder", "corrupt") and (value is None or not 0 <= value <= 1):
            raise ValueError(f"--fault {it}: {s} needs a fraction 0..1 (e.g. {s}=0.1)")
        if s == "outage" and (value is None or not value > 0 or t is None):
            raise ValueError(f"--fault {it}: outage needs SECONDS@T (e.g. outage=0.1@0.5)")
        if s in ("nan-sample", "kill-dcu", "saturate") and t is None:
            raise ValueError(f"--fault {it}: {s} needs a time (e.g. {s}@0.5)")
        out.append({"kind": s, "value": value, "t": t})
    return out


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
        return {"dropped": self.dropped, "duplicated": self.duplicated, "reordered": self.reordered, "corrupted": self.corrupted}
