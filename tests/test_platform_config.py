"""The scenario's platform section: defaults, validation, build()."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from sdhs.config.platform import PlatformSpec
from sdhs.platform import Platform, inverse_kinematics, paper_platform


def test_defaults_build_the_paper_platform():
    built = PlatformSpec().build()
    paper = paper_platform()
    assert isinstance(built, Platform)
    for name in ("geo", "lim", "servo_p", "fko", "home_legs", "home_p_GP_G", "home_R_GP"):
        np.testing.assert_array_equal(getattr(built, name), getattr(paper, name), err_msg=name)
    with pytest.raises(dataclasses.FrozenInstanceError):
        built.dt = 2e-3
    assert built.lim.flags.writeable is False and built.servo_p.flags.writeable is False


def test_yaml_section_and_loop_step():
    text = """
layout: {type: symmetric, base_radius: 1.1, plate_radius: 0.65}
home_height: 1.85
limits: {speed_max: 0.4, base_joint_angle_max_deg: 35}
servo: {bandwidth_hz: 12, delay_ms: 3}
"""
    spec = PlatformSpec.model_validate(yaml.safe_load(text))
    plat = spec.build(dt_ns=500_000)
    assert plat.dt == 5e-4 and plat.servo.dt == 5e-4
    assert plat.limits.speed_max == 0.4 and plat.servo.bandwidth_hz == 12
    assert plat.servo.delay_s == pytest.approx(3e-3)
    np.testing.assert_allclose(np.hypot(*plat.geometry.base_G[:, 1:].T), 1.1)
    # round trip through a dump
    again = PlatformSpec.model_validate(yaml.safe_load(yaml.safe_dump(spec.model_dump())))
    np.testing.assert_array_equal(again.build().geo, spec.build().geo)


def test_explicit_layout():
    paper = paper_platform()
    spec = PlatformSpec(layout={"type": "explicit", "base_G": paper.geometry.base_G.tolist(), "plate_P": paper.geometry.plate_P.tolist()})
    plat = spec.build()
    p, R = paper.home_p_GP_G + [0.1, 0.02, -0.03], np.eye(3)
    np.testing.assert_allclose(inverse_kinematics(plat.geometry, p, R), inverse_kinematics(paper.geometry, p, R), atol=1e-15)
    np.testing.assert_allclose(plat.geometry.base_axis_G, paper.geometry.base_axis_G, atol=1e-15)


@pytest.mark.parametrize(
    "data, message",
    [
        ({"bogus": 1}, "Extra inputs are not permitted"),
        ({"limits": {"bogus": 1}}, "Extra inputs are not permitted"),
        ({"limits": {"length_min": 2.5}}, "platform.limits.length_max: must be > length_min (got 2.28 <= 2.5)"),
        ({"home_height": 3.0}, "platform.home_height: the home pose is outside the workspace: leg"),
        ({"servo": {"bandwidth_hz": 400}}, "platform.servo.bandwidth_hz: must be < a quarter of the loop rate"),
        ({"servo": {"damping_ratio": 0}}, "greater than 0"),
        ({"layout": {"type": "explicit", "base_G": [[0, 0, 0]] * 6, "plate_P": [[0, 1, 0]] * 6}}, "platform.layout.base_G: all six points coincide"),
        ({"layout": {"type": "explicit", "base_G": [[0, 0, 0]] * 5, "plate_P": [[0, 1, 0]] * 6}}, "at least 6 items"),
        ({"layout": {"type": "hexagon"}}, "does not match any of the expected tags"),
        ({"forward_kinematics": {"max_iterations": 0}}, "greater than or equal to 1"),
    ],
)
def test_bad_sections_are_rejected_with_the_field_path(data, message):
    with pytest.raises(ValidationError) as exc:
        PlatformSpec.model_validate(data)
    assert message in str(exc.value)


def test_bad_loop_step():
    with pytest.raises(ValueError, match=r"^dt_ns"):
        PlatformSpec().build(dt_ns=0)
