"""Safety of the distributed HIL: link reception with rejection counts and watchdogs, the
platform state machine (docs/protocols/platform.md), and the fault log.

* :class:`LinkReceiver` reads one UDP link without blocking (or, in lockstep, waits with a
  timeout for the datagram of one tick): it decodes, drops and counts bad datagrams (length,
  magic, checksum, value), duplicates, out-of-order (late) and stale ones
  (:class:`sdhs.net.sequence.SequenceTracker`), and counts consecutive periods without a
  valid datagram (the watchdog, default 20 periods).
* :class:`PlatformStateMachine`: idle -> engaging -> neutral_hold -> ramp -> engaged ->
  parking -> settled; any fault latches ``fault`` (the platform parks within limits) until an
  explicit reset flag arrives with the legs at rest; it never resumes by itself.
* :class:`FaultLog`: every fault with time, source and reason, for summary.json and the
  telemetry events (severity 2); alarms likewise (severity 1).
"""

from __future__ import annotations

import array
import socket
import time
from fcntl import ioctl
from termios import FIONREAD

import numpy as np

from sdhs.net import packets as P
from sdhs.net.sequence import SequenceTracker
from sdhs.units.kernels import check_legs

WATCHDOG_PERIODS = 20  #: consecutive missing periods that trip a link's watchdog
LOCKSTEP_TIMEOUT_S = 5.0  #: a lockstep unit gives up after waiting this long for one tick's input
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
        from sdhs.net.wire import NHDR, REASONS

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
            except P.PacketError as e:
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
        d = self.tracker.as_dict()
        d["watchdog_max_missing_periods"] = self.max_missing
        d["watchdog_tripped"] = self.tripped
        return d


S = P.PlatformState
F = P.FaultBits


class PlatformStateMachine:
    """The platform's states and latched faults (docs/protocols/platform.md).

    The virtual platform has no hydraulics: ``engaging``, ``neutral_hold`` and ``ramp`` last
    one tick each once the SCU requests ``engaged`` (the commands are applied throughout:
    they start at the home pose, inside limits). ``validate`` checks every command against
    the stroke and the per-tick leg step (speed limit); a failure latches a fault.
    """

    def __init__(self, length_min: float, length_max: float, speed_max: float, dt: float, home_legs, log: FaultLog,
                 rest_tol_m: float = 1e-4, rest_speed: float = 1e-3):
        self.length_min = float(length_min)
        self.length_max = float(length_max)
        self.step_max = float(speed_max) * float(dt)
        self.home = [float(v) for v in home_legs]
        self.log = log
        self.rest_tol = rest_tol_m
        self.rest_speed = rest_speed
        self.state = S.IDLE
        self.fault_bits = 0
        self.history: list[tuple[float, str]] = [(0.0, "idle")]
        self._prev = np.array(self.home, dtype=np.float64)  #: the last applied command's legs
        self._prev_seq = None
        self._lo, self._hi = self.length_min - 1e-9, self.length_max + 1e-9  # a command's stroke
        self._lo_act, self._hi_act = self.length_min - 1e-6, self.length_max + 1e-6  # the actual legs' stroke

    def _go(self, state: int, t: float) -> None:
        if state != self.state:
            self.state = state
            self.history.append((float(t), S.NAMES[state]))

    def latch(self, bit: int, t: float, reason: str) -> None:
        if not self.fault_bits & bit:
            self.log.add(t, reason)
        self.fault_bits |= bit
        self._go(S.FAULT, t)

    def validate(self, legs, t: float, ticks: int = 1) -> bool:
        """True if a command may be applied (``ticks``: SCU ticks since the last applied one);
        else a fault is latched."""
        legs = np.asarray(legs, dtype=np.float64)
        step_lim = self.step_max * max(1, ticks) * (1 + 1e-6) + 1e-12
        r = check_legs(legs, self._prev, self._lo, self._hi, step_lim)
        if r < 0:
            return True
        i = r // 2
        if r % 2 == 0:
            self.latch(F.STROKE, t, f"command leg {i} = {legs[i]:.6f} m outside the stroke")
        else:
            self.latch(F.INVALID_COMMAND, t, f"command leg {i} jumps {legs[i] - self._prev[i]:.3e} m in one tick")
        return False

    def command(self, mode: int, flags: int, legs, legs_act, rates_act, t: float, seq: int | None = None) -> bool:
        """Apply the state machine to one valid command; True if the command drives the legs."""
        if self.state == S.FAULT:
            if flags & 1 and self.at_rest(legs_act, rates_act):
                self.fault_bits = 0
                self._go(S.IDLE, t)
            return False
        # ticks of the SCU since the last applied command; before the first one, since the SCU's
        # tick 0 (its seq), where its limiter starts from the home pose: the SCU may have started
        # ticking before the platform did
        prev = -1 if self._prev_seq is None else self._prev_seq
        ticks = 1 if seq is None else (seq - prev) % (1 << 32)
        if not self.validate(legs, t, ticks):
            return False
        self._prev[:] = legs
        self._prev_seq = seq
        if mode == S.PARKING:
            if self.state in (S.ENGAGED, S.RAMP, S.NEUTRAL_HOLD, S.ENGAGING):
                self._go(S.PARKING, t)
            return self.state in (S.PARKING, S.SETTLED)
        if mode == S.ENGAGED:
            if self.state == S.IDLE:
                self._go(S.ENGAGING, t)
            elif self.state == S.ENGAGING:
                self._go(S.NEUTRAL_HOLD, t)
            elif self.state == S.NEUTRAL_HOLD:
                self._go(S.RAMP, t)
            elif self.state == S.RAMP:
                self._go(S.ENGAGED, t)
            return self.state in (S.ENGAGING, S.NEUTRAL_HOLD, S.RAMP, S.ENGAGED)
        return False

    def at_rest(self, legs_act, rates_act) -> bool:
        return all(abs(v) <= self.rest_speed for v in rates_act)

    def after_tick(self, legs_act, rates_act, t: float) -> None:
        if self.state == S.PARKING and self.at_rest(legs_act, rates_act) and all(
            abs(legs_act[i] - self.home[i]) <= self.rest_tol for i in range(6)
        ):
            self._go(S.SETTLED, t)

    def check_actual(self, legs_act, t: float) -> None:
        legs_act = np.asarray(legs_act, dtype=np.float64)
        r = check_legs(legs_act, legs_act, self._lo_act, self._hi_act, -1.0)
        if r >= 0:
            i = r // 2
            self.latch(F.STROKE, t, f"actual leg {i} = {legs_act[i]:.6f} m outside the stroke")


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
        import random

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
