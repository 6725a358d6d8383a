"""`sdhs campaign`: runs per second on Dask, against the same runs in one process and against a
shell loop of `sdhs run`; the boundary method's runs against a grid of the same resolution.

* Workload: the `idss` preset's N = 200 runs (Monte Carlo over the IDSS initial contact
  conditions, 12 s of the paper's docking each).
* "in-process": the same N runs one after another in this process (sdhs.campaign.runner.run_batch,
  kernels loaded before the clock), median of REPEAT: the cost of a run without any distribution.
* "LocalCluster, W workers": the campaign engine on a LocalCluster of W worker processes (one
  thread each), from the first task submitted to the last row written (summary ``wall_time_s``),
  median of REPEAT campaigns; the cluster's start and its workers' warm-up are timed apart.
  The limit for W workers is W / (one run's wall time in-process, kernels warm): W x the
  in-process runs/s; "of the limit" is the cluster's runs/s over it. The parallel efficiency
  1 -> 2 workers is runs/s on 2 workers / (2 x runs/s on 1 worker).
* "`sdhs run` loop": one `sdhs run` process per run (what a shell loop does), the whole command,
  median of 3.
* boundary: the paper case's lateral-offset capture boundary over [0, 0.4] m to 4 mm by bisection
  (9 runs) against a grid of that resolution (101 runs), on 2 workers.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

N = 200
REPEAT = 3


def _client(workers: int):
    import logging

    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(cluster)
    return client, cluster, time.perf_counter() - t0


def run() -> dict:
    from sdhs.campaign import execute
    from sdhs.campaign.runner import WarmUp, run_batch, warm_up
    from sdhs.campaign.sampling import mc_cases
    from sdhs.campaign.spec import base_mapping, load_campaign

    spec, folder = load_campaign("idss")
    spec = spec.model_copy(update={"monte_carlo": spec.monte_carlo.model_copy(update={"n": N})})
    base = base_mapping(spec, folder)
    warm_up(base)
    cases = mc_cases(spec)

    walls = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        rows = run_batch(base, cases, spec.criteria, spec.monte_carlo.seed, None, "none")
        walls.append(time.perf_counter() - t0)
    inproc = statistics.median(walls)
    captured = sum(bool(r["captured"]) for r in rows)
    res = {"runs": N, "captured": captured, "in_process_s": inproc, "in_process_runs_per_s": N / inproc, "cluster": {}}

    for w in (1, 2):
        client, cluster, t_start = _client(w)
        try:
            t1 = time.perf_counter()
            client.register_plugin(WarmUp(base), name="sdhs-warm-up")
            t_warm = time.perf_counter() - t1
            walls = []
            for _ in range(REPEAT):
                with tempfile.TemporaryDirectory() as tmp:
                    s = execute(spec, Path(tmp) / "c", client=client, quiet=True, report=False)
                walls.append(s["wall_time_s"])
            wall = statistics.median(walls)
            res["cluster"][w] = {"start_s": t_start, "warm_up_s": t_warm, "wall_s": wall, "runs_per_s": N / wall,
                                 "efficiency": (N / wall) / (w * N / inproc)}
        finally:
            client.close()
            cluster.close()

    sdhs = str(Path(sys.executable).parent / "sdhs")
    inp = cases[0][1]
    sets = [f"run.duration={base['run']['duration']}", "run.require_capture=false",
            "initial.relative.approach_velocity=[{}, {}, {}]".format(*(inp[f"initial.relative.approach_velocity[{i}]"] for i in range(3))),
            "initial.relative.lateral_offset=[{}, {}]".format(*(inp[f"initial.relative.lateral_offset[{i}]"] for i in range(2)))]
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(3):
            cmd = [sdhs, "run", "paper", "--out", f"{tmp}/r{i}", "-q"] + [a for s in sets for a in ("--set", s)]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
    res["sdhs_run_command_s"] = statistics.median(walls)
    res["sdhs_run_loop_runs_per_s"] = 1.0 / res["sdhs_run_command_s"]

    from sdhs.campaign.spec import parse_campaign

    bspec = parse_campaign({"name": "b", "base": "paper", "set": {"run.duration": 12.0, "run.require_capture": False},
                            "method": "boundary", "keys": {"initial.relative.lateral_offset[0]": {"low": 0.0, "high": 0.4}},
                            "boundary": {"key": "initial.relative.lateral_offset[0]", "tol": 0.004}})
    client, cluster, _ = _client(2)
    try:
        client.register_plugin(WarmUp(base), name="sdhs-warm-up")
        with tempfile.TemporaryDirectory() as tmp:
            s = execute(bspec, Path(tmp) / "b", client=client, quiet=True, report=False)
        rec = s["boundary"][0]
        res["boundary"] = {"runs": s["runs"], "grid_runs": int(round(0.4 / 0.004)) + 1, "wall_s": s["wall_time_s"],
                           "boundary_m": rec["boundary"], "bracket_m": [rec["low"], rec["high"]]}
    finally:
        client.close()
        cluster.close()
    return res


def report(r: dict) -> str:
    lines = [f"idss preset, {r['runs']} runs (12 s each; {r['captured']} captured)", "",
             "| how | runs/s | x in-process | of the limit (W x in-process) | cluster start + warm-up (s) |",
             "|---|---|---|---|---|",
             f"| in-process, one after another | {r['in_process_runs_per_s']:.2f} | 1 | - | - |"]
    for w, c in sorted(r["cluster"].items(), key=lambda kv: int(kv[0])):
        lines.append(f"| LocalCluster, {w} worker{'s' if int(w) > 1 else ''} | {c['runs_per_s']:.2f} | "
                     f"{c['runs_per_s'] / r['in_process_runs_per_s']:.2f} | {c['efficiency']:.2f} | "
                     f"{c['start_s']:.1f} + {c['warm_up_s']:.1f} |")
    lines.append(f"| `sdhs run` loop (one process per run, {r['sdhs_run_command_s']:.2f} s each) | "
                 f"{r['sdhs_run_loop_runs_per_s']:.2f} | {r['sdhs_run_loop_runs_per_s'] / r['in_process_runs_per_s']:.2f} | - | - |")
    c1, c2 = r["cluster"].get(1) or r["cluster"].get("1"), r["cluster"].get(2) or r["cluster"].get("2")
    lines.append("")
    lines.append(f"parallel efficiency 1 -> 2 workers: {c2['runs_per_s'] / (2 * c1['runs_per_s']):.2f}; "
                 f"one run in-process {1e3 * r['in_process_s'] / r['runs']:.1f} ms")
    b = r["boundary"]
    best = max(r["cluster"].values(), key=lambda c: c["runs_per_s"])
    lines += ["", f"campaign on the best cluster vs a `sdhs run` loop: {best['runs_per_s'] / r['sdhs_run_loop_runs_per_s']:.1f}x",
              f"boundary (paper, lateral offset, 4 mm): {b['runs']} runs in {b['wall_s']:.1f} s on 2 workers "
              f"vs {b['grid_runs']} for a grid of that resolution ({b['grid_runs'] / b['runs']:.0f}x fewer); "
              f"boundary {b['boundary_m']:.4f} m, bracket {b['bracket_m'][0]:.4f}..{b['bracket_m'][1]:.4f} m"]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(run()))
