"""ATI Net F/T RDT: codec (layout, round trip, fuzz), conversions, config page, server + own client.

Outside truths: byte strings written out by hand from the spec (docs/protocols/rdt.md),
exact unit factors (lbf, inch), and the server's own counters. Network tests use 127.0.0.1,
ephemeral ports, and every wait has a timeout.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdhs.net import rdt
from sdhs.net.rdt import (
    RECORD_SIZE,
    Calibration,
    Command,
    RdtDecodeError,
    counts_to_wrench,
    decode_record,
    decode_records,
    decode_request,
    encode_record,
    encode_request,
    parse_config_xml,
    render_config_xml,
    sequence_delta,
    wrench_to_counts,
)
from sdhs.net.rdt_client import RdtClient
from sdhs.net.rdt_server import HoldWrench, RdtServer, parse_wrench_arg, serve_hold_wrench

pytestmark = pytest.mark.timing  # wall-clock bounds on loopback: make test runs it in its serial part

u32 = st.integers(0, 2**32 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)
commands = st.sampled_from(list(Command))

# ---- layout against hand-written bytes ------------------------------------------------------


def test_request_layout_is_big_endian_magic_command_count():
    assert encode_request(Command.START_REALTIME, 0) == bytes.fromhex("1234 0002 00000000")
    assert encode_request(Command.SET_SOFTWARE_BIAS, 0x01020304) == bytes.fromhex("1234 0042 01020304")
    assert encode_request(Command.STOP) == bytes.fromhex("1234 0000 00000000")
    assert encode_request(Command.START_BUFFERED, 7) == bytes.fromhex("1234 0003 00000007")
    assert encode_request(Command.RESET_THRESHOLD_LATCH) == bytes.fromhex("1234 0041 00000000")


def test_record_layout():
    data = encode_record(1, 2, 0x80000001, (1, -1, 256, -256, 2**31 - 1, -(2**31)))
    expected = bytes.fromhex(
        "00000001 00000002 80000001 00000001 ffffffff 00000100 ffffff00 7fffffff 80000000"
    )
    assert len(data) == RECORD_SIZE == 36
    assert data == expected
    rec = decode_record(expected)
    assert rec.rdt_sequence == 1 and rec.ft_sequence == 2 and rec.status == 0x80000001
    assert rec.counts == (1, -1, 256, -256, 2**31 - 1, -(2**31))


# ---- round trips -----------------------------------------------------------------------------


@given(commands, u32)
def test_request_round_trip(command, count):
    req = decode_request(encode_request(command, count))
    assert req.command == command and req.sample_count == count


@given(u32, u32, u32, st.tuples(i32, i32, i32, i32, i32, i32))
def test_record_round_trip(seq, ft, status, counts):
    rec = decode_record(encode_record(seq, ft, status, counts))
    assert (rec.rdt_sequence, rec.ft_sequence, rec.status, rec.counts) == (seq, ft, status, counts)


@given(st.lists(st.tuples(u32, u32, u32, st.tuples(i32, i32, i32, i32, i32, i32)), min_size=1, max_size=40))
def test_buffered_datagram_round_trip(records):
    data = b"".join(encode_record(*r) for r in records)
    out = decode_records(data)
    assert [(r.rdt_sequence, r.ft_sequence, r.status, r.counts) for r in out] == records


# ---- fuzzing: never anything but a result or RdtDecodeError -----------------------------------


@settings(max_examples=400)
@given(st.binary(max_size=64))
def test_decode_request_fuzz(data):
    try:
        req = decode_request(data)
    except RdtDecodeError as e:
        if len(data) != 8:
            assert e.reason == "length"
        elif data[:2] != b"\x12\x34":
            assert e.reason == "header"
        else:
            assert e.reason == "command"
            assert struct.unpack(">H", data[2:4])[0] not in {int(c) for c in Command}
        return
    assert len(data) == 8 and data[:2] == b"\x12\x34" and req.command in set(Command)


@settings(max_examples=400)
@given(st.binary(max_size=200))
def test_decode_record_fuzz(data):
    try:
        decode_record(data)
        assert len(data) == 36
    except RdtDecodeError as e:
        assert e.reason == "length" and len(data) != 36
    try:
        recs = decode_records(data)
        assert len(data) > 0 and len(data) % 36 == 0 and len(recs) == len(data) // 36
    except RdtDecodeError as e:
        assert e.reason == "length" and (len(data) == 0 or len(data) % 36 != 0)


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"", "length"),
        (bytes.fromhex("1234 0002 000000"), "length"),  # short
        (bytes.fromhex("1234 0002 00000000 00"), "length"),  # long
        (bytes.fromhex("4321 0002 00000000"), "header"),  # wrong magic (little-endian)
        (bytes.fromhex("1234 0004 00000000"), "command"),  # multi-unit sync: not supported
        (bytes.fromhex("1234 ffff 00000000"), "command"),
    ],
)
def test_decode_request_errors(data, reason):
    with pytest.raises(RdtDecodeError) as ei:
        decode_request(data)
    assert ei.value.reason == reason
    assert isinstance(ei.value, ValueError)


def test_encode_validation():
    with pytest.raises(ValueError, match=r"^rdt\.command:"):
        encode_request(0x0004)
    with pytest.raises(ValueError, match=r"^rdt\.sample_count:"):
        encode_request(Command.START_REALTIME, 2**32)
    with pytest.raises(ValueError, match=r"^rdt\.counts:"):
        encode_record(1, 1, 0, (2**31, 0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match=r"^rdt\.rdt_sequence:"):
        encode_record(-1, 1, 0, (0,) * 6)


def test_sequence_delta():
    assert sequence_delta(5, 4) == 1
    assert sequence_delta(0, 2**32 - 1) == 1  # wrap
    assert sequence_delta(4, 4) == 0
    assert sequence_delta(3, 4) == 2**32 - 1  # older
    assert sequence_delta(10, 4) == 6


# ---- conversions -------------------------------------------------------------------------------


@given(
    st.lists(st.floats(-2000.0, 2000.0, allow_nan=False), min_size=3, max_size=3),
    st.lists(st.floats(-200.0, 200.0, allow_nan=False), min_size=3, max_size=3),
    st.floats(1e3, 1e6),
    st.floats(1e3, 1e7),
)
def test_counts_round_trip_within_half_a_count(force, torque, cpf, cpt):
    cal = Calibration(cpf, cpt)
    w = tuple(force) + tuple(torque)
    counts, sat = wrench_to_counts(w, cal)
    assert not sat
    back = counts_to_wrench(counts, cal)
    for i in range(3):
        assert abs(back[i] - w[i]) <= 0.5 / cpf * (1 + 1e-9)
        assert abs(back[3 + i] - w[3 + i]) <= 0.5 / cpt * (1 + 1e-9)


def test_unit_factors_against_definitions():
    lbf = 0.45359237 * 9.80665  # avoirdupois pound x standard gravity (exact definitions)
    cal = Calibration(1000.0, 1000.0, "lbf", "lbf-in")
    counts, _ = wrench_to_counts((lbf, 2 * lbf, 0, lbf * 0.0254, 0, -3 * lbf * 0.0254), cal)
    assert counts == (1000, 2000, 0, 1000, 0, -3000)
    cal = Calibration(10.0, 10.0, "kN", "N-mm")
    counts, _ = wrench_to_counts((1000.0, 0, 0, 0.001, 0, 0), cal)
    assert counts == (10, 0, 0, 10, 0, 0)
    # ATI's spellings map to the canonical units
    assert Calibration(1, 1, "N", "Nm").torque_unit == "N-m"
    assert Calibration(1, 1, "N", "Nmm").torque_unit == "N-mm"


def test_saturation_and_calibration_validation():
    cal = Calibration(1e6, 1e6)
    counts, sat = wrench_to_counts((3000.0, -3000.0, 0, 0, 0, 0), cal)
    assert sat and counts[0] == 2**31 - 1 and counts[1] == -(2**31)
    assert rdt.max_wrench(cal) == pytest.approx(((2**31 - 1) / 1e6, (2**31 - 1) / 1e6))
    with pytest.raises(ValueError, match=r"^rdt\.counts_per_force:"):
        Calibration(0.0, 1.0)
    with pytest.raises(ValueError, match=r"^rdt\.torque_unit:"):
        Calibration(1.0, 1.0, "N", "furlong-N")
    with pytest.raises(ValueError, match=r"^rdt\.wrench:"):
        wrench_to_counts((1.0, 2.0), cal)


# ---- configuration page --------------------------------------------------------------------------


@pytest.mark.parametrize("fu", sorted(rdt.FORCE_UNIT_N))
@pytest.mark.parametrize("tu", sorted(rdt.TORQUE_UNIT_NM))
def test_config_xml_round_trip(fu, tu):
    cal = Calibration(123456.0, 7.5, fu, tu)
    xml = render_config_xml(cal)
    assert parse_config_xml(xml) == cal
    # the fields pynetft needs appear exactly once each
    for tag in ("prodname", "cfgcpf", "cfgcpt", "scfgfu", "scfgtu"):
        assert xml.count(f"<{tag}>".encode()) == 1


def test_config_xml_units_from_codes_and_errors():
    body = b"<netft><cfgcpf>1000</cfgcpf><cfgcpt>2000</cfgcpt><cfgfu>1</cfgfu><cfgtu>4</cfgtu></netft>"
    assert parse_config_xml(body) == Calibration(1000, 2000, "lbf", "N-mm")
    body = b"<netft><cfgcpf>1000000</cfgcpf><cfgcpt>1000000</cfgcpt><scfgfu>N</scfgfu><scfgtu>Nm</scfgtu></netft>"
    assert parse_config_xml(body) == Calibration(1e6, 1e6, "N", "N-m")
    with pytest.raises(ValueError, match=r"^rdt\.config\.cfgcpt: missing"):
        parse_config_xml(b"<netft><cfgcpf>1</cfgcpf></netft>")
    with pytest.raises(ValueError, match=r"^rdt\.config:"):
        parse_config_xml(b"<netft><cfgcpf>1</netft>")
    with pytest.raises(ValueError, match=r"^rdt\.config\.cfgfu:"):
        parse_config_xml(b"<netft><cfgcpf>1</cfgcpf><cfgcpt>1</cfgcpt><cfgfu>9</cfgfu><cfgtu>3</cfgtu></netft>")


# ---- server + own client -----------------------------------------------------------------------

WRENCH = (10.5, -3.25, 100.0, 0.5, -0.125, 2.0)
CAL = Calibration(1_000_000.0, 1_000_000.0)


def expected_counts(w, cal=CAL):
    return tuple(int(round(v * s)) for v, s in zip(w, cal.scale_si_to_counts()))


@pytest.fixture
def box():
    src = HoldWrench(WRENCH)
    server = RdtServer(src, rdt_port=0, http_port=0, calibration=CAL)
    server.start()
    server.source = src
    try:
        yield server
    finally:
        server.close()


@pytest.fixture
def client(box):
    c = RdtClient("127.0.0.1", box.rdt_port, box.http_port, timeout_s=0.5)
    try:
        yield c
    finally:
        c.close()


def wait_for(pred, timeout_s=2.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def test_constant_wrench_read_back_exactly(box, client):
    cal = client.fetch_calibration()
    assert cal == CAL
    client.start()
    samples = client.read(50, 0.5)
    client.stop()
    assert len(samples) == 50
    for s in samples:
        assert s.counts == expected_counts(WRENCH)
        assert s.status == 0
        for got, want in zip(s.wrench, WRENCH):
            assert abs(got - want) <= 1.0 / 1e6


def test_sequence_numbers_consecutive_from_one(box, client):
    client.fetch_calibration()
    client.start()
    samples = client.read(200, 0.5)
    client.stop()
    assert [s.rdt_sequence for s in samples] == list(range(1, 201))
    ft = np.array([s.ft_sequence for s in samples])
    assert np.all(np.diff(ft) == 1)
    st_ = client.stats()
    assert st_["lost"] == 0 and st_["duplicated"] == 0 and st_["out_of_order"] == 0 and st_["malformed"] == 0


def test_sample_count_honoured(box, client):
    client.fetch_calibration()
    client.start(25)
    samples = client.read(100, 0.3)
    assert len(samples) == 25
    assert samples[-1].rdt_sequence == 25
    assert client.receive(0.1) is None
    assert box.stats()["records_sent"] == 25 and not box.stats()["streaming"]
    # a new start restarts the sequence at 1 while ft_sequence goes on
    client.start(3)
    again = client.read(3, 0.3)
    assert [s.rdt_sequence for s in again] == [1, 2, 3]
    assert again[0].ft_sequence == samples[-1].ft_sequence + 1


def test_stop_stops_the_stream(box, client):
    client.fetch_calibration()
    client.start()
    assert len(client.read(20, 0.5)) == 20
    client.stop()
    assert wait_for(lambda: not box.stats()["streaming"])
    sent = box.stats()["records_sent"]
    time.sleep(0.05)
    assert box.stats()["records_sent"] == sent
    # drain what was in flight, then silence
    for _ in range(2000):
        if client.receive(0.05) is None:
            break
    assert client.receive(0.05) is None


def test_stream_rate_is_about_1khz(box, client):
    client.fetch_calibration()
    client.start()
    client.read(10, 0.5)
    t0 = time.monotonic()
    got = 0
    while time.monotonic() - t0 < 0.5 and got < 5000:
        if client.receive(0.1) is not None:
            got += 1
    client.stop()
    assert 350 < got < 650, got


def test_software_bias_subtracts_current_reading(box, client):
    client.fetch_calibration()
    client.start()
    assert client.receive(0.5) is not None
    client.bias()
    assert wait_for(lambda: box.stats()["requests"]["set_software_bias"] == 1)
    assert box.stats()["bias_counts"] == list(expected_counts(WRENCH))
    client.start()  # fresh stream: every record now carries the biased value
    s = client.read(5, 0.5)
    assert all(x.counts == (0, 0, 0, 0, 0, 0) for x in s)
    box.source.set((11.5, -3.25, 100.0, 0.5, -0.125, 2.0))
    assert wait_for(lambda: (r := client.receive(0.2)) is not None and r.counts[0] == 1_000_000)
    client.stop()


def test_buffered_streaming_packs_records():
    src = HoldWrench(WRENCH)
    with RdtServer(src, rdt_port=0, http_port=None, calibration=CAL, buffer_size=4) as server:
        with RdtClient("127.0.0.1", server.rdt_port, None, calibration=CAL) as c:
            c.start(10, buffered=True)
            samples = c.read(20, 0.3)
            assert [s.rdt_sequence for s in samples] == list(range(1, 11))
            assert server.stats()["datagrams_sent"] == 3  # 4 + 4 + 2
            assert c.stats()["datagrams"] == 3


def test_per_request_mode_answers_at_once():
    src = HoldWrench(WRENCH)
    with RdtServer(src, rdt_port=0, http_port=None, calibration=CAL, mode="per_request") as server:
        with RdtClient("127.0.0.1", server.rdt_port, None, calibration=CAL) as c:
            c.start(3)
            assert [s.rdt_sequence for s in c.read(3, 0.3)] == [1, 2, 3]
            assert c.receive(0.05) is None
            c.start(0)  # 0 counts as one in per-request mode
            assert len(c.read(5, 0.1)) == 1
            assert server.stats()["records_sent"] == 4


def test_malformed_requests_are_dropped_and_counted(box, client):
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        dest = ("127.0.0.1", box.rdt_port)
        raw.sendto(b"x", dest)
        raw.sendto(bytes.fromhex("1234 0002 00000000 ff"), dest)
        raw.sendto(bytes(3000), dest)
        raw.sendto(bytes.fromhex("4321 0002 00000000"), dest)
        raw.sendto(bytes.fromhex("1234 0004 00000000"), dest)
        raw.sendto(bytes.fromhex("1234 0041 00000000"), dest)  # valid: reset threshold latch
        assert wait_for(
            lambda: sum(box.stats()["malformed"].values()) == 5 and box.stats()["requests"]["reset_threshold_latch"] == 1
        )
        assert box.stats()["malformed"] == {"length": 3, "header": 1, "command": 1}
    finally:
        raw.close()
    client.fetch_calibration()
    client.start(5)
    assert len(client.read(5, 0.5)) == 5  # still serving


def test_http_page_and_404(box):
    import urllib.error
    import urllib.request

    with urllib.request.urlopen(f"http://127.0.0.1:{box.http_port}/netftapi2.xml", timeout=1.0) as r:
        body = r.read()
        assert r.status == 200
    assert parse_config_xml(body) == CAL
    with pytest.raises(urllib.error.HTTPError) as ei:
        urllib.request.urlopen(f"http://127.0.0.1:{box.http_port}/other.xml", timeout=1.0)
    assert ei.value.code == 404


def test_fetch_calibration_unreachable_times_out():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now
    with RdtClient("127.0.0.1", 1, port, http_timeout_s=0.5) as c:
        with pytest.raises(ConnectionError):
            c.fetch_calibration()


def test_server_close_is_bounded_and_idempotent():
    server = RdtServer(HoldWrench(), rdt_port=0, http_port=0).start()
    server.close()
    server.close()
    assert not any(t.name.startswith(f"rdt-udp-{server.rdt_port}") and t.is_alive() for t in threading.enumerate())


def test_server_validation_and_port_conflict(box):
    with pytest.raises(ValueError, match=r"^rdt_server\.rate_hz:"):
        RdtServer(HoldWrench(), rdt_port=0, http_port=None, rate_hz=0)
    with pytest.raises(ValueError, match=r"^rdt_server\.mode:"):
        RdtServer(HoldWrench(), rdt_port=0, http_port=None, mode="fast")
    with pytest.raises(ValueError, match=r"^rdt_server\.buffer_size:"):
        RdtServer(HoldWrench(), rdt_port=0, http_port=None, buffer_size=41)
    with pytest.raises(OSError, match=r"rdt_server\.rdt_port: cannot bind"):
        RdtServer(HoldWrench(), rdt_port=box.rdt_port, http_port=None)


# ---- own client against a scripted box: sequence bookkeeping -----------------------------------


def test_client_counts_lost_duplicated_out_of_order_and_malformed():
    fake = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fake.bind(("127.0.0.1", 0))
    fake.settimeout(1.0)
    try:
        with RdtClient("127.0.0.1", fake.getsockname()[1], None, calibration=CAL, timeout_s=0.3) as c:
            c.start()
            req, addr = fake.recvfrom(64)
            assert decode_request(req).command == Command.START_REALTIME
            counts = (1, 2, 3, 4, 5, 6)
            for seq in (1, 2, 3, 5, 5, 4, 6):
                fake.sendto(encode_record(seq, 100 + seq, 0, counts), addr)
            fake.sendto(b"\x00" * 10, addr)
            fake.sendto(b"\x00" * 37, addr)
            fake.sendto(encode_record(7, 107, 0, counts), addr)
            got = c.read(20, 0.3)
            assert [s.rdt_sequence for s in got] == [1, 2, 3, 5, 6, 7]
            s = c.stats()
            assert (s["received"], s["lost"], s["duplicated"], s["out_of_order"], s["malformed"]) == (6, 1, 1, 1, 2)
            assert got[0].wrench == pytest.approx(counts_to_wrench(counts, CAL))
    finally:
        fake.close()


def test_receive_into_writes_newest_wrench(box):
    with RdtClient("127.0.0.1", box.rdt_port, box.http_port) as c:
        c.fetch_calibration()
        out = np.zeros(6)
        c.start(30)
        assert wait_for(lambda: box.stats()["records_sent"] == 30 and not box.stats()["streaming"])
        seq = c.receive_into(out, 0.5)  # all 30 are queued: drains them, keeps the newest
        assert seq == 30
        assert np.allclose(out, WRENCH, atol=1e-6, rtol=0)
        assert c.stats()["received"] == 30 and c.stats()["lost"] == 0
        out[:] = -1.0
        assert c.receive_into(out, 0.05) == -1  # timeout: out untouched
        assert np.all(out == -1.0)


# ---- the CLI entry point --------------------------------------------------------------------


def test_serve_hold_wrench_serves_until_stopped():
    ready: list[RdtServer] = []
    stop = threading.Event()
    result: dict = {}
    t = threading.Thread(
        target=lambda: result.update(
            serve_hold_wrench("1,2,3,0.1,0.2,0.3", rdt_port=0, http_port=0, counts_per_force=1e5, counts_per_torque=1e6, on_ready=ready.append, stop_event=stop)
        ),
        daemon=True,
    )
    t.start()
    assert wait_for(lambda: bool(ready))
    srv = ready[0]
    with RdtClient("127.0.0.1", srv.rdt_port, srv.http_port) as c:
        cal = c.fetch_calibration()
        assert (cal.counts_per_force, cal.counts_per_torque) == (1e5, 1e6)
        c.start(10)
        s = c.read(10, 0.5)
    stop.set()
    t.join(3.0)
    assert not t.is_alive()
    assert len(s) == 10 and s[0].counts == (100000, 200000, 300000, 100000, 200000, 300000)
    assert result["records_sent"] == 10


def test_serve_hold_wrench_duration_and_validation():
    t = time.monotonic()
    stats = serve_hold_wrench((0, 0, 0, 0, 0, 0), rdt_port=0, http_port=None, duration_s=0.1)
    assert time.monotonic() - t >= 0.1 - 1e-3 and stats["records_sent"] == 0  # it served its duration
    with pytest.raises(ValueError, match=r"^rig\.hold_wrench: exceeds"):
        serve_hold_wrench((3000.0, 0, 0, 0, 0, 0), rdt_port=0, http_port=None, duration_s=0.1)
    with pytest.raises(ValueError, match=r"^rig\.hold_wrench:"):
        parse_wrench_arg("1,2,3")
    with pytest.raises(ValueError, match=r"^rig\.hold_wrench:"):
        parse_wrench_arg("1,2,3,4,5,x")
    assert parse_wrench_arg(" 1, -2.5,3e2,0,0,1") == (1.0, -2.5, 300.0, 0.0, 0.0, 1.0)


def test_http_page_shows_the_current_reading_without_a_client(box):
    """A real box's runft shows the running reading at all times, streamed or not."""
    import re
    import urllib.request

    def runft():
        with urllib.request.urlopen(f"http://127.0.0.1:{box.http_port}/netftapi2.xml", timeout=1.0) as r:
            return [int(v) for v in re.search(rb"<runft>([^<]*)</runft>", r.read()).group(1).split()]

    expect, _ = wrench_to_counts(WRENCH, CAL)
    assert runft() == list(expect) and any(expect)  # no client has streamed yet
    box.source.set((1.0, -2.0, 3.5, 0.1, 0.0, -0.25))
    assert runft() == [1_000_000, -2_000_000, 3_500_000, 100_000, 0, -250_000]
