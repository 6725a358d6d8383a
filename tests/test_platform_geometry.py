"""Stewart geometry: validation, the symmetric layout, and the paper-sized default platform."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sdhs.platform import StewartGeometry, check_pose, inverse_kinematics, paper_platform, symmetric_geometry
from sdhs.platform import geometry
from sdhs.platform.model import (
    PAPER_SERVO_SPEED_MAX,
    PAPER_SPEED_MAX,
    PAPER_WORKSPACE_HALF_RANGE_DEG,
    PAPER_WORKSPACE_HALF_RANGE_M,
)

PLATFORM = paper_platform()
GEOM = PLATFORM.geometry


def test_geometry_validation():
    base, plate = GEOM.base_G, GEOM.plate_P
    with pytest.raises(ValueError, match=r"^geometry.base_G: must have shape \(6, 3\)"):
        StewartGeometry(base[:5], plate)
    with pytest.raises(ValueError, match=r"^geometry.plate_P: must be finite"):
        StewartGeometry(base, np.where(np.eye(6, 3) > 0, np.nan, plate))
    dup = base.copy()
    dup[4] = dup[1]
    with pytest.raises(ValueError, match=r"^geometry.base_G: points 1 and 4 coincide"):
        StewartGeometry(dup, plate)
    line = np.column_stack([np.linspace(0, 1, 6), np.zeros(6), np.zeros(6)])
    with pytest.raises(ValueError, match=r"^geometry.plate_P: the six points are collinear"):
        StewartGeometry(base, line)
    axes = np.tile([1.0, 0, 0], (6, 1))
    axes[3] = 0.0
    with pytest.raises(ValueError, match=r"^geometry.base_axis_G: axis 3 has zero length"):
        StewartGeometry(base, plate, base_axis_G=axes)
    with pytest.raises(ValueError, match=r"^geometry.base_G: must be a \(6, 3\) array of numbers"):
        StewartGeometry([["a"] * 3] * 6, plate)


def test_geometry_is_frozen_and_its_arrays_read_only():
    g = StewartGeometry(GEOM.base_G, GEOM.plate_P, base_axis_G=2 * np.tile([0, 0, 1.0], (6, 1)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.base_G = np.zeros((6, 3))
    for arr in (g.base_G, g.plate_P, g.base_axis_G, g.plate_axis_P, g.geo):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    np.testing.assert_allclose(g.base_axis_G, np.tile([0, 0, 1.0], (6, 1)))  # normalised
    np.testing.assert_allclose(g.plate_axis_P, np.tile([1.0, 0, 0], (6, 1)))  # default +x
    # flat layout of the kernels' array
    np.testing.assert_array_equal(g.geo[geometry.GEO_BASE : geometry.GEO_BASE + 18].reshape(6, 3), g.base_G)
    np.testing.assert_array_equal(g.geo[geometry.GEO_PLATE : geometry.GEO_PLATE + 18].reshape(6, 3), g.plate_P)
    assert g.geo[geometry.GEO_CHAR_LENGTH] == g.char_length


def test_symmetric_layout():
    g = symmetric_geometry(1.2, 0.7, 24.0, 16.0, home_height=1.5, plate_joint_depth=0.08, base_joint_height=0.05)
    np.testing.assert_allclose(np.hypot(g.base_G[:, 1], g.base_G[:, 2]), 1.2)
    np.testing.assert_allclose(np.hypot(g.plate_P[:, 1], g.plate_P[:, 2]), 0.7)
    np.testing.assert_allclose(g.base_G[:, 0], 0.05)
    np.testing.assert_allclose(g.plate_P[:, 0], -0.08)
    ang_b = np.degrees(np.arctan2(g.base_G[:, 2], g.base_G[:, 1])) % 360
    ang_p = np.degrees(np.arctan2(g.plate_P[:, 2], g.plate_P[:, 1])) % 360
    np.testing.assert_allclose(ang_b, [348, 12, 108, 132, 228, 252], atol=1e-12)
    np.testing.assert_allclose(ang_p, [308, 52, 68, 172, 188, 292], atol=1e-12)
    home = np.array([1.5, 0, 0])
    L = inverse_kinematics(g, home, np.eye(3))
    np.testing.assert_allclose(L, L[0], rtol=0, atol=1e-14)  # all legs alike at home
    # three-fold symmetry: turning the pose by 120 deg about x_G permutes the legs by two
    rng = np.random.default_rng(0)
    R120 = Rotation.from_rotvec([2 * math.pi / 3, 0, 0]).as_matrix()
    for _ in range(5):
        p = home + rng.uniform(-0.1, 0.1, 3)
        R = Rotation.from_rotvec(rng.uniform(-0.1, 0.1, 3)).as_matrix()
        np.testing.assert_allclose(
            inverse_kinematics(g, R120 @ p, R120 @ R @ R120.T), np.roll(inverse_kinematics(g, p, R), 2), atol=1e-13
        )
    # joint axes are the home leg directions: all joint angles zero at home
    np.testing.assert_allclose(g.base_axis_G, (home + g.plate_P - g.base_G) / L[:, None], atol=1e-15)
    with pytest.raises(ValueError, match=r"^geometry.base_pair_angle_deg"):
        symmetric_geometry(1.0, 0.6, 0.0, 20.0, 1.5)
    with pytest.raises(ValueError, match=r"^geometry.home_height"):
        symmetric_geometry(1.0, 0.6, 20.0, 20.0, 0.05, plate_joint_depth=0.1)
    with pytest.raises(ValueError, match=r"^geometry.base_radius"):
        symmetric_geometry(-1.0, 0.6, 20.0, 20.0, 1.5)


def _workspace_corners():
    half = np.array(PAPER_WORKSPACE_HALF_RANGE_M)
    rot = math.radians(PAPER_WORKSPACE_HALF_RANGE_DEG)
    for s in itertools.product((-1.0, 0.0, 1.0), repeat=6):
        s = np.array(s)
        yield PLATFORM.home_p_GP_G + s[:3] * half, Rotation.from_rotvec(s[3:] * rot).as_matrix()


def test_paper_platform_covers_the_sized_workspace():
    # the docking's motion with margin: x home +- 0.3 m, y, z +- 0.1 m, rotations +- 5 deg,
    # all 3^6 combinations of the extremes, inside every limit
    lengths = []
    for p, R in _workspace_corners():
        chk = check_pose(GEOM, PLATFORM.limits, p, R)
        assert chk.ok, (p, chk.reasons)
        lengths.append(chk.lengths)
    lengths = np.array(lengths)
    assert PAPER_WORKSPACE_HALF_RANGE_M[0] * 2 >= 0.5 and PAPER_WORKSPACE_HALF_RANGE_M[1] >= 0.1
    # the stroke is used well: the box needs most of it, with margins of a few cm at each end
    lim = PLATFORM.limits
    assert 0.01 < lengths.min() - lim.length_min < 0.06
    assert 0.01 < lim.length_max - lengths.max() < 0.06
    # the legs are fast enough for the docking's 0.1 m/s approach with margin
    assert PAPER_SPEED_MAX >= 0.3 and PAPER_SERVO_SPEED_MAX > PAPER_SPEED_MAX
    # an actuator that fits: retracted length >= stroke + 0.3 m of cylinder ends and joints
    stroke = PLATFORM.servo.end_stop_max - PLATFORM.servo.end_stop_min
    assert PLATFORM.servo.end_stop_min >= stroke + 0.3
