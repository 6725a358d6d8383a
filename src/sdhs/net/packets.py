"""sdhs's own wire formats: DCU -> SCU location, SCU <-> platform, telemetry (no sockets here).

Spec: docs/protocols/links.md and docs/protocols/platform.md. Every datagram is big-endian and
starts with the common 24-byte header, and ends with a CRC-32 (zlib, IEEE 802.3) of all bytes
before it::

    u32 magic        ASCII tag that doubles as the version ("SQ01", "SC01", ...)
    u32 seq          per-link sequence number, +1 per datagram, wraps at 2^32
    i64 t_send_ns    sender's clock at sending (CLOCK_MONOTONIC on one host, ns)
    i64 t_origin_ns  the sensor sample time this datagram derives from (0 = none): the
                     end-to-end delay is t_apply - t_origin

Decoders raise :class:`PacketError` with a short ``reason`` ("length", "magic", "crc",
"value") for the caller to count; nothing else escapes them for any input bytes. Encoders
pack into a caller-owned buffer (``pack_into``), so the sending loop allocates nothing.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from typing import NamedTuple

import numpy as np

HEADER = struct.Struct(">IIqq")
CRC = struct.Struct(">I")


def _magic(tag: str) -> int:
    return struct.unpack(">I", tag.encode("ascii"))[0]


MAGIC_LOCATION = _magic("SQ01")  #: DCU -> SCU: platform location q and its rate
MAGIC_COMMAND = _magic("SC01")  #: SCU -> platform: mode and six leg commands
MAGIC_STATUS = _magic("SS01")  #: platform -> SCU: six actual legs, state, faults
MAGIC_FRAME = _magic("ST01")  #: telemetry: one row of values
MAGIC_SCHEMA = _magic("SM01")  #: telemetry: the column names of a source
MAGIC_EVENT = _magic("SE01")  #: telemetry: an event (fault, phase change), JSON
MAGIC_SUBSCRIBE = _magic("SU01")  #: subscriber -> publisher: lease request (header only)


class PacketError(ValueError):
    """A datagram that is not a valid sdhs message; ``reason`` ("length", "magic", "crc",
    "value") is the counter key (docs/protocols/links.md)."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


# ---- fixed-size messages -------------------------------------------------------------------

LOCATION = struct.Struct(">IIqqHH6d6dI")  # header, dcu_state, flags, q(6), qdot(6), crc
COMMAND = struct.Struct(">IIqqHH6d6dI")  # header, mode, flags, legs(6), leg rates(6), crc
STATUS = struct.Struct(">IIqqIHHI6d6dI")  # header, echo_seq, state, reserved, fault_bits, legs(6), rates(6), crc
SUBSCRIBE = struct.Struct(">IIqqI")  # header, crc


def _finish(buf, size: int) -> None:
    CRC.pack_into(buf, size - 4, zlib.crc32(memoryview(buf)[: size - 4]))


def _check(data, st: struct.Struct, magic: int, name: str):
    if len(data) != st.size:
        raise PacketError("length", f"{name}: {len(data)} bytes (expected {st.size})")
    if HEADER.unpack_from(data)[0] != magic:
        raise PacketError("magic", f"{name}: wrong magic")
    (crc,) = CRC.unpack_from(data, st.size - 4)
    if crc != zlib.crc32(memoryview(data)[: st.size - 4]):
        raise PacketError("crc", f"{name}: checksum mismatch")
    return st.unpack(data)


def _finite(vals, name):
    if not all(map(math.isfinite, vals)):
        raise PacketError("value", f"{name}: non-finite value")


class Location(NamedTuple):
    """A decoded location datagram (``SQ01``, DCU -> SCU): header fields, ``dcu_state`` (0
    tracking, 1 frozen, 2 done), ``flags`` (bit 0: captured), ``q`` (6,) and ``qdot`` (6,)
    (m/s, rad/s)."""

    seq: int
    t_send_ns: int
    t_origin_ns: int
    dcu_state: int
    flags: int
    q: tuple  #: (p_GP_G x, y, z (m), alpha, beta, gamma (rad))
    qdot: tuple


def pack_location(buf, seq, t_send_ns, t_origin_ns, dcu_state, flags, q, qdot) -> int:
    """Write a location datagram (``SQ01``, 128 bytes, big-endian; docs/protocols/links.md)
    into ``buf[0:128]``: q (6,) = (p_GP_G (m), alpha, beta, gamma (rad)), qdot (6,) (m/s,
    rad/s). Returns the size, 128. ``seq`` is taken mod 2^32."""
    LOCATION.pack_into(buf, 0, MAGIC_LOCATION, seq & 0xFFFFFFFF, t_send_ns, t_origin_ns, dcu_state, flags, *q, *qdot, 0)
    _finish(buf, LOCATION.size)
    return LOCATION.size


def unpack_location(data) -> Location:
    """Decode a location datagram (``SQ01``, 128 bytes, big-endian; docs/protocols/links.md).

    Raises :class:`PacketError` ("length", "magic", "crc", or "value" for a non-finite q or
    qdot) on a bad datagram.
    """
    f = _check(data, LOCATION, MAGIC_LOCATION, "location")
    _finite(f[6:18], "location")
    return Location(f[1], f[2], f[3], f[4], f[5], f[6:12], f[12:18])


class Command(NamedTuple):
    """A decoded command datagram (``SC01``, SCU -> platform): header fields, ``mode`` (a
    :class:`PlatformState` code), ``flags`` (bit 0: reset latched faults), ``legs`` (6,) and
    ``rates`` (6,)."""

    seq: int
    t_send_ns: int
    t_origin_ns: int
    mode: int
    flags: int
    legs: tuple  #: six leg length commands (m)
    rates: tuple  #: six leg rate feed-forwards (m/s)


def pack_command(buf, seq, t_send_ns, t_origin_ns, mode, flags, legs, rates) -> int:
    """Write a command datagram (``SC01``, 128 bytes, big-endian; docs/protocols/platform.md)
    into ``buf[0:128]``: six leg length commands (m) and six leg rate feed-forwards (m/s).
    Returns the size, 128. ``seq`` is taken mod 2^32."""
    COMMAND.pack_into(buf, 0, MAGIC_COMMAND, seq & 0xFFFFFFFF, t_send_ns, t_origin_ns, mode, flags, *legs, *rates, 0)
    _finish(buf, COMMAND.size)
    return COMMAND.size


def unpack_command(data) -> Command:
    """Decode a command datagram (``SC01``, 128 bytes, big-endian; docs/protocols/platform.md).

    Raises :class:`PacketError` ("length", "magic", "crc", or "value" for a non-finite leg or
    rate) on a bad datagram.
    """
    f = _check(data, COMMAND, MAGIC_COMMAND, "command")
    _finite(f[6:18], "command")
    return Command(f[1], f[2], f[3], f[4], f[5], f[6:12], f[12:18])


class Status(NamedTuple):
    """A decoded status datagram (``SS01``, platform -> SCU): header fields, ``echo_seq``,
    ``state`` (a :class:`PlatformState` code), ``fault_bits`` (:class:`FaultBits`, latched),
    ``legs`` (6,) and ``rates`` (6,)."""

    seq: int
    t_send_ns: int
    t_origin_ns: int
    echo_seq: int  #: seq of the last command the platform applied
    state: int
    fault_bits: int
    legs: tuple  #: six actual leg lengths (m)
    rates: tuple  #: six actual leg rates (m/s)


def pack_status(buf, seq, t_send_ns, t_origin_ns, echo_seq, state, fault_bits, legs, rates) -> int:
    """Write a status datagram (``SS01``, 136 bytes, big-endian; docs/protocols/platform.md)
    into ``buf[0:136]``: six actual leg lengths (m) and rates (m/s). Returns the size, 136.
    ``seq`` and ``echo_seq`` are taken mod 2^32."""
    STATUS.pack_into(
        buf, 0, MAGIC_STATUS, seq & 0xFFFFFFFF, t_send_ns, t_origin_ns, echo_seq & 0xFFFFFFFF, state, 0, fault_bits, *legs, *rates, 0
    )
    _finish(buf, STATUS.size)
    return STATUS.size


def unpack_status(data) -> Status:
    """Decode a status datagram (``SS01``, 136 bytes, big-endian; docs/protocols/platform.md).

    Raises :class:`PacketError` ("length", "magic", "crc", or "value" for a non-finite leg or
    rate) on a bad datagram.
    """
    f = _check(data, STATUS, MAGIC_STATUS, "status")
    _finite(f[8:20], "status")
    return Status(f[1], f[2], f[3], f[4], f[5], f[7], f[8:14], f[14:20])


def pack_subscribe(buf, seq, t_send_ns) -> int:
    """Write a subscribe datagram (``SU01``, header + CRC, 28 bytes, big-endian;
    docs/protocols/links.md, "Telemetry stream") into ``buf[0:28]``; returns 28."""
    SUBSCRIBE.pack_into(buf, 0, MAGIC_SUBSCRIBE, seq & 0xFFFFFFFF, t_send_ns, 0, 0)
    _finish(buf, SUBSCRIBE.size)
    return SUBSCRIBE.size


def is_subscribe(data) -> bool:
    """True if ``data`` is a valid subscribe datagram (``SU01``, 28 bytes, checksum right);
    never raises."""
    try:
        _check(data, SUBSCRIBE, MAGIC_SUBSCRIBE, "subscribe")
    except PacketError:
        return False
    return True


# ---- telemetry (variable size) -------------------------------------------------------------

FRAME_HEAD = struct.Struct(">IIqqIHH")  # header, schema_id, source, n
MAX_FRAME_VALUES = 1024


def frame_size(n: int) -> int:
    """Bytes of a telemetry frame (``ST01``) of ``n`` values: 32-byte head, 8 n of values, 4-byte CRC."""
    return FRAME_HEAD.size + 8 * n + 4


class FramePacker:
    """Packs telemetry rows of a fixed schema into one reusable buffer (no allocation per row)."""

    def __init__(self, schema_id: int, source: int, n: int):
        if not 0 < n <= MAX_FRAME_VALUES:
            raise ValueError(f"telemetry: 1..{MAX_FRAME_VALUES} values per frame (got {n})")
        self.n = n
        self.size = frame_size(n)
        self.buf = bytearray(self.size)
        self.schema_id = schema_id
        self.source = source
        self._values = np.frombuffer(self.buf, dtype=">f8", count=n, offset=FRAME_HEAD.size)  # big-endian, in place
        self._view = memoryview(self.buf)

    def pack(self, seq: int, t_send_ns: int, t_origin_ns: int, values) -> memoryview:
        """Encode one row, ``values`` (n,) float64, as a telemetry frame (``ST01``, big-endian,
        :func:`frame_size` (n) bytes; docs/protocols/links.md) into the packer's buffer and
        return a view of it (valid until the next call). ``seq`` is taken mod 2^32."""
        FRAME_HEAD.pack_into(self.buf, 0, MAGIC_FRAME, seq & 0xFFFFFFFF, t_send_ns, t_origin_ns, self.schema_id, self.source, self.n)
        self._values[:] = values  # one byte-swapping copy, not n Python floats
        _finish(self.buf, self.size)
        return self._view


class Frame(NamedTuple):
    """A decoded telemetry frame (``ST01``): header fields, ``schema_id``, ``source`` (1 dcu,
    2 scu, 3 rig, 4 supervisor) and ``values`` (n floats, non-finite ones allowed)."""

    seq: int
    t_send_ns: int
    t_origin_ns: int
    schema_id: int
    source: int
    values: tuple


def _check_var(data, magic, name, min_size):
    if len(data) < min_size:
        raise PacketError("length", f"{name}: {len(data)} bytes (at least {min_size})")
    if HEADER.unpack_from(data)[0] != magic:
        raise PacketError("magic", f"{name}: wrong magic")
    (crc,) = CRC.unpack_from(data, len(data) - 4)
    if crc != zlib.crc32(memoryview(data)[: len(data) - 4]):
        raise PacketError("crc", f"{name}: checksum mismatch")


def unpack_frame(data) -> Frame:
    """Decode a telemetry frame (``ST01``, big-endian, :func:`frame_size` (n) bytes;
    docs/protocols/links.md).

    Raises :class:`PacketError` ("length" if shorter than 36 bytes or not the size its ``n``
    gives, "magic", "crc") on a bad datagram; the values are not checked for finiteness.
    """
    _check_var(data, MAGIC_FRAME, "frame", FRAME_HEAD.size + 4)
    _, seq, ts, to, sid, src, n = FRAME_HEAD.unpack_from(data)
    if len(data) != frame_size(n):
        raise PacketError("length", f"frame: {len(data)} bytes for {n} values")
    return Frame(seq, ts, to, sid, src, struct.unpack_from(f">{n}d", data, FRAME_HEAD.size))


TEXT_HEAD = struct.Struct(">IIqqIHH")  # header, id (schema id / event seq), source, kind


def _pack_text(magic, seq, t_ns, ident, source, kind, payload: dict) -> bytes:
    body = json.dumps(payload, separators=(",", ":")).encode()
    if len(body) > 60000:
        raise ValueError("telemetry text packet larger than 60000 bytes")
    buf = bytearray(TEXT_HEAD.size + len(body) + 4)
    TEXT_HEAD.pack_into(buf, 0, magic, seq & 0xFFFFFFFF, t_ns, 0, ident, source, kind)
    buf[TEXT_HEAD.size : TEXT_HEAD.size + len(body)] = body
    _finish(buf, len(buf))
    return bytes(buf)


def _unpack_text(data, magic, name):
    _check_var(data, magic, name, TEXT_HEAD.size + 4)
    _, seq, t_ns, _, ident, source, kind = TEXT_HEAD.unpack_from(data)
    try:
        payload = json.loads(bytes(data[TEXT_HEAD.size : len(data) - 4]))
    except (ValueError, UnicodeDecodeError):
        raise PacketError("value", f"{name}: payload is not JSON") from None
    if not isinstance(payload, dict):
        raise PacketError("value", f"{name}: payload is not a JSON object")
    return seq, t_ns, ident, source, kind, payload


def pack_schema(seq, t_ns, schema_id, source, columns: list[str], meta: dict | None = None) -> bytes:
    """A schema datagram (``SM01``, big-endian; docs/protocols/links.md): 32-byte head, the
    UTF-8 JSON ``{"columns": [...], "meta": {...}}``, CRC. Raises ValueError if the JSON
    exceeds 60000 bytes."""
    return _pack_text(MAGIC_SCHEMA, seq, t_ns, schema_id, source, 0, {"columns": list(columns), "meta": meta or {}})


def unpack_schema(data):
    """Decode a schema datagram (``SM01``) to (schema_id, source, columns, meta).

    Raises :class:`PacketError` ("length", "magic", "crc", or "value" for a payload that is
    not a JSON object with a list of column names) on a bad datagram.
    """
    _, _, sid, src, _, p = _unpack_text(data, MAGIC_SCHEMA, "schema")
    cols = p.get("columns")
    if not isinstance(cols, list) or not all(isinstance(c, str) for c in cols):
        raise PacketError("value", "schema: columns must be a list of names")
    return sid, src, cols, p.get("meta", {})


def pack_event(seq, t_ns, source, severity, payload: dict) -> bytes:
    """An event datagram (``SE01``, big-endian; docs/protocols/links.md): 32-byte head with
    ``seq`` as the event seq, ``severity`` (0 info, 1 warning, 2 fault), the UTF-8 JSON
    ``payload``, CRC. Raises ValueError if the JSON exceeds 60000 bytes."""
    return _pack_text(MAGIC_EVENT, seq, t_ns, seq, source, severity, payload)


def unpack_event(data):
    """Decode an event datagram (``SE01``) to (seq, t_ns, source, severity, payload).

    Raises :class:`PacketError` ("length", "magic", "crc", or "value" for a payload that is
    not a JSON object) on a bad datagram.
    """
    seq, t_ns, _, src, sev, p = _unpack_text(data, MAGIC_EVENT, "event")
    return seq, t_ns, src, sev, p


def magic_of(data) -> int:
    """The magic of a datagram (0 if too short)."""
    return HEADER.unpack_from(data)[0] if len(data) >= HEADER.size else 0


def schema_id_of(columns: list[str]) -> int:
    """The schema id of a column list: CRC-32 of the names joined by newlines (uint32)."""
    return zlib.crc32("\n".join(columns).encode())


# ---- codes shared by the SCU and the platform ----------------------------------------------


class PlatformState:
    """The platform state machine (docs/protocols/platform.md); also the command's ``mode``."""

    IDLE = 0
    ENGAGING = 1
    NEUTRAL_HOLD = 2
    RAMP = 3
    ENGAGED = 4
    PARKING = 5
    SETTLED = 6
    FAULT = 7
    NAMES = ("idle", "engaging", "neutral_hold", "ramp", "engaged", "parking", "settled", "fault")


class FaultBits:
    """Platform fault bits (status ``fault_bits``); latched until an explicit reset."""

    STROKE = 1 << 0  #: a leg command or position outside the stroke
    SPEED = 1 << 1  #: a leg rate outside its limit
    FOLLOWING = 1 << 2  #: actual leg too far from the command
    COMMAND_TIMEOUT = 1 << 3  #: the command link's watchdog tripped
    INVALID_COMMAND = 1 << 4  #: a command failed validation
    ESTOP = 1 << 5  #: emergency stop
    NAMES = {1: "stroke", 2: "speed", 4: "following", 8: "command_timeout", 16: "invalid_command", 32: "estop"}

    @classmethod
    def describe(cls, bits: int) -> list[str]:
        return [name for bit, name in cls.NAMES.items() if bits & bit]
