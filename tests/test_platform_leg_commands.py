"""q -> legs: the DCU's platform location through IK and the limiter."""

from __future__ import annotations

import numpy as np

from sdhs.math.rotations import R_from_cardan
from sdhs.platform import leg_commands_from_location, paper_platform, plan_approach
from sdhs.platform import leg_commands
from sdhs.platform import limits
from sdhs.platform import reference as ref

PLATFORM = paper_platform()
GEOM = PLATFORM.geometry
LIM = PLATFORM.limits


def test_location_to_leg_commands_matches_reference():
    rng = np.random.default_rng(0)
    state = PLATFORM.new_limiter_state()
    ws = np.empty(16)
    legs, rep = np.empty(6), np.empty(limits.NREP)
    q_seq = []
    cmd_ref = []
    q = np.concatenate([PLATFORM.home_p_GP_G, np.zeros(3)])
    for _k in range(400):
        q = q + np.concatenate([rng.normal(scale=2e-4, size=3), rng.normal(scale=3e-4, size=3)])
        q_seq.append(q.copy())
        cmd_ref.append(ref.ik(GEOM.base_G, GEOM.plate_P, q[:3], R_from_cardan(q[3:]))[0])
    q_seq.append(q + np.array([0.2, 0, 0, 0, 0, 0]))  # a jump: must be limited
    cmd_ref.append(ref.ik(GEOM.base_G, GEOM.plate_P, q_seq[-1][:3], R_from_cardan(q_seq[-1][3:]))[0])
    out = []
    flags_all = 0
    for qk in q_seq:
        flags_all |= leg_commands.location_to_leg_commands(PLATFORM.geo, PLATFORM.lim, qk, state, ws, legs, rep)
        out.append(legs.copy())
    expect = ref.limiter(np.array(cmd_ref), PLATFORM.home_legs, LIM.length_min, LIM.length_max, LIM.speed_max, LIM.accel_max, PLATFORM.dt)
    # the walk is rough (clipped most steps): the bisection of the reference's braking speed
    # and the kernel's closed form then differ by round-off that accumulates to ~1e-11 m
    np.testing.assert_allclose(np.array(out), expect, rtol=0, atol=1e-10)
    assert flags_all & limits.LIM_ACCEL
    assert int(rep[limits.REP_FLAGS]) & limits.LIM_OFFSET and abs(rep[limits.REP_OFFSET]) > 0.1


def test_planned_locations_pass_unchanged():
    plan = plan_approach(PLATFORM, PLATFORM.home_p_GP_G + [0.12, 0.028, 0.028], R_from_cardan([0.01, -0.01, 0]), [0.1, 0, 0, 0, 0, 0], 2.0)
    state = PLATFORM.new_limiter_state()
    for k in range(1, plan.n_steps + 1):
        legs, rep, flags = leg_commands_from_location(PLATFORM, plan.q[k], state)
        assert flags == 0
        np.testing.assert_allclose(legs, plan.legs[k], rtol=0, atol=1e-12)


def test_pose_and_location_paths_agree():
    state_a = PLATFORM.new_limiter_state()
    state_b = PLATFORM.new_limiter_state()
    q = np.array([1.801, 0.001, -0.0005, 0.0004, -0.0003, 0.0002])
    la, lb, rep = np.empty(6), np.empty(6), np.empty(limits.NREP)
    fa = leg_commands.location_to_leg_commands(PLATFORM.geo, PLATFORM.lim, q, state_a, np.empty(16), la, rep)
    fb = leg_commands.pose_to_leg_commands(PLATFORM.geo, PLATFORM.lim, q[:3].copy(), R_from_cardan(q[3:]), state_b, np.empty(16), lb, rep)
    assert fa == fb
    np.testing.assert_array_equal(la, lb)
