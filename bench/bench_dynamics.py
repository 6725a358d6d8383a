"""DCU step cost: our compiled kernel vs a plain NumPy reference vs MuJoCo (same two-body RK4 at 1 ms).

The DCU step = RK4 of the two-body model under the sensor wrench (moved to both centroids)
+ the platform location q (eq. 14). MuJoCo steps two free bodies with the same masses and
inertias, the same wrench applied through ``xfrc_applied``, ``integrator="RK4"``, 1 ms, no gravity.
Each number is the median of several repeats of many steps (microseconds per step).
Also measured: the start-up of `sdhs run` with a warm compile cache.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
MA, MB = 13000.0, 1300.0
JA = np.array([[1.0e5, 2.0e3, -1.5e3], [2.0e3, 1.2e5, 1.0e3], [-1.5e3, 1.0e3, 0.9e5]])
JB = np.array([[800.0, 20, -15], [20, 1100, 10], [-15, 10, 1300]])
WRENCH_S = np.array([-300.0, 20.0, 10.0, 5.0, -3.0, 2.0])
DT = 1e-3


def _median_us(fn, n_steps, repeats=7):
    fn(200)  # warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n_steps)
        times.append((time.perf_counter() - t0) / n_steps * 1e6)
    return statistics.median(times)


def _dcu_model():
    """The Model and a Data of the bench's two bodies (the inertias of free-flight-example; A's
    static frame 2 m ahead of A, plate 0.3 m and sensor 0.5 m ahead of B), B 1.5 m from A, A
    spinning."""
    from sdhs.config.loader import load_scenario
    from sdhs.dynamics.state import XA_Q, XA_W, XB_P, XB_Q
    from sdhs.model import build_model, make_data

    spec = load_scenario("free-flight-example", [
        f"active.mass={MA}", f"passive.mass={MB}", "active.static_frame.p_A=[2.0, 0, 0]",
        "passive.plate=[0.3, 0, 0]", "passive.sensor.p_B=[0.5, 0, 0]", f"run.step={DT}", "run.integrator=rk4",
    ])  # fmt: skip
    m = build_model(spec)
    d = make_data(m)
    x = d.x
    x[:] = 0.0
    x[XA_Q] = x[XB_Q] = 1.0
    x[XB_P] = 1.5
    x[XA_W : XA_W + 3] = [0.01, -0.02, 0.03]
    return m, d


def ours(n_steps=20000):
    """sdhs.units.dcu.dcu_step in a compiled loop (as the in-process HIL loop calls it)."""
    from numba import njit

    from sdhs.units.dcu import dcu_step

    m, d = _dcu_model()
    q = np.zeros(6)

    @njit(cache=False)
    def loop(n, m, d, wr, q):
        for _ in range(n):
            dcu_step(m, d, wr, q)

    def run(n):
        loop(n, m, d, WRENCH_S, q)

    return _median_us(run, n_steps)


def ours_per_call(n_steps=20000, typed_once=True):
    """The same kernel called once per step from Python: through its entry point typed once for
    the Model and Data (sdhs.units.entry, as the realtime DCU calls its tick), or, with
    ``typed_once=False``, through numba's dispatcher, which types every argument on every call."""
    from sdhs.units.dcu import dcu_step
    from sdhs.units.entry import entry_point

    m, d = _dcu_model()
    q = np.zeros(6)
    call = entry_point(dcu_step, m, d, WRENCH_S, q) if typed_once else dcu_step

    def run(n):
        for _ in range(n):
            call(m, d, WRENCH_S, q)

    return _median_us(run, n_steps)


def reference(n_steps=500):
    """Plain NumPy/SciPy: the same equations, one RK4 step at a time."""
    p_BS_B = np.array([0.5, 0, 0])
    JAi, JBi = np.linalg.inv(JA), np.linalg.inv(JB)

    def qdot(q, w):
        return 0.5 * np.array([-q[1:] @ w, *(q[0] * w + np.cross(q[1:], w))])

    def f(y):
        qA, wA, qB, wB = y[6:10], y[10:13], y[19:23], y[23:26]
        RA = Rotation.from_quat(qA, scalar_first=True).as_matrix()
        RB = Rotation.from_quat(qB, scalar_first=True).as_matrix()
        F_B = RB @ WRENCH_S[:3]
        M_B = RB @ (WRENCH_S[3:] + np.cross(p_BS_B, WRENCH_S[:3]))
        p_AB = y[13:16] - y[0:3]
        M_A = -M_B - np.cross(p_AB, F_B)
        dwA = JAi @ (RA.T @ M_A - np.cross(wA, JA @ wA))
        dwB = JBi @ (RB.T @ M_B - np.cross(wB, JB @ wB))
        return np.concatenate([y[3:6], -F_B / MA, qdot(qA, wA), dwA, y[16:19], F_B / MB, qdot(qB, wB), dwB])

    y = np.zeros(26)
    y[6] = y[19] = 1.0
    y[13] = 1.5
    y[10:13] = [0.01, -0.02, 0.03]

    def run(n):
        nonlocal y
        for _ in range(n):
            k1 = f(y)
            k2 = f(y + 0.5 * DT * k1)
            k3 = f(y + 0.5 * DT * k2)
            k4 = f(y + DT * k3)
            y = y + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            y[6:10] /= np.linalg.norm(y[6:10])
            y[19:23] /= np.linalg.norm(y[19:23])
            RA = Rotation.from_quat(y[6:10], scalar_first=True).as_matrix()
            RB = Rotation.from_quat(y[19:23], scalar_first=True).as_matrix()
            R_GB = RA.T @ RB
            p_GP = R_GB @ np.array([0.3, 0, 0]) - np.array([2.0, 0, 0]) + RA.T @ (y[13:16] - y[0:3])
            Rotation.from_matrix(R_GB).as_euler("YZX")

    return _median_us(run, n_steps, repeats=5)


def mujoco_step(n_steps=20000):
    try:
        import mujoco
    except ImportError:
        return None
    xml = f"""
    <mujoco><option timestep="{DT}" integrator="RK4" gravity="0 0 0"/>
      <worldbody>
        <body name="A"><freejoint/><inertial pos="0 0 0" mass="{MA}" fullinertia="{JA[0,0]} {JA[1,1]} {JA[2,2]} {JA[0,1]} {JA[0,2]} {JA[1,2]}"/></body>
        <body name="B" pos="1.5 0 0"><freejoint/><inertial pos="0 0 0" mass="{MB}" fullinertia="{JB[0,0]} {JB[1,1]} {JB[2,2]} {JB[0,1]} {JB[0,2]} {JB[1,2]}"/></body>
      </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qvel[3:6] = [0.01, -0.02, 0.03]
    # a constant applied wrench on both bodies (MuJoCo's cheapest case: nothing to update per step)
    d.xfrc_applied[2] = WRENCH_S
    d.xfrc_applied[1] = -WRENCH_S
    step = mujoco.mj_step

    def run(n):
        for _ in range(n):
            step(m, d)

    per_call = _median_us(run, n_steps)
    # the same steps inside MuJoCo's own C loop (mujoco.rollout): no Python per step
    from mujoco import rollout

    state0 = np.zeros((1, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    mujoco.mj_getState(m, d, state0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    d2 = mujoco.MjData(m)
    d2.xfrc_applied[:] = d.xfrc_applied

    def run_c(n):
        rollout.rollout(m, d2, state0, nstep=n)

    in_c = _median_us(run_c, n_steps)
    return per_call, in_c


def startup(repeats=5):
    """`sdhs run` of one step (warm cache), median of repeats: (start-up s, whole command s).

    Start-up is the summary's ``startup_s``: process start to the first step (imports, the
    scenario, the system, the compiled loop loaded). The whole command adds the step, the results
    folder and the report with its figures."""
    sdhs = str(Path(sys.executable).parent / "sdhs")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sdhs, "run", "free-flight-example", "--out", tmp, "--set", "run.duration=0.001", "-q"]
        subprocess.run(cmd, check=True, capture_output=True)
        ts, ss = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            ts.append(time.perf_counter() - t0)
            ss.append(json.loads((Path(tmp) / "summary.json").read_text())["startup_s"])
    return statistics.median(ss), statistics.median(ts)


def run() -> dict:
    r = {
        "ours_us": ours(),
        "ours_per_python_call_us": ours_per_call(),
        "ours_per_dispatched_call_us": ours_per_call(typed_once=False),
        "numpy_reference_us": reference(),
        "mujoco_us": None,
        "mujoco_rollout_us": None,
    }
    r["startup_s"], r["one_step_command_s"] = startup()
    mj = mujoco_step()
    if mj is not None:
        r["mujoco_us"], r["mujoco_rollout_us"] = mj
    r["reference_over_ours"] = r["numpy_reference_us"] / r["ours_us"]
    if r["mujoco_us"] is not None:
        r["mujoco_over_ours"] = r["mujoco_us"] / r["ours_us"]
        r["mujoco_over_ours_per_call"] = r["mujoco_us"] / r["ours_per_python_call_us"]
        r["mujoco_rollout_over_ours"] = r["mujoco_rollout_us"] / r["ours_us"]
    return r


def report(r: dict) -> str:
    lines = [
        "DCU step (RK4 two-body + wrench transfer + location q), median us/step",
        f"  sdhs compiled (loop in numba)        {r['ours_us']:9.3f}",
        f"  sdhs compiled (one call per step)    {r['ours_per_python_call_us']:9.3f}   (entry point typed once, as the units)",
        f"  sdhs compiled (one dispatched call)  {r['ours_per_dispatched_call_us']:9.3f}   (numba types the Model and Data per call)",
        f"  plain NumPy/SciPy reference          {r['numpy_reference_us']:9.1f}   ratio {r['reference_over_ours']:.0f}x",
    ]
    if r.get("mujoco_us") is not None:
        lines.append(
            f"  MuJoCo mj_step RK4 (Python loop)     {r['mujoco_us']:9.3f}   ratio {r['mujoco_over_ours']:.1f}x "
            f"(vs ours per call: {r['mujoco_over_ours_per_call']:.1f}x)"
        )
        lines.append(
            f"  MuJoCo rollout RK4 (loop in C)       {r['mujoco_rollout_us']:9.3f}   ratio {r['mujoco_rollout_over_ours']:.1f}x"
        )
    else:
        lines.append("  MuJoCo: not installed (pip install -e '.[bench]')")
    lines.append(f"  `sdhs run` start-up, warm cache      {r['startup_s']:9.3f} s  (process start to the first step; "
                 f"the whole 1-step command with its report {r['one_step_command_s']:.3f} s)")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(run()))
