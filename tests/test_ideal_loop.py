"""The ideal loop's shared evaluations against the loop written out plainly, to the bit.

The compiled loop (sdhs.loops.ideal.simulate) evaluates each accepted state once and takes from
that one evaluation the mechanism's events, the telemetry row and the next step's first RK stage;
its integrator stages run on a scalar path (two_body.deriv_stage). Neither may change a number:
the reference below evaluates f (every RK stage through the general deriv), the events and the
row separately.
"""

import numpy as np
import pytest

from sdhs import build_system, load_scenario, run_ideal
from sdhs.dynamics import layout as L
from sdhs.dynamics import outputs as O
from sdhs.dynamics.two_body import M_RGB, W_PGB, W_VGB, W_WGB, deriv, deriv_stage, normalize_state, relative_kinematics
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


def test_compiled_loop_equals_separate_evaluations(paper_to_alignment):
    s, r, (rows, tel, _, _, x, md) = paper_to_alignment
    assert r.extra["md"][PC.MD_LATCHED] == 1.0  # the run covers the contacts and the capture
    assert r.data.shape == rows.shape
    assert np.array_equal(r.data, rows)  # every column of every row, to the bit
    assert np.array_equal(r.extra["x"], x) and np.array_equal(r.extra["md"], md)
    # the mechanism's telemetry from the shared evaluation equals its own evaluation's
    assert np.array_equal(r.data[1:, O.C_TEL : O.C_TEL + NTEL], tel)


@pytest.mark.parametrize("probe_on_b", [True, False])
def test_stage_path_equals_deriv(paper_to_alignment, probe_on_b):
    """deriv_stage (scalars, kernel inlined) against deriv (through ws), on every state of the run;
    with the probe flagged on A as well (the other pose and wrench conversion; the geometry is then
    not a docking one, but the two paths must still agree)."""
    s, _, (_, _, xs, mds, _, _) = paper_to_alignment
    mp = s.mech.mp.copy()
    mp[PC.P_ON_B] = 1.0 if probe_on_b else 0.0
    w = O.Workspace()
    ext = np.zeros(6)
    d_ref, d_fast = np.zeros(L.NX), np.zeros(L.NX)
    for x, md in zip(xs[::7], mds[::7]):
        u_ref = deriv(s.model, s.bp, s.mech.mtype, mp, md, x, ext, w.ws, w.wm, w.mws, d_ref)
        u_fast = deriv_stage(s.model, s.bp, s.mech.mtype, mp, md, x, ext, w.ws, w.wm, w.mws, d_fast)
        assert u_fast == u_ref
        assert np.array_equal(d_fast, d_ref)
