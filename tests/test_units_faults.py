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
    skip_if_host_stalled(s, 10.0, runaway_before=0.0)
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


def test_reorder_is_counted_late_and_survived(tmp_path):
    p, s = _hil(tmp_path, "--duration", "1.2", "--fault", "reorder=0.05")
    lk = s["distributed"]["links"]["location_dcu_to_scu"]
    n = lk["injected"]["reordered"]
    assert 25 <= n <= 100, lk
    _limits_ok(s)
    skip_if_host_stalled(s, 10.0, runaway_before=0.0)  # a stall stops the run safely and the SCU early: the counts below need the whole run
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
    skip_if_host_stalled(s, 10.0, runaway_before=0.0)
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


def _dcu_frozen_with_the_stop(s, out):
    """The DCU froze its bodies when the SCU's safe stop began (or before it, on a fault of its
    own), and its loop energy E_loop and the passivity controller's E_pc stayed as they were from
    then on: no spurious runaway."""
    dcu = s["distributed"]["ends"]["dcu"]
    t_stop = s["distributed"]["safe_stop"]["t_stop_s"]
    assert dcu["frozen"] and dcu["t_freeze"] <= t_stop + 0.01, (dcu, t_stop)
    assert s["hil"]["runaway"] is None, s["hil"]["runaway"]
    from sdhs.telemetry.parquet import read_telemetry

    d = read_telemetry(out / "telemetry.parquet")
    for name in ("E_loop", "E_pc"):
        after = d[name][d["t"] > dcu["t_freeze"] + 0.002]
        assert after.size > 100 and np.all(after == after[0]), (name, after.min(), after.max())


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
    if not fault.startswith("kill-dcu"):
        assert s["distributed"]["ends"]["dcu"]["froze_for_scu"]
        _dcu_frozen_with_the_stop(s, tmp_path)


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
    _dcu_frozen_with_the_stop(s, tmp_path)


def test_duplicate_and_corrupt_locations_through_capture_keep_the_legs_inside_the_stroke(tmp_path):
    """The link faults without a test of their own, over the whole docking (contact at about 1.0 s,
    capture at about 2.1 s): counted, survived, and the actual legs inside the hard stroke."""
    p, s = _hil(tmp_path, "--duration", "3", *CAPTURED, "--fault", "duplicate=0.05", "--fault", "corrupt=0.05")
    inj = s["distributed"]["links"]["location_dcu_to_scu"]["injected"]
    assert 60 <= inj["duplicated"] <= 250 and 60 <= inj["corrupted"] <= 250, inj
    _limits_ok(s)
    assert s["verdict"] != "unsafe" and s["distributed"]["safe_stop"]["mechanism_within_stroke"]
    skip_if_host_stalled(s, 10.0, runaway_before=0.0)
    assert s["faults"] == [] and s["hil"]["triggered"] and s["verdict"] == "ok", (s["faults"], s["verdict"])


# ---- the hazard on purpose: extra latency and stalls (docs/distributed.md, "Fault injection") --


def _loads_within_limits(out):
    """The true interface loads at the sensor (the rig's wrench) stay below ``hil.limits``."""
    import pyarrow.parquet as pq

    from sdhs.config.loader import load_scenario

    lim = load_scenario(str(out / "scenario.yaml")).hil.limits
    t = pq.read_table(out / "telemetry.parquet")
    fx, fy, fz, mx, my, mz = (t.column(c).to_numpy() for c in
                              ["F_S_S_true_x", "F_S_S_true_y", "F_S_S_true_z", "M_S_S_true_x", "M_S_S_true_y", "M_S_S_true_z"])
    loads = {"compression_N": -fx, "tension_N": fx, "shear_N": np.hypot(fy, fz), "bending_N_m": np.hypot(my, mz),
             "torsion_N_m": np.abs(mx)}
    for name, v in loads.items():
        assert np.isfinite(v).all() and v.max() < getattr(lim, name), (name, float(v.max()), getattr(lim, name))


def _injected_alarms(s):
    return sorted((a["source"], round(a["t"], 6), a["reason"]) for a in s["alarms"] if a["reason"].startswith("injected: "))


def test_delay_jitter_and_a_short_scu_stall_are_applied_logged_and_survived(tmp_path):
    """10 ms on both links during the approach (the loop's delay 20 ms more), jitter up to 3 ms
    after capture, a 10 ms stall of the SCU (half its watchdog's time) in the latched mechanism:
    each takes effect when it should, is logged and counted, and the docking goes on."""
    p, s = _hil(tmp_path, "--duration", "3", *CAPTURED, "--fault", "delay=10@0.3:0.3", "--fault", "jitter=3@2.3",
                "--fault", "stall-scu=10@2.6")
    _limits_ok(s)
    _loads_within_limits(tmp_path)
    d = s["distributed"]
    assert s["verdict"] != "unsafe" and d["safe_stop"]["mechanism_within_stroke"]
    # each fault is below the watchdogs' 20 periods: a watchdog's fault is a host stall, which
    # stops the run before the faults it shows; a runaway is one only before the first delay
    skip_if_host_stalled(s, 10.0, runaway_before=0.3)
    assert [f["description"] for f in d["faults_injected"]] == [
        "delay 10 ms on the sample and location links from 0.3 s for 0.3 s",
        "jitter up to 3 ms on the sample and location links from 2.3 s", "stall of the SCU for 10 ms at 2.6 s"]
    # in the fault log: an alarm of the unit that applies it, when it takes effect
    assert _injected_alarms(s) == [
        ("dcu", 0.3, "injected: delay 10 ms on the location link from 0.3 s for 0.3 s"),
        ("dcu", 2.3, "injected: jitter up to 3 ms on the location link from 2.3 s"),
        ("rig", 0.3, "injected: delay 10 ms on the sample link from 0.3 s for 0.3 s"),
        ("rig", 2.3, "injected: jitter up to 3 ms on the sample link from 2.3 s"),
        ("scu", 2.6, "injected: stall of the SCU for 10 ms at 2.6 s")]
    from sdhs.monitor.columns import faults_from_summary

    shown = [f for f in faults_from_summary(s) if f["reason"].startswith("injected: ")]
    assert len(shown) == 5 and all(f["severity"] == 1 for f in shown)
    for name in ("sample_rig_to_dcu", "location_dcu_to_scu"):
        inj = d["links"][name]["injected"]
        # the window's 300 datagrams and most of the 700 jittered ones were held
        assert inj["delayed"] >= 800 and inj["delay_overflow"] == 0, (name, inj)
        assert 10.0 <= inj["delay_max_ms"] < 60.0, (name, inj)  # never less than the delay; a loaded host adds
    assert d["e2e_delay"]["stats_ns"]["max"] >= 20e6  # both links' 10 ms on the way to the legs
    (stall,) = d["stalls"]
    assert stall["unit"] == "scu" and stall["t_s"] == pytest.approx(2.6) and stall["paused_ms"] >= 10.0
    assert d["timing"]["scu"]["ticks_skipped"] >= 9  # the SCU's executive saw it as a stall
    # no fault, the docking completes
    assert s["faults"] == [] and s["hil"]["runaway"] is None and s["verdict"] == "ok", (s["faults"], s["verdict"])
    assert d["links"]["location_dcu_to_scu"]["watchdog_max_missing_periods"] < 20


def test_a_dcu_stall_after_capture_trips_the_watchdog_and_the_scu_stops_safely(tmp_path):
    """The paper's hazard, a DCU scheduling hiccup: 30 ms (the watchdog's 20 periods and more)
    0.4 s after capture (as stall=30@4 in the full-length run, capture at about 3.58 s)."""
    p, s = _hil(tmp_path, "--duration", "5", *CAPTURED, "--fault", "stall=30@2.5")
    _limits_ok(s)
    _loads_within_limits(tmp_path)
    assert s["verdict"] != "unsafe"
    skip_if_host_stalled(s, 2.5)
    d = s["distributed"]
    assert _injected_alarms(s) == [("dcu", 2.5, "injected: stall of the DCU for 30 ms at 2.5 s")]
    (stall,) = d["stalls"]
    assert stall["unit"] == "dcu" and stall["t_s"] == pytest.approx(2.5) and stall["paused_ms"] >= 30.0
    # the DCU's executive counts it; its virtual bodies catch up the ticks it missed
    assert d["timing"]["dcu"]["overruns"] >= 1 and d["timing"]["dcu"]["ticks_skipped"] >= 25
    assert d["ends"]["dcu"]["caught_up"] >= 25
    # the SCU's location watchdog trips 20 periods into the stall, as on a host stall
    f0 = s["faults"][0]
    assert f0["source"] == "scu" and "location link: no valid location" in f0["reason"] and 2.518 <= f0["t"] <= 2.53, s["faults"]
    stop = _stop_respects_the_mechanism(s)
    assert [n for _, n in stop["states"]] == ["holding", "unloading", "retracting", "held"], stop["states"]
    assert stop["contact_seen"] and stop["unloaded"] and stop["t_parking_s"] is None
    assert p.returncode == 1
    assert d["ends"]["dcu"]["froze_for_scu"]
    _dcu_frozen_with_the_stop(s, tmp_path)


def test_a_sample_delay_beyond_the_watchdog_freezes_the_dcu_and_the_scu_unloads_on_its_own_samples(tmp_path):
    """25 ms more on the rig's samples to the DCU from 0.4 s after capture: the first 25 ms bring
    none, the DCU's sample watchdog trips and it freezes the bodies; the SCU's copy of the samples
    is not delayed, so its safe stop still measures the mechanism and unloads it."""
    p, s = _hil(tmp_path, "--duration", "5", *CAPTURED, "--fault", "delay-sample=25@2.5")
    _limits_ok(s)
    _loads_within_limits(tmp_path)
    assert s["verdict"] != "unsafe"
    skip_if_host_stalled(s, 2.5)
    d = s["distributed"]
    assert _injected_alarms(s) == [("rig", 2.5, "injected: delay 25 ms on the sample link from 2.5 s")]
    sample, location = d["links"]["sample_rig_to_dcu"], d["links"]["location_dcu_to_scu"]
    assert sample["injected"]["delayed"] >= 1000 and 25.0 <= sample["injected"]["delay_max_ms"] < 75.0, sample
    assert sample["stale"] == 0 and sample["watchdog_tripped"], sample  # late, not too old: the gap trips it
    assert location["injected"]["delayed"] == 0
    assert d["e2e_delay"]["stats_ns"]["max"] >= 25e6
    f0 = s["faults"][0]
    assert f0["source"] == "dcu" and "sensor link: no valid sample" in f0["reason"] and 2.518 <= f0["t"] <= 2.53, s["faults"]
    assert d["ends"]["dcu"]["frozen"] and not d["ends"]["dcu"]["froze_for_scu"]  # its own watchdog, first
    _dcu_frozen_with_the_stop(s, tmp_path)
    stop = _stop_respects_the_mechanism(s)
    assert stop["contact_seen"] and stop["unloaded"] and stop["t_parking_s"] is None, stop
    assert p.returncode == 1
