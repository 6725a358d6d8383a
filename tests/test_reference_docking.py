"""The compiled docking kernels against the plain NumPy reference of tests/reference_docking.py.

The paper scenario is stepped in Python with the compiled kernels the way the run loop steps it
(classical RK4 by integrators.step at 1 ms, its first stage from two_body.rhs_kernel, then
mechanism.dispatch.update on the accepted state's evaluation) up to 7 s: free flight, the first
touch, the tip on the cone and in the bore, the pawls, the capture, the latch closing,
cushioning, the retraction's start and end, and the aligned state. At a few hundred of its
states the reference must give what the kernels give:

* ``rhs`` = ``rhs_kernel`` (an integrator stage) and ``evaluate_kernel`` (an accepted state):
  every component of dx (bodies, aux rates, dissipation rates) and the stored energy, with the
  discrete state the step reached the state with and with the one the update left;
* ``update`` = ``dispatch.update``: the same md (flags, phases and times exactly; onset speeds
  and the capture point to 1e-9) and the same end code;
* ``base_row`` = ``record_row``'s base columns.

Tolerance: |reference - kernels| <= 1e-9 (|kernels| + scale), scale the component's largest
magnitude over the compared states (for the total momenta, zero up to round-off, the bodies'
momenta): far below anything a sign, a frame or a missing term changes, and over 100x above the
two codes' round-off (they order their arithmetic differently; the largest difference measured
is 9e-12 of a scale, in the rotated frames).

The paper case never puts the rod on the mouth rim, the tip on the flange, the throat or the
bottom, the buffer on its stops, and never fails; constructed states add those. The paper's
frames are aligned (R_AG = R_BS = I), so every state is checked again with G and the sensor
frame rotated: the same physical configuration, so the kernels' dx must not change either.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import reference_docking
from sdhs import build_model, load_scenario, make_data
from sdhs.dynamics import bodies as BD
from sdhs.dynamics import outputs
from sdhs.dynamics import state
from sdhs.dynamics.integrators import step
from sdhs.dynamics.two_body import evaluate_kernel, rhs_kernel
from sdhs.mechanism import dispatch
from sdhs.mechanism import probe_cone as PC
from sdhs.mechanism.slots import (
    D_DRIVES,
    END_ALIGNED,
    END_BOUNCED_OFF,
    END_ESCAPED,
    END_NO_CAPTURE,
    END_NONE,
    END_OUT_OF_STROKE,
    NAUX,
    NXM,
    WS_DIAG,
)

RTOL = 1e-9
DURATION = 7.0  #: s: past the aligned state (6.58 s)
NDIAG = PC.DIAG.size  #: the probe/cone's diagnostics, mws[WS_DIAG : WS_DIAG + NDIAG] (probe_cone.G_*)

STATE_NAMES = (
    outputs.BASE_COLUMNS[1 : 1 + state.NBODY]
    + ["s", "d1", "d2", "lam", "r"] + [f"aux_{i}" for i in range(5, NXM)]
    + [f"E_diss_{n}" for n in PC.DISS_NAMES] + [f"diss_{i}" for i in range(len(PC.DISS_NAMES), D_DRIVES)]
    + [f"W_in_{n}" for n in PC.DRIVE_NAMES] + [f"drive_{j}" for j in range(len(PC.DRIVE_NAMES), NAUX - NXM - D_DRIVES)]
)  # fmt: skip
RATE_NAMES = [f"d/dt {n}" for n in STATE_NAMES] + ["stored energy"]


def rotated_frames_scenario():
    """The paper scenario with its static frame G and its sensor frame S turned (the same bodies and mechanism)."""
    q_AG = Rotation.from_rotvec([0.3, -0.5, 0.7]).as_quat(scalar_first=True).tolist()
    q_BS = Rotation.from_rotvec([-0.4, 0.2, 0.9]).as_quat(scalar_first=True).tolist()
    return load_scenario("paper", [f"run.duration={DURATION}", f"active.static_frame.q_AG={q_AG}",
                                   f"passive.sensor.q_BS={q_BS}"])  # fmt: skip


def mechanism_with(m, mp=None):
    """The Model's mechanism, or one of its type with the constants mp (read-only, as a Model holds them)."""
    if mp is None:
        return m.mech
    p = np.array(mp, dtype=float)
    p.setflags(write=False)
    return type(m.mech)(p)


class Kernels:
    """The compiled kernels of a Model, one state at a time; ``mp`` replaces its mechanism constants."""

    def __init__(self, m, mp=None):
        self.m = m
        self.mech = mechanism_with(m, mp)
        self.d = make_data(m)

    def rhs(self, x, md, dx=None):
        """An integrator stage's dx and stored energy (rhs_kernel)."""
        m, d = self.m, self.d
        dx = np.zeros(state.NX) if dx is None else dx
        u = rhs_kernel(m.dynamics, m.body, self.mech, x, md, dx, d.mws)
        return dx, u

    def evaluate(self, x, md, dx=None):
        """An accepted state's evaluation (evaluate_kernel): dx and stored energy; kinematics,
        wrench and the mechanism's diagnostics left in the Data's scratch."""
        m, d = self.m, self.d
        dx = np.zeros(state.NX) if dx is None else dx
        u = evaluate_kernel(m.dynamics, m.body, self.mech, x, md, dx, d.ws, d.wm, d.mws)
        return dx, u

    def rates(self, xs, mds, kernel="evaluate"):
        """(n, NX + 1): dx and the stored energy of each (x, md), from ``rhs`` or ``evaluate``."""
        f = getattr(self, kernel)
        return np.array([np.r_[f(x, md)] for x, md in zip(xs, mds)])

    def update(self, x, md, t):
        """dispatch.update on (x, md) at t after the state's evaluation (md changed in place):
        (end code, the mechanism's diagnostics)."""
        self.evaluate(x, md)
        code = dispatch.update(self.mech, md, x[state.AUX : state.AUX + NAUX], self.d.mws, t)
        return code, self.d.mws[WS_DIAG : WS_DIAG + NDIAG].copy()

    def row(self, x, md, t):
        m, d = self.m, self.d
        row = np.zeros(outputs.NCOL)
        _, stored = self.evaluate(x, md, d.kbuf[0])
        outputs.record_row(m.dynamics, m.body, self.mech, x, md, t, stored, d.ws, d.wm, d.mws, d.xi, d.out, row)
        return row


class Run:
    """The paper scenario stepped with the compiled kernels: for each step k = 1..n at t_k = k dt, the
    accepted state x[k - 1], the md it was reached with (md_before) and the md and end code the
    update left (md_after, code), and the kernel's diagnostics of the update."""

    def __init__(self, m):
        kern = Kernels(m)
        d = kern.d
        n, dt = m.n_steps, m.dt
        self.t = dt * np.arange(1, n + 1)
        self.x = np.zeros((n, state.NX))
        self.md_before = np.zeros((n, len(m.md0)))
        self.md_after = np.zeros_like(self.md_before)
        self.code = np.zeros(n, dtype=int)
        self.diag = np.zeros((n, NDIAG))
        self.pawl_width = m.mech.p[PC.P_PW]
        x, md = m.x0.copy(), m.md0.copy()
        for k in range(n):
            kern.rhs(x, md, d.kbuf[0])
            assert step(m.dynamics, m.integrator, dt, m.body, m.mech, x, md, d.kbuf, d.xt, d.mws)
            self.x[k], self.md_before[k] = x, md
            self.code[k], self.diag[k] = kern.update(x, md, self.t[k])
            self.md_after[k] = md
            assert self.code[k] == END_NONE

    def changed(self):
        """Steps at which the update changed md."""
        return np.nonzero((self.md_after != self.md_before).any(axis=1))[0]

    def tip_contact(self):
        return (self.diag[:, PC.G_SEG_D : PC.G_SEG_D + PC.NSEG] > 0.0).any(axis=1)

    def in_pawls(self):
        xi = self.diag[:, PC.G_XI]
        return (self.md_before[:, PC.MD_LATCHED] == 0.0) & (xi >= -self.pawl_width) & (xi <= 0.0)


@pytest.fixture(scope="module")
def paper():
    """(model, run, sampled steps): every 25th step, every 5th with the tip touching a wall or in the
    pawls, every step of the latch closing, and each step at which the update changed md with its two
    neighbours."""
    m = build_model(load_scenario("paper", [f"run.duration={DURATION}"]))
    run = Run(m)
    n = m.n_steps
    busy = np.nonzero(run.tip_contact() | run.in_pawls())[0]
    lam = run.x[:, state.AUX + PC.X_LAM]
    closing = np.nonzero((lam > 0.0) & (lam < 1.0))[0]
    steps = set(range(0, n, 25)) | set(busy[::5]) | set(closing) | {k + d for k in run.changed() for d in (-1, 0, 1)}
    return m, run, np.array(sorted(k for k in steps if 0 <= k < n))


@pytest.fixture(scope="module", params=["paper frames", "rotated frames"])
def frames(request, paper):
    """The Model the sampled states are checked with, and the run's md in its static frame G (the
    capture point md[MD_HC] is stored in G)."""
    m, run, steps = paper
    if request.param == "paper frames":
        return m, run.md_before[steps], run.md_after[steps]
    m2 = build_model(rotated_frames_scenario())
    R_G2G = BD.R_AG_of(m2.body).T @ BD.R_AG_of(m.body)
    mds = []
    for md in (run.md_before[steps], run.md_after[steps]):
        md = md.copy()
        md[:, PC.MD_HC : PC.MD_HC + 3] = md[:, PC.MD_HC : PC.MD_HC + 3] @ R_G2G.T
        mds.append(md)
    return m2, *mds


def assert_matches(got, want, names, what, scale=None):
    """|got - want| <= RTOL (|want| + scale) for (n_states, n_values) arrays; scale (n_values,): the
    largest |want| of each value by default."""
    got, want = np.atleast_2d(got), np.atleast_2d(want)
    assert got.shape == want.shape
    err = np.abs(got - want)
    bound = RTOL * (np.abs(want) + (np.abs(want).max(axis=0) if scale is None else scale))
    if not (err <= bound).all():
        i, j = np.unravel_index(np.argmax(err / np.where(bound > 0, bound, 1e-300)), err.shape)
        raise AssertionError(
            f"{what}: {names[j]} of state {i}: reference {got[i, j]!r}, kernels {want[i, j]!r}, "
            f"difference {err[i, j]:.3g} > {bound[i, j]:.3g}"
        )


def compare_rhs(m, xs, mds, mp=None, what="rhs"):
    """The reference's dx and stored energy against evaluate_kernel's and rhs_kernel's on each
    (x, md); returns the kernels' values (evaluate_kernel's)."""
    ref, kern = reference_docking.DockingRef.of(m, mp), Kernels(m, mp)
    got = np.array([np.r_[reference_docking.rhs(x, md, ref)[:2]] for x, md in zip(xs, mds)])
    want = kern.rates(xs, mds)
    assert_matches(got, want, RATE_NAMES, f"{what} (evaluate_kernel)")
    assert_matches(got, kern.rates(xs, mds, "rhs"), RATE_NAMES, f"{what} (rhs_kernel)")
    return want


def compare_update(m, xs, mds, ts, mp=None, what="update"):
    """The reference's update against dispatch.update on copies of each md; returns (codes, md after,
    the kernels' diagnostics)."""
    ref, kern = reference_docking.DockingRef.of(m, mp), Kernels(m, mp)
    codes, after, diags = [], [], []
    for i, (x, md, t) in enumerate(zip(xs, mds, ts)):
        md_ref, md_kern = md.copy(), md.copy()
        code_ref = reference_docking.update(x, md_ref, t, ref)
        code_kern, diag = kern.update(x, md_kern, t)
        assert code_ref == code_kern, f"{what}: state {i} at t = {t}: end code {code_ref} != {code_kern}"
        np.testing.assert_allclose(md_ref, md_kern, rtol=RTOL, atol=1e-14, err_msg=f"{what}: state {i} at t = {t}")
        assert np.array_equal(md_ref != md, md_kern != md), f"{what}: state {i}: different md slots changed"
        codes.append(code_kern)
        after.append(md_kern)
        diags.append(diag)
    return np.array(codes), np.array(after), np.array(diags)


def compare_rows(m, xs, mds, ts, mp=None, what="row"):
    """The reference's base row against record_row's base columns; returns the kernels' full rows."""
    assert reference_docking.BASE_COLUMNS == outputs.BASE_COLUMNS
    ref, kern = reference_docking.DockingRef.of(m, mp), Kernels(m, mp)
    got = np.array([reference_docking.base_row(x, md, t, ref) for x, md, t in zip(xs, mds, ts)])
    rows = np.array([kern.row(x, md, t) for x, md, t in zip(xs, mds, ts)])
    # the total momenta are zero up to round-off (the centre of mass at rest): their scale is the bodies'
    scale = np.abs(rows[:, : outputs.NBASE]).max(axis=0)
    scale[outputs.C_PN : outputs.C_PN + 6] = momentum_scale(m, xs)
    assert_matches(got, rows[:, : outputs.NBASE], outputs.BASE_COLUMNS, what, scale)
    return rows


def momentum_scale(m, xs):
    """The largest sum of the bodies' linear (N s) and angular (N m s, about N's origin) momentum magnitudes."""
    lin, ang = 0.0, 0.0
    for im, j, o in ((BD.M_A, BD.J_A, state.XA_P), (BD.M_B, BD.J_B, state.XB_P)):
        mass, J = m.body[im], m.body[j : j + 9].reshape(3, 3)
        p, v, w = xs[:, o : o + 3], xs[:, o + 3 : o + 6], xs[:, o + 10 : o + 13]
        lin = lin + mass * np.linalg.norm(v, axis=1)
        ang = ang + mass * np.linalg.norm(np.cross(p, v), axis=1) + np.linalg.norm(w @ J.T, axis=1)
    return np.r_[[lin.max()] * 3, [ang.max()] * 3]


# ---- the paper run -----------------------------------------------------------------------------


def test_sampled_states_cover_every_phase_and_event(paper):
    m, run, steps = paper
    md, diag = run.md_before[steps], run.diag[steps]
    assert {int(p) for p in md[:, PC.MD_PHASE]} == {
        PC.PHASE_FREE, PC.PHASE_CONTACT, PC.PHASE_CAPTURED, PC.PHASE_CUSHIONING, PC.PHASE_ALIGNED,
    }  # fmt: skip
    tip = diag[:, PC.G_SEG_D : PC.G_SEG_D + PC.NSEG] > 0.0
    assert tip[:, 1].sum() >= 10 and tip[:, 2].sum() >= 20  # the tip on the cone and in the bore
    assert run.in_pawls()[steps].sum() >= 20
    aux = run.x[steps, state.AUX :]
    assert ((aux[:, PC.X_LAM] > 0.0) & (aux[:, PC.X_LAM] < 1.0)).sum() >= 15  # the latch closing
    assert (md[:, PC.MD_RETRACTING] > 0.0).sum() >= 50 and (md[:, PC.MD_RETDONE] > 0.0).sum() >= 10
    # every step at which the update changed md is sampled: the first touch, the onsets and ends of
    # the contacts, the capture, the latch closed, the retraction's start and end, the aligned state
    events = run.changed()
    assert set(events) <= set(steps) and len(events) >= 15
    after = run.md_after[events]
    for slot in (PC.MD_T_CONTACT, PC.MD_T_CAPTURE, PC.MD_T_CUSHION, PC.MD_T_RET0, PC.MD_T_RET1, PC.MD_T_ALIGNED):
        assert any(run.md_before[k, slot] < 0.0 <= run.md_after[k, slot] for k in events), slot
    onsets = (after[:, PC.MD_V0 : PC.MD_V0 + 5] > 0.0) & (run.md_before[events, PC.MD_V0 : PC.MD_V0 + 5] == 0.0)
    assert onsets[:, 1].sum() >= 1 and onsets[:, 2].sum() >= 3


def test_rhs_matches_kernels(paper, frames):
    m, run, steps = paper
    m_f, md_before, md_after = frames
    xs = run.x[steps]
    want = compare_rhs(m_f, xs, md_before, what="rhs, md before the update")
    compare_rhs(m_f, xs, md_after, what="rhs, md after the update")
    if m_f is not m:  # the same physical states: the kernels' rates do not depend on the frames G and S
        assert_matches(want, Kernels(m).rates(xs, run.md_before[steps]), RATE_NAMES, "frame invariance")


def test_update_matches_dispatch_update(paper, frames):
    m, run, steps = paper
    m_f, md_before, md_after = frames
    codes, after, _ = compare_update(m_f, run.x[steps], md_before, run.t[steps])
    assert (codes == END_NONE).all()
    np.testing.assert_allclose(after, md_after, rtol=RTOL, atol=1e-14)  # and the run's own md


def test_base_row_matches_record_row(paper, frames):
    m, run, steps = paper
    m_f, _, md_after = frames
    compare_rows(m_f, run.x[steps], md_after, run.t[steps])


# ---- constructed states --------------------------------------------------------------------------


def placed(m, x_A, p_GB_G, R_GB, v_GB_G, w_GB_G, aux=None):
    """A state (NX,) with A's inertial states from the state x_A, B at the pose and twist relative to G
    given, aux zero (or aux)."""
    R_AG = BD.R_AG_of(m.body)
    R_NA = Rotation.from_quat(x_A[state.XA_Q : state.XA_Q + 4], scalar_first=True).as_matrix()
    R_NG = R_NA @ R_AG
    w_NA_N = R_NA @ x_A[state.XA_W : state.XA_W + 3]
    p_AB_N = R_NA @ BD.p_AG_A_of(m.body) + R_NG @ p_GB_G
    R_NB = R_NG @ R_GB
    x = x_A.copy()
    x[state.XB_P : state.XB_P + 3] = x_A[state.XA_P : state.XA_P + 3] + p_AB_N
    x[state.XB_V : state.XB_V + 3] = x_A[state.XA_V : state.XA_V + 3] + np.cross(w_NA_N, p_AB_N) + R_NG @ v_GB_G
    x[state.XB_Q : state.XB_Q + 4] = Rotation.from_matrix(R_NB).as_quat(scalar_first=True)
    x[state.XB_W : state.XB_W + 3] = R_NB.T @ (R_NG @ w_GB_G + w_NA_N)
    x[state.AUX :] = 0.0 if aux is None else aux
    return x


def cone_point(mp, xi, rho, phi):
    """The point at (xi, rho, phi) of the cone's coordinates, in G."""
    a, e1 = mp[PC.P_AXIS : PC.P_AXIS + 3], mp[PC.P_E1 : PC.P_E1 + 3]
    return mp[PC.P_SOCKET : PC.P_SOCKET + 3] + xi * a + rho * (math.cos(phi) * e1 + math.sin(phi) * np.cross(a, e1))


def head_at(m, x_A, X_G, R_GB, v_GB_G, w_GB_G):
    """The state with the probe's (rigid, unlatched) head centre at X_G."""
    mp = m.mech.p
    H_B = mp[PC.P_BASE : PC.P_BASE + 3] + mp[PC.P_L] * mp[PC.P_U : PC.P_U + 3]
    return placed(m, x_A, X_G - R_GB @ H_B, R_GB, v_GB_G, w_GB_G)


def wall_cases(mp):
    """Tip centres (xi, rho) in each wall segment's region and at each edge, about 1-2 mm into the wall."""
    xim, rm, rf, xit, rb, xib, rt = (mp[i] for i in (PC.P_XIM, PC.P_RM, PC.P_RF, PC.P_XIT, PC.P_RB, PC.P_XIB, PC.P_RT))
    c, sn = mp[PC.P_COS], mp[PC.P_SIN]
    n_cone, n_bore = np.array([-sn, -c]), np.array([0.0, -1.0])
    mid = np.array([xim, rm]) + 0.5 * mp[PC.P_LC] * np.array([c, -sn]) + (rt - 1e-3) * n_cone
    throat = np.array([xit, rb]) + (rt - 1e-3) * (n_cone + n_bore) / np.linalg.norm(n_cone + n_bore)
    return {
        "flange": (xim - rt + 1e-3, 0.5 * (rm + rf)),
        "flange edge": (xim - 0.02, rf + 0.02),
        "mouth rim": (xim - 0.02, rm - 0.02),
        "cone": tuple(mid),
        "throat": tuple(throat),
        "bore": (-0.03, rb - rt + 1e-3),
        "bottom": (xib - rt + 1e-3, 1e-3),
        "bore and bottom": (xib - rt + 1e-3, rb - rt + 1e-3),
        "pawls": (-0.004, 1e-3),
        "pawls and bore": (-0.006, rb - rt + 5e-4),
    }


def rod_on_rim(m, x_A, delta, tilt, phi, v, w):
    """The state with the rod's axis passing delta inside its radius from the mouth rim, leaning by tilt
    towards the cone axis in the meridian plane at phi."""
    mp = m.mech.p
    a = mp[PC.P_AXIS : PC.P_AXIS + 3]
    e_r = cone_point(mp, 0.0, 1.0, phi) - mp[PC.P_SOCKET : PC.P_SOCKET + 3]
    C = cone_point(mp, mp[PC.P_XIM], mp[PC.P_RM], phi)
    u = math.cos(tilt) * a - math.sin(tilt) * e_r
    n_in = -(math.sin(tilt) * a + math.cos(tilt) * e_r)  # normal to u, from the rim towards the rod axis
    P = C + (mp[PC.P_RR] - delta) * n_in
    b = P - 0.8 * mp[PC.P_LROD] * u
    R0 = Rotation.align_vectors([a], [mp[PC.P_U : PC.P_U + 3]])[0]
    R_GB = (Rotation.from_rotvec(-tilt * np.cross(a, e_r)) * R0).as_matrix()
    return placed(m, x_A, b - R_GB @ mp[PC.P_BASE : PC.P_BASE + 3], R_GB, v, w)


@pytest.fixture(scope="module")
def constructed(paper):
    """Unlatched states with the tip at each wall and edge, in the pawls, and the rod on the rim; A's states
    from the run (moving and turned a little), B's twist random; md fresh (no onset speed) and with onset
    speeds recorded."""
    m, run, _ = paper
    rng = np.random.default_rng(7)
    x_A = run.x[1200]
    md_fresh = run.md_before[1200].copy()  # in contact, before the capture
    md_v0 = md_fresh.copy()
    md_v0[PC.MD_V0 : PC.MD_V0 + 5] = 0.03
    xs, mds, labels = [], [], []
    for label, (xi, rho) in wall_cases(m.mech.p).items():
        for _ in range(2):
            R_GB = Rotation.from_rotvec(rng.normal(0.0, 0.05, 3)).as_matrix()
            x = head_at(m, x_A, cone_point(m.mech.p, xi, rho, rng.uniform(-math.pi, math.pi)), R_GB,
                        rng.normal(0.0, 0.05, 3), rng.normal(0.0, 0.02, 3))  # fmt: skip
            xs += [x, x]
            mds += [md_fresh, md_v0]
            labels += [label, label]
    for delta in (5e-4, 2e-3):
        for tilt in (0.5, 0.8):
            x = rod_on_rim(m, x_A, delta, tilt, rng.uniform(-math.pi, math.pi), rng.normal(0.0, 0.05, 3),
                           rng.normal(0.0, 0.02, 3))  # fmt: skip
            xs += [x, x]
            mds += [md_fresh, md_v0]
            labels += ["rod", "rod"]
    return m, np.array(xs), np.array(mds), labels


def test_constructed_contacts_match(constructed):
    m, xs, mds, labels = constructed
    ts = np.full(len(xs), 1.2)
    compare_rhs(m, xs, mds, what="rhs, constructed contacts")
    _, _, diag = compare_update(m, xs, mds, ts, what="update, constructed contacts")
    compare_rows(m, xs, mds, ts, what="row, constructed contacts")
    # each case is what it says (from the kernels' diagnostics)
    touching = {lab: set() for lab in labels}
    for lab, d in zip(labels, diag):
        touching[lab] |= {k for k in range(PC.NSEG) if d[PC.G_SEG_D + k] > 0.0}
        if d[PC.G_ROD_D] > 0.0:
            touching[lab].add("rod")
        if -m.mech.p[PC.P_PW] <= d[PC.G_XI] <= 0.0:
            touching[lab].add("pawls")
    expect = {
        "flange": {0}, "flange edge": {0}, "mouth rim": {1}, "cone": {1}, "throat": {2}, "bore": {2},
        "bottom": {3}, "bore and bottom": {2, 3}, "pawls": {"pawls"}, "pawls and bore": {2, "pawls"},
    }  # fmt: skip
    for lab, want in expect.items():
        assert touching[lab] == want, lab
    assert "rod" in touching["rod"]


def test_end_stops_and_failures_match(paper):
    """What the paper run does not reach: the buffer on its stops (force and out-of-stroke end), the
    bounce and escape out of the mouth, the stall, the aligned end, and failures not ending the run."""
    m, run, _ = paper
    mp = m.mech.p
    k_close = np.nonzero((run.x[:, state.AUX + PC.X_LAM] > 0.0) & (run.x[:, state.AUX + PC.X_LAM] < 1.0))[0][5]
    k_cushion, k_contact = 3000, 1200
    cases = []  # (x, md, t, the end code expected)
    for k in (k_close, k_cushion):
        for stroke in (mp[PC.P_SMAX] + 4e-3, mp[PC.P_SMIN] - 4e-3):
            x = run.x[k].copy()
            x[state.AUX + PC.X_S] = stroke
            cases.append((x, run.md_before[k], run.t[k], END_OUT_OF_STROKE))
    md_contact = run.md_before[k_contact]
    x_A = run.x[k_contact]
    out = -0.05 * mp[PC.P_AXIS : PC.P_AXIS + 3]  # moving out of the cone
    xi_out = mp[PC.P_XIM] - mp[PC.P_RT] - mp[PC.P_ESC] - 0.02
    for rho, code in ((0.04, END_BOUNCED_OFF), (mp[PC.P_RM] + 0.05, END_ESCAPED)):
        x = head_at(m, x_A, cone_point(mp, xi_out, rho, 0.7), np.eye(3), out, np.zeros(3))
        cases.append((x, md_contact, run.t[k_contact], code))
    t_late = md_contact[PC.MD_T_CONTACT] + mp[PC.P_TMAX] + 0.5
    cases.append((run.x[k_contact], md_contact, t_late, END_NO_CAPTURE))
    xs, mds, ts, expect = (np.array(c) for c in zip(*cases))

    compare_rhs(m, xs, mds, what="rhs, stops and failures")
    codes, after, _ = compare_update(m, xs, mds, ts, what="update, stops and failures")
    assert codes.tolist() == expect.tolist()
    compare_rows(m, xs, mds, ts, what="row, stops and failures")
    # failures recorded but not ending the run, and a run ending at the aligned state
    mp_go_on = mp.copy()
    mp_go_on[PC.P_ENDF] = 0.0
    codes, after_go_on, _ = compare_update(m, xs, mds, ts, mp_go_on, what="update, failures not ending the run")
    assert (codes == END_NONE).all() and np.array_equal(after_go_on[:, PC.MD_PHASE], after[:, PC.MD_PHASE])
    # a failed mechanism's update only tracks the contacts' onset speeds
    compare_update(m, xs, after, ts + 1.0, what="update after a failure")
    k_aligned = int(np.nonzero(run.md_after[:, PC.MD_PHASE] == PC.PHASE_ALIGNED)[0][0])
    mp_stop = mp.copy()
    mp_stop[PC.P_ENDA] = 1.0
    codes, _, _ = compare_update(m, run.x[[k_aligned]], run.md_before[[k_aligned]], run.t[[k_aligned]], mp_stop,
                                 what="update, ending at the aligned state")  # fmt: skip
    assert codes.tolist() == [END_ALIGNED]
