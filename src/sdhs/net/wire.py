"""Compiled encoders and decoders of sdhs's datagrams, for the units' realtime ticks.

The same wire formats as :mod:`sdhs.net.packets` (docs/protocols/links.md,
docs/protocols/platform.md): big-endian, the common 24-byte header, a CRC-32 (zlib, IEEE 802.3)
of all bytes before it at the end. :mod:`sdhs.net.packets` is the reference: readable, with
named tuples, used for everything but the per-tick path; tests check that both give the same
bytes and the same verdicts for any input (tests/test_wire.py).

Here every kernel works on a ``uint8`` array (a view of the socket's receive buffer or of the
send buffer) and flat ``float64`` / ``int64`` arrays, writes in place, allocates nothing and
returns a small integer: for decoders the index of the rejection reason in :data:`REASONS`
(0: valid). Values are byte-swapped straight between the datagram and the destination array
(the host must be little-endian, checked at import).

Decoded header, ``hdr`` (int64): ``[seq, t_send_ns, t_origin_ns, a, b, c]`` with
``a, b, c`` = (dcu_state, flags, 0) for a location, (mode, flags, 0) for a command,
(echo_seq, state, fault_bits) for a status, (schema_id, source, n) for a telemetry frame.
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit

from sdhs.net.packets import (
    COMMAND,
    FRAME_HEAD,
    LOCATION,
    MAGIC_COMMAND,
    MAGIC_FRAME,
    MAGIC_LOCATION,
    MAGIC_STATUS,
    STATUS,
)

if sys.byteorder != "little":  # pragma: no cover - every supported host is little-endian
    raise ImportError("sdhs.net.wire: the compiled codecs assume a little-endian host")

REASONS = ("", "length", "magic", "crc", "value")  #: a decoder's result -> PacketError.reason
OK, LENGTH, MAGIC, CRC_BAD, VALUE = 0, 1, 2, 3, 4
NHDR = 6  #: length of a decoded header


def _crc_table() -> np.ndarray:
    t = np.zeros(256, dtype=np.uint32)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (0xEDB88320 ^ (c >> 1)) if c & 1 else (c >> 1)
        t[i] = c
    return t


CRC_TABLE = _crc_table()  #: reflected CRC-32, polynomial 0x04C11DB7 (zlib.crc32)
LOCATION_SIZE = LOCATION.size
COMMAND_SIZE = COMMAND.size
STATUS_SIZE = STATUS.size
FRAME_HEAD_SIZE = FRAME_HEAD.size
_FIXED_F = 28  #: offset of the 12 doubles in a location or a command
_STATUS_F = 36  #: offset of the 12 doubles in a status


@njit(cache=True, _nrt=False, fastmath=False)
def crc32(b, n):
    """zlib.crc32 of b[0:n] (table-driven)."""
    c = np.uint32(0xFFFFFFFF)
    for i in range(n):
        c = CRC_TABLE[(c ^ b[i]) & np.uint32(0xFF)] ^ (c >> np.uint32(8))
    return c ^ np.uint32(0xFFFFFFFF)


@njit(cache=True, inline="always")
def _get_u16(b, o):
    return (np.int64(b[o]) << 8) | np.int64(b[o + 1])


@njit(cache=True, inline="always")
def _get_u32(b, o):
    return (np.int64(b[o]) << 24) | (np.int64(b[o + 1]) << 16) | (np.int64(b[o + 2]) << 8) | np.int64(b[o + 3])


@njit(cache=True, inline="always")
def _get_i64(b, o):
    u = np.uint64(0)
    for i in range(8):
        u = (u << np.uint64(8)) | np.uint64(b[o + i])
    return np.int64(u)


@njit(cache=True, inline="always")
def _put_u16(b, o, v):
    b[o] = (v >> 8) & 0xFF
    b[o + 1] = v & 0xFF


@njit(cache=True, inline="always")
def _put_u32(b, o, v):
    b[o] = (v >> 24) & 0xFF
    b[o + 1] = (v >> 16) & 0xFF
    b[o + 2] = (v >> 8) & 0xFF
    b[o + 3] = v & 0xFF


@njit(cache=True, inline="always")
def _put_i64(b, o, v):
    u = np.uint64(v)
    for i in range(8):
        b[o + 7 - i] = np.uint8(u & np.uint64(0xFF))
        u = u >> np.uint64(8)


@njit(cache=True, inline="always")
def _get_doubles(b, o, out, oo, n):
    """out[oo:oo+n] = n big-endian doubles at b[o:]; False if one is not finite."""
    u = out.view(np.uint8)
    ok = True
    for i in range(n):
        for j in range(8):
            u[8 * (oo + i) + j] = b[o + 8 * i + 7 - j]
        ok = ok & np.isfinite(out[oo + i])
    return ok


@njit(cache=True, inline="always")
def _put_doubles(b, o, src, n):
    u = src.view(np.uint8)
    for i in range(n):
        for j in range(8):
            b[o + 8 * i + 7 - j] = u[8 * i + j]


@njit(cache=True, inline="always")
def _put_header(b, magic, seq, t_send_ns, t_origin_ns):
    _put_u32(b, 0, magic)
    _put_u32(b, 4, seq & 0xFFFFFFFF)
    _put_i64(b, 8, t_send_ns)
    _put_i64(b, 16, t_origin_ns)


@njit(cache=True, inline="always")
def _finish(b, size):
    _put_u32(b, size - 4, np.int64(crc32(b, size - 4)))


@njit(cache=True, inline="always")
def _check(b, n, size, magic):
    if n != size:
        return LENGTH
    if _get_u32(b, 0) != magic:
        return MAGIC
    if _get_u32(b, size - 4) != np.int64(crc32(b, size - 4)):
        return CRC_BAD
    return OK


@njit(cache=True, inline="always")
def _get_header(b, hdr):
    hdr[0] = _get_u32(b, 4)
    hdr[1] = _get_i64(b, 8)
    hdr[2] = _get_i64(b, 16)


# ---- location (DCU -> SCU) and command (SCU -> platform): the same layout -------------------


@njit(cache=True, inline="always")
def _pack_fixed(b, magic, seq, t_send_ns, t_origin_ns, a, f, v6a, v6b):
    _put_header(b, magic, seq, t_send_ns, t_origin_ns)
    _put_u16(b, 24, a)
    _put_u16(b, 26, f)
    _put_doubles(b, _FIXED_F, v6a, 6)
    _put_doubles(b, _FIXED_F + 48, v6b, 6)
    _finish(b, LOCATION_SIZE)
    return LOCATION_SIZE


@njit(cache=True, inline="always")
def _decode_fixed(b, n, magic, hdr, vals):
    r = _check(b, n, LOCATION_SIZE, magic)
    if r != OK:
        return r
    if not _get_doubles(b, _FIXED_F, vals, 0, 12):
        return VALUE
    _get_header(b, hdr)
    hdr[3] = _get_u16(b, 24)
    hdr[4] = _get_u16(b, 26)
    hdr[5] = 0
    return OK


@njit(cache=True, _nrt=False, fastmath=False)
def pack_location(b, seq, t_send_ns, t_origin_ns, dcu_state, flags, q, qdot):
    """A location datagram into b (>= 128 bytes); its size."""
    return _pack_fixed(b, MAGIC_LOCATION, seq, t_send_ns, t_origin_ns, dcu_state, flags, q, qdot)


@njit(cache=True, _nrt=False, fastmath=False)
def decode_location(b, n, hdr, vals):
    """b[0:n] as a location: hdr (see the module doc), vals = q(6), qdot(6); a REASONS index."""
    return _decode_fixed(b, n, MAGIC_LOCATION, hdr, vals)


@njit(cache=True, _nrt=False, fastmath=False)
def pack_command(b, seq, t_send_ns, t_origin_ns, mode, flags, legs, rates):
    """A command datagram into b (>= 128 bytes); its size."""
    return _pack_fixed(b, MAGIC_COMMAND, seq, t_send_ns, t_origin_ns, mode, flags, legs, rates)


@njit(cache=True, _nrt=False, fastmath=False)
def decode_command(b, n, hdr, vals):
    """b[0:n] as a command: hdr, vals = legs(6), rates(6); a REASONS index."""
    return _decode_fixed(b, n, MAGIC_COMMAND, hdr, vals)


# ---- status (platform -> SCU) -----------------------------------------------------------------


@njit(cache=True, _nrt=False, fastmath=False)
def pack_status(b, seq, t_send_ns, t_origin_ns, echo_seq, state, fault_bits, legs, rates):
    """A status datagram into b (>= 136 bytes); its size."""
    _put_header(b, MAGIC_STATUS, seq, t_send_ns, t_origin_ns)
    _put_u32(b, 24, echo_seq & 0xFFFFFFFF)
    _put_u16(b, 28, state)
    _put_u16(b, 30, 0)
    _put_u32(b, 32, fault_bits)
    _put_doubles(b, _STATUS_F, legs, 6)
    _put_doubles(b, _STATUS_F + 48, rates, 6)
    _finish(b, STATUS_SIZE)
    return STATUS_SIZE


@njit(cache=True, _nrt=False, fastmath=False)
def decode_status(b, n, hdr, vals):
    """b[0:n] as a status: hdr, vals = legs(6), rates(6); a REASONS index."""
    r = _check(b, n, STATUS_SIZE, MAGIC_STATUS)
    if r != OK:
        return r
    if not _get_doubles(b, _STATUS_F, vals, 0, 12):
        return VALUE
    _get_header(b, hdr)
    hdr[3] = _get_u32(b, 24)
    hdr[4] = _get_u16(b, 28)
    hdr[5] = _get_u32(b, 32)
    return OK


# ---- telemetry frame (one row of a known schema) ---------------------------------------------


@njit(cache=True, _nrt=False, fastmath=False)
def pack_frame(b, seq, t_send_ns, t_origin_ns, schema_id, source, values):
    """A telemetry frame of values into b (>= 36 + 8 len(values) bytes); its size."""
    n = values.shape[0]
    size = FRAME_HEAD_SIZE + 8 * n + 4
    _put_header(b, MAGIC_FRAME, seq, t_send_ns, t_origin_ns)
    _put_u32(b, 24, schema_id)
    _put_u16(b, 28, source)
    _put_u16(b, 30, n)
    _put_doubles(b, FRAME_HEAD_SIZE, values, n)
    _finish(b, size)
    return size


@njit(cache=True, _nrt=False, fastmath=False)
def decode_frame(b, n, schema_id, source, hdr, vals):
    """b[0:n] as a telemetry frame of ``schema_id`` from ``source`` with len(vals) values
    (anything else: "value"), values into vals (non-finite values are allowed: a frame carries
    whatever the row holds); hdr as in the module doc; a REASONS index."""
    if n < FRAME_HEAD_SIZE + 4:
        return LENGTH
    if _get_u32(b, 0) != MAGIC_FRAME:
        return MAGIC
    if _get_u32(b, n - 4) != np.int64(crc32(b, n - 4)):
        return CRC_BAD
    cnt = _get_u16(b, 30)
    if n != FRAME_HEAD_SIZE + 8 * cnt + 4:
        return LENGTH
    if _get_u32(b, 24) != schema_id or _get_u16(b, 28) != source or cnt != vals.shape[0]:
        return VALUE
    _get_doubles(b, FRAME_HEAD_SIZE, vals, 0, cnt)
    _get_header(b, hdr)
    hdr[3] = schema_id
    hdr[4] = source
    hdr[5] = cnt
    return OK
