"""Servo model of the platform's hydraulic actuators (one per leg, identical).

Per leg, in continuous time, with the delayed command u(t) = c(t - T_d):

    x'' = w_n^2 (u - x) - 2 zeta w_n x'        closed-loop position response
    |x'| <= speed_max                           valve (flow) saturation
    end_stop_min <= x <= end_stop_max           mechanical end stops (inelastic)

Bandwidth: ``bandwidth_hz`` is the -3 dB frequency of the closed-loop magnitude |X/U|(j w)
of the linear second-order part, the frequency where |X/U| = 1/sqrt(2). The delay leaves the
magnitude unchanged. So w_n = 2 pi bandwidth_hz / k(zeta) with
k(zeta) = sqrt(1 - 2 zeta^2 + sqrt((1 - 2 zeta^2)^2 + 1)) (k(0.7) = 1.0100).

Discrete time: the loop step dt (1 ms) holds the command constant (zero-order hold) and is
split into ``substeps`` sub-steps of h = dt / substeps. Each sub-step advances the linear
part exactly (the transition matrix expm(A h) of the error coordinates (x - u, x'), computed
once at set-up; rest on the command is an exact fixed point), so the linear response is exact
at every step size and unconditionally stable; the saturation
and end stops are then applied per sub-step, and the delay is resolved to one sub-step
(T_d is rounded to a whole number of sub-steps). The delay line is a ring buffer of past
commands inside the state array.

Overshoot (the soft stroke of :mod:`sdhs.platform.limits` is sized by it): a command that
ramps at speed V and stops dead at c is followed with the lag 2 zeta V / w_n; after the stop
the error e = x - c moves freely from (e, e') = (-2 zeta V / w_n, V) and its first maximum,
at w_n t = (pi - arccos zeta) / beta after the stop (beta = sqrt(1 - zeta^2)), is

    s_ramp = (V / w_n) exp(-zeta (pi - arccos zeta) / beta)      (0 for zeta >= 1)

(:func:`ramp_stop_overshoot`; the paper servo at V = 0.5 m/s: 0.537 mm). It is not quite the
worst: with H the step response and G = 1 - H, any command c(t) <= c with |c'| <= V gives
x - c = -w(0) - int_0^inf G(s) w'(s) ds (w(s) = c - c(t - s) >= 0); the part up to G's first
zero s_1 is <= 0 (the impulse response is positive there), so x - c <= V int_{s_1}^inf |G| ds.
G's lobes after s_1 alternate with areas falling by r = exp(-zeta pi / beta) each, and
s_ramp = V (L_1 - L_2 + ...) = V L_1 / (1 + r), so the bound is

    s_max = s_ramp (1 + r) / (1 - r)                              (:func:`overshoot_bound`)

(1.096 s_ramp at zeta = 0.7: 0.589 mm at 0.5 m/s). The delay only shifts the response.

Speed: the held commands are a staircase, steps of at most V dt once per step (the limiter's
and the rig's check), and x' = sum_k a_k h(t - t_k) with h the impulse response, so

    |x'| <= V dt max_tau sum_k |h(tau + k dt)|                     (:func:`speed_bound`)

which tends to V int |h| = V (1 + r) / (1 - r) as dt -> 0 (0.548 m/s for the paper servo at
0.5 m/s) and is 0.567 m/s at dt = 1 ms. When it is below the valve's ``speed_max`` the servo
never saturates and the overshoot bound holds for the model exactly (the commands' own
acceleration limit only lowers both).

Flat arrays: parameters ``servo_p``, layout :data:`SERVO_PARAMS`, built by :func:`servo_params`;
state (length :func:`servo_state_size`), layout :data:`SERVO_STATE` followed by the ring
buffer of the last ``nbuf`` commands (nbuf x 6, m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
from numba import njit

from sdhs.layout import Block, Layout, scalar

SERVO_PARAMS = Layout(
    "platform.servo_params",
    [
        scalar("substeps", "-", "sub-steps per loop step"),
        scalar("h", "s", "sub-step"),
        scalar("delay_substeps", "-", "transport delay in sub-steps"),
        scalar("nbuf", "-", "ring buffer length in loop steps"),
        Block("phi", 4, "-", "", "transition matrix of (x - u, x') over one sub-step (2x2, row-major)", ("00", "01", "10", "11")),
        scalar("speed_max", "m/s", "valve (flow) saturation"),
        scalar("end_min", "m", "lower mechanical end stop"),
        scalar("end_max", "m", "upper mechanical end stop"),
        scalar("wn", "rad/s", "natural frequency"),
        scalar("zeta", "-", "damping ratio"),
        scalar("dt", "s", "loop step"),
    ],
    doc="servo parameters, built by servo_params",
)
SP_SUBSTEPS = SERVO_PARAMS.at("substeps")
SP_H = SERVO_PARAMS.at("h")
SP_DELAY_SUBSTEPS = SERVO_PARAMS.at("delay_substeps")
SP_NBUF = SERVO_PARAMS.at("nbuf")
SP_PHI = SERVO_PARAMS.at("phi")
SP_SPEED_MAX = SERVO_PARAMS.at("speed_max")
SP_END_MIN = SERVO_PARAMS.at("end_min")
SP_END_MAX = SERVO_PARAMS.at("end_max")
SP_WN = SERVO_PARAMS.at("wn")
SP_ZETA = SERVO_PARAMS.at("zeta")
SP_DT = SERVO_PARAMS.at("dt")
NSP = SERVO_PARAMS.size

#: The fixed head of the servo state; the ring buffer of commands follows it, slot s at
#: SS_BUF + 6 (s mod nbuf), so the state's length depends on the delay (servo_state_size).
SERVO_STATE = Layout(
    "platform.servo_state",
    [
        scalar("step", "-", "loop steps taken since reset"),
        Block("x", 6, "m", "", "leg lengths"),
        Block("v", 6, "m/s", "", "leg speeds"),
    ],
    doc="servo state before the ring buffer of commands, set by servo_reset",
)
SS_STEP = SERVO_STATE.at("step")
SS_X = SERVO_STATE.at("x")
SS_V = SERVO_STATE.at("v")
SS_BUF = SERVO_STATE.size

SERVO_SPEED_SATURATED = 1  #: a leg ran at speed_max during the step
SERVO_END_STOP = 2  #: a leg sat on an end stop during the step


def bandwidth_factor(damping_ratio: float) -> float:
    """k(zeta) = w_-3dB / w_n of x'' + 2 zeta w_n x' + w_n^2 x = w_n^2 u."""
    a = 1.0 - 2.0 * damping_ratio**2
    return math.sqrt(a + math.sqrt(a * a + 1.0))


def natural_frequency(bandwidth_hz: float, damping_ratio: float) -> float:
    """w_n (rad/s) whose -3 dB frequency is ``bandwidth_hz``."""
    return 2.0 * math.pi * bandwidth_hz / bandwidth_factor(damping_ratio)


@dataclass(frozen=True, eq=False)
class ServoParams:
    """Servo parameters and the kernels' ``servo_p`` array (see the module doc)."""

    bandwidth_hz: float
    damping_ratio: float
    delay_ms: float
    speed_max: float
    end_stop_min: float
    end_stop_max: float
    dt: float
    substeps: int
    servo_p: np.ndarray

    @property
    def natural_frequency(self) -> float:
        """w_n (rad/s)."""
        return float(self.servo_p[SP_WN])

    @property
    def delay_s(self) -> float:
        """The delay as modelled (s), a whole number of sub-steps."""
        return float(self.servo_p[SP_DELAY_SUBSTEPS] * self.servo_p[SP_H])

    @property
    def state_size(self) -> int:
        return servo_state_size(self.servo_p)

    def overshoot_bound(self, speed: float) -> float:
        """The largest overshoot (m) beyond the commands' extreme for commands within ``speed`` (m/s)
        (:func:`overshoot_bound`)."""
        return overshoot_bound(self.natural_frequency, self.damping_ratio, speed)

    def speed_bound(self, speed: float) -> float:
        """The largest leg speed (m/s) following held commands within ``speed`` (m/s), at most the
        valve's ``speed_max`` (:func:`speed_bound`)."""
        return min(speed_bound(self.natural_frequency, self.damping_ratio, speed, self.dt), self.speed_max)

    def frequency_response(self, f_hz) -> np.ndarray:
        """Continuous-time X/C(j 2 pi f) of one leg: second order times the modelled delay."""
        return servo_frequency_response(self.servo_p, f_hz)

    def new_state(self, legs) -> np.ndarray:
        """A state at rest at leg lengths ``legs`` (6,) m, the delay line filled with them."""
        state = np.empty(self.state_size)
        servo_reset(self.servo_p, state, np.ascontiguousarray(legs, dtype=np.float64))
        return state


def ramp_stop_overshoot(natural_frequency: float, damping_ratio: float, speed: float) -> float:
    """The overshoot (m) beyond a command that ramps at ``speed`` (m/s) and stops dead (module doc)."""
    z = damping_ratio
    if z >= 1.0:
        return 0.0
    beta = math.sqrt(1.0 - z * z)
    return speed / natural_frequency * math.exp(-z * (math.pi - math.acos(z)) / beta)


def overshoot_bound(natural_frequency: float, damping_ratio: float, speed: float) -> float:
    """The largest overshoot (m) of the linear servo beyond the largest value of any command whose
    speed stays within ``speed`` (m/s): ramp_stop_overshoot (1 + r) / (1 - r), r = exp(-zeta pi / beta)."""
    z = damping_ratio
    if z >= 1.0:
        return 0.0
    r = math.exp(-z * math.pi / math.sqrt(1.0 - z * z))
    return ramp_stop_overshoot(natural_frequency, z, speed) * (1.0 + r) / (1.0 - r)


def speed_bound(natural_frequency: float, damping_ratio: float, speed: float, dt: float) -> float:
    """The largest leg speed (m/s) of the linear servo following held commands that step by at most
    ``speed * dt`` once per step ``dt`` (module doc): V dt max over the phase tau of sum_k |h(tau + k dt)|."""
    wn, z = natural_frequency, damping_ratio
    t = np.arange(0.0, 60.0 / (min(z, 1.0) * wn) + dt, dt)[None, :] + np.linspace(0.0, dt, 129)[:-1, None]
    if z < 1.0:
        b = math.sqrt(1.0 - z * z)
        h = wn / b * np.exp(-z * wn * t) * np.sin(b * wn * t)
    elif z == 1.0:
        h = wn * wn * t * np.exp(-wn * t)
    else:
        g = math.sqrt(z * z - 1.0)
        h = wn / (2.0 * g) * (np.exp(-(z - g) * wn * t) - np.exp(-(z + g) * wn * t))
    return float(speed * dt * np.abs(h).sum(axis=1).max())


def soft_stroke_margin(bandwidth_hz: float, damping_ratio: float, servo_speed_max: float, speed_max: float) -> float:
    """The soft stroke's margin (m) (``platform.limits.stroke_margin: auto``): the overshoot bound
    at the commands' speed limit ``speed_max`` (the valve's ``servo_speed_max`` if lower), rounded
    up to a whole micrometre."""
    s = overshoot_bound(natural_frequency(bandwidth_hz, damping_ratio), damping_ratio, min(speed_max, servo_speed_max))
    return math.ceil(s * 1e6) / 1e6


@lru_cache(maxsize=64)
def _transition(wn: float, zeta: float, h: float) -> np.ndarray:
    """exp(A h) of the error dynamics e'' = -w_n^2 e - 2 zeta w_n e' (read-only; the same few
    servos are built once per run of a campaign, and expm costs more than the rest of a build)."""
    A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    E = scipy.linalg.expm(A * h)
    E.setflags(write=False)
    return E


def servo_params(
    bandwidth_hz: float,
    damping_ratio: float,
    delay_ms: float,
    speed_max: float,
    end_stop_min: float,
    end_stop_max: float,
    dt: float = 1e-3,
    substeps: int = 10,
) -> ServoParams:
    """Build :class:`ServoParams`; raises ValueError ("servo.<field>: ...") on bad values."""
    for name, value in (("bandwidth_hz", bandwidth_hz), ("damping_ratio", damping_ratio), ("speed_max", speed_max), ("dt", dt)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"servo.{name}: must be > 0 (got {value})")
    if not (math.isfinite(delay_ms) and delay_ms >= 0.0):
        raise ValueError(f"servo.delay_ms: must be >= 0 (got {delay_ms})")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"servo.substeps: must be an integer >= 1 (got {substeps})")
    if not end_stop_max > end_stop_min:
        raise ValueError(f"servo.end_stop_max: must be > end_stop_min (got {end_stop_max} <= {end_stop_min})")
    if bandwidth_hz >= 0.25 / dt:
        raise ValueError(f"servo.bandwidth_hz: must be < a quarter of the loop rate {0.25 / dt:g} Hz (got {bandwidth_hz})")
    substeps = int(substeps)
    h = dt / substeps
    wn = natural_frequency(bandwidth_hz, damping_ratio)
    # error coordinates e = x - u (u constant over a sub-step): e'' = -w_n^2 e - 2 zeta w_n e'
    E = _transition(wn, float(damping_ratio), h)
    nd = int(round(delay_ms * 1e-3 / h))
    nbuf = -(-nd // substeps) + 1  # ceil(nd / substeps) + 1
    servo_p = np.empty(NSP)
    servo_p[SP_SUBSTEPS] = substeps
    servo_p[SP_H] = h
    servo_p[SP_DELAY_SUBSTEPS] = nd
    servo_p[SP_NBUF] = nbuf
    servo_p[SERVO_PARAMS.span("phi")] = E.ravel()
    servo_p[SP_SPEED_MAX] = speed_max
    servo_p[SP_END_MIN] = end_stop_min
    servo_p[SP_END_MAX] = end_stop_max
    servo_p[SP_WN] = wn
    servo_p[SP_ZETA] = damping_ratio
    servo_p[SP_DT] = dt
    servo_p.setflags(write=False)
    return ServoParams(bandwidth_hz, damping_ratio, delay_ms, speed_max, end_stop_min, end_stop_max, dt, substeps, servo_p)


def servo_state_size(servo_p) -> int:
    """Length of the servo state for parameters ``servo_p``: the fixed head (SS_BUF) plus the ring
    buffer of nbuf x 6 commands."""
    return SS_BUF + 6 * int(servo_p[SP_NBUF])


def servo_frequency_response(servo_p, f_hz) -> np.ndarray:
    """X/C(j 2 pi f) = w_n^2 / (w_n^2 - w^2 + 2 j zeta w_n w) * exp(-j w T_d) (no sampling effects)."""
    w = 2.0 * np.pi * np.asarray(f_hz, dtype=np.float64)
    wn = servo_p[SP_WN]
    z = servo_p[SP_ZETA]
    td = servo_p[SP_DELAY_SUBSTEPS] * servo_p[SP_H]
    return wn * wn / (wn * wn - w * w + 2j * z * wn * w) * np.exp(-1j * w * td)


@njit(cache=True, fastmath=False)
def servo_reset(servo_p, state, legs):
    """State at rest at ``legs`` (6,) m: x = legs, x' = 0, the delay line filled with legs."""
    state[SS_STEP] = 0.0
    nbuf = int(servo_p[SP_NBUF])
    for i in range(6):
        state[SS_X + i] = legs[i]
        state[SS_V + i] = 0.0
        for s in range(nbuf):
            state[SS_BUF + 6 * s + i] = legs[i]


@njit(cache=True, fastmath=False)
def servo_step(servo_p, state, leg_cmd, out_leg_actual):
    """Advance the six actuators by one loop step dt with the command ``leg_cmd`` (6,) m.

    The command is held over [t_k, t_k + dt) and reaches the actuators after the delay;
    ``out_leg_actual`` (6,) m = the leg lengths at t_k + dt (speeds in state[SS_V:SS_V+6]).
    Returns SERVO_* flags (0 = linear response, no saturation, no end stop).
    """
    nsub = int(servo_p[SP_SUBSTEPS])
    nd = int(servo_p[SP_DELAY_SUBSTEPS])
    nbuf = int(servo_p[SP_NBUF])
    h = servo_p[SP_H]
    p00 = servo_p[SP_PHI]
    p01 = servo_p[SP_PHI + 1]
    p10 = servo_p[SP_PHI + 2]
    p11 = servo_p[SP_PHI + 3]
    vmax = servo_p[SP_SPEED_MAX]
    xmin = servo_p[SP_END_MIN]
    xmax = servo_p[SP_END_MAX]
    k = int(state[SS_STEP])
    slot = k % nbuf
    for i in range(6):
        state[SS_BUF + 6 * slot + i] = leg_cmd[i]
    flags = 0
    for j in range(nsub):
        src = (k * nsub + j - nd) // nsub  # loop step whose command acts now (floor division)
        base = SS_BUF + 6 * (src % nbuf)
        for i in range(6):
            u = state[base + i]
            x = state[SS_X + i]
            v = state[SS_V + i]
            e = x - u
            xn = u + p00 * e + p01 * v
            vn = p10 * e + p11 * v
            if vn > vmax:
                vn = vmax
                xn = x + 0.5 * (v + vn) * h
                flags |= SERVO_SPEED_SATURATED
            elif vn < -vmax:
                vn = -vmax
                xn = x + 0.5 * (v + vn) * h
                flags |= SERVO_SPEED_SATURATED
            if xn > xmax:
                xn = xmax
                if vn > 0.0:
                    vn = 0.0
                flags |= SERVO_END_STOP
            elif xn < xmin:
                xn = xmin
                if vn < 0.0:
                    vn = 0.0
                flags |= SERVO_END_STOP
            state[SS_X + i] = xn
            state[SS_V + i] = vn
    state[SS_STEP] = k + 1
    for i in range(6):
        out_leg_actual[i] = state[SS_X + i]
    return flags


@njit(cache=True, fastmath=False)
def servo_run(servo_p, state, leg_cmds, out_leg_actual):
    """:func:`servo_step` over n steps: leg_cmds (n, 6) -> out_leg_actual (n, 6); returns the OR of flags."""
    flags = 0
    for k in range(leg_cmds.shape[0]):
        flags |= servo_step(servo_p, state, leg_cmds[k], out_leg_actual[k])
    return flags
