"""The telemetry stream: a publisher in each unit, any number of read-only subscribers.

UDP on loopback by default. A subscriber sends a SUBSCRIBE datagram (docs/protocols/links.md)
to the publisher's port at least once a second; the publisher keeps a bounded table of
subscribers whose lease (3 s) has not expired and sends every frame to each with a
non-blocking ``sendto``: a slow, closed or killed subscriber can lose frames but can never
delay the publishing loop. The publisher repeats its schema every second and on each new
subscription, so a late subscriber learns the column names.

Nothing flows from subscribers into the loop except the lease requests, which the publisher
reads without blocking, a bounded number per poll, and polls for at most every 10 ms of its
clock (a 1 kHz unit does not pay a receive call on every tick; a new subscriber gets its
first frame at most 10 ms later).
"""

from __future__ import annotations

import socket
import time

from sdhs.net import packets
from sdhs.net.sequence import SequenceTracker

LEASE_NS = 3_000_000_000
SCHEMA_EVERY_NS = 1_000_000_000
MAX_SUBSCRIBERS = 16
MAX_LEASES_PER_POLL = 8
LEASE_POLL_NS = 10_000_000  #: the publisher reads lease requests at most this often


class Publisher:
    """Publishes rows of a fixed schema (``columns``) from one source; never blocks."""

    def __init__(
        self,
        columns: list[str],
        source: int = 0,
        host: str = "127.0.0.1",
        port: int = 0,
        meta: dict | None = None,
        clock=time.monotonic_ns,
    ):
        self.columns = list(columns)
        self.source = source
        self.meta = dict(meta or {})
        self.schema_id = packets.schema_id_of(self.columns)
        self.packer = packets.FramePacker(self.schema_id, source, len(self.columns))
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.subscribers: dict[tuple, int] = {}  # addr -> lease expiry (ns)
        self.seq = 0
        self.event_seq = 0
        self.sent = 0
        self.dropped = 0
        self._next_schema_ns = 0
        self._next_poll_ns = 0
        self._rx = bytearray(64)

    def _poll_leases(self, now: int) -> None:
        for _ in range(MAX_LEASES_PER_POLL):
            try:
                n, addr = self.sock.recvfrom_into(self._rx)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if packets.is_subscribe(memoryview(self._rx)[:n]):
                new = addr not in self.subscribers
                if new and len(self.subscribers) >= MAX_SUBSCRIBERS:
                    continue
                self.subscribers[addr] = now + LEASE_NS
                if new:
                    self._send_to(addr, self._schema_packet(now))
        if self.subscribers:
            for addr in [a for a, exp in self.subscribers.items() if exp < now]:
                del self.subscribers[addr]

    def _schema_packet(self, now: int) -> bytes:
        return packets.pack_schema(0, now, self.schema_id, self.source, self.columns, self.meta)

    def _send_to(self, addr, data) -> None:
        try:
            self.sock.sendto(data, addr)
            self.sent += 1
        except (BlockingIOError, InterruptedError, ConnectionRefusedError, OSError):
            self.dropped += 1

    def publish(self, values, t_origin_ns: int = 0) -> None:
        """Send one row (len(columns) floats) to every subscriber."""
        now = self.clock()
        if now >= self._next_poll_ns:
            self._next_poll_ns = now + LEASE_POLL_NS
            self._poll_leases(now)
        self.seq += 1
        if not self.subscribers:
            return
        if now >= self._next_schema_ns:
            self._next_schema_ns = now + SCHEMA_EVERY_NS
            schema = self._schema_packet(now)
            for addr in self.subscribers:
                self._send_to(addr, schema)
        data = self.packer.pack(self.seq, now, t_origin_ns, values)
        for addr in self.subscribers:
            self._send_to(addr, data)

    def event(self, payload: dict, severity: int = 0) -> None:
        """Publish an event (fault, phase change); payload is a small JSON object."""
        now = self.clock()
        self._poll_leases(now)
        self.event_seq += 1
        data = packets.pack_event(self.event_seq, now, self.source, severity, payload)
        for addr in self.subscribers:
            self._send_to(addr, data)

    def close(self) -> None:
        self.sock.close()


class Subscriber:
    """Receives frames, schemas and events from one or more publishers (bounded waits)."""

    def __init__(self, publishers: list[tuple[str, int]], host: str = "127.0.0.1", port: int = 0, clock=time.monotonic_ns):
        self.publishers = list(publishers)
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind((host, port))
        self.schemas: dict[tuple[int, int], list[str]] = {}  # (source, schema_id) -> columns
        self.meta: dict[int, dict] = {}
        self.trackers: dict = {}  # source -> SequenceTracker
        self.rejected = 0
        self._buf = bytearray(65536)
        self._lease_seq = 0
        self._next_lease_ns = 0
        self._sub = bytearray(packets.SUBSCRIBE.size)

    def renew(self, now: int | None = None) -> None:
        """Send a subscribe datagram (``SU01``) to every publisher if a second has passed since
        the last (``now``: clock time in ns, default the clock's); send errors are ignored."""
        now = self.clock() if now is None else now
        if now < self._next_lease_ns:
            return
        self._next_lease_ns = now + 1_000_000_000
        self._lease_seq += 1
        packets.pack_subscribe(self._sub, self._lease_seq, now)
        for addr in self.publishers:
            try:
                self.sock.sendto(self._sub, addr)
            except OSError:
                pass

    def receive(self, timeout_s: float = 0.1, max_packets: int = 10000):
        """Yield ("frame", source, columns, Frame) / ("event", source, severity, payload) items
        arriving within timeout_s (at most max_packets)."""
        deadline = self.clock() + int(timeout_s * 1e9)
        count = 0
        while count < max_packets:
            self.renew()
            left = (deadline - self.clock()) / 1e9
            if left <= 0:
                break
            self.sock.settimeout(min(left, 0.5))
            try:
                n = self.sock.recv_into(self._buf)
            except socket.timeout:
                continue
            except OSError:
                break
            count += 1
            data = memoryview(self._buf)[:n]
            m = packets.magic_of(data)
            try:
                if m == packets.MAGIC_FRAME:
                    f = packets.unpack_frame(data)
                    tr = self.trackers.setdefault(f.source, SequenceTracker())
                    if not tr.accept(f.seq):
                        continue
                    cols = self.schemas.get((f.source, f.schema_id))
                    yield ("frame", f.source, cols, f)
                elif m == packets.MAGIC_SCHEMA:
                    sid, src, cols, meta = packets.unpack_schema(data)
                    self.schemas[(src, sid)] = cols
                    self.meta[src] = meta
                elif m == packets.MAGIC_EVENT:
                    _, t_ns, src, sev, payload = packets.unpack_event(data)
                    yield ("event", src, sev, payload)
                else:
                    self.rejected += 1
            except packets.PacketError:
                self.rejected += 1

    def close(self) -> None:
        self.sock.close()
