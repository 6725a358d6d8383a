"""Servo model: step response, frequency response (-3 dB bandwidth, delay), saturation, end stops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from sdhs.platform import paper_platform, servo_params
from sdhs.platform import reference as ref
from sdhs.platform import servo

DT = 1e-3
HOME = 1.825


def make(bw=15.0, zeta=0.7, delay_ms=2.0, vmax=0.6, substeps=10):
    return servo_params(bw, zeta, delay_ms, vmax, 1.0, 3.0, dt=DT, substeps=substeps)


def run(sv, cmds, start=HOME):
    cmds = np.ascontiguousarray(cmds, dtype=np.float64)
    state = sv.new_state(np.broadcast_to(start, (6,)))
    out = np.empty_like(cmds)
    flags = servo.servo_run(sv.servo_p, state, cmds, out)
    return out, flags


def analytic_step(t, wn, zeta, td):
    """Unit step response of w_n^2 / (s^2 + 2 zeta w_n s + w_n^2) delayed by td (zeta < 1)."""
    tau = np.maximum(t - td, 0.0)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * tau) * (np.cos(wd * tau) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tau))
    return np.where(t > td, y, 0.0)


@pytest.mark.parametrize("bw,zeta,delay_ms", [(15.0, 0.7, 2.0), (15.0, 0.7, 2.5), (8.0, 0.4, 0.0), (20.0, 0.9, 3.3)])
def test_step_response_is_the_delayed_second_order_response(bw, zeta, delay_ms):
    sv = make(bw, zeta, delay_ms)
    steps = np.array([1e-3, -2e-3, 5e-4, 0.0, 3e-3, -1e-4])  # small: no saturation
    cmds = np.tile(HOME + steps, (300, 1))
    out, flags = run(sv, cmds)
    assert flags == 0
    t = np.arange(1, 301) * DT  # out[k] is at the end of step k
    assert sv.delay_s == pytest.approx(round(delay_ms / 0.1) * 1e-4)
    y = analytic_step(t, sv.natural_frequency, zeta, sv.delay_s)
    np.testing.assert_allclose(out - HOME, np.outer(y, steps), rtol=0, atol=1e-14)
    # nothing moves before the delay has passed
    k_delay = int(math.floor(sv.delay_s / DT + 1e-9))
    assert np.all(out[: max(k_delay, 0)] == HOME)


def test_matches_scipy_discretisation_for_random_commands():
    rng = np.random.default_rng(0)
    sv = make(15.0, 0.7, 2.0)
    cmds = HOME + np.cumsum(rng.normal(scale=1e-5, size=(800, 6)), axis=0)
    out, flags = run(sv, cmds)
    assert flags == 0
    expect = ref.servo_linear(cmds, HOME, 15.0, 0.7, 2, DT)
    np.testing.assert_allclose(out, expect, rtol=0, atol=1e-13)


def measure_response(sv, f_hz, amplitude=1e-3, settle_s=0.4, periods=6):
    """Complex gain of the sampled output to a held sine command at f_hz (least-squares fit)."""
    n_settle = int(settle_s / DT)
    n_fit = int(round(periods / f_hz / DT))
    k = np.arange(n_settle + n_fit)
    w = 2 * np.pi * f_hz
    cmd = HOME + amplitude * np.sin(w * k * DT)
    out, flags = run(sv, np.tile(cmd[:, None], (1, 6)))
    assert flags == 0
    t_out = (k[n_settle:] + 1) * DT
    A = np.column_stack([np.sin(w * t_out), np.cos(w * t_out), np.ones_like(t_out)])
    coef, *_ = np.linalg.lstsq(A, out[n_settle:, 0] - HOME, rcond=None)
    # y = a sin + b cos = Im{(a + j b) e^{j w t}}: gain (a + j b) / amplitude
    return (coef[0] + 1j * coef[1]) / amplitude


def sampled_model(sv, f_hz):
    """Analytic response of the held, sampled command: H(jw) e^{-jw Td} * ZOH (sinc, half-step lag)."""
    w = 2 * np.pi * f_hz
    return sv.frequency_response(f_hz) * np.sinc(f_hz * DT) * np.exp(-0.5j * w * DT)


@pytest.mark.parametrize("bw,zeta,delay_ms", [(15.0, 0.7, 2.0), (8.0, 0.5, 3.3)])
def test_frequency_response_bandwidth_and_delay(bw, zeta, delay_ms):
    sv = make(bw, zeta, delay_ms)
    for f in (1.0, 0.5 * bw, bw, 1.5 * bw):
        g = measure_response(sv, f)
        assert abs(g - sampled_model(sv, f)) < 1e-4
    # the -3 dB frequency of the simulated model, found on its measured magnitude
    f3 = brentq(lambda f: abs(measure_response(sv, f)) - 1 / math.sqrt(2), 0.5 * bw, 2.0 * bw, xtol=1e-4)
    assert f3 == pytest.approx(bw, rel=2e-3)
    # the delay, from the measured phase minus the second-order phase and the ZOH half step
    for f in (0.5 * bw, bw):
        w = 2 * np.pi * f
        g = measure_response(sv, f)
        h2 = sv.natural_frequency**2 / (sv.natural_frequency**2 - w**2 + 2j * zeta * sv.natural_frequency * w)
        td = -np.angle(g / h2) / w - 0.5 * DT
        assert td == pytest.approx(delay_ms * 1e-3, abs=2e-6)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7, 1.0, 2.0])
def test_bandwidth_definition_is_the_minus_3db_frequency(zeta):
    wn = servo.natural_frequency(15.0, zeta)
    w = 2 * np.pi * 15.0
    assert abs(wn**2 / (wn**2 - w**2 + 2j * zeta * wn * w)) == pytest.approx(1 / math.sqrt(2), abs=1e-12)
    if zeta == 0.7:
        assert servo.bandwidth_factor(0.7) == pytest.approx(1.0100, abs=1e-4)


def test_speed_saturation_and_end_stops():
    sv = make(15.0, 0.7, 2.0, vmax=0.4)
    cmds = np.full((1500, 6), HOME)
    cmds[:, 0] = HOME + 0.3
    cmds[:, 1] = HOME - 0.3
    out, flags = run(sv, cmds)
    assert flags == servo.SERVO_SPEED_SATURATED
    v = np.diff(np.vstack([np.full((1, 6), HOME), out]), axis=0) / DT
    assert np.abs(v).max() <= 0.4 + 1e-12
    # the big steps run at the saturated speed through their middle
    k_mid = int(0.15 / 0.4 / DT)
    assert v[k_mid, 0] == pytest.approx(0.4, abs=1e-12) and v[k_mid, 1] == pytest.approx(-0.4, abs=1e-12)
    # afterwards the servo settles on the command; the other legs never moved
    assert out[-1, 0] == pytest.approx(HOME + 0.3, abs=1e-9) and out[-1, 1] == pytest.approx(HOME - 0.3, abs=1e-9)
    assert np.all(out[:, 2:] == HOME)
    # end stops at 1.0 and 3.0 m: commands beyond them park the legs on the stops
    start = np.array([2.95, 1.05, 2.95, 1.05, 2.0, 2.0])
    cmds = np.tile([3.5, 0.2, 2.95, 1.05, 2.0, 2.0], (500, 1))
    out, flags = run(sv, cmds, start)
    assert flags & servo.SERVO_END_STOP
    assert out[:, 0].max() == 3.0 and out[-1, 0] == 3.0
    assert out[:, 1].min() == 1.0 and out[-1, 1] == 1.0
    assert np.all(out[:, 2:] == start[2:])


def test_parameter_validation():
    with pytest.raises(ValueError, match=r"^servo.bandwidth_hz"):
        make(bw=0.0)
    with pytest.raises(ValueError, match=r"^servo.delay_ms"):
        make(delay_ms=-1.0)
    with pytest.raises(ValueError, match=r"^servo.substeps"):
        make(substeps=0)
    with pytest.raises(ValueError, match=r"^servo.end_stop_max"):
        servo_params(15, 0.7, 2, 0.5, 2.0, 1.0)


def test_pose_bandwidth_equals_leg_bandwidth_for_small_motion():
    """Pose command -> IK -> servo (identical legs) -> FK: the pose follows with the leg response."""
    from sdhs.platform.kinematics import NFKI, NWS, fk_solve, ik_batch

    plat = paper_platform()
    sv = plat.servo
    f = sv.bandwidth_hz
    w = 2 * np.pi * f
    n_settle, n_fit = 400, int(round(6 / f / DT))
    k = np.arange(n_settle + n_fit)
    t_out = (k[n_settle:] + 1) * DT
    A = np.column_stack([np.sin(w * t_out), np.cos(w * t_out), np.ones_like(t_out)])
    amp = 1e-3  # m and rad: small-signal
    ws, info = np.empty(NWS), np.empty(NFKI)
    for axis in range(6):
        dq = np.zeros((k.size, 6))
        dq[:, axis] = amp * np.sin(w * k * DT)
        p_cmd = np.ascontiguousarray(plat.home_p_GP_G + dq[:, :3])
        R_cmd = np.ascontiguousarray(Rotation.from_rotvec(dq[:, 3:]).as_matrix())
        cmds = np.empty((k.size, 6))
        ik_batch(plat.geo, p_cmd, R_cmd, cmds, np.empty((k.size, 6, 3)))
        out = np.empty_like(cmds)
        servo.servo_run(sv.servo_p, plat.new_servo_state(), cmds, out)
        p, R = plat.home_p_GP_G.copy(), np.eye(3)
        x = np.empty((n_fit, 6))
        for j in range(n_fit):
            assert fk_solve(plat.geo, out[n_settle + j], p, R, plat.fko, ws, info) == 0
            x[j, :3] = p - plat.home_p_GP_G
            x[j, 3:] = Rotation.from_matrix(R).as_rotvec()
        coef, *_ = np.linalg.lstsq(A, x, rcond=None)
        g = (coef[0, axis] + 1j * coef[1, axis]) / amp
        # equal to the single-leg response up to the small-signal (second order in amp) error
        assert abs(g - sampled_model(sv, f)) < 1e-3
        assert abs(g) == pytest.approx(1 / math.sqrt(2), abs=1e-3)
        # and the other pose coordinates stay (nearly) still
        others = [i for i in range(6) if i != axis]
        assert np.max(np.hypot(coef[0, others], coef[1, others])) < 1e-2 * amp


# ---- overshoot: the soft stroke's margin (servo module doc) ---------------------------------


def _run(sp, cmds, x0):
    st = sp.new_state(np.full(6, x0))
    out = np.empty((cmds.shape[0], 6))
    flags = servo.servo_run(sp.servo_p, st, np.ascontiguousarray(cmds), out)
    return out, flags


@pytest.mark.parametrize("zeta", [0.4, 0.7, 0.9])
@pytest.mark.parametrize("speed", [0.2, 0.5])
def test_ramp_stop_overshoot_is_the_closed_form(zeta, speed):
    sp = servo_params(15.0, zeta, 2.0, 5.0, 0.0, 10.0)
    x0, c_end = 1.0, 1.0 + 0.2
    t = np.arange(1, 2001) * sp.dt
    c = np.minimum(x0 + speed * t, c_end)  # ramps at `speed`, stops dead at c_end
    out, flags = _run(sp, np.repeat(c[:, None], 6, axis=1), x0)
    assert flags == 0  # linear: no saturation
    s = out[:, 0].max() - c_end
    s_cf = servo.ramp_stop_overshoot(sp.natural_frequency, zeta, speed)
    assert s > 0 and abs(s - s_cf) <= 1e-3 * s_cf, (s, s_cf)
    k_max = int(np.argmax(out[:, 0]))
    # and downwards, the mirror image
    out, _ = _run(sp, np.repeat((2 * x0 - c)[:, None], 6, axis=1), x0)
    assert abs((2 * x0 - c_end) - out[:, 0].min() - s_cf) <= 1e-3 * s_cf
    # the peak comes (pi - arccos zeta) / (w_n beta) after the stop, plus the delay
    k_stop = int(np.argmax(c >= c_end))
    t_peak = (math.pi - math.acos(zeta)) / (sp.natural_frequency * math.sqrt(1 - zeta**2)) + sp.delay_s
    assert abs((k_max - k_stop) * sp.dt - t_peak) <= 1.5 * sp.dt


def test_overdamped_servo_does_not_overshoot():
    sp = servo_params(15.0, 1.2, 2.0, 5.0, 0.0, 10.0)
    assert servo.ramp_stop_overshoot(sp.natural_frequency, 1.2, 0.5) == 0.0 == servo.overshoot_bound(sp.natural_frequency, 1.2, 0.5)
    c = np.minimum(1.0 + 0.5 * np.arange(1, 2001) * sp.dt, 1.2)
    out, _ = _run(sp, np.repeat(c[:, None], 6, axis=1), 1.0)
    assert out.max() <= 1.2 + 1e-12


def test_overshoot_bound_is_reached_by_the_worst_rate_limited_command():
    """The command that rises at the speed limit while G = 1 - H is negative and holds while it is
    positive (the bound's proof, lobe by lobe) overshoots more than the ramp-stop, by the odd
    lobes, and no more than the bound; random rate-limited commands stay below it."""
    zeta, speed = 0.7, 0.5
    sp = servo_params(15.0, zeta, 2.0, 5.0, 0.0, 10.0)
    wn = sp.natural_frequency
    wd = wn * math.sqrt(1 - zeta**2)
    r = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    s_ramp = servo.ramp_stop_overshoot(wn, zeta, speed)
    bound = servo.overshoot_bound(wn, zeta, speed)
    assert bound == pytest.approx(s_ramp * (1 + r) / (1 - r), rel=1e-15)
    zeros = [(n * math.pi - math.acos(zeta)) / wd for n in range(1, 12)]  # G's zeros s_1, s_2, ...
    n = 3000
    k_peak = 2000  # the time the overshoot is aimed at (before the delay)
    s = (k_peak - np.arange(n)) * sp.dt  # how long before the peak each command acts
    rate = np.zeros(n)
    for i in range(0, len(zeros) - 1, 2):  # G < 0 on (s_1, s_2), (s_3, s_4), ...
        rate[(s > zeros[i]) & (s <= zeros[i + 1])] = speed
    # w(s) = int_0^s rate: the command c - w, built back in time from c = 1.2 at the peak
    w = np.zeros(n)
    order = np.argsort(s)
    w[order] = np.cumsum(np.where(s[order] > 0, rate[order], 0.0)) * sp.dt
    c = 1.2 - w
    c[s <= 0] = 1.2
    out, flags = _run(sp, np.repeat(c[:, None], 6, axis=1), float(c[0]))
    assert flags == 0
    worst = out[:, 0].max() - 1.2
    odd = s_ramp * (1 + r) / (1 - r * r)  # V (L_1 + L_3 + ...), L_1 = s_ramp (1 + r) / V
    assert worst == pytest.approx(odd, rel=2e-3) and s_ramp < worst <= bound
    rng = np.random.default_rng(5)
    for _ in range(20):
        v = np.clip(np.cumsum(rng.normal(0, 0.2, n)), -speed, speed) * rng.choice([0.0, 1.0], n, p=[0.1, 0.9])
        c = 1.0 + np.cumsum(v) * sp.dt
        out, _ = _run(sp, np.repeat(c[:, None], 6, axis=1), 1.0)
        assert (out[:, 0] - c.max()).max() <= bound and (c.min() - out[:, 0]).max() <= bound


def test_speed_bound_is_reached_by_the_worst_staircase_and_never_passed():
    """Held commands stepping by at most V dt per step: the staircase whose every step has the sign
    of the impulse response at the aimed-at time drives the leg at the bound (the sum of |h| at the
    steps), random ones stay below it; it tends to V (1 + r) / (1 - r) as dt -> 0."""
    zeta, speed = 0.7, 0.5
    sp = servo_params(15.0, zeta, 2.0, 5.0, 0.0, 10.0)
    wn = sp.natural_frequency
    r = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    bound = servo.speed_bound(wn, zeta, speed, sp.dt)
    assert servo.speed_bound(wn, zeta, speed, 1e-4) == pytest.approx(speed * (1 + r) / (1 - r), rel=1e-4)
    assert speed * (1 + r) / (1 - r) < bound < sp.speed_max == 5.0
    assert sp.speed_bound(speed) == bound and sp.speed_bound(50.0) == sp.speed_max  # the valve caps it

    def v_of(cmds):
        st = sp.new_state(np.full(6, 1.0))
        v = np.empty(cmds.shape[0])
        one = np.empty(6)
        for k in range(cmds.shape[0]):
            servo.servo_step(sp.servo_p, st, np.ascontiguousarray(cmds[k]), one)
            v[k] = st[1 + 6]
        return v

    n, k_peak = 1500, 1200
    wd = wn * math.sqrt(1 - zeta**2)
    best = 0.0
    for phase in np.linspace(0.0, 1.0, 9)[:-1]:  # where between two steps the peak falls
        age = (k_peak - np.arange(n) + phase) * sp.dt - sp.delay_s  # how long each step has acted at the peak
        h = np.where(age > 0, np.exp(-zeta * wn * age) * np.sin(wd * age), 0.0)
        c = 1.0 + np.cumsum(np.sign(h) * speed * sp.dt)
        v = v_of(np.repeat(c[:, None], 6, axis=1))
        best = max(best, np.abs(v).max())
    assert best <= bound * (1 + 1e-9) and best >= 0.99 * bound, (best, bound)
    rng = np.random.default_rng(7)
    for _ in range(10):
        steps = np.clip(np.cumsum(rng.normal(0, 0.3, n)), -1, 1) * speed * sp.dt
        c = 1.0 + np.cumsum(steps)
        assert np.abs(v_of(np.repeat(c[:, None], 6, axis=1))).max() <= bound * (1 + 1e-9)
