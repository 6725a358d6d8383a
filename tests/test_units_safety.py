"""Link reception (rejections, duplicates, out-of-order, stale, watchdog), the platform state
machine and fault parsing, in-process on loopback."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from sdhs.net import packets
from sdhs.distributed.faults import FaultLog, SendFaults, parse_faults
from sdhs.distributed.links import LinkReceiver
from sdhs.distributed.safety import PlatformStateMachine

pytestmark = pytest.mark.timing  # wall-clock bounds on loopback: make test runs it in its serial part

S = packets.PlatformState


def _pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return rx, tx


def _loc(seq, t_send=None):
    buf = bytearray(packets.LOCATION.size)
    packets.pack_location(buf, seq, time.monotonic_ns() if t_send is None else t_send, 0, 0, 0, (1.0,) * 6, (0.0,) * 6)
    return buf


def _drain(r, n_expected, timeout_s=2.0):
    got = []
    deadline = time.monotonic() + timeout_s
    while r.tracker.received < n_expected and time.monotonic() < deadline:
        m = r.poll()
        if m is not None:
            got.append(m.seq)
        time.sleep(0.001)
    return got


def test_rejections_duplicates_late_and_stale_are_counted():
    rx, tx = _pair()
    try:
        r = LinkReceiver("location", rx, packets.unpack_location, stale_ns=50_000_000)
        addr = rx.getsockname()
        bad = _loc(7)
        bad[40] ^= 0x01  # checksum mismatch
        for d in (_loc(1), _loc(2), _loc(2), _loc(5), _loc(4), bad, b"xx", _loc(6, t_send=time.monotonic_ns() - 10**9)):
            tx.sendto(bytes(d), addr)
        _drain(r, 8)
        d = r.stats()
        assert d["received"] == 8
        assert d["accepted"] == 3  # 1, 2, 5
        assert d["duplicated"] == 1 and d["late"] == 1 and d["lost"] == 2  # 3 and 4 never accepted in order
        assert d["rejected"] == {"crc": 1, "length": 1}
        assert d["stale"] == 1
        assert r.latest.seq == 5
    finally:
        rx.close()
        tx.close()


def test_watchdog_trips_after_n_missing_periods_once():
    rx, tx = _pair()
    try:
        r = LinkReceiver("location", rx, packets.unpack_location, watchdog_periods=20)
        assert not any(r.period(False) for _ in range(50))  # not armed before the first datagram
        tx.sendto(bytes(_loc(1)), rx.getsockname())
        _drain(r, 1)
        trips = [r.period(False) for _ in range(25)]
        assert trips.index(True) == 19 and sum(trips) == 1
        assert r.missing == 25 and r.tripped
    finally:
        rx.close()
        tx.close()


def _sm():
    return PlatformStateMachine(1.0, 2.0, 0.5, 0.001, [1.5] * 6, FaultLog("rig"))


def test_state_machine_sequence_parking_settled():
    sm = _sm()
    legs = [1.5] * 6
    rest = [0.0] * 6
    states = []
    for k in range(5):
        assert sm.command(S.ENGAGED, 0, legs, legs, rest, k * 1e-3, k) == (k >= 0)
        states.append(sm.state)
    assert states == [S.ENGAGING, S.NEUTRAL_HOLD, S.RAMP, S.ENGAGED, S.ENGAGED]
    assert sm.command(S.PARKING, 0, legs, legs, rest, 0.01, 5)
    assert sm.state == S.PARKING
    sm.after_tick(legs, rest, 0.011)
    assert sm.state == S.SETTLED
    assert [h[1] for h in sm.history] == ["idle", "engaging", "neutral_hold", "ramp", "engaged", "parking", "settled"]


def test_faults_latch_until_reset_at_rest_never_resume():
    sm = _sm()
    legs = [1.5] * 6
    rest = [0.0] * 6
    sm.command(S.ENGAGED, 0, legs, legs, rest, 0.0, 0)
    # a jump of 1 mm in one tick exceeds 0.5 m/s x 1 ms
    assert not sm.command(S.ENGAGED, 0, [1.501] + legs[1:], legs, rest, 0.001, 1)
    assert sm.state == S.FAULT and sm.fault_bits == packets.FaultBits.INVALID_COMMAND
    # the same jump over 2 ticks of the SCU (0.5 mm/tick allowed x 2) would be valid, but a fault stays latched
    for k in range(2, 50):
        assert not sm.command(S.ENGAGED, 0, legs, legs, rest, k * 1e-3, k)
        assert sm.state == S.FAULT
    # reset refused while the legs move, accepted at rest
    assert not sm.command(S.ENGAGED, 1, legs, legs, [0.1] + rest[1:], 0.05, 50)
    assert sm.state == S.FAULT
    sm.command(S.ENGAGED, 1, legs, legs, rest, 0.051, 51)
    assert sm.state == S.IDLE and sm.fault_bits == 0
    # stroke
    assert not sm.command(S.ENGAGED, 0, [2.0001] + legs[1:], legs, rest, 0.06, 52)
    assert sm.fault_bits & packets.FaultBits.STROKE
    assert [f["reason"].split()[0] for f in sm.log.faults] == ["command", "command"]


def test_step_limit_scales_with_missing_ticks():
    sm = _sm()
    legs = [1.5] * 6
    sm.command(S.ENGAGED, 0, legs, legs, [0.0] * 6, 0.0, 0)
    assert sm.command(S.ENGAGED, 0, [1.5009] + legs[1:], legs, [0.0] * 6, 0.003, 3)  # 0.9 mm in 3 ticks (1.5 allowed)
    assert sm.state != S.FAULT


def test_parse_faults_and_send_faults():
    f = parse_faults(["packet-loss=0.25", "outage=0.1@0.5", "nan-sample@1.5", "kill-dcu@2"])
    assert f[1] == {"kind": "outage", "value": 0.1, "t": 0.5}
    for bad in ("x@1", "outage=0.1", "packet-loss=1.5", "nan-sample", "kill-dcu@-1", "packet-loss=a"):
        with pytest.raises(ValueError, match=r"^--fault"):
            parse_faults([bad])
    sf = SendFaults(f)
    buf = bytearray(_loc(1))
    n = [sf.copies(0.5 + i * 1e-3, buf, len(buf)) for i in range(100)]
    assert n == [0] * 100  # inside the outage
    n = [sf.copies(1.0, buf, len(buf)) for _ in range(4000)]
    assert 0.22 < n.count(0) / 4000 < 0.28


def test_send_faults_reorder_sends_the_held_datagram_after_the_next():
    sf = SendFaults(parse_faults(["reorder=1"]))
    a, b = bytearray(_loc(1)), bytearray(_loc(2))
    assert sf.copies(0.0, a, len(a)) == 0 and sf.released() is None  # held back
    assert sf.copies(0.001, b, len(b)) == 1  # the next one goes out first ...
    late = sf.released()
    assert late == bytes(a) and sf.released() is None  # ... then the held one, once
    assert sf.stats()["reordered"] == 1
    # on the wire: the receiver counts it late and drops it, the newer one is used
    rx, tx = _pair()
    r = LinkReceiver("location", rx, packets.unpack_location)
    tx.sendto(b, rx.getsockname())
    tx.sendto(late, rx.getsockname())
    assert _drain(r, 2) == [2]
    assert r.tracker.late == 1 and r.tracker.accepted == 1


def _command(seq, flags, legs, mode=S.ENGAGED):
    buf = bytearray(packets.COMMAND.size)
    packets.pack_command(buf, seq, time.monotonic_ns(), 0, mode, flags, legs, (0.0,) * 6)
    return bytes(buf)


def test_reset_over_the_network_only_at_rest_and_never_resumes_by_itself():
    """Commands over a real UDP socket into the platform adapter: a latched fault holds through
    valid commands, a reset flag is refused while the legs move, accepted at rest, and then the
    platform starts again from idle through the engage sequence (no jump back to engaged)."""
    from sdhs.distributed.platform_adapter import FLAG_RESET, PlatformAdapter

    rx, tx = _pair()
    scu = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    scu.bind(("127.0.0.1", 0))
    sm = _sm()
    ad = PlatformAdapter(rx, scu.getsockname(), sm, lockstep=False)
    legs = [1.5] * 6
    rest, moving = [0.0] * 6, [0.2] + [0.0] * 5
    to = rx.getsockname()

    def deliver(seq, flags, legs_cmd, rates_act, t):
        tx.sendto(_command(seq, flags, legs_cmd), to)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            before = ad.rx.tracker.received
            drive, done = ad.receive(seq, t, legs, rates_act)
            if ad.rx.tracker.received > before:
                return drive, done
            time.sleep(0.001)
        raise AssertionError("the command did not arrive")

    for k in range(5):
        drive, _ = deliver(k, 0, legs, rest, k * 1e-3)
        assert drive is not None
    assert sm.state == S.ENGAGED
    # a command that jumps 1 cm in one tick latches invalid_command: the platform stops driving
    drive, _ = deliver(5, 0, [1.51] + legs[1:], rest, 0.005)
    assert drive is None and sm.state == S.FAULT and sm.fault_bits & packets.FaultBits.INVALID_COMMAND
    for k in range(6, 30):  # valid commands do not clear it
        drive, _ = deliver(k, 0, legs, rest, k * 1e-3)
        assert drive is None and sm.state == S.FAULT
    drive, _ = deliver(30, FLAG_RESET, legs, moving, 0.030)  # reset while the legs move: refused
    assert drive is None and sm.state == S.FAULT
    drive, _ = deliver(31, FLAG_RESET, legs, rest, 0.031)  # at rest: accepted, back to idle
    assert drive is None and sm.state == S.IDLE and sm.fault_bits == 0
    states = []
    for k in range(32, 36):
        deliver(k, 0, legs, rest, k * 1e-3)
        states.append(sm.state)
    assert states == [S.ENGAGING, S.NEUTRAL_HOLD, S.RAMP, S.ENGAGED]
    # the status datagram carries the state and bits back to the SCU
    ad.send_status(36, time.monotonic_ns(), legs, rest)
    scu.settimeout(2.0)
    st = packets.unpack_status(scu.recv(4096))
    assert st.state == S.ENGAGED and st.fault_bits == 0
    for s_ in (rx, tx, scu):
        s_.close()


def test_unit_health_columns_follow_the_executive_record_and_the_trackers():
    from sdhs.distributed.health import UnitHealth
    from sdhs.net.sequence import LINK_COUNTERS
    from sdhs.realtime.executive import Executive, ExecutiveConfig

    class Rx:
        def __init__(self):
            from sdhs.net.sequence import SequenceTracker

            self.tracker = SequenceTracker()

    rx = Rx()
    h = UnitHealth(("sample",), [rx])
    assert h.columns[:5] == ["wake_latency_ns", "compute_ns", "cpu_ns", "overruns", "ticks_skipped"]
    assert h.columns[5:] == [f"link_sample_{c}" for c in LINK_COUNTERS]
    rows = []
    row = np.zeros(len(h.columns))

    def step(k):
        rx.tracker.accept(2 * k)  # every other sequence number missing: one lost per tick after the first
        if k == 3:
            rx.tracker.rejected("crc")
        h.fill(row, 0, k)
        rows.append(row.copy())
        t_end = time.perf_counter() + (0.0002 if k == 5 else 0.0)
        while time.perf_counter() < t_end:  # CPU-bound work in tick 5
            pass

    ex = Executive(ExecutiveConfig(pacing="afap"), 8)
    h.bind(ex)
    ex.run(step)
    rec = ex.record
    for k, r in enumerate(rows):
        assert r[0] == rec.wake_latency_ns[k]
        if k:
            assert r[1] == rec.compute_ns[k - 1] and r[2] == rec.cpu_ns[k - 1]
        assert r[3] == 0 and r[4] == 0
        bad = 1 if k >= 3 else 0  # the rejected datagram counts as received too
        assert r[5] == k + 1 + bad and r[6] == k + 1 and r[7] == k  # received, accepted, lost
        assert r[11] == bad  # rejected (total)
    assert rows[6][2] >= 150_000  # tick 5's 0.2 ms of CPU shows in the next row


def test_platform_check_judges_commands_by_the_stroke_and_legs_by_the_end_stops():
    """Commands are judged by the soft stroke (stroke_margin inside the hard one), actual legs by
    the end stops: an actual leg past the hard stroke but short of its end stop is reported
    (legs_within_hard_stroke false, by how much), not judged unsafe; a command outside the soft
    stroke, or a leg on its end stop, is."""
    from sdhs import build_model, load_scenario
    from sdhs.distributed.supervisor import _platform_check
    from sdhs.model import platform_of

    hs = build_model(load_scenario("paper"), hil=True)
    plat = platform_of(hs)
    lim, servo = plat.limits, plat.servo
    assert servo.end_stop_max - lim.length_max >= 0.01  # the paper platform's margin (20 mm)

    def rig(legs_act, legs_cmd):
        n = len(legs_act)
        r = {"k": np.arange(n)}
        for i in range(6):
            r[f"leg_act_{i}"] = np.asarray(legs_act, float)
            r[f"legdot_act_{i}"] = np.zeros(n)
            r[f"leg_cmd_applied_{i}"] = np.asarray(legs_cmd, float)
        return r

    top, soft = lim.length_max, lim.soft_length_max
    assert soft == top - lim.stroke_margin and lim.stroke_margin > 0
    over = _platform_check(hs, rig([top - 1e-3, top + 25e-6], [top - 1e-3, soft]))
    assert over["within_stroke"] and over["commands_within_stroke"] and over["legs_within_end_stops"]
    assert over["leg_beyond_stroke_m"] == pytest.approx(25e-6) and not over["legs_within_hard_stroke"]
    assert over["stroke_margin_m"] == lim.stroke_margin
    inside = _platform_check(hs, rig([top - 1e-3, top - 2e-3], [top - 1e-3, top - 2e-3]))
    assert inside["within_stroke"] and inside["leg_beyond_stroke_m"] == 0.0 and inside["legs_within_hard_stroke"]
    bad_cmd = _platform_check(hs, rig([top - 1e-3, top], [top - 1e-3, soft + 1e-6]))
    assert not bad_cmd["within_stroke"] and not bad_cmd["commands_within_stroke"]
    on_stop = _platform_check(hs, rig([top, servo.end_stop_max], [top, top]))
    assert not on_stop["within_stroke"] and not on_stop["legs_within_end_stops"]
    low = _platform_check(hs, rig([lim.length_min - 3e-6], [lim.soft_length_min]))
    assert low["within_stroke"] and low["leg_beyond_stroke_m"] == pytest.approx(3e-6)


# ---- the safe stop (docs/distributed.md, "Safe stop") ------------------------------------------


def _stop_spec(**kw):
    from sdhs.config.hil import SafeStopSpec

    return SafeStopSpec(**kw)


def test_safe_stop_parks_before_contact_and_holds_unloads_retracts_after():
    from sdhs.distributed.safety import SafeStop

    s = SafeStop(_stop_spec(), trigger_force=5.0)
    s.observe(True, 4.9, 0.0)  # below the trigger: no contact
    s.begin(1.0, "x")
    assert s.state == "parking" and s.action == "parked" and "no contact" in s.describe(True)
    s = SafeStop(_stop_spec(hold_time=0.1, unloaded_dwell=0.05, retract_force=150.0), trigger_force=5.0)
    s.observe(True, 600.0, 40.0)
    s.begin(2.0, "x")
    assert s.state == "holding"
    s.update(2.05, 600.0, 40.0, False)
    assert s.state == "holding"
    s.update(2.1, 500.0, 40.0, False)
    assert s.state == "unloading"
    t = 2.1
    for f in (200.0, 50.0, 29.0, 20.0, 10.0):  # within 30 N / 30 N m from 29 N on, dwell 0.05 s
        t += 0.025
        s.update(t, f, 5.0, False)
    assert s.state == "retracting" and s.unloaded
    s.update(t + 0.1, 151.0, 5.0, False)  # the latch pulls back
    assert s.state == "held" and "latched" in s.why_held and s.action == "held"
    s.invalidate(t + 0.2, "sensor lost")
    assert s.state == "held_fixed" and "cannot unload" in s.describe(True)


def test_safe_stop_retracts_to_parking_when_clear_and_holds_without_a_wrench():
    from sdhs.distributed.safety import SafeStop

    s = SafeStop(_stop_spec(hold_time=0.0, unloaded_dwell=0.0), trigger_force=5.0)
    s.observe(True, 50.0, 0.0)
    s.begin(0.0, "x")
    s.update(0.0, 0.0, 0.0, False)
    s.update(0.001, 0.0, 0.0, False)
    assert s.state == "retracting"
    s.update(0.002, 0.0, 0.0, True)  # far enough without a pull
    assert s.state == "parking" and "retracted and parked" in s.describe(True)
    s = SafeStop(_stop_spec(), trigger_force=5.0)
    s.observe(True, 50.0, 0.0)
    s.begin(0.0, "x")
    s.invalidate(0.0, "NaN sample")
    assert s.state == "held_fixed" and s.action == "held" and not s.sensor_ok


def test_comply_location_is_a_damper_admittance_and_unloads_a_spring_at_its_closed_form_rate():
    """The compiled compliant following against a plain reference: the twist is the plate's force
    (R_GP R_BS F_S, in G) over b; against a spring on the plate the force decays as
    (1 - k dt / b)^n exactly (explicit step), towards zero: a sign error would make it grow."""
    import sdhs
    from sdhs.dynamics import bodies
    from sdhs.math.rotations import cardan_yzx_to_R
    from sdhs.units.scu import ADM_R, ADM_T, ADM_VMAX, ADM_WMAX, NADM, comply_location

    m = sdhs.build_model(sdhs.load_scenario("paper"), hil=True)
    d = sdhs.make_data(m)
    q = np.array(m.plan_q[0], dtype=float)
    R_GP = np.zeros((3, 3))
    cardan_yzx_to_R(q[3], q[4], q[5], R_GP)
    R_BS = m.body[bodies.R_BS : bodies.R_BS + 9].reshape(3, 3)
    b_t, b_r = 1e4, 4e3
    adm = np.zeros(NADM)
    adm[ADM_T], adm[ADM_R], adm[ADM_VMAX], adm[ADM_WMAX] = 1 / b_t, 1 / b_r, 10.0, 10.0
    w_S = np.array([30.0, -20.0, 10.0, 0.0, 0.0, 0.0])
    tw, qn = np.zeros(6), np.zeros(6)
    q1 = q.copy()
    comply_location(m, d, w_S, adm, q1, tw, qn)
    F_G = R_GP @ R_BS @ w_S[:3]
    np.testing.assert_allclose(tw[:3], F_G / b_t, rtol=1e-12)
    r = m.body[bodies.P_BS_B : bodies.P_BS_B + 3] - m.body[bodies.P_BP_B : bodies.P_BP_B + 3]
    np.testing.assert_allclose(tw[3:], R_GP @ np.cross(r, R_BS @ w_S[:3]) / b_r, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(q1[:3], q[:3] + tw[:3] * m.dt, rtol=0, atol=1e-15)
    assert float(F_G @ tw[:3]) > 0  # power into the damper: passive
    # a spring k along G's x on the plate, from 1 mm compressed: F_G = -k (x - x0)
    k = 7.5e4
    x0 = q[0] + 1e-3
    qq = q.copy()
    n = 200
    R_SG = (R_GP @ R_BS).T
    for _ in range(n):
        F = np.array([-k * (qq[0] - x0), 0.0, 0.0])
        w = np.zeros(6)
        w[:3] = R_SG @ F
        comply_location(m, d, w, adm, qq, tw, qn)
    expected = -1e-3 * (1 - k * m.dt / b_t) ** n
    assert abs((qq[0] - x0) - expected) <= 1e-9 * 1e-3 + 1e-3 * 1e-6
    assert abs(qq[0] - x0) < 0.25e-3  # unloaded: k dt / b = 0.0075 per tick
