"""Monitor without a browser: the stream aggregate, the replay loader, the column vocabulary,
the read-only HTTP surface and the process plumbing. Also holds the synthetic units that the
browser tests (test_monitor_browser.py) publish from."""

from __future__ import annotations

import json
import math
import os
import socket
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from sdhs.monitor import columns as monitor_columns
from sdhs.net import packets

pytestmark = pytest.mark.timing  # wall-clock bounds on loopback: make test runs it in its serial part

# ---- synthetic units: deterministic rows, a function of the tick k only ---------------------

DCU_COLUMNS = (
    ["t"] + list(monitor_columns.WRENCH_FORCE + monitor_columns.WRENCH_MOMENT + monitor_columns.REL_POSITION + monitor_columns.CARDAN + monitor_columns.PLATE_POSITION)
    + ["phase", "captured", "latch_closure", "dcu_state", "wake_latency_ns", "compute_ns", "overruns",
       "link_rdt_received", "link_rdt_lost", "link_rdt_late"]
)
SCU_COLUMNS = (
    ["t"] + list(monitor_columns.LEG_CMD + monitor_columns.LEG_ACT)
    + ["platform_state", "platform_fault_bits", "e2e_delay_ns", "link_location_received", "link_location_lost", "link_location_late",
       "wake_latency_ns", "compute_ns", "overruns"]
)
SCU_META = {"leg_length_min": 1.38, "leg_length_max": 2.28}
DT = 1e-3


def dcu_row(k: int) -> list[float]:
    t = k * DT
    w = 2 * math.pi * 0.5
    phase = 0.0 if t < 0.5 else (1.0 if t < 1.0 else 3.0)
    return [
        t,
        -600.0 * math.sin(w * t), 40.0 * math.cos(w * t), -25.0 + k % 7, 3.0 * math.sin(3 * t), -2.0, 0.5 * math.sin(5 * t),
        -0.45 + 0.1 * math.sin(w * t), 0.01 * math.cos(w * t), -0.002,
        0.01 * math.sin(t), -0.01 * math.cos(t), 0.004,
        1.8 + 0.05 * math.sin(w * t), 0.02 * math.cos(w * t), -0.01,
        phase, 1.0 if phase >= 2 else 0.0, min(1.0, max(0.0, t - 1.0)), 0.0,
        20_000.0 + (k % 50) * 100.0, 150_000.0 + (k % 13) * 1000.0, float(k // 400),
        float(k), float(k // 1000), 0.0,
    ]


def scu_row(k: int) -> list[float]:
    t = k * DT
    cmd = [1.83 + 0.02 * i + 0.05 * math.sin(2 * math.pi * 0.5 * t + i) for i in range(6)]
    act = [c - 0.001 * (i + 1) for i, c in enumerate(cmd)]
    return [t] + cmd + act + [4.0, 0.0, 2_500_000.0 + (k % 11) * 10_000.0, float(k), 0.0, float(k // 2000), 31_000.0, 77_000.0, 3.0]


class Units:
    """Two publishers (dcu, scu) ticking at about 1 kHz from one thread, for a bounded time."""

    def __init__(self):
        from sdhs.telemetry.stream import Publisher

        self.dcu = Publisher(DCU_COLUMNS, source=1, meta={"mechanism": "probe_cone"})  # as the unit with the phase column names it
        self.scu = Publisher(SCU_COLUMNS, source=2, meta=SCU_META)
        self.k = 0
        self.hold = threading.Event()  # set: keep publishing the same last row
        self._stop = threading.Event()
        self._thread = None

    @property
    def addresses(self) -> list[tuple[str, int]]:
        return [tuple(self.dcu.address), tuple(self.scu.address)]

    def tick(self) -> None:
        if not self.hold.is_set():
            self.k += 1
        t_origin = time.monotonic_ns() - 3_000_000
        self.dcu.publish(dcu_row(self.k))
        self.scu.publish(scu_row(self.k), t_origin_ns=t_origin)

    def start(self, max_s: float = 60.0) -> "Units":
        def run():
            end = time.monotonic() + max_s
            nxt = time.monotonic()
            while not self._stop.is_set() and time.monotonic() < end:
                self.tick()
                nxt += DT
                d = nxt - time.monotonic()
                if d > 0:
                    time.sleep(d)
                else:
                    nxt = time.monotonic()

        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.dcu.close()
        self.scu.close()


def write_results(folder, rows: int = 3001, with_legs: bool = True, faults=None):
    """A results folder in the documented format (docs/telemetry.md), written by sdhs's writer."""
    from sdhs.telemetry.parquet import write_telemetry

    folder.mkdir(parents=True, exist_ok=True)
    extra = [j for j, c in enumerate(SCU_COLUMNS) if c not in DCU_COLUMNS] if with_legs else []
    cols = list(DCU_COLUMNS) + [SCU_COLUMNS[j] for j in extra]
    data = np.array([dcu_row(k) + [scu_row(k)[j] for j in extra] for k in range(rows)])
    write_telemetry(folder / "telemetry.parquet", cols, data, meta={"scenario": "synthetic", "mechanism": "probe_cone"})
    summary = {
        "name": "synthetic", "step_s": DT, "duration_s": (rows - 1) * DT, "rows": rows,
        "end": {"code": 0, "reason": "completed", "completed": True},
        "platform": {"limits": {"length_min": 1.38, "length_max": 2.28}},
        "links": {"location": {"received": 3000, "accepted": 2990, "lost": 10, "duplicated": 0, "late": 2, "stale": 0, "rejected": {}}},
    }
    if faults is not None:
        summary["faults"] = faults
    (folder / "summary.json").write_text(json.dumps(summary))
    return cols, data


def wait_for(pred, timeout_s: float, what: str, every_s: float = 0.02):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


# ---- the column vocabulary -----------------------------------------------------------------


def test_timing_and_link_column_names():
    assert monitor_columns.timing_column_scale("wake_latency_ns") == ("wake_latency", 1e-3)
    assert monitor_columns.timing_column_scale("e2e_delay_ms") == ("e2e_delay", 1e3)
    assert monitor_columns.timing_column_scale("compute_s") == ("compute", 1e6)
    assert monitor_columns.timing_column_scale("wake_latency") is None
    assert monitor_columns.link_column("link_rdt_lost") == ("rdt", "lost")
    assert monitor_columns.link_column("link_dcu_scu_late") == ("dcu_scu", "late")
    assert monitor_columns.link_column("link_rdt") is None and monitor_columns.link_column("leg_cmd_0") is None


def test_stroke_limits_found_in_meta_summary_or_scenario():
    assert monitor_columns.leg_stroke_limits({"leg_length_min": 1.0, "leg_length_max": 2.0}) == (1.0, 2.0)
    assert monitor_columns.leg_stroke_limits({}, {"platform": {"limits": {"length_min": 1.38, "length_max": 2.28}}}) == (1.38, 2.28)
    # a range that is not a range is ignored, the next document is used
    assert monitor_columns.leg_stroke_limits({"stroke_min": 2.0, "stroke_max": 1.0}, {"stroke_min": 0.1, "stroke_max": 0.2}) == (0.1, 0.2)
    assert monitor_columns.leg_stroke_limits({}, {"x": 1}) is None


def test_fault_entries_from_events_and_summary():
    f = monitor_columns.fault_from_event({"kind": "fault", "t": 12.345, "reason": "sensor: NaN sample"}, 1, 2, 0.0)
    assert f == {"t": 12.345, "source": "dcu", "severity": 2, "reason": "sensor: NaN sample"}
    assert monitor_columns.fault_from_event({"kind": "phase", "phase": "captured"}, 1, 0, 1.0) is None
    # severity 2 without a kind is a fault too; missing t takes the fallback
    assert monitor_columns.fault_from_event({"reason": "estop"}, 3, 2, 7.5)["t"] == 7.5
    got = monitor_columns.faults_from_summary({"faults": [{"t": 2.0, "reason": "b", "source": 2}, "plain text", {"t": 1.0, "reason": "a"}]})
    assert [x["reason"] for x in got] == ["a", "b", "plain text"]
    assert got[1]["source"] == "scu"


def test_json_safe_replaces_non_finite():
    assert monitor_columns.json_safe({"a": [1.0, float("nan")], "b": float("inf")}) == {"a": [1.0, None], "b": None}


# ---- the live aggregate --------------------------------------------------------------------


def _frame(seq, t_send_ns, values, source=1, t_origin_ns=0):
    return packets.Frame(seq, t_send_ns, t_origin_ns, packets.schema_id_of(DCU_COLUMNS), source, tuple(values))


def test_live_state_decimates_keeps_latest_and_never_queues():
    from sdhs.monitor.live import LiveState

    st = LiveState(history_period_s=0.01, capacity=100, max_points=50)
    cols = list(DCU_COLUMNS)
    # 1000 frames 1 ms apart (recv clock), as a 1 kHz unit would send them
    for k in range(1000):
        st.ingest_frame(1, cols, _frame(k + 1, k * 1_000_000, dcu_row(k)), recv_ns=k * 1_000_000 + 50_000)
    s = st.sources[1]
    assert s.frames == 1000
    assert s.ring_n == 100  # one row per 10 ms
    assert s.transit_ns == 50_000
    cur = st.new_cursor()
    msgs = st.snapshot(cur)
    assert [m["type"] for m in msgs] == ["hello", "update"]
    up = msgs[1]
    # the latest row is always shown exactly
    assert up["latest"]["1"] == dcu_row(999)
    assert up["values"]["F_S_S_x"] == dcu_row(999)[1]
    # at most max_points rows in one message, the newest ones, each exactly a published row
    ser = up["series"]["1"]
    assert len(ser["t"]) == 50
    ks = [round(t / DT) for t in ser["t"]]
    assert ks == list(range(500, 1000, 10))
    fx = DCU_COLUMNS.index("F_S_S_x")
    assert ser["cols"]["F_S_S_x"] == [dcu_row(k)[fx] for k in ks]
    # a second snapshot carries only what is new; a client far behind skips (bounded ring)
    assert st.snapshot(cur)[0]["series"] == {}
    # ... also when the reader was held up and gets them as one burst (decimation on the unit's clock)
    for k in range(1000, 3000):
        st.ingest_frame(1, cols, _frame(k + 1, k * 1_000_000, dcu_row(k)), recv_ns=3_000_000_000)
    ser = st.snapshot(cur)[0]["series"]["1"]
    assert len(ser["t"]) == 50 and round(ser["t"][-1] / DT) == 2990


def test_live_state_pose_signals_and_faults():
    from sdhs.math.rotations import R_from_cardan
    from sdhs.monitor.live import LiveState

    st = LiveState()
    st.ingest_frame(2, list(SCU_COLUMNS), packets.Frame(1, 10, 0, 0, 2, tuple(scu_row(5))), 20, SCU_META)
    st.ingest_frame(1, list(DCU_COLUMNS), _frame(1, 10, dcu_row(5)), 20, {"mechanism": "probe_cone"})
    st.ingest_event(1, 2, {"kind": "fault", "t": 0.123, "reason": "sensor: NaN sample"}, 30)
    st.ingest_event(2, 0, {"kind": "phase", "phase": "contact"}, 40)
    cur = st.new_cursor()
    hello, up = st.snapshot(cur)
    # the same name from two sources: the lower source id wins ("t" from the dcu)
    assert hello["signals"]["t"] == "1" and hello["signals"]["leg_cmd_0"] == "2"
    assert hello["stroke"] == [1.38, 2.28] or hello["stroke"] == (1.38, 2.28)
    assert hello["phase_names"][3] == "cushioning_aligning"
    assert [f["reason"] for f in up["faults"]] == ["sensor: NaN sample"]
    assert len(up["events"]) == 2
    # plate joints in G = p_GP_G + R_GB plate_P (eq. 14 with R_GP = R_GB), against a plain product
    row = dcu_row(5)
    p = np.array([row[DCU_COLUMNS.index(c)] for c in monitor_columns.PLATE_POSITION])
    phi = np.array([row[DCU_COLUMNS.index(c)] for c in monitor_columns.CARDAN])
    view = st._view
    want = np.array([p + R_from_cardan(phi) @ q for q in view.plate_P])
    np.testing.assert_allclose(np.array(up["pose"]["plate_G"]), want, atol=1e-12)
    R = R_from_cardan(phi)
    np.testing.assert_allclose(np.array(up["pose"]["probe_tip_G"]) - p, 0.5 * R[:, 0], atol=1e-12)
    # the faults are delivered once per client
    assert st.snapshot(cur)[0]["faults"] == []


def test_live_state_resets_a_source_that_changes_its_columns():
    from sdhs.monitor.live import LiveState

    st = LiveState(history_period_s=0.0)
    st.ingest_frame(1, list(DCU_COLUMNS), _frame(1, 1, dcu_row(1)), 1)
    cur = st.new_cursor()
    st.snapshot(cur)
    st.ingest_frame(1, ["t", "F_S_S_x"], packets.Frame(2, 2, 0, 0, 1, (0.5, 7.0)), 2)
    msgs = st.snapshot(cur)
    assert msgs[0]["type"] == "hello" and msgs[0]["sources"]["1"]["columns"] == ["t", "F_S_S_x"]
    assert msgs[1]["series"]["1"] == {"t": [0.5], "cols": {"F_S_S_x": [7.0]}}
    # a frame whose schema is not known yet is counted, not shown
    st.ingest_frame(3, None, packets.Frame(1, 3, 0, 0, 3, (1.0,)), 3)
    assert st.sources[3].frames_unknown_schema == 1 and st.sources[3].latest is None


def test_stream_reader_receives_from_real_publishers():
    from sdhs.monitor.live import LiveState, StreamReader

    u = Units()
    st = LiveState()
    rd = StreamReader(st, u.addresses).start()
    try:
        def got():
            u.tick()
            time.sleep(0.001)
            return 1 in st.sources and 2 in st.sources and st.sources[1].latest is not None and st.sources[2].latest is not None
        wait_for(got, 5.0, "frames from both publishers", every_s=0.0)
        u.hold.set()
        for _ in range(20):
            u.tick()
        wait_for(lambda: st.sources[1].latest == tuple(dcu_row(u.k)), 2.0, "the last row")
        u.dcu.event({"kind": "fault", "t": 1.5, "reason": "rig: estop"}, severity=2)
        wait_for(lambda: st.fault_n == 1, 2.0, "the fault event")
        assert st.faults[-1]["reason"] == "rig: estop" and st.faults[-1]["source"] == "dcu"
        assert st.trackers[1].lost == 0
    finally:
        rd.stop()
        u.stop()


# ---- replay loader ---------------------------------------------------------------------------


def test_load_results_decimates_with_recorded_rows_and_reads_faults(tmp_path):
    from sdhs.monitor.replay import VIEW_PREFIX, load_results

    cols, data = write_results(tmp_path / "run", rows=3001, faults=[{"t": 1.2, "reason": "scu: stroke", "source": 2}])
    full = load_results(tmp_path / "run")
    assert full.stride == 1 and full.rows == 3001
    assert full.faults[0]["reason"] == "scu: stroke" and full.faults[0]["source"] == "scu"
    max_cells = 3001 * (len(cols) + 21) // 7
    small = load_results(tmp_path / "run", max_cells=max_cells)
    assert small.stride in (7, 8)  # a whole stride, the smallest that fits
    assert small.data.size <= max_cells + len(small.columns)  # (+ the last row, always kept)
    idx = list(range(0, 3001, small.stride))
    if idx[-1] != 3000:
        idx.append(3000)
    j = small.columns.index("F_S_S_x")
    np.testing.assert_array_equal(small.data[j], data[idx, cols.index("F_S_S_x")])
    meta = small.meta_json(speed=2.0)
    assert meta["speed"] == 2.0 and meta["t_end"] == pytest.approx(3.0)
    assert meta["stroke"] == [1.38, 2.28] or tuple(meta["stroke"]) == (1.38, 2.28)
    assert meta["links"]["location"]["lost"] == 10
    assert any(c.startswith(VIEW_PREFIX) for c in small.columns)
    raw = np.frombuffer(small.payload(), dtype="<f8").reshape(len(small.columns), small.rows)
    np.testing.assert_array_equal(raw[j], small.data[j])


def test_load_results_rejects_bad_folders(tmp_path):
    from sdhs.monitor.replay import load_results

    with pytest.raises(ValueError, match="^run_dir: .* is not a folder"):
        load_results(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="^run_dir: .* has no telemetry.parquet"):
        load_results(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "telemetry.parquet").write_bytes(b"not parquet")
    with pytest.raises(ValueError, match="^run_dir: .* is not readable Parquet"):
        load_results(tmp_path / "bad")


# ---- the read-only HTTP surface, in a child process ----------------------------------------


def _request(url, method="GET", data=None, headers=None):
    req = urllib.request.Request(url, method=method, data=data, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, {k.lower(): v for k, v in r.headers.items()}, r.read()
    except urllib.error.HTTPError as e:
        return e.code, {k.lower(): v for k, v in e.headers.items()}, e.read()


@pytest.fixture(scope="module")
def live_monitor():
    from sdhs.monitor import start_monitor_process, stop_monitor_process

    u = Units()
    proc, url = start_monitor_process(u.addresses, port=0)
    u.start(max_s=40.0)
    yield u, proc, url
    stop_monitor_process(proc)
    u.stop()


def test_only_get_is_served_every_other_method_is_refused(live_monitor):
    _, _, url = live_monitor
    for path in ["", "index.html", "config.json", "status.json", "ws", "static/monitor.js", "vendor/plotly.min.js", "replay/meta.json", "anything/else"]:
        for method in ["POST", "PUT", "DELETE", "PATCH"]:
            status, headers, _ = _request(url + path, method=method, data=b"{}")
            assert status == 405, (method, path, status)
            assert headers.get("allow") == "GET, HEAD"
    status, headers, body = _request(url)
    assert status == 200 and b"/vendor/plotly.min.js" in body
    csp = headers["content-security-policy"]
    assert "default-src 'none'" in csp and "connect-src 'self'" in csp and "script-src 'self'" in csp
    # the page's own files name no other origin
    from pathlib import Path

    import sdhs.monitor

    static = Path(sdhs.monitor.__file__).with_name("static")
    for f in static.iterdir():
        text = f.read_text()
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, f


def test_host_header_and_cross_origin_websocket_are_refused(live_monitor):
    _, _, url = live_monitor
    status, _, _ = _request(url + "config.json", headers={"Host": "evil.example:8050"})
    assert status == 400
    host, port = url.split("//")[1].rstrip("/").split(":")
    # a websocket handshake from another site's page is refused; from the page's own origin accepted
    def handshake(origin):
        s = socket.create_connection((host, int(port)), timeout=5)
        s.sendall(
            (f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
             f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nOrigin: {origin}\r\n\r\n").encode()
        )
        line = s.recv(4096).split(b"\r\n", 1)[0]
        s.close()
        return line
    assert b"403" in handshake("http://evil.example")
    assert b"101" in handshake(f"http://{host}:{port}")


def test_plotly_is_served_from_the_installed_package(live_monitor):
    import plotly

    from sdhs.monitor.app import plotly_js_path

    _, _, url = live_monitor
    status, headers, body = _request(url + "vendor/plotly.min.js")
    assert status == 200 and headers["content-type"].startswith("text/javascript")
    assert body == plotly_js_path().read_bytes()
    assert str(plotly_js_path()).startswith(os.path.dirname(plotly.__file__))


def test_status_counts_frames_of_both_units(live_monitor):
    _, _, url = live_monitor

    def counted():
        st = json.loads(_request(url + "status.json")[2])
        return st if all(st["sources"].get(s, {}).get("frames", 0) > 200 for s in ("1", "2")) else None

    st = wait_for(counted, 10.0, "frames from both units", every_s=0.2)
    assert st["mode"] == "live" and st["sources"]["1"]["name"] == "dcu"


def test_a_browser_that_never_reads_does_not_stall_the_reader(live_monitor):
    """A websocket client that never reads: the server's send to it blocks, the UDP reader not."""
    _, _, url = live_monitor
    host, port = url.split("//")[1].rstrip("/").split(":")
    status = lambda: json.loads(_request(url + "status.json")[2])
    # a few seconds of history, so that the first message alone is a few hundred kB
    wait_for(lambda: status()["sources"].get("1", {}).get("history_rows", 0) >= 300, 10.0, "3 s of history", every_s=0.1)
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.settimeout(5)
    s.connect((host, int(port)))
    s.sendall(
        (f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
         "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n").encode()
    )
    try:
        # the server's buffers for this client fill up, and its send waits on the browser
        wait_for(lambda: any(c["sending"] for c in status()["clients"]), 8.0, "a send blocked on the stuck client", every_s=0.1)
        f0, t0 = status()["sources"]["1"]["frames"], time.monotonic()
        time.sleep(1.5)
        st = status()
        rate = (st["sources"]["1"]["frames"] - f0) / (time.monotonic() - t0)
        assert any(c["sending"] for c in st["clients"]), st["clients"]
        assert rate > 500, f"reader fell behind with a stuck client: {rate:.0f} frames/s (publisher ~1000/s)"
    finally:
        s.close()


def test_parse_publisher_and_bad_arguments():
    from sdhs.monitor.server import parse_publisher, serve

    assert parse_publisher("127.0.0.1:5000") == ("127.0.0.1", 5000)
    assert parse_publisher("[::1]:6000") == ("::1", 6000)
    for bad, msg in [("nohost", "expected HOST:PORT"), ("h:x", "integer"), ("h:0", "1..65535")]:
        with pytest.raises(ValueError, match="^--attach: .*" + msg):
            parse_publisher(bad)
    with pytest.raises(ValueError, match="^--attach: give"):
        serve()
    with pytest.raises(ValueError, match="^--host: 0.0.0.0 is not a loopback address"):
        serve(publishers=[("127.0.0.1", 9)], host="0.0.0.0")
    with pytest.raises(ValueError, match="^--speed"):
        serve(replay_dir="x", speed=0)


def test_cli_monitor_bad_input_exit_code(tmp_path, capsys):
    from sdhs.cli import main

    assert main(["monitor"]) == 2
    assert main(["monitor", "--replay", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "error: --attach: give" in err and "error: --replay: " in err and "is not a folder" in err
    assert main(["monitor", "--attach", "127.0.0.1:9", "--host", "10.1.2.3"]) == 2
    assert "needs --allow-remote" in capsys.readouterr().err


def test_start_and_stop_monitor_process_reports_url_and_ends_cleanly():
    from sdhs.monitor import start_monitor_process, stop_monitor_process

    proc, url = start_monitor_process([("127.0.0.1", 9)], port=0)
    try:
        assert url.startswith("http://127.0.0.1:") and url.endswith("/")
        assert json.loads(_request(url + "config.json")[2])["mode"] == "live"
        # the child runs at a lower priority than its parent
        assert os.getpriority(os.PRIO_PROCESS, proc.pid) >= os.getpriority(os.PRIO_PROCESS, 0) + 10 or os.getpriority(os.PRIO_PROCESS, proc.pid) == 19
    finally:
        code = stop_monitor_process(proc)
    assert code == 0  # SIGTERM is a clean stop (not the SIGKILL that follows a stop that hangs)
    assert stop_monitor_process(proc) == code  # a second stop is harmless
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url + "config.json", timeout=2)


def test_killing_the_monitor_mid_stream_does_not_slow_the_publisher():
    """Time bursts of publishes with a monitor subscribed, then after kill -9 of the monitor
    (its lease still live at the publisher, so the frames go to a dead port)."""
    from sdhs.monitor import start_monitor_process, stop_monitor_process

    u = Units()
    proc, url = start_monitor_process(u.addresses, port=0)
    try:
        wait_for(lambda: (u.tick() or True) and len(u.dcu.subscribers) == 1 and len(u.scu.subscribers) == 1, 10.0, "the monitor's leases", every_s=0.005)

        def burst(n=2000):
            worst = 0.0
            t0 = time.perf_counter()
            for _ in range(n):
                a = time.perf_counter()
                u.tick()
                worst = max(worst, time.perf_counter() - a)
            return (time.perf_counter() - t0) / n, worst

        burst(500)
        before = min(burst()[0] for _ in range(3))
        sent_before = u.dcu.sent
        proc.kill()
        proc.wait(5.0)
        assert len(u.dcu.subscribers) == 1  # the dead monitor still holds a lease
        runs = [burst() for _ in range(3)]
        after = min(r[0] for r in runs)
        worst = max(r[1] for r in runs)
        # timings are printed, not asserted (they depend on the machine's load); what makes the
        # publisher safe is structural: a non-blocking socket, every row sent or counted dropped
        print(f"publish: {before * 1e6:.1f} us before, {after * 1e6:.1f} us after the kill, worst {worst * 1e3:.2f} ms")
        assert u.dcu.sock.getblocking() is False and u.scu.sock.getblocking() is False
        assert u.dcu.sent + u.dcu.dropped > sent_before
        # the lease then expires and the publisher stops sending to it
        wait_for(lambda: (u.tick() or True) and not u.dcu.subscribers, 5.0, "the lease to expire", every_s=0.01)
    finally:
        stop_monitor_process(proc)
        u.stop()


def test_the_monitor_exits_by_itself_when_its_parent_dies(tmp_path):
    import subprocess
    import sys

    script = (
        "import os\n"
        "from sdhs.monitor import start_monitor_process\n"
        "proc, url = start_monitor_process([('127.0.0.1', 9)], port=0)\n"
        "print(proc.pid, url, flush=True)\n"
        "os._exit(0)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    pid = int(out.stdout.split()[0])

    def gone():
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] == "Z"  # exited, not yet reaped by init
        except FileNotFoundError:
            return True

    try:
        wait_for(gone, 5.0, "the orphaned monitor to exit", every_s=0.1)
    finally:
        if not gone():
            os.kill(pid, 9)
