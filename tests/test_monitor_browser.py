"""The monitor page in a real browser: headless Chromium (Debian's /usr/bin/chromium) driven by
Playwright. Live: values and curves read back from the page equal what the synthetic units
published; a fault event shows in the fault log. Replay: play, pause, the time cursor."""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import numpy as np
import pytest

from test_monitor_state import DCU_COLUMNS, DT, SCU_COLUMNS, Units, dcu_row, scu_row, wait_for, write_results

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (Debian packages chromium and chromium-driver; `make test` installs them)"
    ),
]


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),  # a fresh profile
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 1400, "height": 1700},
        )
        ctx.set_default_timeout(20_000)
        try:
            yield ctx
        finally:
            ctx.close()


class PageLog:
    def __init__(self, page, origin):
        self.origin = origin
        self.requests: list[str] = []
        self.errors: list[str] = []
        page.on("request", lambda r: self.requests.append(r.url))
        page.on("pageerror", lambda e: self.errors.append(str(e)))
        page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)

    def check(self):
        assert not self.errors, self.errors
        foreign = [u for u in self.requests if not (u.startswith(self.origin) or u.startswith("data:"))]
        assert not foreign, f"the page loaded something from elsewhere: {foreign}"


@pytest.fixture(scope="module")
def live(browser):
    from sdhs.monitor import start_monitor_process, stop_monitor_process

    units = Units()
    proc, url = start_monitor_process(units.addresses, port=0)
    units.start(max_s=60.0)
    page = browser.new_page()
    log = PageLog(page, url.rstrip("/"))
    page.goto(url)
    try:
        yield units, page, url, log
    finally:
        page.close()
        stop_monitor_process(proc)
        units.stop()


def _js(page, expr):
    return page.evaluate(f"() => ({expr})")


def test_live_page_updates_ten_times_a_second_with_the_published_rows(live):
    units, page, url, log = live
    page.wait_for_function("() => window.sdhsMonitor && sdhsMonitor.updates > 5 && sdhsMonitor.charts && sdhsMonitor.charts.force && sdhsMonitor.charts.force.chart.traces[0].x.length > 50")
    # the page keeps updating and redrawing from the pushes (the server pushes at push_hz; the
    # rate itself depends on the machine and is printed, not asserted)
    assert json.loads(page.evaluate("async () => JSON.stringify(await (await fetch('/config.json')).json())"))["push_hz"] >= 10
    a = _js(page, "[sdhsMonitor.updates, sdhsMonitor.chartFlushes, performance.now()]")
    page.wait_for_function(f"() => sdhsMonitor.updates >= {a[0] + 20} && sdhsMonitor.chartFlushes >= {a[1] + 10}", timeout=60000)
    b = _js(page, "[sdhsMonitor.updates, sdhsMonitor.chartFlushes, performance.now()]")
    dt = (b[2] - a[2]) / 1000.0
    print(f"page: {(b[0] - a[0]) / dt:.1f} updates/s, {(b[1] - a[1]) / dt:.1f} chart redraws/s")

    # every point of the curves is a published row, exactly (t -> tick k -> the row)
    series = _js(page, "Object.fromEntries(Object.entries(sdhsMonitor.charts).map(([id, c]) => [id, c.chart.traces.map(t => [t.name, t.x, t.y])]))")
    checked = 0
    for panel, cols, row_of, scale in [
        ("force", ["F_S_S_x", "F_S_S_y", "F_S_S_z"], dcu_row, 1.0),
        ("moment", ["M_S_S_x", "M_S_S_y", "M_S_S_z"], dcu_row, 1.0),
        ("relpos", ["p_AB_G_x", "p_AB_G_y", "p_AB_G_z"], dcu_row, 1.0),
        ("cardan", ["phi_alpha", "phi_beta", "phi_gamma"], dcu_row, 1.0),
    ]:
        names = DCU_COLUMNS
        traces = series[panel]
        assert [t[0] for t in traces] == cols
        for name, xs, ys in traces:
            j = names.index(name)
            assert len(xs) > 50
            for x, y in zip(xs, ys):
                k = round(x / DT)
                assert x == k * DT and y == row_of(k)[j] * scale, (panel, name, x, y)
                checked += 1
    # the timing curves are shown in microseconds: wake latency from the dcu, the delay from the scu
    timing = {t[0]: (t[1], t[2]) for t in series["timing"]}
    xs, ys = timing["end-to-end delay"]
    assert all(y == scu_row(round(x / DT))[SCU_COLUMNS.index("e2e_delay_ns")] * 1e-3 for x, y in zip(xs, ys))
    xs, ys = timing["wake latency"]
    assert all(y == dcu_row(round(x / DT))[DCU_COLUMNS.index("wake_latency_ns")] * 1e-3 for x, y in zip(xs, ys))
    assert checked > 600

    # hold the units on one row: the page then shows exactly that row
    units.hold.set()
    try:
        k = units.k
        page.wait_for_function(f"() => sdhsMonitor.values.t === {k * DT!r}")
        time.sleep(0.3)  # let the legs and the 3D view redraw
        values = _js(page, "sdhsMonitor.values")
        latest = _js(page, "sdhsMonitor.latest")
        assert latest["1"] == dcu_row(k) and latest["2"] == scu_row(k)
        for j, c in enumerate(DCU_COLUMNS):
            assert values[c] == dcu_row(k)[j], c
        for j, c in enumerate(SCU_COLUMNS):
            if c not in DCU_COLUMNS:  # a name both publish is shown from the dcu (the lower source id)
                assert values[c] == scu_row(k)[j], c
        # ... and each unit's own loop timing in the sources table
        d = dcu_row(k)
        want = {
            "scu": ["31", "77", "3"],
            "dcu": [f"{d[DCU_COLUMNS.index(c)] * s:g}" for c, s in (("wake_latency_ns", 1e-3), ("compute_ns", 1e-3), ("overruns", 1))],
        }

        def table():  # the tables redraw twice a second
            rows = {r.split("\t")[0]: r.split("\t")[-3:] for r in page.locator("#sources tr").all_inner_texts()}
            return rows if all(rows.get(n) == w for n, w in want.items()) else None

        try:
            wait_for(table, 3.0, "the sources table to show each unit's own timing", every_s=0.1)
        except AssertionError:
            raise AssertionError(f"{page.locator('#sources').inner_text()} != {want}") from None
        # readouts in the DOM (5 significant digits)
        for c in ["F_S_S_x", "M_S_S_y", "p_AB_G_x", "phi_beta", "leg_cmd_3", "leg_act_5"]:
            text = page.locator(f'td[data-col="{c}"]').first.inner_text()
            assert float(text) == pytest.approx(values[c], rel=1e-4, abs=1e-12), c
        # legs: commanded vs actual bars and the stroke limits from the scu's schema meta
        legs = _js(page, "[document.getElementById('chart-legs').data.map(d => d.y), document.getElementById('chart-legs').layout.shapes.map(s => s.y0)]")
        row = scu_row(k)
        assert legs[0][0] == row[1:7] and legs[0][1] == row[7:13]
        assert legs[1] == [1.38, 2.28]
        # cards: phase code 3 is cushioning_aligning (probe/cone), captured, platform state 4 engaged
        assert page.locator("#phase").inner_text() == "cushioning_aligning"
        assert page.locator("#capture").inner_text() == "captured"
        assert page.locator("#platform-state").inner_text() == "engaged"
        assert page.locator("#dcu-state").inner_text() == "tracking"
        assert page.locator("#links").inner_text().count("rdt") == 1
        # 3D view: plate joints in G, from the plate pose of the held row
        from sdhs.math.rotations import R_from_cardan
        from sdhs.monitor.platform_view import PlatformView

        view = PlatformView.from_documents({}, None)
        d = dcu_row(k)
        p = np.array([d[DCU_COLUMNS.index(c)] for c in ("p_GP_G_x", "p_GP_G_y", "p_GP_G_z")])
        R = R_from_cardan([d[DCU_COLUMNS.index(c)] for c in ("phi_alpha", "phi_beta", "phi_gamma")])
        pose = _js(page, "sdhsMonitor.pose")
        np.testing.assert_allclose(np.array(pose["plate_G"]), p + view.plate_P @ R.T, atol=1e-12)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "monitor-live.png"), full_page=True)
    finally:
        units.hold.clear()
    log.check()


def test_a_published_fault_appears_in_the_fault_log(live):
    units, page, url, log = live
    page.wait_for_function("() => window.sdhsMonitor && sdhsMonitor.updates > 0")
    units.dcu.event({"kind": "fault", "t": 4.321, "reason": "sensor: NaN sample"}, severity=2)
    units.scu.event({"kind": "phase", "phase": "captured"}, severity=0)  # not a fault
    page.wait_for_function("() => sdhsMonitor.faults.some(f => f.reason === 'sensor: NaN sample')")
    page.wait_for_function("() => !document.getElementById('fault-banner').classList.contains('hidden')")
    assert page.locator("#fault-banner").inner_text() == "FAULT at t = 4.321 s [dcu]: sensor: NaN sample"
    first = page.locator("#faults tbody tr").first.inner_text()
    assert "4.321" in first and "dcu" in first and "sensor: NaN sample" in first
    units.scu.event({"kind": "fault", "t": 5.0, "reason": "platform: following error"}, severity=2)
    page.wait_for_function("() => document.getElementById('fault-banner').innerText.includes('following error')")
    rows = page.locator("#faults tbody tr").all_inner_texts()
    assert "following error" in rows[0] and "NaN sample" in rows[1]  # the latest on top
    assert _js(page, "sdhsMonitor.faults.length") == 2
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "monitor-live.png"), full_page=True)  # with the fault log
    log.check()


@pytest.fixture(scope="module")
def replay_page(browser, tmp_path_factory):
    from sdhs.monitor import start_monitor_process, stop_monitor_process

    run = tmp_path_factory.mktemp("results") / "synthetic"
    cols, data = write_results(run, rows=3001, faults=[{"t": 1.5, "reason": "scu: stroke limit", "source": 2}])
    proc, url = start_monitor_process(None, port=0, replay_dir=run, speed=2.0)
    page = browser.new_page()
    log = PageLog(page, url.rstrip("/"))
    page.goto(url)
    page.wait_for_function("() => window.sdhsMonitor && sdhsMonitor.replay && sdhsMonitor.replay.shown >= 0")
    try:
        yield page, cols, data, log
    finally:
        page.close()
        stop_monitor_process(proc)


def _seek(page, t):
    page.evaluate(f"() => {{ const c = document.getElementById('cursor'); c.value = '{t!r}'; c.dispatchEvent(new Event('input')); }}")


def _fake_clock(page, ms):
    """Drive the replay's wall clock by hand (ms): the page's time then moves only when we say."""
    page.evaluate(f"() => {{ window.__sdhsClock = {ms!r}; sdhsMonitor.replay.clock = () => window.__sdhsClock; }}")


def _pause(page):
    if _js(page, "sdhsMonitor.replay.playing"):
        page.click("#play")
    page.wait_for_function("() => !sdhsMonitor.replay.playing")


@contextlib.contextmanager
def _replay_of(browser, run, **kw):
    from sdhs.monitor import start_monitor_process, stop_monitor_process

    proc, url = start_monitor_process(None, port=0, replay_dir=run, **kw)
    page = browser.new_page()
    try:
        log = PageLog(page, url.rstrip("/"))
        page.goto(url)
        page.wait_for_function("() => window.sdhsMonitor && sdhsMonitor.replay && sdhsMonitor.replay.shown >= 0")
        yield page, log
    finally:
        page.close()
        stop_monitor_process(proc)


def test_replay_plays_when_it_opens_with_its_controls_shown(browser, tmp_path):
    cols, data = write_results(tmp_path / "synthetic", rows=3001)
    with _replay_of(browser, tmp_path / "synthetic", speed=0.05) as (page, log):  # 3 s of run: 60 s to play
        # it opened playing, from the start, at the given speed, the bar and a hint in view
        assert _js(page, "sdhsMonitor.replay.playing") is True
        assert page.locator("#play").inner_text() == "Pause"
        assert page.locator("#replay-bar").is_visible() and page.locator("#cursor").is_visible()
        assert "playing at 0.05×" in page.locator("#replay-hint").inner_text()
        # the curves grow while it plays: rows drawn past the first, the cursor off the start
        page.wait_for_function("() => sdhsMonitor.replay.shown >= 2 && sdhsMonitor.charts.force.chart.traces[0].x.length >= 3",
                               timeout=20000)
        assert float(page.locator("#cursor").input_value()) > 0.0
        tr = _js(page, "sdhsMonitor.charts.force.chart.traces[0]")
        assert tr["y"] == data[: len(tr["x"]), cols.index("F_S_S_x")].tolist()
        _pause(page)
        assert "paused" in page.locator("#replay-hint").inner_text()
        log.check()


def test_replay_opened_paused_waits_at_the_start(browser, tmp_path):
    write_results(tmp_path / "synthetic", rows=301)
    with _replay_of(browser, tmp_path / "synthetic", speed=1.0, paused=True) as (page, log):
        _fake_clock(page, 0.0)
        page.evaluate("() => { window.__sdhsClock = 5000.0; sdhsMonitor.replay.tick(); }")
        assert _js(page, "[sdhsMonitor.replay.playing, sdhsMonitor.replay.t]") == [False, 0.0]
        assert page.locator("#play").inner_text() == "Play" and "paused" in page.locator("#replay-hint").inner_text()
        log.check()


def test_replay_cursor_shows_the_recorded_row_and_the_faults_up_to_it(replay_page):
    page, cols, data, log = replay_page
    _pause(page)
    assert _js(page, "sdhsMonitor.mode") == "replay"
    assert _js(page, "[sdhsMonitor.replay.tStart, sdhsMonitor.replay.tEnd, sdhsMonitor.replay.speed]") == [0.0, 3.0, 2.0]
    fx = cols.index("F_S_S_x")
    _seek(page, 1.2345)
    page.wait_for_function("() => sdhsMonitor.values.t === 1.234")
    v = _js(page, "sdhsMonitor.values")
    for j, c in enumerate(cols):
        assert v[c] == data[1234, j], c
    force = _js(page, "sdhsMonitor.charts.force.chart.traces[0]")
    assert len(force["x"]) == 1235 and force["x"][-1] == 1.234
    assert force["y"] == data[:1235, fx].tolist()
    # the fault at t = 1.5 s is not shown yet ...
    assert _js(page, "sdhsMonitor.replay.visibleFaults.length") == 0
    assert "hidden" in page.locator("#fault-banner").get_attribute("class")
    # ... and is, once the cursor passes it
    _seek(page, 2.0)
    page.wait_for_function("() => sdhsMonitor.values.t === 2.0")
    assert page.locator("#fault-banner").inner_text() == "FAULT at t = 1.500 s [scu]: scu: stroke limit"
    # going back drops it again and the curves end at the cursor
    _seek(page, 0.5)
    page.wait_for_function("() => sdhsMonitor.values.t === 0.5")
    assert _js(page, "sdhsMonitor.charts.force.chart.traces[0].x.length") == 501
    assert "hidden" in page.locator("#fault-banner").get_attribute("class")
    assert page.locator("#phase").inner_text() == "contact"  # code 1 at t = 0.5 s
    assert "location" in page.locator("#links").inner_text()  # summary.json links
    log.check()


def test_replay_play_pause_at_the_given_speed(replay_page):
    page, cols, data, log = replay_page
    _pause(page)
    _fake_clock(page, 1000.0)  # the page's clock stands still until the test moves it
    _seek(page, 0.0)
    page.wait_for_function("() => sdhsMonitor.values.t === 0.0")
    page.click("#play")
    page.wait_for_function("() => document.getElementById('play').textContent === 'Pause'")
    # 0.5 s of wall clock at 2x: the replay's time moves by exactly 1.0 s
    page.evaluate("() => { window.__sdhsClock = 1500.0; sdhsMonitor.replay.tick(); }")
    assert _js(page, "[sdhsMonitor.replay.t, sdhsMonitor.replay.playing]") == [1.0, True]
    page.wait_for_function("() => sdhsMonitor.values.t === 1.0")
    page.click("#play")
    page.wait_for_function("() => document.getElementById('play').textContent === 'Play'")
    paused = _js(page, "sdhsMonitor.replay.t")
    page.evaluate("() => { window.__sdhsClock = 9000.0; sdhsMonitor.replay.tick(); }")  # 7.5 s later
    assert _js(page, "sdhsMonitor.replay.t") == paused == 1.0
    # the curves grew while playing and show exactly the recorded rows up to the cursor
    force = _js(page, "sdhsMonitor.charts.force.chart.traces[0]")
    n = len(force["x"])
    assert n > 500 and force["y"] == data[:n, cols.index("F_S_S_x")].tolist()
    # play to the end: it stops there, on the last row
    _seek(page, 2.9)
    page.click("#play")
    page.evaluate("() => { window.__sdhsClock += 100.0; sdhsMonitor.replay.tick(); }")  # 0.2 s of replay
    page.wait_for_function("() => !sdhsMonitor.replay.playing", timeout=5000)
    assert "at the end" in page.locator("#replay-hint").inner_text()
    assert _js(page, "sdhsMonitor.replay.t") == 3.0
    assert _js(page, "sdhsMonitor.values.F_S_S_x") == data[-1, cols.index("F_S_S_x")]
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "monitor-replay.png"), full_page=True)
    log.check()
