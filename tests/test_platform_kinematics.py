"""Inverse/forward kinematics, Jacobian and conditioning against NumPy/SciPy references."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from sdhs.platform import (
    FKOptions,
    StewartGeometry,
    forward_kinematics,
    inverse_condition,
    inverse_kinematics,
    jacobian,
    leg_unit_vectors,
    paper_platform,
)
from sdhs.platform import kinematics
from sdhs.platform import reference as ref
from sdhs.platform.model import PAPER_WORKSPACE_HALF_RANGE_DEG, PAPER_WORKSPACE_HALF_RANGE_M


def random_rotation(rng, max_angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(axis * rng.uniform(0.0, max_angle)).as_matrix()


def random_general_geometry(rng, p_ref=(1.5, 0.0, 0.0), min_inverse_condition=0.08):
    """A non-symmetric 6-6 geometry, well conditioned at the reference pose (p_ref, I)."""
    while True:
        ang_b = np.sort(rng.uniform(0.0, 2.0 * np.pi, 6))
        ang_p = np.sort(rng.uniform(0.0, 2.0 * np.pi, 6))
        rb = rng.uniform(0.7, 1.3, 6)
        rp = rng.uniform(0.35, 0.75, 6)
        base = np.column_stack([rng.uniform(-0.1, 0.1, 6), rb * np.cos(ang_b), rb * np.sin(ang_b)])
        # connect in a zig-zag so that the legs cross the gap like a real hexapod
        plate = np.column_stack([rng.uniform(-0.15, 0.05, 6), rp * np.cos(ang_p), rp * np.sin(ang_p)])
        plate = np.roll(plate, 1, axis=0)
        try:
            g = StewartGeometry(base, plate)
        except ValueError:
            continue
        if inverse_condition(g, np.asarray(p_ref), np.eye(3)) >= min_inverse_condition:
            return g


def pose_distance(p1, R1, p2, R2, char_length=1.0):
    """|p1 - p2| + char_length * angle(R1^T R2)."""
    ang = Rotation.from_matrix(R1.T @ R2).magnitude()
    return float(np.linalg.norm(p1 - p2) + char_length * ang)


PLATFORM = paper_platform()
GEOM = PLATFORM.geometry
HOME_P = PLATFORM.home_p_GP_G
HALF = np.array(PAPER_WORKSPACE_HALF_RANGE_M)
HALF_ROT = np.radians(PAPER_WORKSPACE_HALF_RANGE_DEG)


def random_workspace_pose(rng):
    p = HOME_P + rng.uniform(-1.0, 1.0, 3) * HALF
    R = Rotation.from_rotvec(rng.uniform(-HALF_ROT, HALF_ROT, 3)).as_matrix()
    return p, R


def general_cases(n_geometries=4, n_poses=12, seed=7):
    rng = np.random.default_rng(seed)
    p_ref = np.array([1.5, 0.0, 0.0])
    for _ in range(n_geometries):
        g = random_general_geometry(rng, p_ref)
        poses = []
        while len(poses) < n_poses:
            p = p_ref + rng.uniform(-0.15, 0.15, 3)
            R = random_rotation(rng, 0.1)
            if inverse_condition(g, p, R) > 0.05:
                poses.append((p, R))
        yield g, poses


# ---- inverse kinematics --------------------------------------------------------------------


def test_ik_matches_reference_and_direct_geometry():
    rng = np.random.default_rng(1)
    for _ in range(50):
        p, R = random_workspace_pose(rng)
        L = inverse_kinematics(GEOM, p, R)
        L_ref, u_ref = ref.ik(GEOM.base_G, GEOM.plate_P, p, R)
        np.testing.assert_allclose(L, L_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(leg_unit_vectors(GEOM, p, R), u_ref, rtol=0, atol=1e-14)
        # leg i, one at a time: distance between the base joint and the moved plate joint
        for i in range(6):
            assert abs(L[i] - np.linalg.norm(p + R @ GEOM.plate_P[i] - GEOM.base_G[i])) < 1e-14


def test_ik_at_home_is_symmetric_and_known():
    L = inverse_kinematics(GEOM, HOME_P, np.eye(3))
    # closed form for the symmetric layout: plate joint at x = h - depth, horizontal gap
    # between base joint at -10 deg (r = 1.0) and plate joint at -50 deg (r = 0.6)
    gap2 = 1.0**2 + 0.6**2 - 2 * 1.0 * 0.6 * np.cos(np.radians(40.0))
    np.testing.assert_allclose(L, np.sqrt((1.8 - 0.1) ** 2 + gap2), rtol=0, atol=1e-14)


def test_ik_rejects_bad_pose():
    with pytest.raises(ValueError, match="R_GP"):
        inverse_kinematics(GEOM, HOME_P, 2.0 * np.eye(3))
    with pytest.raises(ValueError, match="p_GP_G"):
        inverse_kinematics(GEOM, [1.0, 2.0], np.eye(3))


# ---- forward kinematics --------------------------------------------------------------------


def _assert_same_pose(res, p, R, tol=1e-10):
    assert res.converged, res.message
    assert np.max(np.abs(res.p_GP_G - p)) <= tol
    assert Rotation.from_matrix(res.R_GP.T @ R).magnitude() <= tol
    assert np.max(np.abs(res.R_GP.T @ res.R_GP - np.eye(3))) < 1e-14


def test_fk_round_trip_symmetric_cold_and_warm():
    rng = np.random.default_rng(2)
    for _ in range(60):
        p, R = random_workspace_pose(rng)
        L = inverse_kinematics(GEOM, p, R)
        cold = forward_kinematics(GEOM, L, HOME_P, np.eye(3))
        _assert_same_pose(cold, p, R)
        assert cold.residual <= 1e-12
        warm = forward_kinematics(GEOM, L, p + rng.uniform(-1e-3, 1e-3, 3), random_rotation(rng, 1e-3) @ R)
        _assert_same_pose(warm, p, R)
        assert warm.iterations <= 4


def test_fk_round_trip_general_geometries():
    rng = np.random.default_rng(3)
    for g, poses in general_cases():
        for p, R in poses:
            L = inverse_kinematics(g, p, R)
            guess_p = p + rng.uniform(-0.02, 0.02, 3)
            guess_R = random_rotation(rng, 0.02) @ R
            _assert_same_pose(forward_kinematics(g, L, guess_p, guess_R), p, R)


def test_fk_matches_numpy_reference_iterate_by_iterate():
    rng = np.random.default_rng(4)
    for g, poses in general_cases(n_geometries=2, n_poses=5, seed=11):
        for p, R in poses:
            L = inverse_kinematics(g, p, R)
            gp, gR = p + rng.uniform(-0.1, 0.1, 3), random_rotation(rng, 0.15) @ R
            res = forward_kinematics(g, L, gp, gR)
            p_ref, R_ref, it_ref, ok_ref = ref.fk_newton(g.base_G, g.plate_P, L, gp, gR)
            assert res.converged and ok_ref
            assert res.iterations == it_ref
            np.testing.assert_allclose(res.p_GP_G, p_ref, rtol=0, atol=1e-12)
            np.testing.assert_allclose(res.R_GP, R_ref, rtol=0, atol=1e-12)


def _find_modes(g, lengths, rng, n_starts=300):
    wide = FKOptions(max_iterations=300, max_step_position=0.3, max_step_rotation=0.3)
    modes = []
    for _ in range(n_starts):
        p0 = rng.uniform([-2.5, -2.0, -2.0], [2.5, 2.0, 2.0])
        R0 = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        res = forward_kinematics(g, lengths, p0, R0, wide)
        if not res.converged:
            continue
        if all(pose_distance(res.p_GP_G, res.R_GP, m[0], m[1]) > 1e-6 for m in modes):
            modes.append((res.p_GP_G, res.R_GP))
    return modes


def test_fk_stays_in_the_assembly_mode_of_the_guess():
    rng = np.random.default_rng(5)
    g = random_general_geometry(rng)
    p_true = np.array([1.45, 0.08, -0.05])
    R_true = random_rotation(rng, 0.1)
    L = inverse_kinematics(g, p_true, R_true)
    modes = _find_modes(g, L, rng)
    # every mode really has these leg lengths
    for p, R in modes:
        np.testing.assert_allclose(inverse_kinematics(g, p, R), L, rtol=0, atol=1e-11)
    usable = []
    for j, (p, R) in enumerate(modes):
        sep = min((pose_distance(p, R, q, S) for k, (q, S) in enumerate(modes) if k != j), default=np.inf)
        if inverse_condition(g, p, R) > 0.02 and sep > 0.05:
            usable.append((p, R, sep))
    assert len(modes) >= 4, f"expected several assembly modes, found {len(modes)}"
    assert len(usable) >= 3, f"expected >= 3 well separated regular modes, found {len(usable)}"
    assert any(pose_distance(p, R, p_true, R_true) < 1e-9 for p, R, _ in usable)
    for p, R, sep in usable:
        step = min(0.05, 0.2 * sep)
        for _ in range(4):
            gp = p + rng.uniform(-step, step, 3)
            gR = random_rotation(rng, step) @ R
            res = forward_kinematics(g, L, gp, gR)
            _assert_same_pose(res, p, R, tol=1e-9)


def test_fk_reports_failure():
    # six legs of 0.1 m: no rigid plate of radius 0.6 fits on a base of radius 1.0
    res = forward_kinematics(GEOM, np.full(6, 0.1), HOME_P, np.eye(3))
    assert not res.converged
    assert res.status in (kinematics.FK_MAX_ITERATIONS, kinematics.FK_NO_DESCENT, kinematics.FK_SINGULAR)
    assert res.residual > 0.1
    bad = forward_kinematics(GEOM, [np.nan, 1, 1, 1, 1, 1], HOME_P, np.eye(3))
    assert not bad.converged and bad.status == kinematics.FK_BAD_INPUT and bad.iterations == 0
    # a planar platform in the base plane is singular: every leg is perpendicular to x_G
    base = GEOM.base_G.copy()
    plate = GEOM.plate_P.copy()
    plate[:, 0] = 0.0
    flat = StewartGeometry(base, plate)
    L = inverse_kinematics(flat, np.zeros(3), np.eye(3))
    sing = forward_kinematics(flat, L, np.zeros(3), np.eye(3))
    assert not sing.converged and sing.status == kinematics.FK_SINGULAR
    capped = forward_kinematics(GEOM, inverse_kinematics(GEOM, HOME_P + [0.3, 0.1, 0.1], np.eye(3)), HOME_P, np.eye(3),
                                FKOptions(max_iterations=2))
    assert not capped.converged and capped.status == kinematics.FK_MAX_ITERATIONS and capped.iterations == 2
    assert "iteration limit" in capped.message


def test_fk_steps_are_limited():
    # from home to a pose 0.3 m away with 0.05 m steps: at least 6 iterations, each within the limit
    p = HOME_P + np.array([0.3, 0.0, 0.0])
    L = inverse_kinematics(GEOM, p, np.eye(3))
    res = forward_kinematics(GEOM, L, HOME_P, np.eye(3))
    assert res.converged and res.iterations >= 6


# ---- Jacobian and conditioning -------------------------------------------------------------


def _fd_jacobian(g, p, R, eps=1e-6):
    J = np.empty((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = eps
        Rp = expm(ref.skew(e[3:])) @ R
        Rm = expm(ref.skew(-e[3:])) @ R
        J[:, k] = (inverse_kinematics(g, p + e[:3], Rp) - inverse_kinematics(g, p - e[:3], Rm)) / (2 * eps)
    return J


def test_jacobian_against_finite_differences_on_the_manifold():
    rng = np.random.default_rng(6)
    cases = [(GEOM, *random_workspace_pose(rng)) for _ in range(10)]
    for g, poses in general_cases(n_geometries=2, n_poses=5, seed=13):
        cases += [(g, p, R) for p, R in poses]
    for g, p, R in cases:
        J = jacobian(g, p, R)
        np.testing.assert_allclose(J, _fd_jacobian(g, p, R), rtol=0, atol=2e-9)
        np.testing.assert_allclose(J, ref.jacobian(g.base_G, g.plate_P, p, R), rtol=0, atol=1e-14)
        # twist -> leg rates: J (v, w) equals d/dt L along p + v t, expm(skew(w t)) R
        tw = rng.normal(size=6)
        h = 1e-6
        Lp = inverse_kinematics(g, p + h * tw[:3], expm(ref.skew(h * tw[3:])) @ R)
        Lm = inverse_kinematics(g, p - h * tw[:3], expm(ref.skew(-h * tw[3:])) @ R)
        np.testing.assert_allclose(J @ tw, (Lp - Lm) / (2 * h), rtol=0, atol=1e-8)


def test_inverse_condition_matches_svd_and_flags_singularity():
    rng = np.random.default_rng(8)
    for _ in range(20):
        p, R = random_workspace_pose(rng)
        J = jacobian(GEOM, p, R)
        assert abs(inverse_condition(GEOM, p, R) - ref.inverse_condition(J, GEOM.char_length)) < 1e-10
    plate = GEOM.plate_P.copy()
    plate[:, 0] = 0.0
    flat = StewartGeometry(GEOM.base_G, plate)
    assert inverse_condition(flat, np.zeros(3), np.eye(3)) < 1e-6
    assert inverse_condition(flat, np.array([1e-3, 0, 0]), np.eye(3)) < 1e-2
    # at home the paper platform is far from singular
    assert inverse_condition(GEOM, HOME_P, np.eye(3)) > 0.25


def test_symmetric_eigen_extremes_matches_numpy():
    rng = np.random.default_rng(9)
    for n in (2, 3, 6):
        for _ in range(20):
            A = rng.normal(size=(n, n))
            A = A @ A.T if rng.random() < 0.5 else A + A.T
            w = np.linalg.eigvalsh(A)
            lmin, lmax = kinematics.symmetric_eigen_extremes(A.copy(), n)
            assert abs(lmin - w[0]) < 1e-12 * max(1.0, abs(w).max())
            assert abs(lmax - w[-1]) < 1e-12 * max(1.0, abs(w).max())


def test_rotation_exp_and_orthonormalize():
    rng = np.random.default_rng(10)
    out = np.empty((3, 3))
    for scale in (1e-12, 1e-7, 1e-3, 0.5, 3.0):
        w = rng.normal(size=3)
        w *= scale / np.linalg.norm(w)
        kinematics.rotation_exp(w[0], w[1], w[2], out)
        np.testing.assert_allclose(out, expm(ref.skew(w)), rtol=0, atol=5e-15)
    R = Rotation.random(random_state=1).as_matrix() + 1e-9 * rng.normal(size=(3, 3))
    kinematics.orthonormalize(R)
    assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-15 and np.linalg.det(R) > 0


def test_solve6_matches_numpy_and_detects_singular():
    rng = np.random.default_rng(12)
    M = np.empty((6, 7))
    x = np.empty(6)
    for _ in range(20):
        A = rng.normal(size=(6, 6))
        b = rng.normal(size=6)
        assert kinematics.solve6(A, b, M, x)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
    A[:, 2] = A[:, 0]
    assert not kinematics.solve6(A, b, M, x)


def test_workspace_corners_round_trip_cold_from_home():
    # the corners of the sized workspace box: FK from the home guess finds each of them
    for s in itertools.product((-1.0, 1.0), repeat=6):
        s = np.array(s)
        p = HOME_P + s[:3] * HALF
        R = Rotation.from_rotvec(s[3:] * HALF_ROT).as_matrix()
        _assert_same_pose(forward_kinematics(GEOM, inverse_kinematics(GEOM, p, R), HOME_P, np.eye(3)), p, R)


def test_reference_rodrigues_matches_scipy_expm():
    rng = np.random.default_rng(14)
    for scale in (0.0, 1e-9, 1e-3, 1.0, 3.0):
        w = rng.normal(size=3) * scale
        np.testing.assert_allclose(ref.rotvec_to_R(w), expm(ref.skew(w)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ref.rotvec_to_R(w), Rotation.from_rotvec(w).as_matrix(), rtol=0, atol=5e-15)
