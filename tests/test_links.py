"""sdhs's own wire formats, sequence bookkeeping, the telemetry stream and the crash-safe recorder."""

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdhs.net import packets
from sdhs.net.sequence import SequenceTracker
from sdhs.telemetry.recorder import StreamRecorder, read_stream_file, stream_to_parquet
from sdhs.telemetry.stream import Publisher, Subscriber

pytestmark = pytest.mark.timing  # wall-clock bounds on loopback: make test runs it in its serial part

fin = st.floats(-1e6, 1e6, allow_nan=False)
six = st.tuples(fin, fin, fin, fin, fin, fin)
u32 = st.integers(0, 2**32 - 1)
i64 = st.integers(-(2**62), 2**62)


@settings(max_examples=200, deadline=None)
@given(seq=u32, ts=i64, to=i64, a=st.integers(0, 65535), b=st.integers(0, 65535), q=six, qd=six)
def test_location_and_command_round_trip(seq, ts, to, a, b, q, qd):
    buf = bytearray(packets.LOCATION.size)
    n = packets.pack_location(buf, seq, ts, to, a, b, q, qd)
    loc = packets.unpack_location(bytes(buf[:n]))
    assert (loc.seq, loc.t_send_ns, loc.t_origin_ns, loc.dcu_state, loc.flags, loc.q, loc.qdot) == (seq, ts, to, a, b, q, qd)
    buf = bytearray(packets.COMMAND.size)
    packets.pack_command(buf, seq, ts, to, a, b, q, qd)
    c = packets.unpack_command(bytes(buf))
    assert (c.seq, c.mode, c.flags, c.legs, c.rates) == (seq, a, b, q, qd)


@settings(max_examples=200, deadline=None)
@given(seq=u32, echo=u32, state=st.integers(0, 65535), faults=u32, legs=six, rates=six)
def test_status_round_trip(seq, echo, state, faults, legs, rates):
    buf = bytearray(packets.STATUS.size)
    packets.pack_status(buf, seq, 5, 6, echo, state, faults, legs, rates)
    s = packets.unpack_status(bytes(buf))
    assert (s.seq, s.echo_seq, s.state, s.fault_bits, s.legs, s.rates) == (seq, echo, state, faults, legs, rates)


@settings(max_examples=500, deadline=None)
@given(data=st.binary(max_size=300))
def test_decoders_never_crash_on_garbage(data):
    for fn in (packets.unpack_location, packets.unpack_command, packets.unpack_status, packets.unpack_frame, packets.unpack_schema, packets.unpack_event):
        try:
            fn(data)
        except packets.PacketError as e:
            assert e.reason in ("length", "magic", "crc", "value")


def test_corrupt_and_nonfinite_rejected_with_reason():
    buf = bytearray(packets.LOCATION.size)
    packets.pack_location(buf, 1, 2, 3, 0, 0, (0.0,) * 6, (0.0,) * 6)
    bad = bytearray(buf)
    bad[40] ^= 0x01
    with pytest.raises(packets.PacketError) as e:
        packets.unpack_location(bytes(bad))
    assert e.value.reason == "crc"
    with pytest.raises(packets.PacketError) as e:
        packets.unpack_location(bytes(buf[:-1]))
    assert e.value.reason == "length"
    with pytest.raises(packets.PacketError) as e:
        packets.unpack_command(bytes(buf[: packets.COMMAND.size]))
    assert e.value.reason == "magic"
    packets.pack_location(buf, 1, 2, 3, 0, 0, (float("nan"),) + (0.0,) * 5, (0.0,) * 6)
    with pytest.raises(packets.PacketError) as e:
        packets.unpack_location(bytes(buf))
    assert e.value.reason == "value"


def test_frame_schema_event_round_trip():
    cols = ["t", "F_S_S_x", "p_AB_G_x"]
    sid = packets.schema_id_of(cols)
    pk = packets.FramePacker(sid, 3, 3)
    f = packets.unpack_frame(bytes(pk.pack(7, 100, 50, (0.5, -2.0, 1e-9))))
    assert (f.seq, f.t_send_ns, f.t_origin_ns, f.schema_id, f.source, f.values) == (7, 100, 50, sid, 3, (0.5, -2.0, 1e-9))
    assert packets.unpack_schema(packets.pack_schema(1, 2, sid, 3, cols, {"unit": "dcu"})) == (sid, 3, cols, {"unit": "dcu"})
    seq, t, src, sev, payload = packets.unpack_event(packets.pack_event(4, 99, 2, 1, {"kind": "fault", "reason": "watchdog"}))
    assert (seq, t, src, sev, payload) == (4, 99, 2, 1, {"kind": "fault", "reason": "watchdog"})


def test_sequence_tracker_counts_loss_duplicates_late_and_wrap():
    tr = SequenceTracker()
    for s in [1, 2, 3, 3, 6, 5, 7]:
        tr.accept(s)
    assert (tr.accepted, tr.lost, tr.duplicated, tr.late) == (5, 2, 1, 1)
    tr = SequenceTracker()
    for s in [2**32 - 2, 2**32 - 1, 0, 1, 3]:
        assert tr.accept(s)
    assert tr.lost == 1 and tr.late == 0
    tr.rejected("crc")
    assert tr.as_dict()["rejected"] == {"crc": 1}


def test_sequence_tracker_restart_rule():
    """With restart_seq (an RDT stream begins at 1) an out-of-turn 1 is a restart, not a late
    datagram or a gap; without it, the same 1 is late; a duplicate 1 stays a duplicate."""
    got = []
    tr = SequenceTracker(restart_seq=1)
    for s in [5, 6, 1, 2, 2, 10, 1]:
        got.append(tr.accept(s))
    assert got == [True, True, True, True, False, True, True]
    assert (tr.restarts, tr.lost, tr.duplicated, tr.late, tr.last) == (2, 7, 1, 0, 1)
    plain = SequenceTracker()
    assert [plain.accept(s) for s in [5, 6, 1]] == [True, True, False] and plain.late == 1 and plain.restarts == 0
    tr.reset()
    assert tr.accept(1000) and tr.last == 1000 and tr.lost == 7


def test_stream_publisher_subscriber_loopback_and_dead_subscriber_does_not_block():
    cols = ["t", "x"]
    pub = Publisher(cols, source=1)
    sub = Subscriber([pub.address])
    sub.renew()
    time.sleep(0.05)
    for i in range(50):
        pub.publish((i * 1e-3, float(i)))
    got = [item for item in sub.receive(timeout_s=0.3)]
    frames = [g for g in got if g[0] == "frame"]
    assert len(frames) == 50
    assert frames[0][2] == cols and frames[-1][3].values == (0.049, 49.0)
    pub.event({"kind": "fault", "reason": "test"})
    evs = [g for g in sub.receive(timeout_s=0.2) if g[0] == "event"]
    assert evs and evs[0][3]["reason"] == "test"
    # the subscriber goes away without a word: publishing stays fast and never raises
    sub.close()
    attempts0 = pub.sent + pub.dropped
    assert pub.sock.getblocking() is False  # a publish never waits on a peer
    for i in range(2000):
        pub.publish((0.0, 0.0))
    # its lease still runs, so every row was sent to it or counted as dropped, none raised
    assert len(pub.subscribers) == 1
    assert pub.sent + pub.dropped - attempts0 >= 2000
    pub.close()


def test_publisher_bound_to_loopback_by_default():
    pub = Publisher(["t"])
    assert pub.address[0] == "127.0.0.1"
    pub.close()


def test_recorder_round_trip_and_parquet(tmp_path):
    cols = ["t", "a"]
    rec = StreamRecorder(tmp_path / "x.arrows", cols, capacity=7)
    for i in range(100):
        rec.append((i * 1e-3, i * 2.0))
    rec.close()
    t = read_stream_file(tmp_path / "x.arrows")
    assert t.num_rows == 100 and t.column("a").to_pylist()[-1] == 198.0
    assert stream_to_parquet(tmp_path / "x.arrows", tmp_path / "x.parquet") == 100


def test_preallocated_recorder_round_trip_overflow_and_compaction(tmp_path):
    cols = ["k", "a", "b"]
    path = tmp_path / "p.arrows"
    rec = StreamRecorder(path, cols, rows=50, capacity=7, meta={"unit": "x"})
    big = path.stat().st_size
    assert big > 50 * 3 * 8  # the 50 rows are in the file from the start
    for i in range(30):
        rec.append(np.array([i, 2.0 * i, -1.0 * i]))
    t = read_stream_file(path)  # while it runs: exactly the rows written so far
    assert t.num_rows == 30 and t.column_names == cols and t.column("a").to_pylist()[-1] == 58.0
    for i in range(30, 80):  # 30 more than preallocated: they go to flushed batches
        rec.append(np.array([i, 2.0 * i, -1.0 * i]))
    rec.close()
    t = read_stream_file(path)
    assert t.num_rows == 80 and t.column("k").to_pylist() == list(range(80))
    assert t.column("b").to_pylist() == [-1.0 * i for i in range(80)]
    assert (t.schema.metadata or {})[b"sdhs.unit"] == b"x"
    import pyarrow.ipc as ipc

    with open(path, "rb") as f:  # compacted at the clean close: one batch of the 80 rows
        batches = list(ipc.open_stream(f))
    assert [b.num_rows for b in batches] == [80]
    with pytest.raises(ValueError, match="recorder.rows"):
        StreamRecorder(tmp_path / "bad.arrows", cols, rows=0)


def test_preallocated_recorder_loses_nothing_on_kill_9(tmp_path):
    path = tmp_path / "m.arrows"
    code = textwrap.dedent(
        f"""
        import sys, numpy as np
        from sdhs.telemetry.recorder import StreamRecorder
        rec = StreamRecorder({str(path)!r}, ["k", "v"], rows=100_000)
        row = np.zeros(2)
        for i in range(1000):
            row[0], row[1] = i, 3.0 * i
            rec.append(row)
        print("appended 1000", flush=True)
        sys.stdin.readline()  # hold, never closing the recorder
        """
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "appended 1000"
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    t = read_stream_file(path)
    assert t.column("k").to_pylist() == list(range(1000))  # every row, none lost, none extra
    assert t.column("v").to_pylist() == [3.0 * i for i in range(1000)]


def test_recorder_survives_kill_9_losing_at_most_100ms(tmp_path):
    path = tmp_path / "k.arrows"
    code = textwrap.dedent(
        f"""
        import time, sys
        from sdhs.telemetry.recorder import StreamRecorder
        rec = StreamRecorder({str(path)!r}, ["t", "wall"], flush_s=0.1)
        t0 = time.monotonic()
        print(repr(t0), flush=True)
        i = 0
        while True:
            rec.append((i * 1e-3, time.monotonic() - t0))
            i += 1
            if i == 200:
                print("go", flush=True)
            time.sleep(0.001)
        """
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        t0_child = float(p.stdout.readline())
        assert p.stdout.readline().strip() == "go"
        time.sleep(0.5)
        t_kill_rel = time.monotonic() - t0_child
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    t = read_stream_file(path)
    wall = np.asarray(t.column("wall"))
    assert t.num_rows > 200
    # rows are contiguous; the newest kept row is within ~0.1 s (+ scheduling) of the last one appended
    assert np.all(np.diff(np.asarray(t.column("t"))) > 0)
    # the writer appended until the kill; what is missing is at most one flush period
    # (0.1 s) plus the time the writer was not scheduled (slack 0.05 s on a loaded machine)
    assert wall[-1] >= t_kill_rel - 0.15, (wall[-1], t_kill_rel)
