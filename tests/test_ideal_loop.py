"""The ideal loop's shared evaluations against the loop written out plainly.

The compiled loop (sdhs.loops.ideal.simulate, record_rows) evaluates each accepted state once
and takes from that one evaluation the mechanism's events and the next step's first RK stage;
its integrator stages run on a scalar path (two_body.deriv_stage) compiled with fused
multiply-add and reassociation (sdhs.math.fp.FAST); its rows are written from the logged
states on a second thread. None of it may change the run beyond the last bits: the reference
below evaluates f (every RK stage through the general deriv, compiled without those flags), the
events and the row separately, on one thread. The discrete behaviour (phases, event times) must
be the same to the step, every number the same to 1e-10 of its column's scale.
"""

import numpy as np
import pytest

from sdhs import build_system, load_scenario, run_ideal
from sdhs.dynamics import layout as L
from sdhs.dynamics import outputs as O
from sdhs.dynamics.two_body import M_RGB, W_PGB, W_VGB, W_WGB, deriv, deriv_stage, normalize_state, relative_kinematics
from sdhs.loops.ideal import CTL_PUMPING
from sdhs.mechanism import probe_cone as PC
from sdhs.mechanism.kernel import NAUX, NTEL, mech_telemetry, mech_update


def rk4_step(s, md, x, ext, w):
    """The classical RK4 step written out, every stage through the general deriv (as the
    integrator computes it: the same operations in the same order)."""
    f = lambda y, k: deriv(s.model, s.bp, s.mech.mtype, s.mech.mp, md, y, ext, w.ws, w.wm, w.mws, k)  # noqa: E731
    dt = s.dt
    k1, k2, k3, k4 = (np.zeros(L.NX) for _ in range(4))
    f(x, k1)
    f(x + 0.5 * dt * k1, k2)
    f(x + 0.5 * dt * k2, k3)
    f(x + dt * k3, k4)
    x += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    normalize_state(s.model, x)


def separate_evaluations(s):
    """Each step: an RK4 step from a fresh f at its start, the events on the accepted state (their
    own evaluation), the row on a fresh evaluation with the updated md, and the mechanism's
    telemetry once more through its own evaluation. Returns (rows, mechanism telemetry, the
    accepted states and the md each was reached with, the final x and md)."""
    x = s.x0.copy()
    md = s.mech.md0.copy()
    ext = np.zeros(6)
    w = O.Workspace()
    mt, mp = s.mech.mtype, s.mech.mp
    rows = np.zeros((s.n_steps + 1, O.NCOL))
    tel = np.zeros((s.n_steps + 1, NTEL))
    xs, mds = [], []
    O.fill_row(s.model, s.bp, mt, mp, md, x, ext, 0.0, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, rows[0])
    for k in range(1, s.n_steps + 1):
        rk4_step(s, md, x, ext, w)
        t = k * s.dt
        xs.append(x.copy())
        mds.append(md.copy())
        relative_kinematics(s.model, s.bp, x, w.ws, w.wm)
        pose = (w.ws[W_PGB : W_PGB + 3], w.wm[M_RGB], w.ws[W_VGB : W_VGB + 3], w.ws[W_WGB : W_WGB + 3])
        code = mech_update(mt, mp, md, x[L.AUX : L.AUX + NAUX], *pose, w.mws, t)
        O.fill_row(s.model, s.bp, mt, mp, md, x, ext, t, w.kbuf, w.xt, w.ws, w.wm, w.mws, w.xi, w.out, rows[k])
        pose = (w.ws[W_PGB : W_PGB + 3], w.wm[M_RGB], w.ws[W_VGB : W_VGB + 3], w.ws[W_WGB : W_WGB + 3])
        mech_telemetry(mt, mp, md, x[L.AUX : L.AUX + NAUX], *pose, w.mws, tel[k])
        if code != 0:
            return rows[: k + 1], tel[1 : k + 1], np.array(xs), np.array(mds), x, md
    return rows, tel[1:], np.array(xs), np.array(mds), x, md


@pytest.fixture(scope="module")
def paper_to_alignment():
    """The paper case from the approach through first contact, capture, latch and retraction start."""
    s = build_system(load_scenario("paper", ["run.duration=3.0"]))
    return s, run_ideal(s), separate_evaluations(s)


REL = 1e-10  #: of a column's scale; the two computations differ in rounding only (about 3e-13 seen)


def column_scales(s, rows):
    """Each column's largest magnitude over the run; for the total momentum (zero up to rounding)
    the bodies' momentum magnitude, and that times 1 m for the angular momentum."""
    scale = np.abs(rows).max(axis=0)
    v = rows[:, 1 + L.XA_V : 1 + L.XA_V + 3], rows[:, 1 + L.XB_V : 1 + L.XB_V + 3]
    p = float((s.bp[L.M_A] * np.linalg.norm(v[0], axis=1) + s.bp[L.M_B] * np.linalg.norm(v[1], axis=1)).max())
    scale[O.C_PN : O.C_PN + 3] = np.maximum(scale[O.C_PN : O.C_PN + 3], p)
    scale[O.C_PN + 3 : O.C_PN + 6] = np.maximum(scale[O.C_PN + 3 : O.C_PN + 6], p * 1.0)
    return np.maximum(scale, 1e-300)


def test_compiled_loop_equals_separate_evaluations(paper_to_alignment):
    s, r, (rows, tel, _, _, x, md) = paper_to_alignment
    assert r.extra["md"][PC.MD_LATCHED] == 1.0  # the run covers the contacts and the capture
    assert r.data.shape == rows.shape
    ph = r.columns.index("phase")
    assert np.array_equal(r.data[:, ph], rows[:, ph])  # the same phase at every step
    times = list(PC.MD_TIMES) + [PC.MD_PHASE, PC.MD_LATCHED, PC.MD_RETRACTING, PC.MD_RETDONE, PC.MD_END]
    assert np.array_equal(r.extra["md"][times], md[times])  # the events at the same steps
    scale = column_scales(s, rows)
    err = np.abs(r.data - rows) / scale
    worst = int(err.max(axis=0).argmax())
    assert err.max() <= REL, f"{r.columns[worst]}: {err.max():.2e} of its scale"
    assert np.allclose(r.extra["x"], x, rtol=REL, atol=REL * np.abs(x).max())
    assert np.allclose(r.extra["md"], md, rtol=REL, atol=0.0)
    # the mechanism's telemetry from the shared evaluation against its own evaluation's
    assert (np.abs(r.data[1:, O.C_TEL : O.C_TEL + NTEL] - tel) <= REL * scale[O.C_TEL : O.C_TEL + NTEL]).all()


@pytest.mark.parametrize("probe_on_b, g_turned", [(True, False), (False, False), (True, True)])
def test_stage_path_equals_deriv(paper_to_alignment, probe_on_b, g_turned):
    """deriv_stage (scalars, kernel inlined) against deriv (through ws), on every state of the run;
    with the probe flagged on A as well (the other pose and wrench conversion; the geometry is then
    not a docking one, but the two paths must still agree), and with G turned against A."""
    s, _, (_, _, xs, mds, _, _) = paper_to_alignment
    mp = s.mech.mp.copy()
    mp[PC.P_ON_B] = 1.0 if probe_on_b else 0.0
    bp = s.bp.copy()
    if g_turned:  # G not parallel to A: the scalar path's general R_AG products (the paper's G_IS_A skips them)
        from scipy.spatial.transform import Rotation

        bp[L.R_AG : L.R_AG + 9] = Rotation.from_rotvec([0.3, -0.5, 0.7]).as_matrix().ravel()
        bp[L.G_IS_A] = 0.0
    w = O.Workspace()
    ext = np.zeros(6)
    states = list(zip(xs[::7], mds[::7]))
    d_ref, d_fast = np.zeros((len(states), L.NX)), np.zeros((len(states), L.NX))
    u_ref, u_fast = np.zeros(len(states)), np.zeros(len(states))
    for i, (x, md) in enumerate(states):
        u_ref[i] = deriv(s.model, bp, s.mech.mtype, mp, md, x, ext, w.ws, w.wm, w.mws, d_ref[i])
        u_fast[i] = deriv_stage(s.model, bp, s.mech.mtype, mp, md, x, ext, w.ws, w.wm, w.mws, d_fast[i])
    scale = np.maximum(np.abs(d_ref).max(axis=0), 1e-300)  # per state component over the run
    assert (np.abs(d_fast - d_ref) <= 1e-11 * scale).all()
    assert np.allclose(u_fast, u_ref, rtol=1e-11, atol=1e-11 * np.abs(u_ref).max())
    assert np.abs(d_ref[:, : L.NBODY]).max(axis=0).min() > 0.0  # every body rate takes part


@pytest.mark.parametrize(
    "sets",
    [
        ["run.duration=2.5"],  # several chunks, the short last one
        ["run.duration=2.5", "run.record_every=3"],
        ["initial.relative.approach_velocity=[0.35,0,0]", "run.record_every=3"],  # ends at step 527 (out of stroke)
    ],
)
def test_rows_on_a_second_thread_equal_rows_between_chunks(monkeypatch, sets):
    """run_ideal has the rows written by a row pump on a second thread while the next chunks run
    (with two CPUs, as here), the stepping thread helping when it finds no free log; without,
    the stepping thread writes them all between the chunks. The same kernels on the same logs:
    the same rows to the bit, also when the run ends between two recorded steps."""
    from sdhs import runner

    s = build_system(load_scenario("paper", sets))
    pr = runner.prepare_ideal(s)
    if pr.pump is None:
        pr.close()
        pytest.skip("no row pump here (one CPU, or the CPU affinity request refused)")
    assert pr.ctl[CTL_PUMPING] == 1  # start-up waited for it
    threaded = run_ideal(s, None, pr)
    assert threaded.extra["row_blocks_by_row_thread"] > 0
    monkeypatch.setattr(runner, "cpu_split", lambda: None)
    single = run_ideal(s)
    assert single.extra["row_blocks_by_row_thread"] == 0
    assert (threaded.steps, threaded.end_code) == (single.steps, single.end_code)
    assert threaded.data.shape == single.data.shape
    assert np.array_equal(threaded.data, single.data)
    re = s.scenario.run.record_every
    last = threaded.steps if threaded.end_code != 0 else threaded.steps // re * re  # a run's end is recorded
    assert threaded.data[-1, 0] == pytest.approx(last * s.dt)
    assert np.all(np.diff(threaded.data[:, 0]) > 0)  # no row left empty


@pytest.mark.parametrize("pump_idle", [1 << 28, 1])
def test_rows_through_many_short_chunks_and_shared_blocks(monkeypatch, pump_idle):
    """Chunks of 5 steps in 4 logs: every log is filled, shared and freed hundreds of times while
    the pump and the stepping thread claim its rows in blocks (of 2 entries here, 3 in a log).
    With the pump quitting at once (pump_idle = 1: it finds nothing to do at its first look) the
    stepping thread writes them all. The rows equal those written between the chunks."""
    from sdhs import runner

    if runner.cpu_split() is None:
        pytest.skip("one CPU available: run_ideal has no row thread here")
    s = build_system(load_scenario("paper", ["run.duration=1.2", "run.record_every=2"]))
    with monkeypatch.context() as m:
        m.setattr(runner, "cpu_split", lambda: None)
        single = run_ideal(s)
    monkeypatch.setattr(runner, "LOG_STEPS", 5)
    monkeypatch.setattr(runner, "TAIL_STEPS", 1)
    monkeypatch.setattr(runner, "PUMP_IDLE_SPINS", pump_idle)
    monkeypatch.setattr(runner, "ROW_BLOCK", 2)
    shared = run_ideal(s)
    assert (shared.steps, shared.end_code) == (single.steps, single.end_code)
    assert np.array_equal(shared.data, single.data)
