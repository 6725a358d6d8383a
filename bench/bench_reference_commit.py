"""This tree against commit 0ff94c5 (the core before the Model/Data split), side by side in one run.

Measured for each tree, alternating between the two:

* the cold compile of `sdhs run paper`: the whole command (12 s simulated, its results folder and
  report) with an empty numba cache, and the same command with the cache warm; the compile is
  their difference;
* the warm command's simulation wall time (summary.json's ``wall_time_s``) and start-up
  (``startup_s``);
* the DCU step: each tree's own bench/bench_dynamics.py ``ours()`` (the step in a compiled loop)
  and ``ours_per_call()`` (one call per step from Python, as that tree's realtime DCU calls it).

The reference tree is a clone of this repository checked out at 0ff94c5 in a temporary folder.
Both run in this virtualenv with PYTHONPATH at the tree's src/ and a numba cache directory of
their own (NUMBA_CACHE_DIR; a fresh empty one for every cold run). Medians of the repeats.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = "0ff94c5"
COLD_REPEATS = 2
WARM_REPEATS = 5
STEP_REPEATS = 3


def _env(tree: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree / "src")
    env["NUMBA_CACHE_DIR"] = str(cache)
    return env


def _run_paper(tree: Path, cache: Path, out: Path) -> tuple[float, dict]:
    """(wall s of the whole command, its summary.json)."""
    cmd = [sys.executable, "-m", "sdhs", "run", "paper", "--out", str(out), "-q"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=_env(tree, cache), cwd=tree, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{tree}: sdhs run paper exit {p.returncode}: {p.stderr.strip()[-400:]}")
    return wall, json.loads((out / "summary.json").read_text())


_STEP = """
import json, sys
sys.path.insert(0, "bench")
import bench_dynamics as b
print(json.dumps([b.ours(), b.ours_per_call()]))
"""


def _dcu_step(tree: Path, cache: Path) -> tuple[float, float]:
    p = subprocess.run([sys.executable, "-c", _STEP], env=_env(tree, cache), cwd=tree, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{tree}: DCU step bench failed: {p.stderr.strip()[-400:]}")
    loop_us, call_us = json.loads(p.stdout.strip().splitlines()[-1])
    return loop_us, call_us


def _clone(tmp: Path) -> Path:
    ref = tmp / "reference"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(ref)], check=True)
    subprocess.run(["git", "-C", str(ref), "checkout", "-q", REFERENCE], check=True)
    return ref


def run() -> dict:
    with tempfile.TemporaryDirectory(prefix="sdhs-bench-") as t:
        tmp = Path(t)
        trees = {"this": ROOT, REFERENCE: _clone(tmp)}
        res = {name: {"cold_s": [], "warm_s": [], "sim_s": [], "startup_s": [], "step_loop_us": [], "step_call_us": []}
               for name in trees}
        warm_cache = {name: tmp / f"cache-{name}" for name in trees}
        for i in range(COLD_REPEATS):
            for name, tree in trees.items():
                cold = tmp / f"cold-{name}-{i}"
                wall, _ = _run_paper(tree, cold, tmp / f"out-{name}")
                res[name]["cold_s"].append(wall)
                if i == 0:  # the first cold cache becomes the warm one
                    cold.rename(warm_cache[name])
        for _ in range(WARM_REPEATS):
            for name, tree in trees.items():
                wall, s = _run_paper(tree, warm_cache[name], tmp / f"out-{name}")
                res[name]["warm_s"].append(wall)
                res[name]["sim_s"].append(s["wall_time_s"])
                res[name]["startup_s"].append(s.get("startup_s"))
        for _ in range(STEP_REPEATS):
            for name, tree in trees.items():
                loop_us, call_us = _dcu_step(tree, warm_cache[name])
                res[name]["step_loop_us"].append(loop_us)
                res[name]["step_call_us"].append(call_us)
    out: dict = {"reference": REFERENCE, "cold_repeats": COLD_REPEATS, "warm_repeats": WARM_REPEATS,
                 "step_repeats": STEP_REPEATS, "raw": res}
    for name, r in res.items():
        med = {k: statistics.median(v) for k, v in r.items() if v and all(x is not None for x in v)}
        med["compile_s"] = med["cold_s"] - med["warm_s"]
        out[name] = med
    a, b = out["this"], out[REFERENCE]
    out["ratios"] = {k: a[k] / b[k] for k in ("cold_s", "compile_s", "warm_s", "sim_s", "step_loop_us", "step_call_us")}
    return out


def report(r: dict) -> str:
    ref = r["reference"]
    a, b, q = r["this"], r[ref], r["ratios"]
    rows = [
        ("`sdhs run paper`, cold cache (whole command)", "cold_s", "s", 1),
        ("  of which compile (cold - warm)", "compile_s", "s", 1),
        ("`sdhs run paper`, warm cache (whole command)", "warm_s", "s", 2),
        ("  simulation wall time (summary)", "sim_s", "s", 3),
        ("DCU step, compiled loop", "step_loop_us", "us", 3),
        ("DCU step, one call per step from Python", "step_call_us", "us", 3),
    ]
    lines = [f"this tree vs {ref}, medians (cold x{r['cold_repeats']}, warm x{r['warm_repeats']}, step x{r['step_repeats']})",
             f"  {'':48s} {'this':>9s} {ref:>9s}  ratio"]
    for label, k, unit, nd in rows:
        lines.append(f"  {label:48s} {a[k]:9.{nd}f} {b[k]:9.{nd}f}  {q[k]:5.2f}   {unit}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(run()))
