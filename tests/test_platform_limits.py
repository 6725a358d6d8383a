"""Workspace check and the leg command limiter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from sdhs.platform import PlatformLimits, check_pose, limit_leg_commands, paper_platform
from sdhs.platform import limits as LM
from sdhs.platform import reference as ref

PLATFORM = paper_platform()
GEOM = PLATFORM.geometry
LIMITS = PLATFORM.limits
LIM = PLATFORM.lim
DT = PLATFORM.dt
# the command stroke is the soft one, stroke_margin inside [length_min, length_max]
LO, HI, VMAX, AMAX = LIMITS.soft_length_min, LIMITS.soft_length_max, LIMITS.speed_max, LIMITS.accel_max


# ---- pose check ----------------------------------------------------------------------------


def test_pose_check_values_match_reference():
    rng = np.random.default_rng(0)
    for _ in range(30):
        p = PLATFORM.home_p_GP_G + rng.uniform(-0.4, 0.4, 3)
        R = Rotation.from_rotvec(rng.uniform(-0.3, 0.3, 3)).as_matrix()
        chk = check_pose(GEOM, LIMITS, p, R)
        L, ab, ap, ic = ref.pose_check_values(GEOM.base_G, GEOM.plate_P, GEOM.base_axis_G, GEOM.plate_axis_P, GEOM.char_length, p, R)
        np.testing.assert_allclose(chk.lengths, L, rtol=0, atol=1e-14)
        np.testing.assert_allclose(chk.base_joint_angles, ab, rtol=0, atol=1e-7)
        np.testing.assert_allclose(chk.plate_joint_angles, ap, rtol=0, atol=1e-7)
        assert abs(chk.inverse_condition - ic) < 1e-10
        expect = (
            (LM.POSE_LENGTH_MIN if L.min() < LO else 0)
            | (LM.POSE_LENGTH_MAX if L.max() > HI else 0)
            | (LM.POSE_BASE_JOINT if ab.max() > LIMITS.base_joint_angle_max else 0)
            | (LM.POSE_PLATE_JOINT if ap.max() > LIMITS.plate_joint_angle_max else 0)
            | (LM.POSE_SINGULAR if ic < LIMITS.inverse_condition_min else 0)
        )
        assert chk.flags == expect
        assert chk.ok == (expect == 0) and len(chk.reasons) == bin(expect).count("1")


def test_pose_check_home_and_violations():
    home = check_pose(GEOM, LIMITS, PLATFORM.home_p_GP_G, np.eye(3))
    assert home.ok and home.reasons == ()
    np.testing.assert_allclose(home.base_joint_angles, 0.0, atol=1e-7)  # axes = home leg directions
    high = check_pose(GEOM, LIMITS, PLATFORM.home_p_GP_G + [0.6, 0, 0], np.eye(3))
    assert high.flags & LM.POSE_LENGTH_MAX and "length_max" in high.reasons[0]
    low = check_pose(GEOM, LIMITS, PLATFORM.home_p_GP_G - [0.6, 0, 0], np.eye(3))
    assert low.flags & LM.POSE_LENGTH_MIN
    tilted = PlatformLimits(1.0, 3.0, 1.0, 1.0, math.radians(5.0), math.radians(5.0))
    chk = check_pose(GEOM, tilted, PLATFORM.home_p_GP_G + [0, 0.3, 0], np.eye(3))
    assert chk.flags & LM.POSE_BASE_JOINT and chk.flags & LM.POSE_PLATE_JOINT
    strict = PlatformLimits(1.0, 3.0, 1.0, 1.0, 1.0, 1.0, inverse_condition_min=0.9)
    assert check_pose(GEOM, strict, PLATFORM.home_p_GP_G, np.eye(3)).flags == LM.POSE_SINGULAR


def test_limits_validation_messages():
    with pytest.raises(ValueError, match=r"^limits.length_max: must be > length_min"):
        PlatformLimits(2.0, 1.0, 1.0, 1.0, 0.5, 0.5)
    with pytest.raises(ValueError, match=r"^limits.speed_max"):
        PlatformLimits(1.0, 2.0, 0.0, 1.0, 0.5, 0.5)
    with pytest.raises(ValueError, match=r"^limits.inverse_condition_min"):
        PlatformLimits(1.0, 2.0, 1.0, 1.0, 0.5, 0.5, 1.5)


# ---- braking envelope ----------------------------------------------------------------------


def _covered(v, a, dt):
    """Distance covered moving v for one step then braking, simulated step by step."""
    total, s = v * dt, v
    while s > 0.0:
        s = max(s - a * dt, 0.0)
        total += s * dt
    return total


@pytest.mark.parametrize("distance", [0.0, 1e-9, 5e-6, 1e-5, 3.3e-5, 1e-3, 0.0123, 0.5, 1.7])
def test_braking_speed_is_the_largest_stoppable_speed(distance):
    v = LM.braking_speed(distance, AMAX, DT)
    assert abs(v - ref.braking_speed(distance, AMAX, DT)) <= 1e-9 * max(v, 1e-12)
    assert _covered(v, AMAX, DT) <= distance * (1 + 1e-13)
    if distance > 0:
        assert _covered(v * (1 + 1e-7), AMAX, DT) > distance


# ---- limiter -------------------------------------------------------------------------------


def _assert_within_limits(out, initial, lo=LO, hi=HI, vmax=VMAX, amax=AMAX, dt=DT):
    y = np.vstack([initial[None, :], out])
    v = np.diff(y, axis=0) / dt
    a = np.diff(np.vstack([np.zeros((1, 6)), v]), axis=0) / dt  # at rest before the first step
    assert out.min() >= lo and out.max() <= hi
    # round-off only: the output differences carry ~1e-16 m position rounding
    assert np.abs(v).max() <= vmax * (1 + 1e-10)
    assert np.abs(a).max() <= amax * (1 + 1e-7)


commands = st.lists(
    st.tuples(
        st.sampled_from(["hold", "jump", "ramp", "noise", "far"]),
        st.integers(min_value=1, max_value=400),
        st.floats(min_value=-1.5, max_value=1.5),
    ),
    min_size=1,
    max_size=8,
)


def _stream(segments, start, rng):
    rows = []
    c = start.copy()
    for kind, n, x in segments:
        for _ in range(n):
            if kind == "jump":
                c = start + x * 0.6
            elif kind == "ramp":
                c = c + x * 1e-3
            elif kind == "noise":
                c = c + x * 1e-2 * rng.normal(size=6)
            elif kind == "far":
                c = start + 5.0 * x
            rows.append(c.copy())
    return np.array(rows)


limit_sets = st.tuples(
    st.floats(0.05, 2.0),  # speed_max m/s
    st.floats(0.5, 100.0),  # accel_max m/s^2
    st.sampled_from([5e-4, 1e-3, 2e-3]),  # dt s
    st.floats(0.05, 1.5),  # stroke m
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(segments=commands, seed=st.integers(0, 2**31 - 1), start_frac=st.floats(0.0, 1.0), limits=st.none() | limit_sets)
def test_limiter_never_lets_a_violation_through(segments, seed, start_frac, limits):
    rng = np.random.default_rng(seed)
    if limits is None:
        lim, lo, hi, vmax, amax, dt = LIM, LO, HI, VMAX, AMAX, DT
    else:
        vmax, amax, dt, stroke = limits
        margin = 0.01 * stroke * (seed % 3)  # 0, 1 or 2 % of the stroke as the soft margin
        lim = PlatformLimits(1.0, 1.0 + stroke, vmax, amax, 0.5, 0.5, stroke_margin=margin).as_array(dt)
        lo, hi = 1.0 + margin, 1.0 + stroke - margin
    start = np.full(6, lo + start_frac * (hi - lo))
    cmds = _stream(segments, start, rng)
    if seed % 7 == 0:
        cmds[rng.integers(0, cmds.shape[0], 3), rng.integers(0, 6, 3)] = np.nan
    out, rep, _flags = limit_leg_commands(lim, cmds, start)
    _assert_within_limits(out, start, lo, hi, vmax, amax, dt)
    flags = rep[:, LM.REP_FLAGS :].astype(int)
    assert not np.any(flags & LM.LIM_UNSAFE)
    finite = np.isfinite(cmds)
    assert np.array_equal(~finite, (flags & LM.LIM_INVALID) != 0)
    ok = finite.all(axis=1)
    np.testing.assert_allclose(rep[ok, LM.REP_OFFSET : LM.REP_OFFSET + 6], cmds[ok] - out[ok], rtol=0, atol=1e-15)
    # a clip is always reported: where the output misses the command by > OFFSET_TOL
    missed = np.abs(cmds[ok] - out[ok]) > LM.OFFSET_TOL
    assert np.array_equal(missed, (flags[ok] & LM.LIM_OFFSET) != 0)
    outside = (cmds[ok] < lo) | (cmds[ok] > hi)
    assert np.array_equal(outside, (flags[ok] & LM.LIM_STROKE) != 0)


def test_limiter_matches_plain_reference():
    rng = np.random.default_rng(3)
    start = np.full(6, 1.8)
    cmds = _stream([("jump", 150, 0.7), ("noise", 100, 1.0), ("far", 200, -0.3), ("ramp", 150, 0.4), ("hold", 50, 0)], start, rng)
    out, _rep, _flags = limit_leg_commands(LIM, cmds, start)
    np.testing.assert_allclose(out, ref.limiter(cmds, start, LO, HI, VMAX, AMAX, DT), rtol=0, atol=1e-12)


def test_feasible_commands_pass_unchanged():
    t = np.arange(1, 4001) * DT
    start = np.full(6, 1.825)
    # amplitude 0.2 m at 0.25 Hz: speed 0.31 m/s, acceleration 0.49 m/s^2, inside every limit
    phase = np.arange(6) * 0.7
    cmds = start + 0.2 * (1 - np.cos(2 * np.pi * 0.25 * t[:, None] + 0 * phase))
    cmds[:, 3:] = start[3:] - 0.1 * np.sin(np.pi * 0.5 * t[:, None]) ** 2
    out, rep, flags = limit_leg_commands(LIM, cmds, start)
    assert flags == 0
    np.testing.assert_allclose(out, cmds, rtol=0, atol=1e-12)


def test_jump_is_followed_time_optimally_without_overshoot():
    start = np.full(6, 1.6)
    target = 2.0
    cmds = np.full((2000, 6), target)
    out, rep, flags = limit_leg_commands(LIM, cmds, start)
    assert flags & LM.LIM_SPEED and flags & LM.LIM_ACCEL
    assert out.max() <= target + 1e-12
    k_done = int(np.argmax(np.abs(out[:, 0] - target) < 1e-12))
    # continuous time-optimal bang-coast-bang: accelerate to 0.5 m/s, cruise, brake
    d = target - 1.6
    t_opt = d / VMAX + VMAX / AMAX
    assert abs(k_done * DT - t_opt) < 3 * DT
    assert np.all(rep[k_done + 1 :, LM.REP_FLAGS :] == 0)  # caught up: no more clipping


def test_brakes_ahead_of_the_end_stop():
    start = np.full(6, 2.0)
    # a command ramping at the speed limit far past length_max
    cmds = start + VMAX * DT * np.arange(1, 3001)[:, None]
    out, rep, flags = limit_leg_commands(LIM, cmds, start)
    _assert_within_limits(out, start)
    assert flags & LM.LIM_BRAKE and flags & LM.LIM_STROKE
    assert out[-1, 0] == HI  # stops exactly at the end of the stroke
    v = np.diff(np.concatenate([start[:1], out[:, 0]])) / DT
    k_cruise = int(np.argmax(v >= VMAX - 1e-12))
    k_brake = k_cruise + int(np.argmax(v[k_cruise:] < VMAX - 1e-9))  # first slower step
    brake_flags = rep[:, LM.REP_FLAGS].astype(int) & LM.LIM_BRAKE
    assert np.all(brake_flags[k_brake : k_brake + 50])  # the envelope sets the speed while braking
    assert np.all(np.diff(v[k_brake:]) <= 1e-9)
    # braking starts when the remaining stroke is the stopping distance v^2 / (2 a) (+ one step)
    remaining = HI - out[k_brake - 1, 0]
    assert abs(remaining - VMAX**2 / (2 * AMAX)) < VMAX * DT + 1e-9


def test_bad_states_and_commands_are_reported():
    state = np.empty(LM.NLS)
    LM.limiter_reset(state, np.full(6, 2.27))
    state[LM.LS_V : LM.LS_V + 6] = VMAX  # too fast to stop within 1 cm: unsafe
    out = np.empty(6)
    rep = np.empty(LM.NREP)
    flags = LM.limiter_step(LIM, state, np.full(6, 2.27), out, rep)
    assert flags & LM.LIM_UNSAFE
    assert out.max() <= HI
    LM.limiter_reset(state, np.full(6, HI + 0.1))  # reset outside the stroke
    flags = LM.limiter_step(LIM, state, np.full(6, 1.8), out, rep)
    assert flags & LM.LIM_UNSAFE and np.all(out == HI)
    LM.limiter_reset(state, np.full(6, 1.8))
    cmd = np.full(6, 1.8)
    cmd[2] = np.nan
    flags = LM.limiter_step(LIM, state, cmd, out, rep)
    assert flags == LM.LIM_INVALID and np.all(out == 1.8) and int(rep[LM.REP_FLAGS + 2]) == LM.LIM_INVALID


# ---- the soft stroke: the actual legs stay inside the hard one ------------------------------


def _actual(lim, cmds, start):
    from sdhs.platform.servo import servo_run

    out, _rep, _flags = limit_leg_commands(lim, cmds, start)
    st = PLATFORM.servo.new_state(start)
    act = np.empty_like(out)
    servo_run(PLATFORM.servo.servo_p, st, out, act)
    return out, act


def test_soft_stroke_margin_is_the_servo_overshoot_bound():
    sv = PLATFORM.servo
    bound = sv.overshoot_bound(min(VMAX, sv.speed_max))
    assert bound <= LIMITS.stroke_margin < bound + 1e-6  # rounded up to a micrometre
    assert LIMITS.stroke_margin == pytest.approx(0.59e-3, abs=1e-12)
    assert LO == LIMITS.length_min + LIMITS.stroke_margin and HI == LIMITS.length_max - LIMITS.stroke_margin


@pytest.mark.parametrize("seed", [0, 1])
def test_actual_legs_stay_inside_the_hard_stroke(seed):
    """Commands into and beyond both ends (ramps at the speed limit, jumps far outside, noise
    while pressed against an end, reversals): the limited commands through the servo model keep
    every actual leg inside [length_min, length_max]; without the soft margin the overshoot
    takes them past it."""
    rng = np.random.default_rng(seed)
    start = np.full(6, 1.83)
    cmds = _stream([("far", 1200, 0.5), ("noise", 300, 1.0), ("far", 2200, -0.5), ("noise", 300, 1.5), ("jump", 300, 1.2),
                    ("ramp", 800, 1.0), ("far", 300, -0.3), ("far", 400, 1.0)], start, rng)
    out, act = _actual(LIM, cmds, start)
    assert out.min() >= LO and out.max() <= HI
    assert act.max() < LIMITS.length_max and act.min() > LIMITS.length_min
    assert PLATFORM.servo.end_stop_max - act.max() > PLATFORM.servo.end_stop_max - LIMITS.length_max
    hard = PlatformLimits(LIMITS.length_min, LIMITS.length_max, VMAX, AMAX, 0.5, 0.5).as_array(DT)
    _, act0 = _actual(hard, cmds, start)
    assert act0.max() > LIMITS.length_max + 1e-4 and act0.min() < LIMITS.length_min - 1e-4


def test_stroke_margin_validation():
    with pytest.raises(ValueError, match=r"^limits.stroke_margin: must be >= 0 m and below half the stroke"):
        PlatformLimits(1.0, 2.0, 1.0, 1.0, 0.5, 0.5, stroke_margin=0.5)
    with pytest.raises(ValueError, match=r"^limits.stroke_margin"):
        PlatformLimits(1.0, 2.0, 1.0, 1.0, 0.5, 0.5, stroke_margin=-1e-3)
