"""The injected delay, jitter and stall faults (sdhs.distributed.faults): their parsing, the
held-datagram queue on real UDP sockets on 127.0.0.1 (a datagram never arrives before its delay;
a delay keeps the order; seeded jitter repeats), the pool's bound, the alarms, and the stall's
real pause. The realtime runs with these faults are in tests/test_units_faults.py."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sdhs.cli import main
from sdhs.distributed.faults import (
    FORMS,
    DelayLine,
    FaultLog,
    Stalls,
    describe_fault,
    fault_arg,
    parse_faults,
)
from sdhs.net import packets

pytestmark = pytest.mark.timing  # wall-clock bounds on loopback: make test runs it in its serial part

PERIOD_NS = 1_000_000
SIZE = packets.LOCATION.size


def _pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    return rx, tx


def _location(seq: int, t_send_ns: int) -> bytearray:
    buf = bytearray(SIZE)
    packets.pack_location(buf, seq, t_send_ns, t_send_ns, 0, 0, (0.0,) * 6, (0.0,) * 6)
    return buf


def _drain(rx, arrivals: list) -> None:
    """Read every datagram queued at rx: (seq, arrival - t_send in ns)."""
    while True:
        try:
            data = rx.recv(4096)
        except BlockingIOError:
            return
        now = time.monotonic_ns()
        loc = packets.unpack_location(data)
        arrivals.append((loc.seq, now - loc.t_send_ns))


def _run_ticks(line: DelayLine, rx, addr, n: int, period_ns: int = PERIOD_NS) -> list:
    """A sender's loop of n ticks on the real clock: each tick releases what is due and hands one
    location (seq = tick, stamped now) over; the receiver reads after each tick and at the end."""
    arrivals: list = []
    t0 = time.monotonic_ns()
    for k in range(n):
        while time.monotonic_ns() < t0 + k * period_ns:
            time.sleep(50e-6)
        now = time.monotonic_ns()
        line.release(now)
        line.send(_location(k, now), addr, k * period_ns * 1e-9, now)
        _drain(rx, arrivals)
    deadline = time.monotonic() + 2.0
    while line.held() and time.monotonic() < deadline:  # the sender keeps ticking until all is out
        time.sleep(period_ns * 1e-9)
        line.release(time.monotonic_ns())
        _drain(rx, arrivals)
    time.sleep(0.01)
    _drain(rx, arrivals)
    return arrivals


# ---- parsing ---------------------------------------------------------------------------------


def test_the_new_kinds_parse_to_their_links_units_and_windows():
    f = parse_faults(["delay=20@2:1", "delay-sample=5@0", "delay-location=3@1.5", "jitter=3", "jitter-sample=2@1:0.5",
                      "stall=30@4", "stall-scu=10@1.5"])
    assert f[0] == {"kind": "delay", "value": 20.0, "t": 2.0, "duration": 1.0, "links": ["sample", "location"]}
    assert f[1]["links"] == ["sample"] and f[1]["duration"] is None
    assert f[2]["links"] == ["location"]
    assert f[3] == {"kind": "jitter", "value": 3.0, "t": None, "duration": None, "links": ["sample", "location"]}
    assert f[4]["links"] == ["sample"] and (f[4]["t"], f[4]["duration"]) == (1.0, 0.5)
    assert f[5] == {"kind": "stall", "value": 30.0, "t": 4.0, "unit": "dcu"}
    assert f[6]["unit"] == "scu"
    assert describe_fault(f[0]) == "delay 20 ms on the sample and location links from 2 s for 1 s"
    assert describe_fault(f[1]) == "delay 5 ms on the sample link from 0 s"
    assert describe_fault(f[3]) == "jitter up to 3 ms on the sample and location links from 0 s"
    assert describe_fault(f[5]) == "stall of the DCU for 30 ms at 4 s"


def test_every_kind_goes_through_its_argument_and_back():
    items = ["packet-loss=0.1", "outage=0.1@0.5", "duplicate=0.05", "reorder=0.05", "corrupt=0.05", "nan-sample@1.5",
             "saturate@2", "kill-dcu@2", "delay=20@2:1", "delay-sample=0.123456789@0.3", "jitter=3", "jitter-location=2@1:0.25",
             "delay-location=1e-3@0", "jitter-sample=7@0:1e-3", "stall=30@4", "stall-scu=10@1.5"]
    assert {it.partition("=")[0].partition("@")[0] for it in items} == set(FORMS)
    for f in parse_faults(items):
        assert parse_faults([fault_arg(f)]) == [f], fault_arg(f)
        assert describe_fault(f)


@pytest.mark.parametrize("item, needle", [
    ("delay=abc", "the value after = must be a number"),
    ("delay=20", "needs a time"),
    ("delay=0@1", "MS > 0"),
    ("delay=2000@1", "<= 1000"),
    ("delay=20@-1", "the time must be >= 0"),
    ("delay=20@1:0", "the duration must be > 0"),
    ("delay=20@1:x", "the duration after : must be a number"),
    ("delay-sample=nan@1", "must be finite"),
    ("jitter", "MS > 0"),
    ("jitter=-2", "MS > 0"),
    ("stall=30", "needs a time"),
    ("stall=30@1:2", "the time after @ must be a number"),
    ("stall-scu=0@1", "MS > 0"),
    ("outage=0.1@0.5:1", "the time after @ must be a number"),
    ("packet-loss=0.1@3", "takes no time"),
    ("nan-sample=1@2", "takes no value"),
])
def test_a_bad_item_is_named_with_its_form(item, needle):
    with pytest.raises(ValueError) as e:
        parse_faults([item])
    text = str(e.value)
    kind = item.partition("=")[0].partition("@")[0]
    assert text.startswith(f"--fault {item}: ") and needle in text, text
    assert text.endswith(f"the form is {FORMS[kind]}") and "\n" not in text, text


def test_a_bad_fault_exits_2_with_one_line(tmp_path, capsys):
    for item in ("delay=abc", "jitter=0", "stall=30", "delay=5@1:-1", "bogus@1", "outage=0.1", "packet-loss=2", "nan-sample"):
        assert main(["hil", "paper", "--out", str(tmp_path / "o"), "--pacing", "realtime", "--fault", item]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: --fault {item}: ") and err.count("\n") == 1, err
    # faults need realtime pacing: lockstep waits for every tick's input
    assert main(["hil", "paper", "--out", str(tmp_path / "o"), "--fault", "nan-sample@1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --fault") and "realtime" in err and err.count("\n") == 1, err
    p = subprocess.run([Path(sys.executable).parent / "sdhs", "hil", "paper", "--out", str(tmp_path / "o"), "--pacing", "realtime",
                        "--fault", "delay=abc"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [p.stderr.strip()] and "Traceback" not in p.stderr
    assert p.stderr.startswith("error: --fault delay=abc: ") and "delay=MS@T[:S]" in p.stderr
    assert not (tmp_path / "o").exists()


# ---- the held-datagram queue on real sockets -------------------------------------------------


def test_a_delay_holds_each_datagram_at_least_its_delay_and_keeps_the_order():
    rx, tx = _pair()
    log = FaultLog("rig")
    # 5 ms on the datagrams handed over in [20 ms, 70 ms) of a 100-tick run
    line = DelayLine("sample", parse_faults(["delay-sample=5@0.02:0.05"]), SIZE, PERIOD_NS, tx, log=log)
    arrivals = _run_ticks(line, rx, rx.getsockname(), 100)
    seqs = [s for s, _ in arrivals]
    assert seqs == list(range(100)), seqs  # none lost, none reordered: a delay is a queue
    late = dict(arrivals)
    for k in range(20, 70):
        assert late[k] >= 5_000_000, (k, late[k])  # never before its delay
        assert late[k] < 5_000_000 + 50_000_000, (k, late[k])  # generous: a loaded host delays the sender's ticks
    s = line.stats()
    assert s["delayed"] >= 50 and s["delay_released"] + s["delay_flushed"] == s["delayed"]
    assert 5.0 <= s["delay_max_ms"] < 55.0 and s["delay_overflow"] == 0 and s["delay_held_max"] <= s["delay_pool"]
    assert [(a["t"], a["reason"]) for a in log.alarms] == [
        (pytest.approx(0.02), "injected: delay 5 ms on the sample link from 0.02 s for 0.05 s")]
    rx.close()
    tx.close()


def test_jitter_delays_each_datagram_up_to_its_bound_and_may_reorder():
    rx, tx = _pair()
    line = DelayLine("location", parse_faults(["jitter-location=4"]), SIZE, PERIOD_NS, tx, seed=7)
    arrivals = _run_ticks(line, rx, rx.getsockname(), 200)
    assert sorted(s for s, _ in arrivals) == list(range(200))  # all arrive
    assert [s for s, _ in arrivals] != list(range(200))  # some overtake others
    extra = [e for _, e in arrivals]
    assert min(extra) >= 0 and max(extra) < 4_000_000 + 50_000_000
    s = line.stats()
    assert s["delayed"] >= 150 and s["delay_max_ms"] < 54.0 and s["delay_overflow"] == 0
    rx.close()
    tx.close()


def _wire_order(seed: int, item: str = "jitter-location=4", n: int = 300) -> list[int]:
    """The order in which n locations arrive on a real socket through a DelayLine driven by a
    simulated clock (one tick per period): deterministic for a seed."""
    rx, tx = _pair()
    line = DelayLine("location", parse_faults([item]), SIZE, PERIOD_NS, tx, seed=seed)
    for k in range(n + 10):
        now = k * PERIOD_NS
        line.release(now)
        if k < n:
            line.send(_location(k, now), rx.getsockname(), k * 1e-3, now)
    line.flush(now)
    time.sleep(0.02)
    arrivals: list = []
    _drain(rx, arrivals)
    rx.close()
    tx.close()
    return [s for s, _ in arrivals]


def test_seeded_jitter_repeats_and_another_seed_differs():
    a, b, c = _wire_order(1), _wire_order(1), _wire_order(2)
    assert sorted(a) == list(range(300))
    assert a == b and a != c


def test_jitter_and_delay_on_a_simulated_clock_never_early_never_beyond_the_bound():
    """On a clock of exact ticks: each datagram goes out at the first tick at or after its due
    time: its extra latency lies in [delay, delay + jitter + one period)."""
    sent = []

    class Sock:
        def sendto(self, buf, addr):
            sent.append(packets.unpack_location(bytes(buf)).seq)

    line = DelayLine("sample", parse_faults(["delay=3@0.1:0.1", "jitter-sample=2@0.05:0.2"]), SIZE, PERIOD_NS, Sock(), seed=3)
    out_tick = {}
    for k in range(400):
        now = k * PERIOD_NS
        before = len(sent)
        line.release(now)
        line.send(_location(k, now), None, k * 1e-3, now)
        for s in sent[before:]:
            out_tick[s] = k
    assert sorted(out_tick) == list(range(400))
    for k, m in out_tick.items():
        t = k * 1e-3
        lo = 3 if 0.1 <= t < 0.2 else 0
        hi = lo + (2 if 0.05 <= t < 0.25 else 0) + 1
        if 0.2 <= t < 0.21:  # behind the delayed ones: the queue drains at the last one's due time
            lo, hi = 0, 3 + 2 + 1
        assert lo <= m - k <= hi, (k, m)
    assert line.stats()["delay_max_ms"] <= 6.0


def test_the_pool_is_bounded_and_a_full_pool_drops_and_counts():
    rx, tx = _pair()
    line = DelayLine("location", parse_faults(["delay-location=10@0"]), SIZE, PERIOD_NS, tx)
    assert line.capacity == 2 * 10 + 16
    for j in range(100):  # a burst in one tick: more than the pool holds
        line.send(_location(j, 0), rx.getsockname(), 0.0, 0)
        line.release(0)
    s = line.stats()
    assert s["delay_held_max"] == line.capacity and s["delay_overflow"] == 100 - line.capacity
    assert line.flush() == line.capacity and line.held() == 0
    time.sleep(0.01)
    arrivals: list = []
    _drain(rx, arrivals)
    assert [seq for seq, _ in arrivals] == list(range(line.capacity))  # the first ones, in order
    rx.close()
    tx.close()


def test_without_a_delay_or_jitter_of_its_link_a_line_sends_at_once():
    rx, tx = _pair()
    log = FaultLog("dcu")
    line = DelayLine("location", parse_faults(["delay-sample=5@0", "stall=30@1", "packet-loss=0.1"]), SIZE, PERIOD_NS, tx, log=log)
    assert not line.active and line.capacity == 0
    now = time.monotonic_ns()
    line.send(_location(1, now), rx.getsockname(), 0.0, now)
    time.sleep(0.01)
    arrivals: list = []
    _drain(rx, arrivals)
    assert [s for s, _ in arrivals] == [1] and line.stats()["delayed"] == 0 and log.alarms == []
    rx.close()
    tx.close()


# ---- stalls ----------------------------------------------------------------------------------


def test_a_stall_blocks_the_unit_once_for_its_time_and_is_logged():
    log = FaultLog("dcu")
    faults = parse_faults(["stall=30@0.005", "stall-scu=200@0.001"])  # the SCU's is not the DCU's
    stalls = Stalls(faults, "dcu", 1e-3, log)
    took = []
    for k in range(12):
        c0 = time.monotonic_ns()
        stalls.check(k)
        took.append(time.monotonic_ns() - c0)
    assert took[5] >= 30_000_000 and max(took[:5] + took[6:]) < 5_000_000, took
    assert log.alarms == [{"t": 0.005, "source": "dcu", "reason": "injected: stall of the DCU for 30 ms at 0.005 s"}]
    assert len(stalls.applied) == 1 and stalls.applied[0]["t_s"] == 0.005 and stalls.applied[0]["paused_ms"] >= 30.0


def test_a_stall_due_in_a_skipped_tick_happens_at_the_next_tick_run():
    slept = []
    stalls = Stalls(parse_faults(["stall-scu=20@0.010", "stall-scu=5@0.012"]), "scu", 1e-3, sleep=slept.append)
    for k in (0, 3, 9, 14, 15):  # ticks 10..13 skipped (a host stall)
        stalls.check(k)
    assert slept == [0.02, 0.005] and [a["t_s"] for a in stalls.applied] == [0.014, 0.014]
