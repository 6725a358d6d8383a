"""Fault injection in realtime distributed runs: the platform stays inside its limits, a safe
stop follows detection within 50 ms where the fault calls for one, nothing hangs, and the
summary says what happened."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hil_runs import skip_if_host_stalled

pytestmark = [pytest.mark.realtime, pytest.mark.slow]

PY = sys.executable
SHORT = ["--set", "hil.approach_time=0.8", "--set", "hil.cruise_time=0.2", "--pacing", "realtime", "--no-report"]
RUN_TIMEOUT_S = 600


def _hil(out, *args):
    p = subprocess.run([PY, "-m", "sdhs", "hil", "paper", "--out", str(out), *SHORT, *args], capture_output=True,
                       timeout=RUN_TIMEOUT_S)
    return p, json.loads((out / "summary.json").read_text())


def _limits_ok(summary):
    plat = summary["distributed"]["platform"]
    assert plat["within_stroke"], plat
    # the soft stroke: commands stroke_margin inside it, the actual legs inside the hard stroke,
    # the end stops (end_stop_margin beyond it) never near
    assert plat["stroke_margin_m"] > 0 and plat["leg_cmd_max_m"] <= plat["stroke_max_m"] - plat["stroke_margin_m"] + 1e-12, plat
    assert plat["legs_within_hard_stroke"] and plat["leg_beyond_stroke_m"] == 0.0, plat
    assert plat["leg_max_m"] < plat["stroke_max_m"] < plat["end_stop_max_m"] and plat["leg_min_m"] > plat["stroke_min_m"], plat
    # the servo follows limited commands: the actual leg speed stays within the linear servo's bound
    # for commands held one tick each (docs/platform.md); a rig that held a command over a missing
    # period, or caught up ticks a host stall skipped, applied one over several ticks, and then
    # only the valve's limit holds
    dist = summary["distributed"]
    held = (dist["timing"]["rig"].get("ticks_skipped", 0), dist["links"]["command_scu_to_rig"].get("watchdog_max_missing_periods", 0))
    bound = plat["leg_speed_bound_m_s"] if held == (0, 0) else plat["servo_speed_max_m_s"]
    assert plat["leg_speed_max_m_s"] <= bound * (1 + 1e-9), (held, plat)


def _safe_stop(summary, t_fault, max_latency_s=0.05):
    stop = summary["distributed"]["safe_stop"]
    assert stop["t_parking_s"] is not None, stop
    assert t_fault - 1e-9 <= stop["t_parking_s"] <= t_fault + max_latency_s + 0.025, stop  # 20 ms watchdog at most
    assert summary["distributed"]["ends"]["scu"]["parking"]


@pytest.mark.parametrize("fault", ["nan-sample@0.5", "saturate@0.5"])
def test_sensor_fault_freezes_dcu_and_parks(tmp_path, fault):
    p, s = _hil(tmp_path, "--duration", "1.2", "--fault", fault)
    assert p.returncode == 1
    _limits_ok(s)
    skip_if_host_stalled(s, 0.5)
    dcu = [f for f in s["faults"] if f["source"] == "dcu"]
    assert dcu and ("NaN" in dcu[0]["reason"] or "saturated" in dcu[0]["reason"])
    assert 0.495 <= dcu[0]["t"] <= 0.505
    assert s["distributed"]["ends"]["dcu"]["frozen"]
    stop = s["distributed"]["safe_stop"]
    assert stop["latency_s"] is not None and 0 <= stop["latency_s"] <= 0.05
    _limits_ok(s)
    assert s["verdict"].startswith("safe stop")
    # the end reason names the fault that ended the run, as the verdict does
    first = s["faults"][0]
    assert s["end"]["reason"].startswith(f"stopped on a fault: {first['source']}: {first['reason']}")
    assert f"{first['source']}: {first['reason']}" in s["verdict"] and "mechanism_reason" in s["end"]


def test_outage_trips_watchdog_and_parks(tmp_path):
    p, s = _hil(tmp_path, "--duration", "1.2", "--fault", "outage=0.2@0.4")
    _limits_ok(s)
    skip_if_host_stalled(s, 0.4)
    scu = [f for f in s["faults"] if f["source"] == "scu"]
    assert scu and "location link" in scu[0]["reason"]
    # 20 missing periods after the outage began (+ a few for pacing)
    assert 0.419 <= scu[0]["t"] <= 0.43, scu
    _safe_stop(s, scu[0]["t"], 0.0)
    assert s["distributed"]["links"]["location_dcu_to_scu"]["injected"]["dropped"] >= 150
    _limits_ok(s)
    assert p.returncode == 1


def test_packet_loss_is_counted_and_survived(tmp_path):
    p, s = _hil(tmp_path, "--duration", "1.2", "--fault", "packet-loss=0.1")
    lk = s["distributed"]["links"]["location_dcu_to_scu"]
    assert 60 <= lk["injected"]["dropped"] <= 180
    assert lk["lost"] >= lk["injected"]["dropped"] * 0.9
    _limits_ok(s)
    skip_if_host_stalled(s, 10.0)
    # 10 % random loss never makes 20 consecutive periods: no fault, the docking goes on
    assert s["faults"] == []
    assert s["hil"]["triggered"]
    _limits_ok(s)


def test_kill_dcu_parks_and_nothing_hangs(tmp_path):
    p, s = _hil(tmp_path, "--duration", "1.2", "--fault", "kill-dcu@0.5")
    kinds = [(f["source"], f["reason"]) for f in s["faults"]]
    assert ("supervisor", "injected: DCU process killed") in kinds
    _limits_ok(s)
    assert s["distributed"]["exit_codes"]["dcu"] != 0
    assert s["distributed"]["exit_codes"]["scu"] == 0 and s["distributed"]["exit_codes"]["rig"] == 0
    t_kill = [f["t"] for f in s["faults"] if f["source"] == "supervisor"][0]
    if s["faults"][0]["source"] != "supervisor":
        # a loaded host stalled a unit for 20 periods before the kill: that fault already parked
        # the platform (checked above); the kill's own detection cannot be measured in this run
        pytest.skip(f"an earlier fault stopped the run first: {s['faults'][0]}")
    scu = [f for f in s["faults"] if f["source"] == "scu"]
    assert scu and "location link" in scu[0]["reason"]
    assert 0 < scu[0]["t"] - t_kill <= 0.05
    _safe_stop(s, scu[0]["t"], 0.0)
    assert s["distributed"]["exit_codes"]["dcu"] != 0
    assert s["distributed"]["exit_codes"]["scu"] == 0 and s["distributed"]["exit_codes"]["rig"] == 0
    assert s["distributed"]["ends"]["scu"]["settled"]
    _limits_ok(s)


def test_bad_fault_argument_is_bad_input(tmp_path):
    for arg in ("bogus@1", "outage=0.1", "packet-loss=2", "nan-sample"):
        p = subprocess.run([PY, "-m", "sdhs", "hil", "paper", "--out", str(tmp_path), "--pacing", "realtime", "--fault", arg],
                           capture_output=True, timeout=60)
        assert p.returncode == 2, arg
        assert p.stderr.decode().startswith("error: --fault"), p.stderr
    p = subprocess.run([PY, "-m", "sdhs", "hil", "paper", "--out", str(tmp_path), "--fault", "nan-sample@1"],
                       capture_output=True, timeout=60)
    assert p.returncode == 2 and "realtime" in p.stderr.decode()


def test_reorder_is_counted_late_and_survived(tmp_path):
    p, s = _hil(tmp_path, "--duration", "1.2", "--fault", "reorder=0.05")
    lk = s["distributed"]["links"]["location_dcu_to_scu"]
    n = lk["injected"]["reordered"]
    assert 25 <= n <= 100, lk
    _limits_ok(s)
    skip_if_host_stalled(s, 10.0)  # a stall stops the run safely and the SCU early: the counts below need the whole run
    # each held-back location arrives after a newer one: dropped as late (a shorter stall can make
    # a few of them stale instead)
    assert n - 3 <= lk["late"] + lk["stale"] <= n + 3, lk
    assert s["faults"] == [] and s["hil"]["triggered"]


def test_end_to_end_delay_is_measured_and_alarms_above_the_assumed_delay(tmp_path):
    # a limit below the loop's one-tick order: every applied command exceeds it
    p, s = _hil(tmp_path, "--duration", "1.2", "--set", "hil.max_e2e_delay_ms=0.3")
    e2e = s["distributed"]["e2e_delay"]
    assert e2e["limit_ns"] == 300_000
    assert e2e["measured"] >= 1000 and e2e["over_limit"] >= 0.9 * e2e["measured"]
    # sample sent in rig tick k, applied in rig tick k+1: about one step
    assert 0.4e6 < e2e["stats_ns"]["p50"] < 2.1e6, e2e
    alarms = s["alarms"]
    assert len(alarms) == 1 and alarms[0]["source"] == "rig" and alarms[0]["severity"] == 1, alarms
    assert "end-to-end delay" in alarms[0]["reason"] and "0.30 ms" in alarms[0]["reason"]
    # an alarm is not a fault: the run goes on
    skip_if_host_stalled(s, 10.0)
    assert s["faults"] == [] and s["hil"]["triggered"]
    _limits_ok(s)
    # and the rig recorded the delay of every applied command
    from sdhs.telemetry.recorder import read_stream_file

    rig = read_stream_file(tmp_path / "units" / "rig.arrows")
    d = rig.column("e2e_delay_ns").to_numpy()
    assert (d[100:] > 0).all() and np.median(d[100:]) == pytest.approx(e2e["stats_ns"]["p50"], rel=0.2)


# ---- the safe stop by the mechanism's state (docs/distributed.md, "Safe stop") --------------
# The short approach touches at about 1.0 s and captures at about 2.1 s; the mechanism's own
# retraction is off, so that a latched docking is left alone by the mechanism after the fault.
CAPTURED = ["--set", "run.require_capture=false", "--set", "mechanism.retraction.enabled=false"]


def _stop_respects_the_mechanism(s):
    """The platform inside its limits, the buffer inside its stroke, the platform settled, and the
    verdict naming what the stop did."""
    _limits_ok(s)
    stop = s["distributed"]["safe_stop"]
    assert stop["mechanism_within_stroke"], stop
    assert s["end"]["mechanism_reason"] != "buffer out of stroke", s["end"]
    assert stop["settled"] and stop["platform_at_rest"], stop
    assert s["verdict"].startswith("safe stop") and stop["description"] in s["verdict"], s["verdict"]
    return stop


@pytest.mark.parametrize("fault, t_fault", [("outage=0.05@2.5", 2.5), ("kill-dcu@2.5", 2.5)])
def test_link_fault_after_capture_holds_unloads_and_stays_holding_the_latched_mechanism(tmp_path, fault, t_fault):
    p, s = _hil(tmp_path, "--duration", "5", *CAPTURED, "--fault", fault)
    skip_if_host_stalled(s, t_fault)
    stop = _stop_respects_the_mechanism(s)
    names = [n for _, n in stop["states"]]
    # hold, unload (the wrench towards zero), try to retract, find the latch pulling, hold
    assert names == ["holding", "unloading", "retracting", "held"], stop["states"]
    assert stop["contact_seen"] and stop["unloaded"] and stop["action"] == "held"
    assert "latched" in stop["held_because"], stop
    assert stop["wrench_last"]["F_N"] <= 30.0 and stop["wrench_last"]["M_N_m"] <= 30.0, stop
    assert stop["t_parking_s"] is None  # it never pulled the latched mechanism home
    assert p.returncode == 1


@pytest.mark.parametrize("fault", ["nan-sample@2.5", "saturate@2.5"])
def test_sensor_fault_after_capture_holds_the_pose_and_says_it_cannot_unload(tmp_path, fault):
    p, s = _hil(tmp_path, "--duration", "3.5", *CAPTURED, "--fault", fault)
    skip_if_host_stalled(s, 2.5)
    stop = _stop_respects_the_mechanism(s)
    assert [n for _, n in stop["states"]] == ["holding", "held_fixed"], stop["states"]
    assert stop["action"] == "held" and "cannot unload" in s["verdict"] and stop["t_parking_s"] is None
    assert p.returncode == 1


def test_fault_in_contact_before_capture_unloads_then_retracts_and_parks(tmp_path):
    p, s = _hil(tmp_path, "--duration", "5", *CAPTURED, "--fault", "outage=0.05@1.3")
    skip_if_host_stalled(s, 1.3)
    stop = _stop_respects_the_mechanism(s)
    assert stop["contact_seen"] and stop["unloaded"], stop
    assert [n for _, n in stop["states"]] == ["holding", "unloading", "retracting", "parking"], stop["states"]
    assert stop["action"] == "parked" and "retracted and parked" in s["verdict"]
    assert s["distributed"]["platform_final_state"] == "settled"


def test_duplicate_and_corrupt_locations_through_capture_keep_the_legs_inside_the_stroke(tmp_path):
    """The link faults without a test of their own, over the whole docking (contact at about 1.0 s,
    capture at about 2.1 s): counted, survived, and the actual legs inside the hard stroke."""
    p, s = _hil(tmp_path, "--duration", "3", *CAPTURED, "--fault", "duplicate=0.05", "--fault", "corrupt=0.05")
    inj = s["distributed"]["links"]["location_dcu_to_scu"]["injected"]
    assert 60 <= inj["duplicated"] <= 250 and 60 <= inj["corrupted"] <= 250, inj
    _limits_ok(s)
    assert s["verdict"] != "unsafe" and s["distributed"]["safe_stop"]["mechanism_within_stroke"]
    skip_if_host_stalled(s, 10.0)
    assert s["faults"] == [] and s["hil"]["triggered"] and s["verdict"] == "ok", (s["faults"], s["verdict"])
