"""Rotations and wrench transfer against scipy's Rotation and first principles."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sdhs.math import rotations
from sdhs.math.rotations import (
    cardan_from_R,
    quat_from_R,
    R_from_cardan,
    quat_product,
    R_from_quat,
    skew_matrix,
)
from sdhs.math.wrench import velocity_transferred, moment_transferred

rng = np.random.default_rng(12)
angle = st.floats(-np.pi, np.pi, allow_nan=False)
vec = st.lists(st.floats(-10, 10, allow_nan=False), min_size=3, max_size=3).map(np.array)


def random_rotations(n):
    return Rotation.random(n, random_state=7)


def test_cardan_matches_scipy_intrinsic_YZX():
    for _ in range(200):
        a, b = rng.uniform(-np.pi, np.pi, 2)
        g = rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3)
        R = R_from_cardan([a, b, g])
        Rs = Rotation.from_euler("YZX", [b, g, a]).as_matrix()
        np.testing.assert_allclose(R, Rs, atol=1e-15)
        # R_GB = Ry(beta) Rz(gamma) Rx(alpha), built explicitly
        Ry = Rotation.from_rotvec([0, b, 0]).as_matrix()
        Rz = Rotation.from_rotvec([0, 0, g]).as_matrix()
        Rx = Rotation.from_rotvec([a, 0, 0]).as_matrix()
        np.testing.assert_allclose(R, Ry @ Rz @ Rx, atol=1e-15)
        np.testing.assert_allclose(cardan_from_R(R), [a, b, g], atol=1e-12)


def test_cardan_singularity_returns_alpha_zero_and_same_rotation():
    for g in (np.pi / 2, -np.pi / 2):
        for a, b in rng.uniform(-np.pi, np.pi, (20, 2)):
            R = R_from_cardan([a, b, g])
            phi = cardan_from_R(R)
            assert phi[0] == 0.0
            assert abs(phi[2] - g) < 1e-7
            np.testing.assert_allclose(R_from_cardan(phi), R, atol=1e-12)


def test_quaternion_conversions_and_product_match_scipy():
    Rs = random_rotations(300)
    for i in range(300):
        q = Rs[i].as_quat(scalar_first=True)
        np.testing.assert_allclose(R_from_quat(q), Rs[i].as_matrix(), atol=1e-14)
        q2 = quat_from_R(Rs[i].as_matrix())
        assert q2[0] >= 0
        np.testing.assert_allclose(q2, q * np.sign(q[0]), atol=1e-14)
    for i in range(0, 300, 2):
        qa, qb = Rs[i].as_quat(scalar_first=True), Rs[i + 1].as_quat(scalar_first=True)
        np.testing.assert_allclose(R_from_quat(quat_product(qa, qb)), (Rs[i] * Rs[i + 1]).as_matrix(), atol=1e-14)


def test_R_to_quat_near_180_degrees():
    for axis in np.eye(3):
        Rm = Rotation.from_rotvec(np.pi * axis).as_matrix()
        np.testing.assert_allclose(R_from_quat(quat_from_R(Rm)), Rm, atol=1e-14)


def test_quaternion_kinematics_body_rate():
    """dq/dt = 1/2 q (x) (0, w_B) gives dR/dt = R [w_B]x (w in the rotated frame)."""
    for i in range(50):
        q = Rotation.random(random_state=i).as_quat(scalar_first=True)
        w = rng.normal(size=3)
        dq = np.empty(4)
        rotations.quat_derivative(q, w, dq)
        h = 1e-7
        dR = (R_from_quat(q + h * dq) - R_from_quat(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(dR, R_from_quat(q) @ skew_matrix(w), atol=1e-7)


def test_eq13_cardan_rates_against_finite_differences():
    """(alpha', beta', gamma') from w_GB_B equal the derivative of the angles of R exp(t [w]x)."""
    for i in range(100):
        a, b = rng.uniform(-3, 3, 2)
        g = rng.uniform(-1.4, 1.4)
        w = rng.normal(size=3)
        R0 = R_from_cardan([a, b, g])
        h = 1e-6
        Rp = R0 @ Rotation.from_rotvec(h * w).as_matrix()
        Rm = R0 @ Rotation.from_rotvec(-h * w).as_matrix()
        fd = (cardan_from_R(Rp) - cardan_from_R(Rm)) / (2 * h)
        out = np.empty(3)
        rotations.cardan_yzx_rates(np.array([a, b, g]), w, out)
        np.testing.assert_allclose(out, fd, atol=1e-6)
        U = np.empty((3, 3))
        rotations.cardan_yzx_rate_matrix(np.array([a, b, g]), U)
        np.testing.assert_allclose(U @ w, [out[1], out[2], out[0]], atol=1e-12)


def test_skew_is_cross_product():
    for _ in range(20):
        a, b = rng.normal(size=(2, 3))
        np.testing.assert_allclose(skew_matrix(a) @ b, np.cross(a, b), atol=1e-14)


@settings(max_examples=200, deadline=None)
@given(F=vec, M=vec, w=vec, v=vec, pa=vec, pb=vec)
def test_wrench_and_twist_transfer_round_trip_and_power(F, M, w, v, pa, pb):
    M_b = moment_transferred(F, M, pa - pb)
    np.testing.assert_allclose(moment_transferred(F, M_b, pb - pa), M, atol=1e-10)
    v_b = velocity_transferred(v, w, pa - pb)
    np.testing.assert_allclose(velocity_transferred(v_b, w, pb - pa), v, atol=1e-10)
    # power invariance: F.v_a + M_a.w = F.v_b + M_b.w
    assert abs((F @ v + M @ w) - (F @ v_b + M_b @ w)) <= 1e-9 * (1 + np.abs(F).sum() * 100 + np.abs(M).sum() * 10)
    # a point force at a: its moment about b is (p_a - p_b) x F
    np.testing.assert_allclose(moment_transferred(F, np.zeros(3), pa - pb), np.cross(pa - pb, F), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(a=angle, b=angle, g=st.floats(-1.5, 1.5))
def test_rotate_wrench_preserves_power(a, b, g):
    R = R_from_cardan([a, b, g])
    F, M, v, w = rng.normal(size=(4, 3))
    from sdhs.math.wrench import rotate_wrench

    F2, M2 = np.empty(3), np.empty(3)
    rotate_wrench(R, F, M, F2, M2)
    assert abs(F2 @ (R @ v) + M2 @ (R @ w) - (F @ v + M @ w)) < 1e-12
