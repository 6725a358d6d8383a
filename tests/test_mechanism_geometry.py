"""Contact geometry of the mechanisms, and their wrenches as minus the gradient of stored energy.

Outside truths: analytic positions on the cone's surface and rim, finite differences of the
stored energy over B's pose (force = -dU/dp, moment about B's centroid = -dU/dphi with the
rotation perturbed as R_GB <- exp([dphi]x) R_GB), r x F of the force's line, and scipy's
rotation vector for buffer6.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sdhs.config.mechanisms import Buffer6Mechanism, ContactLaw, PlaneContactMechanism, ProbeConeMechanism
from sdhs.mechanism import dispatch
from sdhs.mechanism import probe_cone as PC
from sdhs.mechanism import slots
from sdhs.mechanism import types as mech_types

Z3 = np.zeros(3)


def build(spec, p_AG_A=Z3, R_AG=np.eye(3)):
    """The compiled constants of a mechanism spec (G = A by default)."""
    return mech_types.build(spec, p_AG_A, R_AG)[1]


def evaluate(m, p, R, v=Z3, w=Z3, md=None, aux=None):
    """(U, wrench on B (6,), daux, telemetry dict) of mechanism m at B's pose (p_GB_G, R_GB) and twist."""
    md = m.md0.copy() if md is None else md
    aux = m.aux0.copy() if aux is None else aux
    ws = np.zeros(slots.NWS)
    da = np.zeros(slots.NAUX)
    tel = np.zeros(slots.NTEL)
    pose = tuple(tuple(float(c) for c in np.ravel(a)) for a in (p, R, v, w))
    u, F, M = dispatch.wrench(m.params, md, aux, pose, ws, da, False)
    dispatch.wrench(m.params, md, aux, pose, ws, np.zeros(slots.NAUX), True)
    dispatch.telemetry(m.params, md, aux, ws, tel)
    names = mech_types.of_params(type(m.params)).telemetry_names
    return u, np.array([*F, *M]), da, dict(zip(names, tel))


def fd_wrench(m, p, R, md=None, aux=None, h=1e-7):
    """-(dU/dp, dU/dphi) by central differences."""
    g = np.zeros(6)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        up = evaluate(m, p + e, R, md=md, aux=aux)[0]
        um = evaluate(m, p - e, R, md=md, aux=aux)[0]
        g[i] = -(up - um) / (2 * h)
        Rp = Rotation.from_rotvec(e).as_matrix() @ R
        Rm = Rotation.from_rotvec(-e).as_matrix() @ R
        up = evaluate(m, p, Rp, md=md, aux=aux)[0]
        um = evaluate(m, p, Rm, md=md, aux=aux)[0]
        g[3 + i] = -(up - um) / (2 * h)
    return g


def assert_conservative(m, p, R, md=None, aux=None, rtol=2e-5):
    u, w, _, _ = evaluate(m, p, R, md=md, aux=aux)
    g = fd_wrench(m, p, R, md=md, aux=aux)
    scale = np.abs(w).max()
    assert scale > 1.0, "the configuration should load the mechanism"
    np.testing.assert_allclose(w, g, atol=rtol * scale)
    return u, w


# ---- probe / cone -------------------------------------------------------------------------

PCM = build(ProbeConeMechanism())  # G = A: cone numbers as given
MP = PCM.params.p
S = MP[PC.P_SOCKET:PC.P_SOCKET + 3]
TIP_B = MP[PC.P_BASE:PC.P_BASE + 3] + MP[PC.P_L] * MP[PC.P_U:PC.P_U + 3]
RT, RB, RM = MP[PC.P_RT], MP[PC.P_RB], MP[PC.P_RM]
XIM, XIT, XIB = MP[PC.P_XIM], MP[PC.P_XIT], MP[PC.P_XIB]
TH = math.atan2(MP[PC.P_SIN], MP[PC.P_COS])


def cone_point(xi, rho, phi):
    """A point of the cone's meridian coordinates (cone axis = +x_G)."""
    return S + np.array([xi, rho * math.cos(phi), rho * math.sin(phi)])


def pose_for_tip(X, R=np.eye(3)):
    """p_GB_G that puts the (rest) tip centre at X with orientation R."""
    return X - R @ TIP_B


def small_rotation(seed):
    return Rotation.from_rotvec(np.random.default_rng(seed).normal(0, 0.05, 3)).as_matrix()


def test_cone_derived_geometry():
    assert MP[PC.P_LC] == pytest.approx((XIT - XIM) / math.cos(TH))
    assert RM - RB == pytest.approx((XIT - XIM) * math.tan(TH))
    assert XIB == pytest.approx(RT + 0.01)


@settings(max_examples=60, deadline=None)
@given(tau=st.floats(0.05, 0.95), phi=st.floats(-math.pi, math.pi), delta=st.floats(0.0, 3e-3))
def test_tip_on_cone_surface(tau, phi, delta):
    # wall point at parameter tau along the generator, free-side normal (-sin th, -cos th)
    xw = XIM + tau * (XIT - XIM)
    rw = RM - tau * (RM - RB)
    n2 = np.array([-math.sin(TH), -math.cos(TH)])
    xi, rho = np.array([xw, rw]) + (RT - delta) * n2
    X = cone_point(xi, rho, phi)
    R = np.eye(3)
    u, w, _, tel = evaluate(PCM, pose_for_tip(X), R)
    assert tel["tip_penetration"] == pytest.approx(delta, abs=1e-12)
    if delta < 1e-9:
        assert np.abs(w[:3]).max() < 1e-6 and u < 1e-12
        return
    n3 = np.array([n2[0], n2[1] * math.cos(phi), n2[1] * math.sin(phi)])
    F = w[:3]
    assert F / np.linalg.norm(F) == pytest.approx(n3, abs=1e-9)
    # the force's line passes through the tip centre: moment about B's centroid = (H - p) x F
    assert w[3:] == pytest.approx(np.cross(X - pose_for_tip(X), F), rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(psi=st.floats(0.0, 1.0), phi=st.floats(-math.pi, math.pi), delta=st.floats(1e-4, 3e-3))
def test_tip_against_mouth_rim(psi, phi, delta):
    # directions between the flange normal (-1, 0) and the cone normal belong to the rim edge
    n2 = (1 - psi) * np.array([-1.0, 0.0]) + psi * np.array([-math.sin(TH), -math.cos(TH)])
    n2 /= np.linalg.norm(n2)
    xi, rho = np.array([XIM, RM]) + (RT - delta) * n2
    X = cone_point(xi, rho, phi)
    _, w, _, tel = evaluate(PCM, pose_for_tip(X), np.eye(3))
    assert tel["tip_penetration"] == pytest.approx(delta, abs=1e-12)
    n3 = np.array([n2[0], n2[1] * math.cos(phi), n2[1] * math.sin(phi)])
    assert w[:3] / np.linalg.norm(w[:3]) == pytest.approx(n3, abs=1e-9)


def test_tip_in_bore_and_on_bottom():
    for phi in (0.3, 2.0):
        X = cone_point(XIT + 0.03, RB - RT + 1e-3, phi)  # 1 mm into the bore wall
        _, w, _, tel = evaluate(PCM, pose_for_tip(X), np.eye(3))
        assert tel["tip_penetration"] == pytest.approx(1e-3, abs=1e-12)
        assert w[:3] / np.linalg.norm(w[:3]) == pytest.approx([0, -math.cos(phi), -math.sin(phi)], abs=1e-12)
    X = cone_point(XIB - RT + 2e-3, 0.0, 0.0)  # 2 mm into the bottom, on the axis
    _, w, _, tel = evaluate(PCM, pose_for_tip(X), np.eye(3))
    assert tel["tip_penetration"] == pytest.approx(2e-3, abs=1e-12)
    assert w[:3] / np.linalg.norm(w[:3]) == pytest.approx([-1, 0, 0], abs=1e-12)
    # centred in the bore (clearance 3 mm), between the pawls and the bottom: nothing touches
    X = cone_point(0.004, 0.0, 0.0)
    u, w, _, tel = evaluate(PCM, pose_for_tip(X), np.eye(3))
    assert np.abs(w).max() == 0.0 and u == 0.0 and tel["tip_penetration"] == 0.0


def test_pawl_bump_is_conservative_and_axial():
    wp, ep = MP[PC.P_PW], MP[PC.P_PE]
    for xi in (-0.75 * wp, -0.5 * wp, -0.25 * wp):
        X = cone_point(xi, 1e-3, 0.0)
        u, w, _, tel = evaluate(PCM, pose_for_tip(X), np.eye(3))
        assert u == pytest.approx(ep * math.sin(math.pi * (xi + wp) / wp) ** 2, rel=1e-12)
        assert tel["F_pawl"] == pytest.approx(-ep * math.pi / wp * math.sin(2 * math.pi * (xi + wp) / wp), abs=1e-9)
        assert w[1] == 0.0 and w[2] == 0.0
    # resists entry in the first half, pulls the head in in the second
    assert evaluate(PCM, pose_for_tip(cone_point(-0.75 * wp, 0, 0)), np.eye(3))[1][0] < 0.0
    assert evaluate(PCM, pose_for_tip(cone_point(-0.25 * wp, 0, 0)), np.eye(3))[1][0] > 0.0


def _rod_pose(delta, tilt=0.8):
    """A pose whose rod passes delta inside the top of the mouth rim, in the x-y meridian plane."""
    u = np.array([math.cos(tilt), -math.sin(tilt), 0.0])  # probe axis leaning towards the cone axis
    R = Rotation.from_rotvec([0, 0, -tilt]).as_matrix()
    assert R @ np.array([1.0, 0, 0]) == pytest.approx(u)
    C = S + np.array([XIM, RM, 0.0])  # rim point
    nrm = np.array([math.sin(tilt), math.cos(tilt), 0.0])  # normal to u in the plane, from C inwards... sign below
    nrm = -nrm if nrm[1] > 0 else nrm
    P = C + (MP[PC.P_RR] - delta) * nrm  # rod axis point
    # the rod axis point P lies at parameter 0.8 of the capsule
    b = P - 0.8 * MP[PC.P_LROD] * u
    p = b - R @ MP[PC.P_BASE:PC.P_BASE + 3]
    return p, R, C, P


def test_rod_against_mouth_rim():
    p, R, C, P = _rod_pose(2e-3)
    _, w, _, tel = evaluate(PCM, p, R)
    assert tel["tip_penetration"] == 0.0  # only the rod touches
    assert tel["rod_penetration"] == pytest.approx(2e-3, abs=1e-9)
    n = (P - C) / np.linalg.norm(P - C)
    assert w[:3] / np.linalg.norm(w[:3]) == pytest.approx(n, abs=1e-7)
    # force line through the rim point
    assert w[3:] == pytest.approx(np.cross(C - p, w[:3]), rel=1e-6, abs=1e-6)


@pytest.mark.parametrize(
    "where",
    ["cone", "rim", "throat", "bore+pawl", "bottom", "rod"],
)
def test_probe_cone_force_is_minus_energy_gradient(where):
    R = small_rotation(hash(where) % 1000)
    if where == "rod":
        p, R, _, _ = _rod_pose(2e-3)
    else:
        xi_rho = {
            "cone": (0.5 * (XIM + XIT) - 0.01, 0.5 * (RM + RB) - 0.002),
            "rim": (XIM - 0.02, RM - 0.01),
            "throat": (XIT - 0.005, RB - 0.02),
            "bore+pawl": (-0.004, RB - RT + 1.5e-3),
            "bottom": (XIB - RT + 1e-3, 0.001),
        }[where]
        X = cone_point(*xi_rho, 0.7)
        p = pose_for_tip(X, R)
    assert_conservative(PCM, p, R)


def test_latched_joint_buffer_and_aligning_spring_are_conservative():
    spec = ProbeConeMechanism()
    spec.latch.joint_damping = 0.0  # the joint's spring alone (the body twist is zero)
    m = build(spec)
    md = m.md0.copy()
    md[PC.MD_LATCHED] = 1.0
    md[PC.MD_PHASE] = PC.PHASE_CUSHIONING
    md[PC.MD_HC:PC.MD_HC + 3] = [0.0, 1e-3, -2e-3]
    aux = m.aux0.copy()
    aux[PC.X_S], aux[PC.X_D1], aux[PC.X_D2], aux[PC.X_LAM], aux[PC.X_R] = 0.004, 1e-3, -5e-4, 0.6, 0.05
    R = Rotation.from_rotvec([0.002, 0.015, -0.01]).as_matrix()
    X = cone_point(0.003, 0.002, 1.0)
    H_B = MP[PC.P_BASE:PC.P_BASE + 3] + (MP[PC.P_L] - 0.05 - 0.004) * np.array([1, 0, 0]) + np.array([0, 1e-3, -5e-4])
    p = X - R @ H_B
    u, w = assert_conservative(m, p, R, md=md, aux=aux)
    _, _, da, tel = evaluate(m, p, R, md=md, aux=aux)
    assert tel["tip_xi"] == pytest.approx(0.003, abs=1e-12)
    assert tel["axis_angle"] == pytest.approx(np.linalg.norm([0.015, -0.01]), rel=1e-3)
    assert da[PC.X_LAM] == pytest.approx(1.0 / spec.latch.closing_time)


@pytest.mark.parametrize("latched", [False, True])
def test_probe_on_active_side_mirrors_probe_on_passive(latched):
    """Swapping which body carries which half gives the reaction wrench of the same configuration.

    World 1: cone on A (= G), probe on B at pose (p, R). World 2: probe on A, with the probe's
    geometry given in A as it is in B in world 1; cone on B, at the pose that world 1's G has
    seen from its B: (p', R') = (-R^T p, R^T). The stored energy must be equal, and the wrench on
    B in world 2 (on the cone) the reaction of world 1's wrench on the probe, moved to B's origin.
    """
    base = ProbeConeMechanism()
    base.latch.joint_damping = 0.0  # so that the configuration is conservative at zero twist
    m1 = build(base)
    md = m1.md0.copy()
    aux = m1.aux0.copy()
    if latched:
        md[PC.MD_LATCHED] = 1.0
        md[PC.MD_HC:PC.MD_HC + 3] = [0.0, 1e-3, 0.0]
        aux[PC.X_S], aux[PC.X_LAM] = 0.003, 1.0
        X = cone_point(0.002, 0.003, 0.4)
    else:
        X = cone_point(0.5 * (XIM + XIT) - 0.01, 0.5 * (RM + RB) - 0.002, 0.4)
    R = Rotation.from_rotvec([0.01, -0.02, 0.015]).as_matrix()
    p = pose_for_tip(X, R)
    u1, w1, _, _ = evaluate(m1, p, R, md=md, aux=aux)
    sw = base.model_copy(deep=True)
    sw.probe_on = "active"
    m2 = build(sw)
    p2, R2 = -R.T @ p, R.T
    u2, w2, _, _ = evaluate(m2, p2, R2, md=md, aux=aux)
    assert u2 == pytest.approx(u1, rel=1e-10)
    # world 1's wrench on the probe (about its origin), in the probe's own frame: (R^T F1, R^T M1).
    # In world 2 that frame is G and the probe's origin is G's origin; the cone body gets the
    # reaction: F2 = -R^T F1, moment about B's origin = -R^T M1 + (0 - p2) x F2.
    F2 = -R.T @ w1[:3]
    M2 = -R.T @ w1[3:] + np.cross(-p2, F2)
    assert w2[:3] == pytest.approx(F2, rel=1e-9, abs=1e-9)
    assert w2[3:] == pytest.approx(M2, rel=1e-8, abs=1e-8)
    assert_conservative(m2, p2, R2, md=md, aux=aux)


# ---- plane contact -------------------------------------------------------------------------


@pytest.mark.parametrize("sphere_on", ["passive", "active"])
def test_plane_contact_penetration_normal_and_gradient(sphere_on):
    spec = PlaneContactMechanism(sphere_on=sphere_on, sphere_center=[0.3, -0.1, 0.2], sphere_radius=0.05,
                                 plane_point=[0.5, 0.2, -0.1], plane_normal=[-1.0, 0.2, 0.1],
                                 contact=ContactLaw(law="hunt_crossley", stiffness=1e8, friction=0.3))
    p_AG_A = np.array([0.2, -0.3, 0.1])
    R_AG = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    m = build(spec, p_AG_A, R_AG)
    R = Rotation.from_rotvec([0.2, 0.1, -0.3]).as_matrix()
    n_A = np.array(spec.plane_normal)
    # geometry in G from A-frame data
    to_G = lambda x: R_AG.T @ (np.asarray(x) - p_AG_A)  # noqa: E731
    delta = 2e-3
    if sphere_on == "passive":
        n_G, p0_G = R_AG.T @ n_A, to_G(spec.plane_point)
        c_G = p0_G + (0.05 - delta) * n_G + np.array([0.0, 0.3, 0.2]) - (np.array([0.0, 0.3, 0.2]) @ n_G) * n_G
        p = c_G - R @ np.array(spec.sphere_center)
    else:  # plane on B, sphere on A: place the plane (on B) so the fixed sphere penetrates delta
        c_G = to_G(spec.sphere_center)
        n_G = R @ n_A
        # p0_G = p + R p0_B with (c - p0).n = r - delta
        p = c_G - (0.05 - delta) * n_G - R @ np.array(spec.plane_point)
    u, w, _, tel = evaluate(m, p, R)
    assert tel["penetration"] == pytest.approx(delta, abs=1e-12)
    F = w[:3]
    sign = 1.0 if sphere_on == "passive" else -1.0  # the plane pushes the sphere along +n
    assert sign * F / np.linalg.norm(F) == pytest.approx(n_G, abs=1e-12)
    assert u == pytest.approx(1e8 * delta**2.5 / 2.5, rel=1e-12)
    assert_conservative(m, p, R)


# ---- buffer6 -------------------------------------------------------------------------------


def _buffer(kr=(2e4, 5e4, 1e5)):
    spec = Buffer6Mechanism(frame_active=[1.0, 0.2, -0.1], q_active=list(Rotation.from_rotvec([0.1, 0.2, -0.1]).as_quat(scalar_first=True)),
                            frame_passive=[-0.5, 0.1, 0.3], q_passive=list(Rotation.from_rotvec([-0.2, 0.05, 0.3]).as_quat(scalar_first=True)),
                            stiffness=[1e4, 3e4, 5e4], damping=[100.0, 200.0, 300.0], rot_stiffness=list(kr), rot_damping=[10.0, 20.0, 30.0])
    p_AG_A = np.array([0.3, 0.0, -0.2])
    R_AG = Rotation.from_rotvec([0.0, 0.1, 0.2]).as_matrix()
    return spec, build(spec, p_AG_A, R_AG), p_AG_A, R_AG


def _buffer_reference(spec, p_AG_A, R_AG, p, R, v, w):
    """Plain NumPy/scipy reference of buffer6: (U, F on B, moment about B's centroid, d, theta, P_diss)."""
    R_GA = R_AG.T
    R_GFa = R_GA @ Rotation.from_quat(spec.q_active, scalar_first=True).as_matrix()
    p_GFa = R_GA @ (np.array(spec.frame_active) - p_AG_A)
    R_BFb = Rotation.from_quat(spec.q_passive, scalar_first=True).as_matrix()
    lever = R @ np.array(spec.frame_passive)
    d = R_GFa.T @ (p + lever - p_GFa)
    vd = R_GFa.T @ (v + np.cross(w, lever))
    th = Rotation.from_matrix(R_GFa.T @ R @ R_BFb).as_rotvec()
    wa = R_GFa.T @ w
    kt, ct, kr, cr = map(np.array, (spec.stiffness, spec.damping, spec.rot_stiffness, spec.rot_damping))
    U = 0.5 * (kt * d * d).sum() + 0.5 * (kr * th * th).sum()
    F = R_GFa @ (-kt * d - ct * vd)
    return U, F, d, th, (ct * vd * vd).sum() + (cr * wa * wa).sum(), lever


def test_buffer6_matches_reference_and_is_conservative():
    spec, m, p_AG_A, R_AG = _buffer()
    p = np.array([0.05, -0.02, 0.03]) + R_AG.T @ (np.array(spec.frame_active) - p_AG_A) - np.array(spec.frame_passive)
    R = Rotation.from_rotvec([0.6, -0.4, 0.5]).as_matrix()  # a large rotation: the Jacobian matters
    v = np.array([0.1, -0.2, 0.05])
    w = np.array([0.3, 0.1, -0.2])
    u, out, da, tel = evaluate(m, p, R, v, w)
    U, F, d, th, P, lever = _buffer_reference(spec, p_AG_A, R_AG, p, R, v, w)
    assert u == pytest.approx(U, rel=1e-12)
    assert out[:3] == pytest.approx(F, rel=1e-12)
    assert [tel[k] for k in ("d_x", "d_y", "d_z")] == pytest.approx(d, rel=1e-12)
    assert [tel[k] for k in ("theta_x", "theta_y", "theta_z")] == pytest.approx(th, rel=1e-10)
    assert da[slots.NXM] + da[slots.NXM + 1] == pytest.approx(P, rel=1e-12)
    _, w0 = assert_conservative(m, p, R, rtol=1e-6)
    # the naive couple -Kr theta would not be the gradient: it differs here by far more than the tolerance
    R_GFa = R_AG.T @ Rotation.from_quat(spec.q_active, scalar_first=True).as_matrix()
    naive = R_GFa @ (-np.array(spec.rot_stiffness) * th) + np.cross(lever, w0[:3])
    assert np.abs(naive - w0[3:]).max() > 1e-2 * np.abs(w0[3:]).max()


def test_buffer6_isotropic_couple_is_minus_k_theta():
    spec, m, p_AG_A, R_AG = _buffer(kr=(4e4, 4e4, 4e4))
    p = R_AG.T @ (np.array(spec.frame_active) - p_AG_A) - np.array(spec.frame_passive)  # Fb at Fa
    R = Rotation.from_rotvec([0.7, 0.2, -0.9]).as_matrix()
    u, out, _, tel = evaluate(m, p, R)
    th = np.array([tel[k] for k in ("theta_x", "theta_y", "theta_z")])
    R_GFa = R_AG.T @ Rotation.from_quat(spec.q_active, scalar_first=True).as_matrix()
    lever = R @ np.array(spec.frame_passive)
    assert out[3:] == pytest.approx(R_GFa @ (-4e4 * th) + np.cross(lever, out[:3]), rel=1e-10, abs=1e-8)


def test_axis_angle_equals_atan2_on_both_sides_of_its_series_bound():
    """probe_cone.axis_angle takes small angles from a series: it must give atan2's angle (and
    theta / sin theta) to rounding, for angles on both sides of the series' bound."""
    rng = np.random.default_rng(7)
    th = np.concatenate([rng.uniform(0.0, 0.2, 4000), [0.0, 1e-300, 1e-9, math.asin(PC.AXIS_SERIES_MAX)],
                         rng.uniform(0.2, 3.1, 500)])
    for t in th:
        sn, cs = math.sin(t), math.cos(t)
        got, ratio = PC.axis_angle(sn, cs)
        ref = math.atan2(sn, cs)
        assert abs(got - ref) <= 4e-16 * max(ref, 1e-300), (t, got, ref)
        assert abs(ratio - (ref / sn if sn > 1e-15 else 1.0)) <= 4e-16, (t, ratio)
