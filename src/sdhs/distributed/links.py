"""The distributed units' links: reception with rejection counts and watchdogs.

:class:`LinkReceiver` reads one UDP link without blocking (or, in lockstep, waits with a timeout
for the datagram of one tick): it decodes, drops and counts bad datagrams (length, magic,
checksum, value), duplicates, out-of-order (late) and stale ones
(:class:`sdhs.net.sequence.SequenceTracker`), and counts consecutive periods without a valid
datagram (the watchdog, default 20 periods). :class:`ArrayDecoder` is its compiled decoder for
the units' datagrams (sdhs.net.wire), its messages (:class:`ArrayMessage`) updated in place.
"""

from __future__ import annotations

import array
import socket
import time
from fcntl import ioctl
from termios import FIONREAD

import numpy as np

from sdhs.net import packets
from sdhs.net.sequence import SequenceTracker
from sdhs.net.wire import NHDR, REASONS

WATCHDOG_PERIODS = 20  #: consecutive missing periods that trip a link's watchdog
LOCKSTEP_TIMEOUT_S = 5.0  #: a lockstep unit gives up after waiting this long for one tick's input


class ArrayMessage:
    """The newest accepted datagram of a link read by an :class:`ArrayDecoder`: one object per
    link, updated in place. ``values`` is a float64 array copied into on each acceptance, so
    views of it (``q``, ``legs``, ... in the subclasses) stay valid and always hold the newest
    values; a consumer tells a new datagram by its ``seq``."""

    __slots__ = ("seq", "t_send_ns", "t_origin_ns", "values")
    nvals = 0

    def __init__(self):
        self.seq = self.t_send_ns = self.t_origin_ns = 0
        self.values = np.zeros(self.nvals)

    def load(self, hdr: list) -> None:
        self.seq, self.t_send_ns, self.t_origin_ns = hdr[0], hdr[1], hdr[2]


class LocationMessage(ArrayMessage):
    """A location (sdhs.net.wire.decode_location): ``q`` and ``qdot`` are views of ``values``."""

    __slots__ = ("dcu_state", "flags", "q", "qdot")
    nvals = 12

    def __init__(self):
        super().__init__()
        self.dcu_state = self.flags = 0
        self.q, self.qdot = self.values[0:6], self.values[6:12]

    def load(self, hdr: list) -> None:
        self.seq, self.t_send_ns, self.t_origin_ns, self.dcu_state, self.flags, _ = hdr


class CommandMessage(ArrayMessage):
    """A command (sdhs.net.wire.decode_command): ``legs`` and ``rates`` are views of ``values``."""

    __slots__ = ("mode", "flags", "legs", "rates")
    nvals = 12

    def __init__(self):
        super().__init__()
        self.mode = self.flags = 0
        self.legs, self.rates = self.values[0:6], self.values[6:12]

    def load(self, hdr: list) -> None:
        self.seq, self.t_send_ns, self.t_origin_ns, self.mode, self.flags, _ = hdr

    def copy_from(self, m: "CommandMessage") -> "CommandMessage":
        """Copy the header and the values of ``m`` into this message (its views stay valid); returns self."""
        self.seq, self.t_send_ns, self.t_origin_ns, self.mode, self.flags = m.seq, m.t_send_ns, m.t_origin_ns, m.mode, m.flags
        self.values[:] = m.values
        return self


class StatusMessage(ArrayMessage):
    """A platform status (sdhs.net.wire.decode_status): ``legs`` and ``rates`` are views of ``values``."""

    __slots__ = ("echo_seq", "state", "fault_bits", "legs", "rates")
    nvals = 12

    def __init__(self):
        super().__init__()
        self.echo_seq = self.state = self.fault_bits = 0
        self.legs, self.rates = self.values[0:6], self.values[6:12]

    def load(self, hdr: list) -> None:
        self.seq, self.t_send_ns, self.t_origin_ns, self.echo_seq, self.state, self.fault_bits = hdr


def sample_message(nvals: int):
    """The message class of a telemetry frame of ``nvals`` values (sdhs.net.wire.decode_frame)."""
    return type("FrameMessage", (ArrayMessage,), {"__slots__": (), "nvals": int(nvals)})


class ArrayDecoder:
    """A compiled decoder for :class:`LinkReceiver`: ``kernel(buf, n, *args, hdr, scratch)``
    returns an index of :data:`sdhs.net.wire.REASONS` (0: valid) and writes the header and the
    values (sdhs.net.wire); on acceptance the receiver copies them into ``message``
    (an :class:`ArrayMessage` subclass), which its poll returns."""

    def __init__(self, kernel, message_class, args: tuple = ()):
        self.kernel = kernel
        self.args = tuple(args)
        self.message = message_class()
        self.hdr = np.zeros(NHDR, dtype=np.int64)
        self.scratch = np.zeros(self.message.values.size)
        self.reasons = REASONS
        kernel(np.zeros(1, dtype=np.uint8), 0, *self.args, self.hdr, self.scratch)  # load it now, not at the first datagram

    def accept(self, hdr: list) -> ArrayMessage:
        """The message, loaded with the decoded header (``hdr``: ``self.hdr`` as a list) and values."""
        m = self.message
        m.load(hdr)
        m.values[:] = self.scratch
        return m


class LinkReceiver:
    """One link's receiving side: decode, reject and count, keep the newest valid datagram.

    ``decode`` is either ``decode(data) -> message``, raising
    :class:`sdhs.net.packets.PacketError` (messages have ``seq`` and ``t_send_ns``), or an
    :class:`ArrayDecoder` (compiled, for the units' ticks: one message object updated in place).
    ``stale_ns``: datagrams older than this are dropped (None: no age check, as in lockstep).
    """

    def __init__(self, name: str, sock: socket.socket, decode, stale_ns: int | None = None,
                 watchdog_periods: int = WATCHDOG_PERIODS, clock=time.monotonic_ns):
        self.name = name
        self.sock = sock
        self.decode = decode
        self.stale_ns = stale_ns
        self.watchdog_periods = int(watchdog_periods)
        self.clock = clock
        self.tracker = SequenceTracker()
        self.missing = 0  #: consecutive periods without a valid datagram
        self.max_missing = 0
        self.tripped = False
        self.latest = None
        self._buf = bytearray(4096)
        self._view = memoryview(self._buf)  # datagrams are decoded from this buffer, not copied
        self._u8 = np.frombuffer(self._buf, dtype=np.uint8)
        self._array = decode if isinstance(decode, ArrayDecoder) else None
        self._fd = sock.fileno()
        self._nread = array.array("i", [0])
        self.sock.setblocking(False)

    def _one(self, n: int):
        """Decode, check and count the datagram of n bytes in the buffer; the message or None."""
        dec = self._array
        if dec is None:
            try:
                m = self.decode(self._view[:n])
            except packets.PacketError as e:
                self.tracker.rejected(e.reason)
                return None
            seq, t_send = m.seq, m.t_send_ns
        else:
            r = dec.kernel(self._u8, n, *dec.args, dec.hdr, dec.scratch)
            if r:
                self.tracker.rejected(dec.reasons[r])
                return None
            hdr = dec.hdr.tolist()
            seq, t_send = hdr[0], hdr[1]
        if self.stale_ns is not None and self.clock() - t_send > self.stale_ns:
            self.tracker.received += 1
            self.tracker.stale()
            return None
        if not self.tracker.accept(seq):
            return None
        return m if dec is None else dec.accept(hdr)

    def poll(self, max_packets: int = 64):
        """Drain up to max_packets without blocking; the newest valid message, or None. Updates the watchdog.

        After a datagram the socket's queue is asked (FIONREAD: the size of the next datagram,
        0 if none) instead of trying another receive: an empty receive costs an exception."""
        got = None
        fd, nread = self._fd, self._nread
        for _ in range(max_packets):
            try:
                n = self.sock.recv_into(self._buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            m = self._one(n)
            if m is not None:
                got = m
            ioctl(fd, FIONREAD, nread, True)
            if not nread[0]:
                break
        if got is not None:
            self.latest = got
        self.period(got is not None)
        return got

    def period(self, received: bool) -> bool:
        """Count one period; True when the watchdog trips (the first time)."""
        if received:
            self.missing = 0
            return False
        if self.latest is None:  # armed by the first valid datagram
            return False
        self.missing += 1
        self.max_missing = max(self.max_missing, self.missing)
        if self.missing >= self.watchdog_periods and not self.tripped:
            self.tripped = True
            return True
        return False

    def wait_seq(self, seq: int, timeout_s: float = LOCKSTEP_TIMEOUT_S):
        """Lockstep: block (bounded) for the valid message with this seq; None on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(min(left, 0.5))
            try:
                n = self.sock.recv_into(self._buf)
            except socket.timeout:
                continue
            except OSError:
                return None
            finally:
                self.sock.setblocking(False)
            m = self._one(n)
            if m is not None:
                self.latest = m
                if m.seq == seq:
                    return m

    def stats(self) -> dict:
        """The link's counters (:meth:`sdhs.net.sequence.SequenceTracker.as_dict`) with the
        watchdog's longest run of missing periods and whether it tripped."""
        d = self.tracker.as_dict()
        d["watchdog_max_missing_periods"] = self.max_missing
        d["watchdog_tripped"] = self.tripped
        return d
