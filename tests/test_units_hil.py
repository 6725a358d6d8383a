"""Distributed HIL (`sdhs hil`): lockstep equals the in-process loop step for step; realtime
completes with link and timing statistics; injected faults end in a safe stop.

Every run is a real `sdhs hil` subprocess (which starts the rig, SCU and DCU processes) on
127.0.0.1 with free ports; every wait is bounded. The scenario is the paper's with a short
approach (first touch at 0.85 s) so that the contact phase is inside 1.2 s.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hil_runs import skip_if_host_stalled

pytestmark = pytest.mark.slow  # the realtime-paced tests are marked realtime, each; lockstep times nothing

PY = sys.executable
SHORT = ["--set", "hil.approach_time=0.8", "--set", "hil.cruise_time=0.2"]
RUN_TIMEOUT_S = 600  # includes a cold numba compile of the kernels


def _hil(out, *args):
    p = subprocess.run([PY, "-m", "sdhs", "hil", "paper", "--out", str(out), *SHORT, *args], capture_output=True,
                       timeout=RUN_TIMEOUT_S)
    summary = json.loads((out / "summary.json").read_text())
    return p, summary


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("lockstep")
    p, summary = _hil(out, "--duration", "1.2")
    return out, p, summary


@pytest.fixture(scope="module")
def realtime_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("realtime")
    p, summary = _hil(out, "--pacing", "realtime", "--duration", "1.2", "--no-report")
    return out, p, summary


def test_lockstep_equals_in_process_run(lockstep_run):
    from sdhs.config.loader import load_scenario
    from sdhs.loops.hil import run_hil
    from sdhs.model import build_model
    from sdhs.telemetry.parquet import read_telemetry

    out, p, summary = lockstep_run
    d = read_telemetry(out / "telemetry.parquet")
    r = run_hil(build_model(load_scenario(str(out / "scenario.yaml")), hil=True))
    assert len(d["t"]) == r.data.shape[0] == 1201
    assert set(r.columns) <= set(d)
    for i, c in enumerate(r.columns):
        a = r.data[:, i]
        np.testing.assert_allclose(d[c], a, rtol=1e-12, atol=1e-12, err_msg=c)
    # the run crossed first touch: the DCU took over and the contact force is real
    assert d["dcu_active"].max() == 1.0 and summary["hil"]["triggered"]
    assert summary["hil"]["trigger_time_s"] == pytest.approx(0.85, abs=0.02)
    assert np.abs(d["F_S_S_true_x"]).max() > 50.0


def test_lockstep_equals_in_process_run_with_the_passivity_controller(tmp_path):
    """The uncompensated paper loop with hil.passivity: controller, which acts from first touch
    (1.9 J removed in 1.2 s): the lockstep run equals the in-process one tick for tick, the
    controller's own values included (the DCU's record) and its summary."""
    from sdhs.config.loader import load_scenario
    from sdhs.loops.hil import hil_summary, run_hil
    from sdhs.model import build_model
    from sdhs.telemetry.parquet import read_telemetry
    from sdhs.telemetry.recorder import read_stream_file

    p, summary = _hil(tmp_path, "--duration", "1.2", "--set", "hil.passivity=controller",
                      "--set", "hil.compensation.method=none")
    d = read_telemetry(tmp_path / "telemetry.parquet")
    r = run_hil(build_model(load_scenario(str(tmp_path / "scenario.yaml")), hil=True))
    assert len(d["t"]) == r.data.shape[0] == 1201
    for i, c in enumerate(r.columns):  # the controller's columns included
        np.testing.assert_allclose(d[c], r.data[:, i], rtol=1e-12, atol=1e-12, err_msg=c)
    t = read_stream_file(tmp_path / "units" / "dcu.arrows")
    dcu = {c: t.column(c).to_numpy() for c in ("E_pc", "alpha_pc", "P_pc", "F_pc_S_x", "F_pc_S_y", "F_pc_S_z", "E_loop")}
    for c in dcu:
        np.testing.assert_allclose(dcu[c], r.col(c)[1:], rtol=1e-12, atol=1e-12, err_msg=c)
    assert r.col("E_pc")[-1] > 1.0
    ref = hil_summary(r)["passivity"]
    got = summary["hil"]["passivity"]
    assert got["mode"] == "controller" and got["removed_J"] == pytest.approx(ref["removed_J"], rel=1e-12)
    assert got["max_alpha_N_s_per_m"] == pytest.approx(ref["max_alpha_N_s_per_m"], rel=1e-12)


def test_units_started_as_commands_run_as_the_forked_ones(lockstep_run, tmp_path):
    """`sdhs hil` forks its units (their kernels loaded); started as their own `sdhs rig|scu|dcu`
    commands, as on separate machines, the lockstep run is the same bit for bit."""
    from sdhs.config.loader import load_scenario
    from sdhs.distributed.supervisor import run_distributed
    from sdhs.telemetry.parquet import read_telemetry

    out, p, summary = lockstep_run
    spec = load_scenario(str(out / "scenario.yaml"))
    res = run_distributed(spec, tmp_path, pacing="lockstep", launch="exec")
    assert res.summary["distributed"]["exit_codes"] == {"rig": 0, "scu": 0, "dcu": 0}
    forked, execd = read_telemetry(out / "telemetry.parquet"), read_telemetry(tmp_path / "telemetry.parquet")
    assert list(forked) == list(execd)
    for c in forked:
        np.testing.assert_array_equal(execd[c], forked[c], err_msg=c)
    with pytest.raises(ValueError, match="launch: 'fork' or 'exec'"):
        run_distributed(spec, tmp_path / "x", launch="spawn")


def test_lockstep_summary_links_and_exit(lockstep_run):
    out, p, summary = lockstep_run
    # the paper requires capture, which 1.2 s does not reach: exit 1 with that reason, no faults
    assert p.returncode == 1, p.stderr.decode()
    assert "no capture" in summary["failure"]
    assert summary["faults"] == []
    # figures and report as `sdhs run` writes them, failed run or not
    assert (out / "report.html").is_file() and (out / "figures" / "fig7.png").is_file()
    links = summary["distributed"]["links"]
    for name in ("sample_rig_to_dcu", "location_dcu_to_scu", "command_scu_to_rig"):
        lk = links[name]
        assert lk["lost"] == 0 and lk["duplicated"] == 0 and lk["late"] == 0 and lk["rejected"] == {}, name
        assert lk["accepted"] >= 1200, name
    assert summary["distributed"]["exit_codes"] == {"rig": 0, "scu": 0, "dcu": 0}
    assert (out / "scenario.yaml").is_file() and (out / "units" / "dcu.arrows").is_file()


@pytest.mark.realtime
def test_realtime_completes_with_statistics(realtime_run):
    from sdhs.config.loader import load_scenario
    from sdhs.loops.hil import run_hil
    from sdhs.model import build_model
    from sdhs.telemetry.parquet import read_telemetry

    out, p, summary = realtime_run
    # --no-report: the results folder without figures/ and report.html (`sdhs report` draws them)
    assert not (out / "figures").exists() and not (out / "report.html").exists() and (out / "telemetry.parquet").is_file()
    dist = summary["distributed"]
    assert dist["pacing"] == "realtime"
    assert set(dist["overruns"]) == {"dcu", "scu", "rig"} and all(isinstance(v, int) for v in dist["overruns"].values())
    assert dist["timing"]["dcu"]["ticks_run"] >= 1100
    for lk in dist["links"].values():
        assert {"sent", "received", "lost", "late", "duplicated"} <= set(lk)
    assert dist["platform"]["within_stroke"]
    # the realtime run follows the in-process loop (which lockstep equals, above) before contact (a
    # loop delay of a tick or two; a stalled unit on a loaded host adds lag that the limiter catches
    # up): within 2 cm, where a sign or frame error of the loop is tens of cm off
    d = read_telemetry(out / "telemetry.parquet")
    ref = run_hil(build_model(load_scenario(str(out / "scenario.yaml")), hil=True))
    n = min(800, len(d["t"]))
    assert np.abs(d["p_GP_G_act_x"][:n] - ref.col("p_GP_G_act_x")[:n]).max() < 2e-2
    assert summary["hil"]["triggered"]


@pytest.mark.realtime
def test_realtime_paper_run_captures_and_completes(tmp_path):
    """The paper's docking through the three processes at 1 kHz (short approach): touch, capture,
    cushioning, retraction, aligned; no fault, the platform inside its limits."""
    p, s = _hil(tmp_path, "--pacing", "realtime", "--duration", "8.0", "--no-report")
    m = s["mechanism"]
    dist = s["distributed"]
    assert dist["platform"]["within_stroke"]
    skip_if_host_stalled(s)
    assert s["faults"] == [], s["faults"]
    assert p.returncode == 0 and s["verdict"] == "ok", (s["verdict"], s["failure"])
    assert m["captured"] and m["final_phase"] == "aligned", m
    # the same phases as the in-process loop, within a few ticks of loop delay
    assert m["first_contact_s"] == pytest.approx(0.85, abs=0.02)
    assert 1.5 < m["capture_time_s"] < 3.5, m
    assert dist["exit_codes"] == {"rig": 0, "scu": 0, "dcu": 0}
    # a stall of the whole VM (both CPUs, about 0.1 s, seen now and then on the 2-core VM) skips
    # about 100 ticks in every unit without tripping a watchdog: allow 2.5 % of the 8000
    assert all(t["ticks_run"] >= 7800 for t in dist["timing"].values())
    # the loop's delay as measured: one step in the loop's order
    assert 0.5e6 < dist["e2e_delay"]["stats_ns"]["p50"] < 1.5e6, dist["e2e_delay"]


def test_lockstep_runaway_stops_safely_where_the_in_process_loop_stops(tmp_path):
    """A (low, test-set) compression limit, reached at first touch: the DCU freezes at the first
    sample above it and names the limit, the SCU stops safely (holds, unloads, retracts, parks),
    the platform and the mechanism stay inside their limits; the in-process loop stops in the
    same tick on the same value. The true load rises on for a few ms after the detection (the
    loop's delay): within the documented margin (docs/hil.md, 25 % here)."""
    from sdhs.config.loader import load_scenario
    from sdhs.loops.hil import run_hil
    from sdhs.model import build_model
    from sdhs.telemetry.parquet import read_telemetry

    p, s = _hil(tmp_path, "--duration", "2.5", "--no-report", "--set", "hil.limits.compression_N=300", "--set", "run.require_capture=false",
                "--set", "mechanism.retraction.enabled=false")
    assert p.returncode == 1, p.stderr.decode()[-2000:]
    ra = s["hil"]["runaway"]
    assert ra["limit"] == "hil.limits.compression_N" and ra["bound"] == 300.0 and 300.0 < ra["value"] < 303.5
    first = s["faults"][0]
    assert first["source"] == "dcu" and first["reason"].startswith("runaway: compression") and "hil.limits.compression_N" in first["reason"]
    assert s["verdict"].startswith("safe stop: dcu: runaway: compression") and s["distributed"]["ends"]["dcu"]["frozen"]
    stop = s["distributed"]["safe_stop"]
    assert stop["latency_s"] == 0.0 and stop["contact_seen"] and stop["action"] == "parked" and stop["settled"], stop
    assert stop["mechanism_within_stroke"] and s["distributed"]["platform"]["within_stroke"]
    assert s["distributed"]["platform"]["legs_within_hard_stroke"]
    d = read_telemetry(tmp_path / "telemetry.parquet")
    after = d["t"] >= ra["t"]
    assert (-d["F_S_S_true_x"][after]).max() <= 1.25 * 300.0
    # the in-process loop: the same tick, the same value
    r = run_hil(build_model(load_scenario(str(tmp_path / "scenario.yaml")), hil=True))
    assert r.extra["runaway"]["limit"] == ra["limit"] and r.extra["runaway"]["t"] == pytest.approx(ra["t"], abs=1e-9)
    assert r.extra["runaway"]["value"] == pytest.approx(ra["value"], rel=1e-12)
