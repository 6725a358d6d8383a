"""Approach trajectory planner (the paper's Fig. 6): home pose -> pose of first touch.

Before contact the planner drives the plate so that the probe meets the cone at the
requested initial conditions; at the touch the dynamics take over. The trajectory has two
segments, both C2 (continuous pose, velocity and acceleration, also at t = 0 and where they
meet):

1. ramp, t in [0, T1]: from rest at home (zero velocity and acceleration) to the start
   pose of segment 2 with the touch twist and zero acceleration. Per pose coordinate a
   quintic: position p(t) = p_home + (p_1 - p_home) s(tau) + v T1 g(tau), rotation
   R(t) = expm(skew(phi(t))) R_1 with phi(t) = phi_0 (1 - s(tau)) + w T1 g(tau),
   phi_0 = log(R_home R_1^T), tau = t / T1, s = 10 tau^3 - 15 tau^4 + 6 tau^5 (0 -> 1 at rest),
   g = -4 tau^3 + 7 tau^4 - 3 tau^5 (0 -> 0, unit end slope). The angular velocity is
   w_GP_G = J_l(phi) phi' (J_l the left Jacobian of SO(3)); at tau = 1, phi = 0, so w = w_touch
   and dw/dt = 0 exactly.
2. cruise, t in [T1, t_touch], duration ``cruise_time``: the constant touch twist, as in free
   drift before contact: p(t) = p_touch + v (t - t_touch), R(t) = expm(skew(w (t - t_touch))) R_touch.

Twist: (v_P_G, w_GP_G) = (d/dt p_GP_G, angular velocity of P relative to G, in G), m/s and rad/s.

The sampled trajectory (one sample per loop step, t_k = k dt, k = 0..n) is checked through
the inverse kinematics: every pose inside the workspace (stroke, joint angles, conditioning),
and the discrete leg speeds and accelerations, exactly as the limiter sees them, within the
limits; finally the limiter itself is run over the leg commands and must pass them unchanged.
Any failure raises :class:`PlanError` (a ValueError) that says what, where and when.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.platform.kinematics import NWS, as_rotation, as_vector3, ik_batch, leg_jacobian
from sdhs.platform.limits import (
    LIMITER_FLAG_TEXT,
    LIMITER_REPORT,
    NPV,
    POSE_VALUES,
    PV_INV_COND,
    REP_FLAGS,
    describe_pose_flags,
    limit_leg_commands,
    pose_check_batch,
)

#: Discrete leg speeds / accelerations may exceed the limits by this relative amount (round-off).
_REL_TOL = 1e-9


class PlanError(ValueError):
    """The requested approach cannot be flown. ``reason``: 'input', 'workspace', 'speed',
    'acceleration' or 'limiter'; ``t`` (s) and ``leg`` where it first fails (None if n/a)."""

    def __init__(self, message: str, reason: str, t: float | None = None, leg: int | None = None):
        super().__init__(message)
        self.reason = reason
        self.t = t
        self.leg = leg


@dataclass(frozen=True, eq=False)
class ApproachPlan:
    """Sampled approach trajectory, one row per loop step (n + 1 rows, t = 0 .. t_touch).

    ``t`` (n+1,) s; ``p_GP_G`` (n+1, 3) m in G; ``R_GP`` (n+1, 3, 3); ``phi`` (n+1, 3) the
    Cardan (alpha, beta, gamma) of R_GP (rad); ``q`` (n+1, 6) = (p_GP_G, phi), the platform
    location; ``twist`` (n+1, 6) = (v_P_G m/s, w_GP_G rad/s) in G; ``legs`` (n+1, 6) leg length
    commands (m); ``leg_rates`` (n+1, 6) m/s (J @ twist). Peaks: ``peak_leg_speed`` (m/s),
    ``peak_leg_accel`` (m/s^2, discrete, as the limiter sees it), ``min_inverse_condition``.
    """

    t: np.ndarray
    p_GP_G: np.ndarray
    R_GP: np.ndarray
    phi: np.ndarray
    q: np.ndarray
    twist: np.ndarray
    legs: np.ndarray
    leg_rates: np.ndarray
    dt: float
    t_touch: float
    ramp_time: float
    cruise_time: float
    peak_leg_speed: float
    peak_leg_accel: float
    min_inverse_condition: float

    @property
    def n_steps(self) -> int:
        """Loop steps from home to the touch (rows - 1)."""
        return self.t.shape[0] - 1


def _skew_batch(v):
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def left_jacobian_so3(phi: np.ndarray) -> np.ndarray:
    """J_l(phi) (..., 3, 3): d/dt expm(skew(phi)) = skew(J_l(phi) phi') expm(skew(phi))."""
    th2 = np.sum(phi * phi, axis=-1)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    safe = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (safe - np.sin(safe)) / safe**3)
    K = _skew_batch(phi)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def _quintic_profiles(tau):
    """s, s', s'', g, g', g'' (derivatives with respect to tau)."""
    t2 = tau * tau
    t3 = t2 * tau
    s = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - tau) ** 2
    d2s = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    g = t3 * (-4.0 + 7.0 * tau - 3.0 * t2)
    dg = t2 * (-12.0 + 28.0 * tau - 15.0 * t2)
    d2g = tau * (-24.0 + 84.0 * tau - 60.0 * t2)
    return s, ds, d2s, g, dg, d2g


def _check_poses(platform, p, R, t, what: str):
    n = p.shape[0]
    values = np.empty((n, NPV))
    flags = np.empty(n, dtype=np.int64)
    pose_check_batch(platform.geometry.geo, platform.lim, p, R, np.empty(NWS), values, flags)
    bad = np.flatnonzero(flags)
    if bad.size:
        k = int(bad[0])
        reasons = "; ".join(describe_pose_flags(int(flags[k]), values[k], platform.limits))
        raise PlanError(f"{what} at t = {t[k]:.4f} s: {reasons}", "workspace", float(t[k]), None)
    return values


def plan_approach(platform, p_touch_G, R_touch_GP, twist_touch, t_touch: float, cruise_time: float = 0.5) -> ApproachPlan:
    """Plan home -> touch for ``platform`` (a :class:`sdhs.platform.model.Platform`).

    ``p_touch_G`` (3,) m and ``R_touch_GP`` (3, 3): the plate pose at first touch; ``twist_touch``
    (6,) = (v_P_G m/s, w_GP_G rad/s) in G at the touch; ``t_touch`` (s, a whole number of loop
    steps): when the touch happens, counted from the start at home; ``cruise_time`` (s): length
    of the final constant-twist segment (0 for none). Raises :class:`PlanError` if the request
    cannot be met inside the limits.
    """
    dt = platform.dt
    try:
        p_touch = as_vector3("planner.p_touch_G", p_touch_G)
        R_touch = as_rotation("planner.R_touch_GP", R_touch_GP)
    except ValueError as exc:
        raise PlanError(str(exc), "input") from None
    tw = np.array(twist_touch, dtype=np.float64).reshape(-1)
    if tw.shape != (6,) or not np.all(np.isfinite(tw)):
        raise PlanError(f"planner.twist_touch: must be a finite 6-vector (v_P_G, w_GP_G) (got {twist_touch!r})", "input")
    if not (math.isfinite(t_touch) and t_touch > 0.0):
        raise PlanError(f"planner.t_touch: must be > 0 s (got {t_touch})", "input")
    n_float = t_touch / dt
    n = int(round(n_float))
    if abs(n_float - n) > 1e-6:
        raise PlanError(f"planner.t_touch: must be a whole number of loop steps of {dt} s (got {t_touch} s)", "input")
    if not (math.isfinite(cruise_time) and 0.0 <= cruise_time):
        raise PlanError(f"planner.cruise_time: must be >= 0 s (got {cruise_time})", "input")
    ramp_time = t_touch - cruise_time
    if not ramp_time >= 2.0 * dt:
        raise PlanError(
            f"planner.cruise_time: must leave a ramp of at least two loop steps before the touch (got cruise_time {cruise_time} s, t_touch {t_touch} s)",
            "input",
        )
    v_touch = tw[:3]
    w_touch = tw[3:]
    p_home = np.asarray(platform.home_p_GP_G, dtype=np.float64)
    R_home = np.asarray(platform.home_R_GP, dtype=np.float64)
    T = n * dt
    t = np.arange(n + 1) * dt

    _check_poses(platform, p_home[None, :], R_home[None, :, :], t[:1], "planner.home: the home pose is outside the workspace")
    _check_poses(platform, p_touch[None, :], R_touch[None, :, :], t[-1:], "planner.p_touch_G: the touch pose is outside the workspace")

    # the touch twist itself must be within the leg speed limit
    J_touch = np.empty((6, 6))
    leg_jacobian(platform.geometry.geo, p_touch, R_touch, np.empty(6), J_touch)
    rates_touch = J_touch @ tw
    i = int(np.argmax(np.abs(rates_touch)))
    if abs(rates_touch[i]) > platform.limits.speed_max:
        raise PlanError(
            f"planner.twist_touch: the touch twist needs leg {i} speed {abs(rates_touch[i]):.4g} m/s > speed_max "
            f"{platform.limits.speed_max:.4g} m/s at the touch pose",
            "speed",
            T,
            i,
        )

    # start of the cruise segment
    R1 = Rotation.from_rotvec(-w_touch * cruise_time).as_matrix() @ R_touch
    p1 = p_touch - v_touch * cruise_time
    phi0 = Rotation.from_matrix(R_home @ R1.T).as_rotvec()

    p = np.empty((n + 1, 3))
    R = np.empty((n + 1, 3, 3))
    twist = np.empty((n + 1, 6))
    ramp = t <= ramp_time
    tau = t[ramp] / ramp_time
    s, ds, _d2s, g, dg, _d2g = _quintic_profiles(tau)
    p[ramp] = p_home + np.outer(s, p1 - p_home) + np.outer(g, v_touch * ramp_time)
    twist[ramp, :3] = np.outer(ds / ramp_time, p1 - p_home) + np.outer(dg, v_touch)
    phi = np.outer(1.0 - s, phi0) + np.outer(g, w_touch * ramp_time)
    dphi = np.outer(-ds / ramp_time, phi0) + np.outer(dg, w_touch)
    R[ramp] = Rotation.from_rotvec(phi).as_matrix() @ R1
    twist[ramp, 3:] = np.einsum("kij,kj->ki", left_jacobian_so3(phi), dphi)
    cruise = ~ramp
    tc = t[cruise] - T
    p[cruise] = p_touch + np.outer(tc, v_touch)
    R[cruise] = Rotation.from_rotvec(np.outer(tc, w_touch)).as_matrix() @ R_touch
    twist[cruise] = tw
    # the last sample is the touch itself, exactly
    p[-1] = p_touch
    R[-1] = R_touch
    twist[-1] = tw
    p = np.ascontiguousarray(p)
    R = np.ascontiguousarray(R)

    values = _check_poses(platform, p, R, t, "planner.t_touch: the trajectory leaves the workspace")
    min_ic = float(np.min(values[:, PV_INV_COND]))
    legs = np.ascontiguousarray(values[:, POSE_VALUES.span("lengths")])
    lengths_chk = np.empty_like(legs)
    u = np.empty((n + 1, 6, 3))
    ik_batch(platform.geometry.geo, p, R, lengths_chk, u)
    r = np.einsum("kij,lj->kli", R, platform.geometry.plate_P)  # plate joints rel. P, in G
    leg_rates = np.einsum("kli,ki->kl", u, twist[:, :3]) + np.einsum("kli,ki->kl", np.cross(r, u), twist[:, 3:])

    lim = platform.limits
    speed = np.diff(legs, axis=0, prepend=legs[:1]) / dt  # speed[0] = 0: at rest at home
    accel = np.diff(speed, axis=0, prepend=np.zeros((1, 6))) / dt
    over = np.abs(speed) > lim.speed_max * (1.0 + _REL_TOL)
    if over.any():
        k, i = (int(x) for x in np.argwhere(over)[0])
        raise PlanError(
            f"planner.t_touch: leg {i} speed {abs(speed[k, i]):.4g} m/s > speed_max {lim.speed_max:.4g} m/s at t = {t[k]:.4f} s "
            "(lower the approach twist or allow more time)",
            "speed",
            float(t[k]),
            i,
        )
    over = np.abs(accel) > lim.accel_max * (1.0 + _REL_TOL)
    if over.any():
        k, i = (int(x) for x in np.argwhere(over)[0])
        raise PlanError(
            f"planner.t_touch: leg {i} acceleration {abs(accel[k, i]):.4g} m/s^2 > accel_max {lim.accel_max:.4g} m/s^2 "
            f"at t = {t[k]:.4f} s (allow more time for the ramp)",
            "acceleration",
            float(t[k]),
            i,
        )
    _out, rep, flags = limit_leg_commands(platform.lim, legs[1:], legs[0])
    if flags:
        leg_flags = LIMITER_REPORT.span("flags")
        k = int(np.flatnonzero(np.any(rep[:, leg_flags] != 0, axis=1))[0])
        i = int(np.flatnonzero(rep[k, leg_flags])[0])
        bits = int(rep[k, REP_FLAGS + i])
        words = ", ".join(text for bit, text in LIMITER_FLAG_TEXT.items() if bits & bit)
        raise PlanError(
            f"planner.t_touch: the limiter would alter leg {i} at t = {t[k + 1]:.4f} s ({words})", "limiter", float(t[k + 1]), i
        )

    phi_out = np.empty((n + 1, 3))
    for k in range(n + 1):
        R_to_cardan_yzx(R[k], phi_out[k])
    q = np.hstack([p, phi_out])
    for arr in (t, p, R, phi_out, q, twist, legs, leg_rates):
        arr.setflags(write=False)
    return ApproachPlan(
        t=t,
        p_GP_G=p,
        R_GP=R,
        phi=phi_out,
        q=q,
        twist=twist,
        legs=legs,
        leg_rates=leg_rates,
        dt=dt,
        t_touch=T,
        ramp_time=ramp_time,
        cruise_time=cruise_time,
        peak_leg_speed=float(np.max(np.abs(speed))),
        peak_leg_accel=float(np.max(np.abs(accel))),
        min_inverse_condition=min_ic,
    )
