"""Docking runs of the probe/cone mechanism on a plain NumPy two-body reference.

The reference integrates both bodies in N (centroid position and velocity, attitude quaternion,
body rate; Newton and Euler) and the mechanism's aux with classical RK4 at 1 ms, calling the
compiled mechanism only through its interface (dispatch.wrench at every stage, dispatch.update
after every step). It shares no code with the project's run loop. Bodies: 13 t and 1.3 t; inertias
and the static frame's place are the assumptions of docs/mechanism.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdhs.config.mechanisms import ProbeConeMechanism, RelativeInitial
from sdhs.mechanism import dispatch
from sdhs.mechanism import probe_cone as PC
from sdhs.mechanism import slots
from sdhs.mechanism import types as mech_types
from sdhs.mechanism.initial_conditions import body_initial_states, relative_initial_state

M_A, M_B = 13000.0, 1300.0
J_A = np.diag([14625.0, 46312.0, 46312.0])
J_B = np.diag([416.0, 641.0, 641.0])
P_AG_A = np.array([-5.0, 0.0, 0.0])
R_AG = np.eye(3)


def quat_R(q):
    w, x, y, z = q / math.sqrt(q @ q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_dot(q, w, out):
    qw, qx, qy, qz = q
    p, r, s = w
    out[0] = 0.5 * (-qx * p - qy * r - qz * s)
    out[1] = 0.5 * (qw * p + qy * s - qz * r)
    out[2] = 0.5 * (qw * r - qx * s + qz * p)
    out[3] = 0.5 * (qw * s + qx * r - qy * p)


def cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class TwoBody:
    """y = [p_A, v_A, q_A, w_A (body), p_B, v_B, q_B, w_B (body), aux]."""

    def __init__(self, m):
        self.m = m
        self.md = m.md0.copy()
        self.ws = np.zeros(slots.NWS)
        self.w = np.zeros(6)
        self.da = np.zeros(slots.NAUX)
        self.tel = np.zeros(slots.NTEL)
        self.JAi = np.linalg.inv(J_A)
        self.JBi = np.linalg.inv(J_B)

    def relative(self, y):
        R_NA, R_NB = quat_R(y[6:10]), quat_R(y[19:23])
        R_NG = R_NA @ R_AG
        R_GN = R_NG.T
        wA_N = R_NA @ y[10:13]
        wB_N = R_NB @ y[23:26]
        d = y[13:16] - y[0:3]
        p = R_GN @ (d - R_NA @ P_AG_A)
        v = R_GN @ (y[16:19] - y[3:6] - cross(wA_N, d))
        return p, np.ascontiguousarray(R_GN @ R_NB), v, R_GN @ (wB_N - wA_N), R_NA, R_NB, R_NG, d

    def wrench(self, y, p, R, v, w, diag=False):
        """The mechanism's stored energy; its wrench on B into self.w, d aux/dt into self.da."""
        pose = (tuple(p), tuple(R.ravel()), tuple(v), tuple(w))
        u, F, M = dispatch.wrench(self.m.params, self.md, np.ascontiguousarray(y[26:]), pose, self.ws, self.da, diag)
        self.w[:3] = F
        self.w[3:] = M
        return u

    def deriv(self, y, diag=False):
        p, R, v, w, R_NA, R_NB, R_NG, d = self.relative(y)
        u = self.wrench(y, p, R, v, w, diag)
        F = R_NG @ self.w[:3]
        MB = R_NG @ self.w[3:]
        MA = -MB - cross(d, F)
        dy = np.empty_like(y)
        dy[0:3] = y[3:6]
        dy[3:6] = -F / M_A
        quat_dot(y[6:10], y[10:13], dy[6:10])
        wa = y[10:13]
        dy[10:13] = self.JAi @ (R_NA.T @ MA - cross(wa, J_A @ wa))
        dy[13:16] = y[16:19]
        dy[16:19] = F / M_B
        quat_dot(y[19:23], y[23:26], dy[19:23])
        wb = y[23:26]
        dy[23:26] = self.JBi @ (R_NB.T @ MB - cross(wb, J_B @ wb))
        dy[26:] = self.da
        return dy, u

    def energy(self, y, u):
        ke = 0.5 * M_A * y[3:6] @ y[3:6] + 0.5 * y[10:13] @ J_A @ y[10:13]
        ke += 0.5 * M_B * y[16:19] @ y[16:19] + 0.5 * y[23:26] @ J_B @ y[23:26]
        # kinetic + stored + dissipated - the drives' work in: constant
        return ke + u + y[26 + slots.NXM:26 + slots.NXM + slots.D_DRIVES].sum() - y[26 + slots.NXM + slots.D_DRIVES:].sum()

    def run(self, y, t_end, dt=1e-3, every=5):
        """RK4 to t_end or an END code; rows every `every` steps: t, F_B_G_x, probe base, stroke, phase, E."""
        mech = self.m.params
        rows = []
        code = 0
        n = int(round(t_end / dt))
        k1, u = self.deriv(y)
        self.E0 = self.energy(y, u)
        for k in range(1, n + 1):
            k2, _ = self.deriv(y + 0.5 * dt * k1)
            k3, _ = self.deriv(y + 0.5 * dt * k2)
            k4, _ = self.deriv(y + dt * k3)
            y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            y[6:10] /= math.sqrt(y[6:10] @ y[6:10])
            y[19:23] /= math.sqrt(y[19:23] @ y[19:23])
            t = k * dt
            p, R, v, w = self.relative(y)[:4]
            self.wrench(y, p, R, v, w, True)
            code = dispatch.update(mech, self.md, np.ascontiguousarray(y[26:]), self.ws, t)
            # the next step's first stage: the wrench, energy and diagnostics at the accepted state
            k1, u = self.deriv(y, True)
            if k % every == 0 or code != 0:
                dispatch.telemetry(mech, self.md, np.ascontiguousarray(y[26:]), self.ws, self.tel)
                rows.append((t, self.w[0], *self.tel[[16, 17, 18, 8, 0]], self.energy(y, u)))
            if code != 0:
                break
        cols = ("t", "Fx", "base_x", "base_y", "base_z", "stroke", "phase", "E")
        a = np.array(rows)
        return y, code, {c: a[:, i] for i, c in enumerate(cols)}


def initial(spec, rel):
    m = mech_types.build(spec, P_AG_A, R_AG)[1]
    p, R, v, w = relative_initial_state(spec, rel, P_AG_A, R_AG)
    bs = body_initial_states(p, R, v, w, M_A, M_B, R_AG, rel.momentum)
    y = np.concatenate([bs.p_NA_N, bs.v_NA_N, bs.q_NA, bs.w_NA_A, bs.p_NB_N, bs.v_NB_N, bs.q_NB, bs.w_NB_B, m.aux0])
    return m, y


def test_initial_state_puts_the_tip_at_the_offsets_a_gap_before_touch():
    spec, rel = ProbeConeMechanism(), RelativeInitial()
    m, y = initial(spec, rel)
    sim = TwoBody(m)
    p, R, v, w = sim.relative(y)[:4]
    tel = np.zeros(slots.NTEL)
    ws = np.zeros(slots.NWS)
    da = np.zeros(slots.NAUX)

    def telemetry(p):
        pose = (tuple(p), tuple(R.ravel()), tuple(v), tuple(w))
        md, aux = m.md0.copy(), m.aux0.copy()
        dispatch.wrench(m.params, md, aux, pose, ws, da, True)
        dispatch.telemetry(m.params, md, aux, ws, tel)

    telemetry(p)
    mp = m.params.p
    tip = p + R @ (mp[PC.P_BASE:PC.P_BASE + 3] + mp[PC.P_L] * np.array([1.0, 0, 0]))
    S = mp[PC.P_SOCKET:PC.P_SOCKET + 3]
    assert tip[1:] - S[1:] == pytest.approx([0.028, 0.028], abs=1e-12)
    assert v == pytest.approx([0.1, 0.0, 0.0], abs=1e-12) and w == pytest.approx(np.zeros(3), abs=1e-12)
    assert tel[1] == 0.0  # no penetration yet
    # 5 mm further along the approach it touches: penetration exactly 0 there, > 0 just after
    for dx, touching in ((0.005 - 1e-7, False), (0.005 + 1e-6, True)):
        telemetry(p + [dx, 0, 0])
        assert (tel[1] > 0.0) == touching
    # total momentum zero, A's centroid at the origin
    assert M_A * y[3:6] + M_B * y[16:19] == pytest.approx(np.zeros(3), abs=1e-12)
    assert y[0:3] == pytest.approx(np.zeros(3))


@pytest.fixture(scope="module")
def paper_run():
    m, y = initial(ProbeConeMechanism(), RelativeInitial())
    sim = TwoBody(m)
    y, code, r = sim.run(y, 9.0)
    return sim, sim.E0, code, r


def test_paper_scenario_captures_aligns_and_closes_its_energy_budget(paper_run):
    sim, E0, code, r = paper_run
    md = sim.md
    assert code == 0
    assert 0.0 < md[PC.MD_T_CONTACT] < md[PC.MD_T_CAPTURE] < 3.0
    assert md[PC.MD_PHASE] == PC.PHASE_ALIGNED
    t_cap = md[PC.MD_T_CAPTURE]
    assert md[PC.MD_T_ALIGNED] - t_cap < 8.0
    assert md[PC.MD_T_RET1] > md[PC.MD_T_RET0] > md[PC.MD_T_CUSHION] > t_cap
    # energy budget: kinetic + stored + booked (dissipated, latch, drive) is conserved to RK4's accuracy
    assert np.abs(r["E"] - E0).max() < 1e-3
    assert E0 == pytest.approx(0.5 * (M_A * M_B / (M_A + M_B)) * 0.01, rel=1e-9)


def test_paper_cushioning_aligning_falls_in_the_fig7_ranges(paper_run):
    sim, _, _, r = paper_run
    after = r["t"] >= sim.md[PC.MD_T_CAPTURE]
    Fx = r["Fx"][after]
    assert -700.0 < Fx.min() < -500.0 and 300.0 < Fx.max() < 500.0  # Fig. 7(a): about -600 .. +400 N
    bx = r["base_x"][after]
    assert bx.max() - bx.min() == pytest.approx(0.2, abs=0.02)  # Fig. 7(b): -0.45 .. -0.25 m
    assert -0.47 < bx.min() < -0.43 and -0.27 < bx[-1] < -0.23
    assert np.abs(r["base_y"][after]).max() < 0.01  # Fig. 7(d): within +-0.01 m
    assert np.abs(r["stroke"][after]).max() < 0.02


def test_lateral_offset_beyond_the_mouth_fails_to_capture():
    m, y = initial(ProbeConeMechanism(), RelativeInitial(lateral_offset=[0.3, 0.0]))
    sim = TwoBody(m)
    y, code, r = sim.run(y, 5.0)
    E0 = sim.E0
    assert code == slots.END_ESCAPED
    assert sim.md[PC.MD_LATCHED] == 0.0 and sim.md[PC.MD_T_CONTACT] > 0.0
    assert np.abs(r["E"] - E0).max() < 1e-3


def test_too_fast_approach_bottoms_out_the_buffer():
    m, y = initial(ProbeConeMechanism(), RelativeInitial(approach_velocity=[0.35, 0.0, 0.0]))
    sim = TwoBody(m)
    y, code, r = sim.run(y, 3.0)
    assert code == slots.END_OUT_OF_STROKE
    assert sim.md[PC.MD_LATCHED] == 1.0
    assert r["stroke"][-1] > ProbeConeMechanism().buffer.stroke_max


def test_head_on_capture_energy_budget_across_latch_engagement():
    """No offsets, no angles: the tip goes straight to the socket through the pawls and latches."""
    spec = ProbeConeMechanism()
    spec.retraction.enabled = False
    m, y = initial(spec, RelativeInitial(lateral_offset=[0.0, 0.0], cardan=[0.0, 0.0, 0.0]))
    sim = TwoBody(m)
    y, code, r = sim.run(y, 1.0, every=1)
    md = sim.md
    # the first touch is the pawls' zone, reached after the 5 mm gap at 0.1 m/s
    assert md[PC.MD_T_CONTACT] == pytest.approx(0.05, abs=1.5e-3)
    assert md[PC.MD_T_CAPTURE] == pytest.approx(0.05 + spec.latch.pawl_width / 0.1, abs=0.02)
    kind = mech_types.of_params(type(m.params))
    names = dict(zip(kind.dissipation, y[26 + slots.NXM:26 + slots.NXM + slots.D_DRIVES]))
    names.update(zip(kind.drives, y[26 + slots.NXM + slots.D_DRIVES:26 + slots.NAUX]))
    assert names["tip_normal"] == 0.0 and names["tip_friction"] == 0.0  # never touched a wall
    # the pawl damper took about c_p v^2 t = c_p v w_p
    assert names["pawl_damper"] == pytest.approx(spec.latch.pawl_damping * 0.1 * spec.latch.pawl_width, rel=0.1)
    # the jaws hold the head where they caught it; while they close (tau = 20 ms) the head moves on
    # against the stiffening grip, and that stiffening, 1/2 k_j |e|^2 df/dt, is all they put in
    assert 0.0 < names["latch_closing"] < 0.25
    assert names["buffer_dampers"] > 1.0 and names["joint_damper"] > 0.0
    assert np.abs(r["E"] - sim.E0).max() < 1e-4
    assert md[PC.MD_PHASE] in (PC.PHASE_CUSHIONING, PC.PHASE_ALIGNED)


def test_plane_initial_state_and_momentum_choices():
    from scipy.spatial.transform import Rotation

    from sdhs.config.mechanisms import LinkMechanism, PlaneContactMechanism

    spec = PlaneContactMechanism(sphere_center=[0.5, 0.0, 0.0], sphere_radius=0.05, plane_point=[-2.0, 0.0, 0.0],
                                 plane_normal=[-1.0, 0.0, 0.0])
    rel = RelativeInitial(lateral_offset=[0.01, -0.02], cardan=[0.0, 0.02, 0.0], gap=0.01,
                          angular_velocity=[0.0, 0.0, 0.01], momentum="active_at_rest")
    p_AG_A = np.array([-1.0, 0.1, 0.0])
    R_AG = Rotation.from_rotvec([0.0, 0.0, 0.05]).as_matrix()
    p, R, v, w = relative_initial_state(spec, rel, p_AG_A, R_AG)
    # sphere centre: one radius plus the gap in front of the plane, at the lateral offset
    p_GB = p - R_AG.T @ p_AG_A
    c = p_GB + R @ np.array(spec.sphere_center)
    n_G = R_AG.T @ np.array([-1.0, 0, 0])
    p0 = R_AG.T @ (np.array(spec.plane_point) - p_AG_A)
    vhat = np.array([1.0, 0, 0])
    assert (c - p0) @ n_G == pytest.approx(0.05 + 0.01 * (vhat @ -n_G), abs=1e-12)
    assert R == pytest.approx(Rotation.from_euler("YZX", [0.02, 0.0, 0.0]).as_matrix(), abs=1e-12)
    bs = body_initial_states(p, R, v, w, M_A, M_B, R_AG, rel.momentum)
    assert bs.v_NA_N == pytest.approx(np.zeros(3)) and bs.v_NB_N == pytest.approx(R_AG @ v)
    R_NB = quat_R(bs.q_NB)
    assert R_NB == pytest.approx(R_AG @ R, abs=1e-12)
    assert R_NB @ bs.w_NB_B == pytest.approx(R_AG @ w, abs=1e-12)
    zero = body_initial_states(p, R, v, w, M_A, M_B, R_AG, "zero_total")
    assert zero.v_NB_N - zero.v_NA_N == pytest.approx(R_AG @ v)
    assert M_A * zero.v_NA_N + M_B * zero.v_NB_N == pytest.approx(np.zeros(3), abs=1e-12)
    init = zero.as_initial()
    assert set(init) == {"active", "passive"} and set(init["passive"]) == {"p_N", "v_N", "q_N", "w_B"}
    with pytest.raises(ValueError, match="initial.relative"):
        relative_initial_state(LinkMechanism(attach_active=[0, 0, 0], attach_passive=[0, 0, 0], stiffness=1.0),
                               rel, p_AG_A, R_AG)
