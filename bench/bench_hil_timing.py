"""A full `sdhs hil paper --pacing realtime` run: each unit's compute time and overruns.

The run is the paper's docking through the three unit processes at 1 kHz (approach, first touch,
capture, cushioning), under SCHED_FIFO when the OS grants it. For each unit it reports the step's
wall time (``compute_ns``: includes any time the thread was descheduled) and CPU time
(``cpu_ns``: the unit's own compute), their p50 / p99 / p99.9 against the 5 % of the step goal,
the overruns and how many of them the unit's own compute caused (CPU time above a period), the
skipped ticks, and the end-to-end delay (sensor sample -> applied leg command). Repeated
``REPEATS`` times; medians of the per-run figures.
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


def _one() -> dict:
    sdhs = str(Path(sys.executable).parent / "sdhs")
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([sdhs, "hil", "paper", "--out", tmp, "--pacing", "realtime"], capture_output=True, timeout=900)
        s = json.loads((Path(tmp) / "summary.json").read_text())
    d = s["distributed"]
    out = {"exit": p.returncode, "captured": bool(s["mechanism"].get("captured")),
           "verdict": s["verdict"], "faults": len(s["faults"]), "e2e": d.get("e2e_delay")}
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


def run() -> dict:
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
    summary["verdicts"] = [r["verdict"] for r in runs]
    summary["captured"] = [r["captured"] for r in runs]
    return {"summary": summary, "runs": runs}


def report(r: dict) -> str:
    s = r["summary"]
    lines = [f"`sdhs hil paper --pacing realtime`, {REPEATS} runs (medians); goal: compute p99.9 < 5 % of the step, "
             "no overrun caused by our own compute", "",
             "| unit | wall p50 (us) | wall p99.9 (us) | CPU p50 (us) | CPU p99 (us) | CPU p99.9 (us) | p99.9 / step | "
             "overruns | by own compute | skipped | SCHED_FIFO |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for u in UNITS:
        x = s[u]
        lines.append(f"| {u} | {x['compute_p50_us']:.0f} | {x['compute_p999_us']:.0f} | {x['cpu_p50_us']:.0f} | {x['cpu_p99_us']:.0f} | "
                     f"{x['cpu_p999_us']:.0f} | {x['cpu_p999_us'] / x['period_us'] * 100:.0f} % | {x['overruns']:g} | "
                     f"{x['overruns_by_compute']:g} | {x['ticks_skipped']:g} | {x['sched_fifo']} |")
    if s["e2e_p50_ms"] is not None:
        lines.append(f"\nend-to-end delay (sample -> applied command): p50 {s['e2e_p50_ms']:.2f} ms, p99 {s['e2e_p99_ms']:.2f} ms")
    lines.append(f"verdicts: {s['verdicts']}; captured: {s['captured']}")
    return "\n".join(lines)
