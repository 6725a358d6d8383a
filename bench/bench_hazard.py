"""Realtime `sdhs hil paper` runs with the timing hazards injected, with and without the passivity
controller: how many end `ok`, in a safe stop or `unsafe`, how many captured, the first fault and
the energy the loop created and the controller removed (docs/performance.md).

Cases: `--fault jitter=2` (every datagram of the sample and location links 0..2 ms late, the same
seeded sequence in every run; the runs differ in their real timing) and `--fault stall=30@4` (the
DCU's loop paused 30 ms at 4 s, after capture at about 3.58 s), each with `hil.passivity` observer
(the default) and controller. Runs of 6 s; SDHS_BENCH_HAZARD_RUNS runs per case (default 20,
about 15 s each on 2 cores: 80 runs take 20 min); SDHS_BENCH_HAZARD_CASES=WORD runs only the cases
whose "fault / mode" name contains WORD (e.g. `stall`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CASES = (("jitter=2", "observer"), ("jitter=2", "controller"), ("stall=30@4", "observer"), ("stall=30@4", "controller"))
DURATION_S = 6.0


def _one(out: Path, fault: str, mode: str, seed: int) -> dict:
    cmd = [sys.executable, "-m", "sdhs", "hil", "paper", "--out", str(out), "--pacing", "realtime", "--no-report",
           "--duration", str(DURATION_S), "--fault", fault, "--set", f"hil.passivity={mode}",
           "--set", "run.require_capture=false", "--set", f"run.seed={seed}"]
    p = subprocess.run(cmd, capture_output=True, timeout=300)
    s = json.loads((out / "summary.json").read_text())
    h = s.get("hil", {})
    dist = s.get("distributed", {})
    return {
        "code": p.returncode,
        "verdict": s["verdict"].split(":")[0],
        "faults": [f["reason"] for f in s.get("faults", [])][:2],
        "E_loop_J": h.get("E_loop_J"),
        "removed_J": (h.get("passivity") or {}).get("removed_J"),
        "captured": bool(s.get("mechanism", {}).get("captured")),
        "within_stroke": (dist.get("platform") or {}).get("within_stroke"),
    }


def run() -> dict:
    n = int(os.environ.get("SDHS_BENCH_HAZARD_RUNS", "20"))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        pick = os.environ.get("SDHS_BENCH_HAZARD_CASES", "")
        for fault, mode in CASES:
            if pick not in f"{fault} / {mode}":
                continue
            rows = []
            for i in range(n):
                rows.append(_one(Path(tmp) / f"{fault}-{mode}-{i}", fault, mode, seed=i))  # run.seed: the sensor's noise
            out[f"{fault} / {mode}"] = rows
    return {"runs_per_case": n, "duration_s": DURATION_S, "cases": out}


def report(r: dict) -> str:
    lines = [f"{r['runs_per_case']} realtime `sdhs hil paper` runs of {r['duration_s']:g} s per case",
             "| fault / hil.passivity | ok | safe stop | unsafe | other | captured | E_loop median (J) | removed median (J) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, rows in r["cases"].items():
        v = [x["verdict"] for x in rows]
        ok, safe, unsafe = v.count("ok"), sum(x.startswith("safe stop") for x in v), v.count("unsafe")
        el = sorted(x["E_loop_J"] for x in rows if x["E_loop_J"] is not None)
        rm = sorted(x["removed_J"] for x in rows if x["removed_J"] is not None)
        med = lambda a: f"{a[len(a) // 2]:.3g}" if a else "n/a"  # noqa: E731
        lines.append(f"| {name} | {ok} | {safe} | {unsafe} | {len(v) - ok - safe - unsafe} | {sum(x['captured'] for x in rows)} "
                     f"| {med(el)} | {med(rm)} |")
        reasons = sorted({f for x in rows for f in x["faults"][:1]})
        if reasons:
            lines.append(f"|   first faults | {'; '.join(reasons)[:300]} | | | | | | |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(run()))
