"""The monitor on a real distributed run: `sdhs hil paper --pacing realtime --monitor` with an
injected sensor fault, its page in headless Chromium (Debian's /usr/bin/chromium, Playwright).

The curves fill while the units run, every point drawn is a row the units recorded (the units'
own crash-safe recordings in units/*.arrows are the exact rows they published), the fault shows
in the fault log; and a monitor killed in the middle of a run changes nothing in the loop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil_runs import skip_if_host_stalled
from test_monitor_browser import ARTIFACTS, CHROMIUM, PageLog, _js, browser  # noqa: F401  (fixture)

PY = sys.executable
SHORT = ["--set", "hil.approach_time=0.8", "--set", "hil.cruise_time=0.2", "--pacing", "realtime", "--no-report"]
DT = 1e-3

pytestmark = [
    pytest.mark.browser, pytest.mark.slow,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (Debian packages chromium and chromium-driver; `make test` installs them)"
    ),
]


def _start_hil(out: Path, *args) -> tuple[subprocess.Popen, str]:
    """Start `sdhs hil ... --monitor`; return the process and the monitor's URL (from its stdout).
    With ``--monitor-wait`` among ``args`` the run starts once the page is open."""
    p = subprocess.Popen([PY, "-m", "sdhs", "hil", "paper", "--out", str(out), *SHORT, "--monitor", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 300.0  # a cold numba cache compiles the kernels first
    while time.monotonic() < deadline:
        line = p.stdout.readline().decode()
        if not line:
            break
        if line.startswith("monitor: "):
            # keep draining its stdout so that it never blocks on a full pipe
            threading.Thread(target=p.stdout.read, daemon=True).start()
            return p, line.split(" ", 1)[1].strip()
    p.kill()
    raise AssertionError(f"no monitor URL from sdhs hil: {p.stderr.read().decode()[-2000:]}")


def _finish(p: subprocess.Popen, timeout_s: float = 120.0) -> int:
    try:
        return p.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        raise


def _monitor_pids(parent: int) -> list[int]:
    """PIDs of `python -m sdhs.monitor` processes whose parent is ``parent``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and b"sdhs.monitor" in cmd:
            out.append(int(d.name))
    return out


def _rows(path: Path) -> dict[str, np.ndarray]:
    from sdhs.telemetry.recorder import read_stream_file

    t = read_stream_file(path)
    return {c: t.column(c).to_numpy() for c in t.column_names}


def test_live_page_of_a_real_run_shows_its_rows_and_its_fault(browser, tmp_path):  # noqa: F811
    out = tmp_path / "run"
    p, url = _start_hil(out, "--duration", "6.0", "--fault", "nan-sample@4.0", "--monitor-wait", "60")
    page = browser.new_page()
    log = PageLog(page, url.rstrip("/"))
    try:
        page.goto(url)
        page.wait_for_function("() => window.sdhsMonitor && sdhsMonitor.updates > 5 && sdhsMonitor.charts.force"
                               " && sdhsMonitor.charts.force.chart.traces[0].x.length > 20", timeout=60_000)
        a = _js(page, "[sdhsMonitor.updates, performance.now(), sdhsMonitor.values.t]")
        assert a[2] is not None
        # the latest values advance while the run goes (the rate is printed, not asserted)
        page.wait_for_function(f"() => sdhsMonitor.updates >= {a[0] + 5} && sdhsMonitor.values.t > {a[2]!r}", timeout=30_000)
        b = _js(page, "[sdhsMonitor.updates, performance.now(), sdhsMonitor.values.t]")
        print(f"page: {(b[0] - a[0]) / ((b[1] - a[1]) / 1000.0):.1f} updates/s")
        # the injected fault reaches the fault log and the banner; a loaded host that stalls a
        # unit past its watchdog before 4 s stops the run safely first (a skip, counted)
        try:
            page.wait_for_function("() => sdhsMonitor.faults.some(f => f.reason.includes('NaN sample'))", timeout=30_000)
        except Exception:
            shown = _js(page, "sdhsMonitor.faults")
            _finish(p)
            summary = json.loads((out / "summary.json").read_text())
            skip_if_host_stalled(summary, 4.0)
            raise AssertionError(f"no NaN-sample fault on the page; page: {shown}; summary: {summary['faults']}")
        # the latest fault is the banner (the SCU's parking follows the DCU's detection)
        page.wait_for_function("() => document.getElementById('fault-banner').innerText.startsWith('FAULT at t = ')")
        log_text = page.locator("#faults").inner_text()
        assert "dcu" in log_text and "NaN sample" in log_text, log_text
        time.sleep(0.3)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "monitor-live-run.png"), full_page=True)
        series = _js(page, "Object.fromEntries(Object.entries(sdhsMonitor.charts).map(([id, c]) => [id, c.chart.traces.map(t => [t.name, t.x, t.y])]))")
        faults = _js(page, "sdhsMonitor.faults")
        signals = _js(page, "sdhsMonitor.hello.signals")
    finally:
        page.close()
    assert _finish(p) == 1  # the fault stops the run safely: exit 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["verdict"].startswith("safe stop")
    dcu = _rows(out / "units" / "dcu.arrows")
    rig = _rows(out / "units" / "rig.arrows")
    # the named columns come from the units that own them
    assert signals["F_S_S_x"] == "1" and signals["phase"] == "3" and signals["e2e_delay_ns"] == "3" and signals["leg_cmd_0"] == "2"
    # every drawn point is the DCU's recorded row at that time (its telemetry), exactly
    k_of = {round(t / DT): i for i, t in enumerate(dcu["t"])}
    checked = 0
    for panel, cols in [("force", ["F_S_S_x", "F_S_S_y", "F_S_S_z"]), ("relpos", ["p_AB_G_x", "p_AB_G_y", "p_AB_G_z"]),
                        ("cardan", ["phi_alpha", "phi_beta", "phi_gamma"])]:
        traces = series[panel]
        assert [t[0] for t in traces] == cols
        for name, xs, ys in traces:
            assert len(xs) > 100, (panel, name, len(xs))
            for x, y in zip(xs, ys):
                i = k_of[round(x / DT)]
                assert x == dcu["t"][i] and (y == dcu[name][i] or (y is None and not np.isfinite(dcu[name][i]))), (name, x, y)
                checked += 1
    # the contact force was real during the run (first touch at about 0.85 s)
    fx = [y for _, xs, ys in series["force"][:1] for x, y in zip(xs, ys) if y is not None]
    assert max(abs(v) for v in fx) > 20.0
    # the end-to-end delay curve is the rig's recorded value (us)
    timing = {t[0]: (t[1], t[2]) for t in series["timing"]}
    xs, ys = timing["end-to-end delay"]
    rk = {round(t / DT): i for i, t in enumerate(rig["t"])}
    assert len(xs) > 100 and all(y == rig["e2e_delay_ns"][rk[round(x / DT)]] * 1e-3 for x, y in zip(xs, ys))
    assert checked > 900
    # the fault the page logged is the one in summary.json, at the same time
    f = [f for f in summary["faults"] if "NaN sample" in f["reason"]][0]
    shown = [g for g in faults if "NaN sample" in g["reason"]][0]
    assert shown["source"] == "dcu" and shown["t"] == pytest.approx(f["t"], abs=1e-9)
    # the monitor ends with the run: the page's reconnect attempts after that are expected
    log.errors = [e for e in log.errors if "ERR_CONNECTION_REFUSED" not in e]
    log.check()


def test_killing_the_monitor_mid_run_leaves_the_loop_alone(tmp_path):
    out = tmp_path / "run"
    p, url = _start_hil(out, "--duration", "2.5")
    pids = _monitor_pids(p.pid)
    assert len(pids) == 1, pids
    time.sleep(1.5)  # the units are running (go comes 0.1 s after the URL)
    os.kill(pids[0], signal.SIGKILL)
    code = _finish(p)
    summary = json.loads((out / "summary.json").read_text())
    dist = summary["distributed"]
    # the run went on to its end: every unit ran all its ticks and exited normally, no fault and
    # no watchdog came near tripping (the monitor's subscription only ever received)
    assert dist["exit_codes"] == {"rig": 0, "scu": 0, "dcu": 0}, dist["exit_codes"]
    assert summary["faults"] == [], summary["faults"]
    assert (code, summary["failure"]) == (0, None) or (code == 1 and "no capture" in summary["failure"]), (code, summary["failure"])
    assert dist["ends"]["dcu"]["end"] == "completed" and dist["timing"]["rig"]["halt_reason"] in ("completed", "stop_requested")
    for name, lk in dist["links"].items():
        if "watchdog_max_missing_periods" in lk:
            assert lk["watchdog_max_missing_periods"] < 20, (name, lk)
    assert summary["hil"]["triggered"] and dist["platform"]["within_stroke"]
