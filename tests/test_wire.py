"""The compiled codecs (sdhs.net.wire) against the reference codecs (sdhs.net.packets): the same
bytes out, the same values and the same verdict (valid, or the same rejection reason) for any
bytes in, including truncated, extended, bit-flipped and random datagrams."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from sdhs.net import packets
from sdhs.net import wire

RNG_SEED = 20261213


def _u8(buf) -> np.ndarray:
    return np.frombuffer(buf, dtype=np.uint8)


def _verdict_ref(decode, data):
    try:
        return "", decode(bytes(data))
    except packets.PacketError as e:
        return e.reason, None


def _mutations(good: bytes, rng: np.random.Generator, n: int):
    """Truncated, extended, bit-flipped, byte-replaced and random variants of a datagram."""
    yield good
    for _ in range(n):
        kind = rng.integers(5)
        b = bytearray(good)
        if kind == 0:
            b = b[: rng.integers(0, len(b))]
        elif kind == 1:
            b += bytes(rng.integers(0, 256, rng.integers(1, 16), dtype=np.uint8))
        elif kind == 2:
            i = rng.integers(len(b))
            b[i] ^= 1 << int(rng.integers(8))
        elif kind == 3:  # a valid datagram with a changed field: re-checksummed, so only the value decides
            i = rng.integers(24, len(b) - 4)
            b[i] = int(rng.integers(256))
            b[-4:] = zlib.crc32(bytes(b[:-4])).to_bytes(4, "big")
        else:
            b = bytearray(rng.integers(0, 256, len(good), dtype=np.uint8).tobytes())
        yield bytes(b)


def test_crc32_equals_zlib():
    rng = np.random.default_rng(RNG_SEED)
    for n in [0, 1, 3, 4, 24, 124, 132, 316, 1000]:
        data = rng.integers(0, 256, n, dtype=np.uint8)
        assert int(wire.crc32(data, n)) == zlib.crc32(data.tobytes())
    assert int(wire.crc32(np.frombuffer(b"123456789", np.uint8), 9)) == 0xCBF43926  # the CRC-32 check value


def _vals(rng, n=12):
    v = rng.normal(size=n) * 10.0 ** rng.integers(-6, 4, n)
    return v


@pytest.mark.parametrize("kind", ["location", "command", "status"])
def test_fixed_messages_same_bytes_same_values_same_verdicts(kind):
    rng = np.random.default_rng(RNG_SEED)
    size = {"location": packets.LOCATION.size, "command": packets.COMMAND.size, "status": packets.STATUS.size}[kind]
    ref_buf = bytearray(size)
    out = np.zeros(size + 8, dtype=np.uint8)
    hdr = np.zeros(wire.NHDR, dtype=np.int64)
    vals = np.zeros(12)
    for trial in range(40):
        seq = int(rng.integers(0, 2**33))  # also beyond 2^32: both wrap
        ts, to = int(rng.integers(-2**62, 2**62)), int(rng.integers(0, 2**62))
        a = _vals(rng)
        if kind == "status":
            echo, state, bits = int(rng.integers(0, 2**32)), int(rng.integers(0, 8)), int(rng.integers(0, 2**32))
            packets.pack_status(ref_buf, seq, ts, to, echo, state, bits, a[:6], a[6:])
            n = wire.pack_status(out, seq, ts, to, echo, state, bits, a[:6].copy(), a[6:].copy())
            decode_ref, decode = packets.unpack_status, wire.decode_status
            fields = (echo, state, bits)
        else:
            st, fl = int(rng.integers(0, 2**16)), int(rng.integers(0, 2**16))
            pack_ref = packets.pack_location if kind == "location" else packets.pack_command
            pack = wire.pack_location if kind == "location" else wire.pack_command
            decode_ref = packets.unpack_location if kind == "location" else packets.unpack_command
            decode = wire.decode_location if kind == "location" else wire.decode_command
            pack_ref(ref_buf, seq, ts, to, st, fl, a[:6], a[6:])
            n = pack(out, seq, ts, to, st, fl, a[:6].copy(), a[6:].copy())
            fields = (st, fl, 0)
        assert n == size and out[:n].tobytes() == bytes(ref_buf)
        assert decode(out, n, hdr, vals) == 0
        assert tuple(hdr) == (seq & 0xFFFFFFFF, ts, to) + fields
        assert np.array_equal(vals, a)
        if trial == 0:
            a[3] = math.nan  # non-finite values are refused by both
            (packets.pack_status(ref_buf, 1, 2, 3, 4, 5, 6, a[:6], a[6:]) if kind == "status"
             else pack_ref(ref_buf, 1, 2, 3, 4, 5, a[:6], a[6:]))
            assert _verdict_ref(decode_ref, ref_buf)[0] == "value"
            assert wire.REASONS[decode(_u8(ref_buf), size, hdr, vals)] == "value"
        for data in _mutations(bytes(ref_buf), rng, 60):
            reason, ref = _verdict_ref(decode_ref, data)
            buf = np.zeros(4096, dtype=np.uint8)
            buf[: len(data)] = np.frombuffer(data, np.uint8)
            got = wire.REASONS[decode(buf, len(data), hdr, vals)]
            assert got == reason, (kind, data.hex())
            if not reason:
                assert hdr[0] == ref.seq and hdr[1] == ref.t_send_ns and hdr[2] == ref.t_origin_ns
                legs = ref.q + ref.qdot if kind == "location" else ref.legs + ref.rates
                assert tuple(vals) == legs


def test_frame_same_bytes_and_verdicts_and_nan_passes():
    rng = np.random.default_rng(RNG_SEED)
    n = 35
    schema, source = packets.schema_id_of([f"c{i}" for i in range(n)]), 3
    packer = packets.FramePacker(schema, source, n)
    out = np.zeros(packets.frame_size(n) + 16, dtype=np.uint8)
    hdr = np.zeros(wire.NHDR, dtype=np.int64)
    vals = np.zeros(n)
    for trial in range(30):
        v = _vals(rng, n)
        if trial == 1:
            v[7] = math.nan  # a NaN sample travels (the DCU must see it to freeze)
        seq, ts, to = int(rng.integers(0, 2**32)), int(rng.integers(0, 2**62)), int(rng.integers(0, 2**62))
        ref = bytes(packer.pack(seq, ts, to, v))
        size = wire.pack_frame(out, seq, ts, to, schema, source, v)
        assert size == len(ref) and out[:size].tobytes() == ref
        assert wire.decode_frame(out, size, schema, source, hdr, vals) == 0
        assert tuple(hdr) == (seq, ts, to, schema, source, n)
        assert np.array_equal(vals, v, equal_nan=True)
        for data in _mutations(ref, rng, 60):
            try:
                f = packets.unpack_frame(data)
                reason = "" if (f.schema_id == schema and f.source == source and len(f.values) == n) else "value"
            except packets.PacketError as e:
                reason = e.reason
            buf = np.zeros(4096, dtype=np.uint8)
            buf[: len(data)] = np.frombuffer(data, np.uint8)
            assert wire.REASONS[wire.decode_frame(buf, len(data), schema, source, hdr, vals)] == reason, data.hex()
            if not reason:
                assert np.array_equal(vals, np.array(f.values), equal_nan=True)
    # another schema, another source, another count: "value"
    size = wire.pack_frame(out, 1, 2, 3, schema, source, np.zeros(n))
    assert wire.REASONS[wire.decode_frame(out, size, schema + 1, source, hdr, vals)] == "value"
    assert wire.REASONS[wire.decode_frame(out, size, schema, source + 1, hdr, vals)] == "value"
    assert wire.REASONS[wire.decode_frame(out, size, schema, source, hdr, np.zeros(n - 1))] == "value"
