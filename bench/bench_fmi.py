"""Cost of a DCU step through the FMU interface (fmpy driving `sdhs fmu export --kind dcu`)
against a direct call of the compiled `dcu_step`, in the same run.

Per step, microseconds (medians of interleaved rounds of many steps):

* ``direct``: ``dcu_step(m, d, w_S, q)`` called from Python (numba's dispatcher types the
  Model and Data on each call);
* ``entry``: the same kernel through its entry point for fixed types (what the realtime DCU
  calls, ``sdhs.units.entry``);
* ``fmu_step``: fmpy's ``doStep`` of one scenario step (the DCU step, the telemetry row of its
  outputs, pythonfmu's C-to-Python call);
* ``fmu_loop``: what a co-simulation master does per step: ``setReal`` of the 6 wrench inputs,
  ``doStep``, ``getReal`` of the 6 location outputs q.

Prints each with its ratio to ``direct`` and to ``entry``.

    python bench/bench_fmi.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

N_STEPS = 2000
ROUNDS = 15


def _per_step_us(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n * 1e6


def run(n_steps: int = N_STEPS, rounds: int = ROUNDS) -> dict:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from sdhs.config.loader import load_scenario
    from sdhs.fmi.export import export_fmu
    from sdhs.model import build_model, make_data
    from sdhs.units.dcu import dcu_step
    from sdhs.units.entry import entry_point

    spec = load_scenario("paper")
    m = build_model(spec)
    dt = m.dt
    w = np.array([-120.0, 3.0, 0.0, 0.0, 1.5, 0.0])
    q = np.zeros(6)
    with tempfile.TemporaryDirectory(prefix="sdhs-bench-fmi-") as tmp:
        path = export_fmu(spec, "dcu", Path(tmp) / "dcu.fmu")
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, unzipdir=Path(tmp) / "u"),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        vin = [vr[n] for n in ("F_S_S_x", "F_S_S_y", "F_S_S_z", "M_S_S_x", "M_S_S_y", "M_S_S_z")]
        vq = [vr[n] for n in ("p_GP_G_x", "p_GP_G_y", "p_GP_G_z", "phi_alpha", "phi_beta", "phi_gamma")]
        wl = list(w)
        t = [0.0]

        d_direct, d_entry = make_data(m), make_data(m)
        step_entry = entry_point(dcu_step, m, d_entry, w, q)
        dcu_step(m, d_direct, w, q)

        def direct(n):
            for _ in range(n):
                dcu_step(m, d_direct, w, q)

        def entry(n):
            for _ in range(n):
                step_entry(m, d_entry, w, q)

        def fmu_step(n):
            tt = t[0]
            for _ in range(n):
                fmu.doStep(currentCommunicationPoint=tt, communicationStepSize=dt)
                tt += dt
            t[0] = tt

        def fmu_loop(n):
            tt = t[0]
            for _ in range(n):
                fmu.setReal(vin, wl)
                fmu.doStep(currentCommunicationPoint=tt, communicationStepSize=dt)
                fmu.getReal(vq)
                tt += dt
            t[0] = tt

        cases = {"direct": direct, "entry": entry, "fmu_step": fmu_step, "fmu_loop": fmu_loop}
        fmu.setReal(vin, wl)
        for fn in cases.values():  # warm: caches, the first calls' set-up
            fn(100)
        samples: dict[str, list[float]] = {k: [] for k in cases}
        for _ in range(rounds):
            for k, fn in cases.items():
                samples[k].append(_per_step_us(fn, n_steps))
        fmu.terminate()
        fmu.freeInstance()
    med = {k: statistics.median(v) for k, v in samples.items()}
    return {
        "steps_per_round": n_steps,
        "rounds": rounds,
        "us_per_step": med,
        "ratio_to_direct": {k: med[k] / med["direct"] for k in med},
        "ratio_to_entry": {k: med[k] / med["entry"] for k in med},
    }


def report(r: dict) -> str:
    lines = [f"DCU step of the paper scenario, median of {r['rounds']} rounds x {r['steps_per_round']} steps",
             f"{'path':10s} {'us/step':>9s} {'x direct':>9s} {'x entry':>9s}"]
    for k, v in r["us_per_step"].items():
        lines.append(f"{k:10s} {v:9.2f} {r['ratio_to_direct'][k]:9.2f} {r['ratio_to_entry'][k]:9.2f}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(run()))
    sys.exit(0)
