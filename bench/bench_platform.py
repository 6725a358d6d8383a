"""Platform kernel timings: inverse kinematics and warm-started forward kinematics.

Compiled kernels against the plain NumPy reference (sdhs.platform.reference), on the
paper-sized platform. "call" = one kernel call from Python (includes numba's dispatch),
"loop" = per call inside a compiled loop (what the compiled run loops pay), "numpy" = the
reference. FK is warm-started like the realtime loop: the guess is the previous step's pose
along a docking-like motion sampled at 1 ms. Medians over repetitions.

Run: python bench/bench_platform.py    (run() returns the numbers as a dict)
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation

from sdhs.platform import paper_platform
from sdhs.platform import kinematics
from sdhs.platform import reference as ref

REPEATS = 15


@njit(cache=True)
def _ik_loop(geo, p, R, L, u, n):
    for _ in range(n):
        kinematics.ik_legs(geo, p, R, L, u)


@njit(cache=True)
def _fk_loop(geo, legs, p, R, fko, ws, info):
    total_iterations = 0.0
    for k in range(legs.shape[0]):
        kinematics.fk_solve(geo, legs[k], p, R, fko, ws, info)
        total_iterations += info[0]
    return total_iterations


def _median_per_call_us(fn, n_calls, repeats=REPEATS):
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        samples.append((time.perf_counter_ns() - t0) / n_calls / 1e3)
    return statistics.median(samples)


def _trajectory(platform, n):
    """Docking-like motion at 1 ms: 0.1 m/s along x with a 1 Hz swing of 5 cm and small tilts."""
    t = np.arange(n) * platform.dt
    p = platform.home_p_GP_G + np.column_stack([0.1 * t + 0.05 * np.sin(2 * np.pi * t), 0.02 * np.sin(3 * t), 0.01 * np.cos(2 * t)])
    rv = np.column_stack([0.01 * np.sin(2 * t), 0.02 * np.sin(1.3 * t), 0.01 * np.cos(t)])
    R = Rotation.from_rotvec(rv).as_matrix()
    legs = np.empty((n, 6))
    kinematics.ik_batch(platform.geo, np.ascontiguousarray(p), np.ascontiguousarray(R), legs, np.empty((n, 6, 3)))
    return p, R, legs


def run() -> dict:
    plat = paper_platform()
    geo = plat.geo
    base, plate = plat.geometry.base_G, plat.geometry.plate_P
    p = plat.home_p_GP_G + np.array([0.05, 0.01, -0.02])
    R = Rotation.from_rotvec([0.01, -0.02, 0.015]).as_matrix()
    L = np.empty(6)
    u = np.empty((6, 3))

    # ---- IK
    n = 2000
    kinematics.ik_legs(geo, p, R, L, u)
    _ik_loop(geo, p, R, L, u, 1)

    def ik_call():
        for _ in range(n):
            kinematics.ik_legs(geo, p, R, L, u)

    n_loop = 200_000
    ik_call_us = _median_per_call_us(ik_call, n)
    ik_loop_us = _median_per_call_us(lambda: _ik_loop(geo, p, R, L, u, n_loop), n_loop)
    n_np = 500
    ik_np_us = _median_per_call_us(lambda: [ref.ik(base, plate, p, R) for _ in range(n_np)], n_np)

    # ---- FK, warm start from the previous pose
    n_steps = 2000
    p_traj, R_traj, legs = _trajectory(plat, n_steps + 1)
    ws = np.zeros(kinematics.NWS)
    info = np.empty(kinematics.NFKI)
    fko = plat.fko

    def fk_call():
        pg, Rg = p_traj[0].copy(), R_traj[0].copy()
        for k in range(1, n_steps + 1):
            kinematics.fk_solve(geo, legs[k], pg, Rg, fko, ws, info)

    pg, Rg = p_traj[0].copy(), R_traj[0].copy()
    _fk_loop(geo, legs[1:2], pg, Rg, fko, ws, info)
    fk_call()
    fk_call_us = _median_per_call_us(fk_call, n_steps)

    def fk_loop():
        pg, Rg = p_traj[0].copy(), R_traj[0].copy()
        return _fk_loop(geo, legs[1:], pg, Rg, fko, ws, info)

    fk_loop_us = _median_per_call_us(fk_loop, n_steps)
    mean_iterations = fk_loop() / n_steps
    pg, Rg = p_traj[0].copy(), R_traj[0].copy()
    max_err = 0.0
    for k in range(1, n_steps + 1):
        kinematics.fk_solve(geo, legs[k], pg, Rg, fko, ws, info)
        max_err = max(max_err, float(np.max(np.abs(pg - p_traj[k]))))

    n_np_fk = 200

    def fk_np():
        pg, Rg = p_traj[0], R_traj[0]
        for k in range(1, n_np_fk + 1):
            pg, Rg, _it, _ok = ref.fk_newton(base, plate, legs[k], pg, Rg)

    fk_np_us = _median_per_call_us(fk_np, n_np_fk, repeats=5)

    return {
        "ik_us": {"compiled_call": ik_call_us, "compiled_loop": ik_loop_us, "numpy": ik_np_us},
        "fk_warm_us": {"compiled_call": fk_call_us, "compiled_loop": fk_loop_us, "numpy": fk_np_us},
        "fk_warm_mean_iterations": mean_iterations,
        "fk_warm_max_position_error_m": max_err,
        "ratio_numpy_over_compiled_call": {"ik": ik_np_us / ik_call_us, "fk_warm": fk_np_us / fk_call_us},
        "ratio_numpy_over_compiled_loop": {"ik": ik_np_us / ik_loop_us, "fk_warm": fk_np_us / fk_loop_us},
    }


def main() -> None:
    r = run()
    print("platform kernels, paper-sized platform, median over repetitions (microseconds per call)")
    print(f"{'kernel':<10} {'compiled call':>14} {'compiled loop':>14} {'numpy':>10} {'numpy/call':>11} {'numpy/loop':>11}")
    for key, label in (("ik_us", "IK"), ("fk_warm_us", "FK warm")):
        row = r[key]
        name = "ik" if key == "ik_us" else "fk_warm"
        print(
            f"{label:<10} {row['compiled_call']:>14.3f} {row['compiled_loop']:>14.3f} {row['numpy']:>10.2f} "
            f"{r['ratio_numpy_over_compiled_call'][name]:>10.0f}x {r['ratio_numpy_over_compiled_loop'][name]:>10.0f}x"
        )
    print(f"FK warm start: {r['fk_warm_mean_iterations']:.2f} Newton steps per solve on average, "
          f"max position error {r['fk_warm_max_position_error_m']:.1e} m")


if __name__ == "__main__":
    main()
