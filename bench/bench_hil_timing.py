"""A full `sdhs hil paper --pacing realtime` run: each unit's compute time and overruns.

The run is the paper's docking through the three unit processes at 1 kHz (approach, first touch,
capture, cushioning), under SCHED_FIFO when the OS grants it. For each unit it reports the step's
wall time (``compute_ns``: includes any time the thread was descheduled) and CPU time
(``cpu_ns``: the unit's own compute), their p50 / p99 / p99.9 against the 5 % of the step goal,
the overruns and how many of them the unit's own compute caused (CPU time above a period), the
skipped ticks, and the end-to-end delay (sensor sample -> applied leg command). Repeated
``REPEATS`` times; medians of the per-run figures.

The reference measured in the same session is the machine's floor: three processes with the
same executive, priority, phases (0, 0.3, 0.6 ms) and CPU-latency setting as the units, whose
step is a fixed few microseconds of Python (``FLOOR_WORK``). Their CPU time per tick at p99.9
is what this machine charges a 1 kHz Python loop for doing almost nothing (interrupts,
cache refills after each sleep); the units' figures are compared with it.

A second floor, also measured in the same session, adds to that trivial step exactly the
socket calls each unit makes per tick on loopback, with datagrams of the units' sizes and
nothing else: the rig drains its command socket and sends a sample frame and a status, the
DCU drains its sample socket and sends a location, the SCU drains its location and status
sockets and sends a command, and each polls its publisher's socket for subscriptions every
10 ms, as the units' publishers do. What
the kernel charges for these calls (each send runs the receiver's side of the loopback too)
is part of every unit's CPU time whatever the language of the rest of its tick.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPEATS = 3
UNITS = ("dcu", "scu", "rig")
FLOOR_TICKS = 12_000
FLOOR_WORK = 100  #: loop iterations of the floor's step (a few microseconds of Python, warm)
FLOOR_CODE = """
import json, sys, time
from sdhs.realtime.executive import Executive, ExecutiveConfig
from sdhs.realtime.os_tuning import OsTuning
t0, n, work = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
def step(k):
    s = 0.0
    for i in range(work):
        s += i * 0.5
cfg = ExecutiveConfig(period_ns=1_000_000, pacing="realtime", start_at_ns=t0, freeze_gc=False,
                      os_tuning=OsTuning(fifo_priority=80, cpu_dma_latency_us=0))
ex = Executive(cfg, n)
sm = ex.run(step)
print(json.dumps({"cpu_ns": sm["cpu_ns"], "overruns": sm["overruns"], "ticks_skipped": sm["ticks_skipped"]}))
"""

#: per unit: (phase ns, the sockets it drains, [(datagram bytes, destination socket)])
IO_UNITS = {
    "rig": (0, ["command"], [(316, "sample"), (136, "status")]),
    "dcu": (300_000, ["sample"], [(128, "location")]),
    "scu": (600_000, ["location", "status"], [(128, "command")]),
}
IO_FLOOR_CODE = """
import json, socket, sys
from sdhs.realtime.executive import Executive, ExecutiveConfig
from sdhs.realtime.os_tuning import OsTuning
t0, n, work = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
spec = json.loads(sys.argv[4])  # {"rx": [fd], "pub": fd, "tx": [[bytes, port]]}
rx = [socket.socket(fileno=fd) for fd in spec["rx"]]
pub = socket.socket(fileno=spec["pub"])
out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
out.setblocking(False)
for s in rx + [pub]:
    s.setblocking(False)
tx = [(bytes(size), ("127.0.0.1", port)) for size, port in spec["tx"]]
buf = bytearray(4096)
def step(k):
    s = 0.0
    for i in range(work):
        s += i * 0.5
    for r in rx:
        for _ in range(64):
            try:
                r.recv_into(buf)
            except OSError:
                break
    for data, addr in tx:
        try:
            out.sendto(data, addr)
        except OSError:
            pass
    if k % 10 == 0:  # the publisher reads lease requests every 10 ms (sdhs.telemetry.stream)
        try:
            pub.recv_into(buf)
        except OSError:
            pass
cfg = ExecutiveConfig(period_ns=1_000_000, pacing="realtime", start_at_ns=t0, freeze_gc=False,
                      os_tuning=OsTuning(fifo_priority=80, cpu_dma_latency_us=0))
ex = Executive(cfg, n)
sm = ex.run(step)
print(json.dumps({"cpu_ns": sm["cpu_ns"], "overruns": sm["overruns"], "ticks_skipped": sm["ticks_skipped"]}))
"""


def _io_floor() -> dict:
    """The trivial step plus each unit's socket calls per tick (see the module doc); per unit."""
    import socket
    import time

    socks = {}
    for name in ("command", "sample", "location", "status", "pub_rig", "pub_dcu", "pub_scu"):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", 0))
        socks[name] = s
    t0 = time.monotonic_ns() + 1_500_000_000
    procs = {}
    try:
        for u, (phase, rx, tx) in IO_UNITS.items():
            fds = [socks[r].fileno() for r in rx] + [socks[f"pub_{u}"].fileno()]
            spec = {"rx": fds[:-1], "pub": fds[-1], "tx": [[size, socks[d].getsockname()[1]] for size, d in tx]}
            procs[u] = subprocess.Popen([sys.executable, "-c", IO_FLOOR_CODE, str(t0 + phase), str(FLOOR_TICKS), str(FLOOR_WORK),
                                         json.dumps(spec)], stdout=subprocess.PIPE, text=True, pass_fds=fds)
        outs = {u: json.loads(p.communicate(timeout=120)[0]) for u, p in procs.items()}
    finally:
        for s in socks.values():
            s.close()
    return {u: {"cpu_p50_us": o["cpu_ns"]["p50"] * 1e-3, "cpu_p99_us": o["cpu_ns"]["p99"] * 1e-3,
                "cpu_p999_us": o["cpu_ns"]["p99_9"] * 1e-3, "overruns": o["overruns"], "ticks_skipped": o["ticks_skipped"]}
            for u, o in outs.items()}


def _one() -> dict:
    sdhs = str(Path(sys.executable).parent / "sdhs")
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sdhs, "hil", "paper", "--out", tmp, "--pacing", "realtime"], capture_output=True, timeout=900)
        s = json.loads((Path(tmp) / "summary.json").read_text())
    d = s["distributed"]
    out = {"exit": p.returncode, "captured": bool(s["mechanism"].get("captured")),
           "verdict": s["verdict"], "faults": len(s["faults"]), "e2e": d.get("e2e_delay"), "host_steal_s": d.get("host_steal_s")}
    for u in UNITS:
        t = d["timing"][u]
        out[u] = {
            "period_ns": t["period_ns"],
            "ticks_run": t["ticks_run"],
            "overruns": t["overruns"],
            "overruns_by_compute": t.get("overruns_by_compute"),
            "ticks_skipped": t["ticks_skipped"],
            "compute_ns": t["compute_ns"],
            "cpu_ns": t.get("cpu_ns"),
            "sched_fifo": (t.get("os_tuning") or {}).get("sched_fifo", {}).get("applied"),
        }
    return out


def _floor() -> dict:
    """Three trivial units at the units' phases, priority and latency setting (see the module doc)."""
    import time

    t0 = time.monotonic_ns() + 1_500_000_000
    procs = [subprocess.Popen([sys.executable, "-c", FLOOR_CODE, str(t0 + ph), str(FLOOR_TICKS), str(FLOOR_WORK)],
                              stdout=subprocess.PIPE, text=True) for ph in (0, 300_000, 600_000)]
    outs = [json.loads(p.communicate(timeout=120)[0]) for p in procs]
    return {"cpu_p50_us": statistics.median(o["cpu_ns"]["p50"] for o in outs) * 1e-3,
            "cpu_p99_us": statistics.median(o["cpu_ns"]["p99"] for o in outs) * 1e-3,
            "cpu_p999_us": statistics.median(o["cpu_ns"]["p99_9"] for o in outs) * 1e-3,
            "overruns": sum(o["overruns"] for o in outs), "ticks_skipped": sum(o["ticks_skipped"] for o in outs)}


def run() -> dict:
    floors = [_floor() for _ in range(REPEATS)]
    io_floors = [_io_floor() for _ in range(REPEATS)]
    runs = [_one() for _ in range(REPEATS)]
    summary = {}
    for u in UNITS:
        per = [r[u] for r in runs]
        summary[u] = {
            "compute_p50_us": statistics.median(r["compute_ns"]["p50"] for r in per) * 1e-3,
            "compute_p999_us": statistics.median(r["compute_ns"]["p99_9"] for r in per) * 1e-3,
            "cpu_p50_us": statistics.median(r["cpu_ns"]["p50"] for r in per) * 1e-3,
            "cpu_p99_us": statistics.median(r["cpu_ns"]["p99"] for r in per) * 1e-3,
            "cpu_p999_us": statistics.median(r["cpu_ns"]["p99_9"] for r in per) * 1e-3,
            "overruns": statistics.median(r["overruns"] for r in per),
            "overruns_by_compute": statistics.median(r["overruns_by_compute"] for r in per),
            "ticks_skipped": statistics.median(r["ticks_skipped"] for r in per),
            "ticks_run": statistics.median(r["ticks_run"] for r in per),
            "period_us": per[0]["period_ns"] * 1e-3,
            "sched_fifo": all(r["sched_fifo"] for r in per),
        }
    e2e = [r["e2e"]["stats_ns"] for r in runs if r.get("e2e") and r["e2e"]["stats_ns"]["count"]]
    summary["e2e_p50_ms"] = statistics.median(x["p50"] for x in e2e) * 1e-6 if e2e else None
    summary["e2e_p99_ms"] = statistics.median(x["p99"] for x in e2e) * 1e-6 if e2e else None
    summary["floor"] = {k: statistics.median(f[k] for f in floors) for k in floors[0]}
    summary["io_floor"] = {u: {k: statistics.median(f[u][k] for f in io_floors) for k in io_floors[0][u]} for u in UNITS}
    summary["verdicts"] = [r["verdict"] for r in runs]
    summary["captured"] = [r["captured"] for r in runs]
    return {"summary": summary, "runs": runs}


def report(r: dict) -> str:
    s = r["summary"]
    r_runs = r["runs"]
    lines = [f"`sdhs hil paper --pacing realtime`, {REPEATS} runs (medians); goal: compute p99.9 < 5 % of the step, "
             "no overrun caused by our own compute", "",
             "| unit | wall p50 (us) | wall p99.9 (us) | CPU p50 (us) | CPU p99 (us) | CPU p99.9 (us) | p99.9 / step | "
             "overruns | by own compute | skipped | SCHED_FIFO |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    f = s["floor"]
    lines.append(f"| floor (trivial step, 3 processes) | | | {f['cpu_p50_us']:.0f} | {f['cpu_p99_us']:.0f} | "
                 f"{f['cpu_p999_us']:.0f} | {f['cpu_p999_us'] / 1e3 * 100:.0f} % | {f['overruns']:g} | | "
                 f"{f['ticks_skipped']:g} | |")
    for u in UNITS:
        f = s["io_floor"][u]
        lines.append(f"| floor with the {u}'s socket calls | | | {f['cpu_p50_us']:.0f} | {f['cpu_p99_us']:.0f} | "
                     f"{f['cpu_p999_us']:.0f} | {f['cpu_p999_us'] / 1e3 * 100:.0f} % | {f['overruns']:g} | | {f['ticks_skipped']:g} | |")
    for u in UNITS:
        x = s[u]
        lines.append(f"| {u} | {x['compute_p50_us']:.0f} | {x['compute_p999_us']:.0f} | {x['cpu_p50_us']:.0f} | {x['cpu_p99_us']:.0f} | "
                     f"{x['cpu_p999_us']:.0f} | {x['cpu_p999_us'] / x['period_us'] * 100:.0f} % | {x['overruns']:g} | "
                     f"{x['overruns_by_compute']:g} | {x['ticks_skipped']:g} | {x['sched_fifo']} |")
    if s["e2e_p50_ms"] is not None:
        lines.append(f"\nend-to-end delay (sample -> applied command): p50 {s['e2e_p50_ms']:.2f} ms, p99 {s['e2e_p99_ms']:.2f} ms")
    f = s["floor"]
    lines.append(f"units' CPU p99.9 / floor's: " + ", ".join(f"{u} {s[u]['cpu_p999_us'] / f['cpu_p999_us']:.1f}x" for u in UNITS))
    lines.append(f"units' CPU p99.9 / their socket floor's: "
                 + ", ".join(f"{u} {s[u]['cpu_p999_us'] / s['io_floor'][u]['cpu_p999_us']:.1f}x" for u in UNITS))
    lines.append(f"verdicts: {s['verdicts']}; captured: {s['captured']}")
    lines.append("CPU time the host took from this VM during each run (steal): "
                 + ", ".join("n/a" if r.get("host_steal_s") is None else f"{r['host_steal_s'] * 1e3:.0f} ms" for r in r_runs))
    return "\n".join(lines)
