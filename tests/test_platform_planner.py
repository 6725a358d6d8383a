"""Approach trajectory planner: end conditions, continuity, limits, unreachable requests."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sdhs.math.rotations import R_from_cardan
from sdhs.platform import PlanError, jacobian, limit_leg_commands, paper_platform, plan_approach
from sdhs.platform import reference as ref
from sdhs.platform.planner import left_jacobian_so3

PLATFORM = paper_platform()
DT = PLATFORM.dt
HOME = PLATFORM.home_p_GP_G
# the paper's first touch: 0.028 m lateral offsets, 0.01 rad about x_G, -0.01 rad about y_G,
# 0.1 m/s along x_G; here 0.15 m beyond home
P_TOUCH = HOME + np.array([0.15, 0.028, 0.028])
R_TOUCH = R_from_cardan([0.01, -0.01, 0.0])
TWIST = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def plan():
    return plan_approach(PLATFORM, P_TOUCH, R_TOUCH, TWIST, t_touch=3.0, cruise_time=0.5)


@pytest.fixture(scope="module")
def spinning_plan():
    tw = np.array([0.1, 0.005, -0.004, 0.002, -0.003, 0.004])
    return plan_approach(PLATFORM, P_TOUCH, R_TOUCH, tw, t_touch=2.5, cruise_time=0.4), tw


def test_starts_at_rest_at_home_and_ends_at_the_touch(plan, spinning_plan):
    for pl, tw in ((plan, TWIST), spinning_plan):
        assert pl.n_steps == round(pl.t_touch / DT) and pl.t[-1] == pytest.approx(pl.t_touch)
        np.testing.assert_allclose(pl.p_GP_G[0], HOME, atol=1e-15)
        np.testing.assert_allclose(pl.R_GP[0], np.eye(3), atol=1e-15)
        np.testing.assert_allclose(pl.twist[0], 0.0, atol=1e-15)
        np.testing.assert_allclose(pl.p_GP_G[-1], P_TOUCH, atol=1e-12)
        np.testing.assert_allclose(pl.R_GP[-1], R_TOUCH, atol=1e-12)
        np.testing.assert_allclose(pl.twist[-1], tw, atol=1e-12)
        np.testing.assert_allclose(pl.legs[0], PLATFORM.home_legs, atol=1e-14)
        # the last samples before the touch carry the touch twist (constant-twist segment)
        n_cruise = int(pl.cruise_time / DT)
        np.testing.assert_allclose(pl.twist[-n_cruise:], np.tile(tw, (n_cruise, 1)), atol=1e-12)
        np.testing.assert_allclose(pl.q[:, :3], pl.p_GP_G)
        for k in (0, pl.n_steps // 2, pl.n_steps):
            np.testing.assert_allclose(R_from_cardan(pl.phi[k]), pl.R_GP[k], atol=1e-14)


def _vee_log(R):
    return Rotation.from_matrix(R).as_rotvec()


def test_twist_is_the_derivative_of_the_pose(spinning_plan):
    pl, _tw = spinning_plan
    v_fd = (pl.p_GP_G[2:] - pl.p_GP_G[:-2]) / (2 * DT)
    np.testing.assert_allclose(pl.twist[1:-1, :3], v_fd, atol=1e-7)
    w_fd = np.array([_vee_log(pl.R_GP[k + 1] @ pl.R_GP[k - 1].T) for k in range(1, pl.n_steps)]) / (2 * DT)
    np.testing.assert_allclose(pl.twist[1:-1, 3:], w_fd, atol=1e-7)
    # leg rates are J @ twist and the derivative of the leg commands
    for k in (1, pl.n_steps // 3, pl.n_steps - 1):
        np.testing.assert_allclose(pl.leg_rates[k], jacobian(PLATFORM.geometry, pl.p_GP_G[k], pl.R_GP[k]) @ pl.twist[k], atol=1e-13)
    np.testing.assert_allclose(pl.leg_rates[1:-1], (pl.legs[2:] - pl.legs[:-2]) / (2 * DT), atol=1e-7)


def test_velocity_and_acceleration_are_continuous(plan, spinning_plan):
    for pl in (plan, spinning_plan[0]):
        acc = np.diff(pl.twist, axis=0) / DT  # (n, 6), acceleration between samples
        # a velocity jump of dv would show as an acceleration spike dv / dt; an acceleration
        # jump as a step in acc: both bounded here by the smooth (quintic) jerk
        assert np.abs(acc).max() < 0.2
        assert np.abs(np.diff(acc, axis=0)).max() < 1e-3
        # zero acceleration at the start (from rest) and at the touch (free drift)
        assert np.abs(acc[0]).max() < 1e-3 and np.abs(acc[-1]).max() < 1e-9
        k1 = int(round(pl.ramp_time / DT))
        assert np.abs(acc[k1 - 2 : k1 + 2]).max() < 1e-3  # where ramp and cruise meet
        leg_acc = np.diff(pl.legs, n=2, axis=0) / DT**2
        assert np.abs(np.diff(leg_acc, axis=0)).max() < 1e-2


def test_limits_are_respected_and_the_limiter_passes_the_plan(plan, spinning_plan):
    lim = PLATFORM.limits
    for pl in (plan, spinning_plan[0]):
        assert pl.peak_leg_speed <= lim.speed_max and pl.peak_leg_accel <= lim.accel_max
        assert pl.legs.min() >= lim.length_min and pl.legs.max() <= lim.length_max
        assert pl.min_inverse_condition >= lim.inverse_condition_min
        out, _rep, flags = limit_leg_commands(PLATFORM.lim, pl.legs[1:], pl.legs[0])
        assert flags == 0
        np.testing.assert_allclose(out, pl.legs[1:], atol=1e-12)
        # legs equal the reference IK of the sampled poses
        for k in (0, pl.n_steps // 2, pl.n_steps):
            np.testing.assert_allclose(pl.legs[k], ref.ik(PLATFORM.geometry.base_G, PLATFORM.geometry.plate_P, pl.p_GP_G[k], pl.R_GP[k])[0], atol=1e-14)


def test_left_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    for scale in (0.0, 1e-8, 0.05, 1.0):
        phi = rng.normal(size=3) * scale
        dphi = rng.normal(size=3)
        h = 1e-6
        Rp = Rotation.from_rotvec(phi + h * dphi).as_matrix()
        Rm = Rotation.from_rotvec(phi - h * dphi).as_matrix()
        w_fd = _vee_log(Rp @ Rm.T) / (2 * h)
        np.testing.assert_allclose(left_jacobian_so3(phi) @ dphi, w_fd, atol=1e-8)


def test_unreachable_requests_are_reported():
    with pytest.raises(PlanError, match=r"^planner.p_touch_G: the touch pose is outside the workspace.*length_max") as exc:
        plan_approach(PLATFORM, HOME + [0.6, 0, 0], np.eye(3), TWIST, 3.0)
    assert exc.value.reason == "workspace"
    with pytest.raises(PlanError, match=r"^planner.twist_touch: the touch twist needs leg \d speed") as exc:
        plan_approach(PLATFORM, P_TOUCH, R_TOUCH, [0.8, 0, 0, 0, 0, 0], 3.0)
    assert exc.value.reason == "speed" and exc.value.leg is not None
    # reachable at the touch, but the ramp must go faster than the legs can
    with pytest.raises(PlanError, match=r"^planner.t_touch: leg \d speed .* > speed_max") as exc:
        plan_approach(PLATFORM, HOME + [0.25, 0, 0], np.eye(3), [0.1, 0, 0, 0, 0, 0], 0.3, cruise_time=0.1)
    assert exc.value.reason == "speed" and 0.0 < exc.value.t < 0.2
    with pytest.raises(PlanError, match=r"^planner.t_touch: leg \d acceleration .* > accel_max") as exc:
        plan_approach(PLATFORM, HOME + [0.01, 0, 0], np.eye(3), [0.2, 0, 0, 0, 0, 0], 0.05, cruise_time=0.01)
    assert exc.value.reason == "acceleration"
    with pytest.raises(PlanError, match=r"^planner.t_touch: must be a whole number of loop steps"):
        plan_approach(PLATFORM, P_TOUCH, R_TOUCH, TWIST, 3.0004)
    with pytest.raises(PlanError, match=r"^planner.cruise_time"):
        plan_approach(PLATFORM, P_TOUCH, R_TOUCH, TWIST, 1.0, cruise_time=1.0)
    with pytest.raises(PlanError, match=r"^planner.twist_touch: must be a finite 6-vector"):
        plan_approach(PLATFORM, P_TOUCH, R_TOUCH, [0.1, 0, 0], 3.0)
    with pytest.raises(ValueError, match=r"^planner.R_touch_GP"):
        plan_approach(PLATFORM, P_TOUCH, 2 * np.eye(3), TWIST, 3.0)
    # a path through a workspace violation: touch pose fine, but the ramp overshoots backwards
    # far out of the stroke (a long cruise at speed from a touch close to home)
    with pytest.raises(PlanError) as exc:
        plan_approach(PLATFORM, HOME + [0.05, 0, 0], np.eye(3), [0.45, 0, 0, 0, 0, 0], 4.0, cruise_time=3.0)
    assert exc.value.reason == "workspace" and "leaves the workspace" in str(exc.value)


def test_touch_too_close_to_an_end_stop_to_brake_is_reported():
    # leg 0 at 2.273 m of 2.28 m moving out at 0.38 m/s needs 7.2 mm to stop: the limiter
    # would have to brake before the touch, so the plan is refused
    with pytest.raises(PlanError, match=r"^planner.t_touch: the limiter would alter leg \d .*braking ahead of an end stop") as exc:
        plan_approach(PLATFORM, [2.274, 0.0, 0.0], np.eye(3), [0.4, 0, 0, 0, 0, 0], 2.6, cruise_time=0.2)
    assert exc.value.reason == "limiter"
    # slower, it fits
    pl = plan_approach(PLATFORM, [2.274, 0.0, 0.0], np.eye(3), [0.2, 0, 0, 0, 0, 0], 4.0, cruise_time=0.2)
    assert pl.legs[-1].max() < PLATFORM.limits.length_max
