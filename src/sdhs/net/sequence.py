"""Per-link bookkeeping of sequence numbers: received, lost, duplicated, late, rejected."""

from __future__ import annotations

UINT32_MOD = 1 << 32


class SequenceTracker:
    """Classify each arriving sequence number (uint32, wrapping) of one link.

    ``accept(seq)`` returns True for a datagram to be used (newer than the last accepted one)
    and False for a duplicate or an out-of-order (late) one, which the caller drops. Gaps count
    as lost. ``rejected(reason)`` counts datagrams dropped before their sequence number was read
    (bad length, magic, checksum, value), and ``stale()`` those dropped for their age.

    ``restart_seq``: a sender that restarts its numbering at this value (an ATI Net F/T box
    begins each stream at 1): an out-of-turn datagram with it is a restart, counted in
    ``restarts`` and accepted as the new reference, instead of a gap or a late one.
    ``reset()`` forgets the reference (the next datagram sets it).
    """

    __slots__ = ("received", "accepted", "lost", "duplicated", "late", "stale_count", "rejected_by", "rejected_total",
                 "restarts", "restart_seq", "_last")

    def __init__(self, restart_seq: int | None = None):
        self.received = 0
        self.accepted = 0
        self.lost = 0
        self.duplicated = 0
        self.late = 0
        self.stale_count = 0
        self.rejected_by: dict[str, int] = {}
        self.rejected_total = 0
        self.restarts = 0
        self.restart_seq = restart_seq
        self._last: int | None = None

    def reset(self) -> None:
        self._last = None

    def accept(self, seq: int) -> bool:
        """Count ``seq`` (uint32); True if the datagram is to be used: the first one, a newer one
        (a gap of d adds d - 1 to ``lost``) or a restart at ``restart_seq``; False for a
        duplicate or a late one (more than 2^31 behind, mod 2^32)."""
        self.received += 1
        if self._last is None:
            self._last = seq
            self.accepted += 1
            return True
        d = (seq - self._last) % UINT32_MOD
        if d == 0:
            self.duplicated += 1
            return False
        if d != 1 and seq == self.restart_seq:
            self.restarts += 1
            self._last = seq
            self.accepted += 1
            return True
        if d >= (1 << 31):
            self.late += 1
            return False
        self.lost += d - 1
        self._last = seq
        self.accepted += 1
        return True

    def rejected(self, reason: str) -> None:
        """Count a datagram dropped before its sequence number was read, under ``reason``
        (a PacketError / RdtDecodeError reason such as "length", "magic", "crc", "value")."""
        self.received += 1
        self.rejected_by[reason] = self.rejected_by.get(reason, 0) + 1
        self.rejected_total += 1

    def stale(self) -> None:
        self.stale_count += 1

    @property
    def last(self) -> int | None:
        return self._last

    def as_dict(self) -> dict:
        return {
            "received": self.received,
            "accepted": self.accepted,
            "lost": self.lost,
            "duplicated": self.duplicated,
            "late": self.late,
            "stale": self.stale_count,
            "rejected": dict(self.rejected_by),
        }


#: the timing columns each realtime unit adds to its rows (sdhs.distributed.health)
TIMING_COLUMNS = ["wake_latency_ns", "compute_ns", "cpu_ns", "overruns", "ticks_skipped"]
#: a link's counters as the units publish them, ``link_<name>_<counter>`` (SequenceTracker's)
LINK_COUNTERS = ("received", "accepted", "lost", "duplicated", "late", "stale", "rejected")


def health_columns(link_names) -> list[str]:
    """The health columns of a unit that receives the links ``link_names``: its timing, then
    each link's counters."""
    return TIMING_COLUMNS + [f"link_{n}_{c}" for n in link_names for c in LINK_COUNTERS]
