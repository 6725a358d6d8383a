"""sdhs's Net F/T RDT client (used by the DCU): calibration, start/stop/bias, samples, sequence checks.

Spec: docs/protocols/rdt.md. Every wait has a timeout; every loop is bounded.

    with RdtClient("127.0.0.1", rdt_port, http_port) as c:
        c.fetch_calibration()             # counts per unit and units from /netftapi2.xml
        c.start()                         # 0x0002, infinite
        s = c.receive(timeout_s=0.1)      # RdtSample or None on timeout
        c.stop()
        c.stats()                         # received, lost, duplicated, out_of_order, malformed, ...

For a fixed-step loop, :meth:`RdtClient.receive_into` writes the newest wrench (SI) into a
caller-owned float64 array and returns its rdt_sequence (-1 on timeout), creating no
per-sample objects beyond the decoder's transient tuple.
"""

from __future__ import annotations

import collections
import socket
import time
import urllib.error
import urllib.request
from dataclasses import dataclass

from sdhs.net.rdt import (
    CONFIG_PATH,
    HTTP_PORT,
    RDT_PORT,
    RECORD,
    RECORD_SIZE,
    Calibration,
    Command,
    counts_to_wrench,
    encode_request,
    parse_config_xml,
)
from sdhs.net.sequence import SequenceTracker

MAX_CONFIG_BYTES = 65_536
MAX_DRAIN = 4096  #: datagrams discarded at most when a stream (re)starts
RX_BUFFER_BYTES = 1 << 20


@dataclass(frozen=True)
class RdtSample:
    """One accepted record. ``wrench`` = (Fx, Fy, Fz, Tx, Ty, Tz) in N and N m (None without
    a calibration); ``received_ns`` = time.monotonic_ns() at reception."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]
    wrench: tuple[float, float, float, float, float, float] | None
    received_ns: int


class RdtClient:
    """Client of one Net F/T box (real or :class:`sdhs.net.rdt_server.RdtServer`).

    ``calibration``: if None, :meth:`fetch_calibration` must be called before samples carry
    SI wrenches (counts are always there). ``timeout_s`` is the default receive timeout.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        rdt_port: int = RDT_PORT,
        http_port: int | None = HTTP_PORT,
        *,
        calibration: Calibration | None = None,
        timeout_s: float = 0.5,
        http_timeout_s: float = 1.0,
        max_pending: int = 4096,
    ):
        if timeout_s <= 0 or http_timeout_s <= 0:
            raise ValueError("rdt_client.timeout_s: must be > 0")
        self.host = host
        self.rdt_port = int(rdt_port)
        self.http_port = http_port
        self.calibration = calibration
        self.timeout_s = float(timeout_s)
        self.http_timeout_s = float(http_timeout_s)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RX_BUFFER_BYTES)
        except OSError:
            pass
        self._sock.connect((host, self.rdt_port))  # the kernel then drops datagrams from others
        self._rx = bytearray(RECORD_SIZE * 64)
        self._pending: collections.deque = collections.deque(maxlen=int(max_pending))
        self._seq = SequenceTracker(restart_seq=1)  # a box begins each stream at rdt_sequence 1
        self._counters = {"datagrams": 0, "malformed": 0, "timeouts": 0, "refused": 0, "pending_dropped": 0}

    # ---- configuration ----------------------------------------------------------------------

    def fetch_calibration(self) -> Calibration:
        """GET /netftapi2.xml (timeout ``http_timeout_s``); store and return the calibration.

        Raises ConnectionError if the page cannot be fetched, ValueError if it is malformed.
        """
        if self.http_port is None:
            raise ValueError("rdt_client.http_port: none given, cannot fetch the calibration")
        url = f"http://{self.host}:{int(self.http_port)}{CONFIG_PATH}"
        try:
            with urllib.request.urlopen(url, timeout=self.http_timeout_s) as resp:
                body = resp.read(MAX_CONFIG_BYTES + 1)
        except (urllib.error.URLError, OSError) as e:
            raise ConnectionError(f"rdt_client: cannot fetch {url}: {e}") from None
        if len(body) > MAX_CONFIG_BYTES:
            raise ValueError(f"rdt.config: page larger than {MAX_CONFIG_BYTES} bytes")
        self.calibration = parse_config_xml(body)
        return self.calibration

    # ---- commands -----------------------------------------------------------------------------

    def _send(self, command: int, count: int = 0) -> None:
        try:
            self._sock.send(encode_request(command, count))
        except ConnectionRefusedError:
            self._counters["refused"] += 1

    def start(self, sample_count: int = 0, *, buffered: bool = False) -> None:
        """Start streaming (0x0002, or 0x0003 if ``buffered``); ``sample_count`` 0 = infinite.

        Stale datagrams of an earlier stream are discarded first and the sequence tracking
        restarts (the first record of the new stream sets the reference).
        """
        self._discard_pending_datagrams()
        self._seq.reset()
        self._send(Command.START_BUFFERED if buffered else Command.START_REALTIME, sample_count)

    def stop(self) -> None:
        self._send(Command.STOP)

    def bias(self) -> None:
        """Set the box's software bias to the current reading (0x0042)."""
        self._send(Command.SET_SOFTWARE_BIAS)

    def reset_threshold_latch(self) -> None:
        self._send(Command.RESET_THRESHOLD_LATCH)

    def _discard_pending_datagrams(self) -> int:
        self._pending.clear()
        n = 0
        self._sock.setblocking(False)
        try:
            for _ in range(MAX_DRAIN):
                try:
                    self._sock.recv_into(self._rx)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionRefusedError:
                    self._counters["refused"] += 1
                    continue
                n += 1
        finally:
            self._sock.setblocking(True)
        return n

    # ---- receiving ----------------------------------------------------------------------------

    def _recv_datagram(self, deadline_ns: int) -> int:
        """Receive one datagram into the buffer before the deadline; its length or -1 on timeout."""
        sock = self._sock
        while True:
            remaining = deadline_ns - time.monotonic_ns()
            if remaining <= 0:
                return -1
            sock.settimeout(remaining * 1e-9)
            try:
                return sock.recv_into(self._rx)
            except socket.timeout:
                return -1
            except ConnectionRefusedError:  # ICMP from an earlier send: box not there (yet)
                self._counters["refused"] += 1

    def _decode_into_pending(self, n: int, now_ns: int) -> None:
        c = self._counters
        c["datagrams"] += 1
        k, rem = divmod(n, RECORD_SIZE)
        if k == 0 or rem or n >= len(self._rx):
            c["malformed"] += 1
            return
        cal = self.calibration
        for i in range(k):
            v = RECORD.unpack_from(self._rx, i * RECORD_SIZE)
            if not self._seq.accept(v[0]):
                continue
            counts = v[3:9]
            if len(self._pending) == self._pending.maxlen:
                c["pending_dropped"] += 1
            self._pending.append(
                RdtSample(v[0], v[1], v[2], counts, counts_to_wrench(counts, cal) if cal else None, now_ns)
            )

    def receive(self, timeout_s: float | None = None) -> RdtSample | None:
        """The next accepted sample, or None after ``timeout_s`` (default: the client's)."""
        if self._pending:
            return self._pending.popleft()
        deadline = time.monotonic_ns() + int((self.timeout_s if timeout_s is None else timeout_s) * 1e9)
        while True:
            n = self._recv_datagram(deadline)
            if n < 0:
                self._counters["timeouts"] += 1
                return None
            self._decode_into_pending(n, time.monotonic_ns())
            if self._pending:
                return self._pending.popleft()

    def read(self, n: int, timeout_s: float | None = None) -> list[RdtSample]:
        """Up to ``n`` samples; stops early at the first receive timeout."""
        out = []
        for _ in range(int(n)):
            s = self.receive(timeout_s)
            if s is None:
                break
            out.append(s)
        return out

    def receive_into(self, out_wrench, timeout_s: float | None = None) -> int:
        """Wait for data, drain what is queued, write the newest wrench (N, N m) into
        ``out_wrench[0:6]``; return its rdt_sequence, or -1 if nothing new arrived before the
        timeout (also when every record was a duplicate or out of order; ``out_wrench`` is
        then untouched).

        Every record is still checked for sequence gaps. Needs a calibration.
        """
        cal = self.calibration
        if cal is None:
            raise ValueError("rdt_client.calibration: none; call fetch_calibration() or pass one")
        c = self._counters
        sock = self._sock
        rx = self._rx
        deadline = time.monotonic_ns() + int((self.timeout_s if timeout_s is None else timeout_s) * 1e9)
        self._pending.clear()
        newest = -1
        n = self._recv_datagram(deadline)
        if n < 0:
            c["timeouts"] += 1
            return -1
        fs, ts = cal.counts_per_newton, cal.counts_per_newton_metre
        sock.setblocking(False)
        try:
            for _ in range(MAX_DRAIN):
                c["datagrams"] += 1
                k, rem = divmod(n, RECORD_SIZE)
                if k == 0 or rem or n >= len(rx):
                    c["malformed"] += 1
                else:
                    for i in range(k):
                        v = RECORD.unpack_from(rx, i * RECORD_SIZE)
                        if self._seq.accept(v[0]):
                            newest = v[0]
                            out_wrench[0] = v[3] / fs
                            out_wrench[1] = v[4] / fs
                            out_wrench[2] = v[5] / fs
                            out_wrench[3] = v[6] / ts
                            out_wrench[4] = v[7] / ts
                            out_wrench[5] = v[8] / ts
                try:
                    n = sock.recv_into(rx)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionRefusedError:
                    c["refused"] += 1
                    break
        finally:
            sock.setblocking(True)
        return newest

    # ---- bookkeeping --------------------------------------------------------------------------

    def stats(self) -> dict:
        """Counters as a plain dict: datagrams, malformed, timeouts, refused, pending_dropped,
        and from the sequence check received, lost, duplicated, out_of_order, restarts and
        last_rdt_sequence (None before the first record)."""
        tr = self._seq
        out = dict(self._counters)
        out.update(received=tr.accepted, lost=tr.lost, duplicated=tr.duplicated, out_of_order=tr.late, restarts=tr.restarts,
                   last_rdt_sequence=tr.last)
        return out

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "RdtClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
