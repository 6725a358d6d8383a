"""Platform limits: the workspace check of a pose and the leg command limiter.

Limits (:class:`PlatformLimits`, flat array ``lim``, layout :data:`LIM`):

* ``length_min``, ``length_max`` (m): leg length range (joint centre to joint centre) that
  commands may use; the actuators' mechanical end stops lie outside it (servo model)
* ``speed_max`` (m/s), ``accel_max`` (m/s^2): leg speed and acceleration of the commands
* ``base_joint_angle_max``, ``plate_joint_angle_max`` (rad): largest angle between a leg and
  its joint's axis (see :mod:`sdhs.platform.geometry`)
* ``inverse_condition_min``: poses whose scaled Jacobian has a smaller inverse condition
  number count as near-singular
* ``dt`` (s, in ``lim`` only): the loop step the limiter runs at
* ``stroke_margin`` (m): the soft stroke. Commands stay inside
  [length_min + stroke_margin, length_max - stroke_margin], so that an actual leg, which follows
  its command with the servo's overshoot, stays inside the hard stroke [length_min, length_max]
  (and the end stops beyond it are never reached). The scenario sizes it from the servo model's
  worst overshoot (:func:`sdhs.platform.servo.overshoot_bound`, docs/platform.md); 0 = the
  commands may use the whole stroke. The pose check uses the soft stroke too: a pose whose legs
  lie in the margin cannot be commanded.

The pose check's values, the limiter's state and its report are the layouts
:data:`POSE_VALUES`, :data:`LIMITER_STATE` and :data:`LIMITER_REPORT`.

The limiter works in discrete time on the output sequence y_k (one value per leg per step):
speed v_k = (y_k - y_{k-1}) / dt, acceleration (v_k - v_{k-1}) / dt. Its state per leg is
(y, v, previous command). Each step it picks v_k in the intersection of

    [v_{k-1} - a dt, v_{k-1} + a dt]       acceleration
    [-v_max, v_max]                       speed
    [-B(y_{k-1} - L_min), B(L_max - y_{k-1})]   stroke, braking ahead of the end stops

where B(s) is the largest speed from which moving one step and then braking at the full
acceleration (the speed falling by a dt per step) covers at most s (:func:`braking_speed`).
Call a state *safe* if |v| <= v_max and y + D(v) <= L_max, y - D(-v) >= L_min (D = the braking
distance). From a safe state the interval is never empty: v = clamp(0, v - a dt, v + a dt)
(keep braking) lies in it, because braking one step leaves the stopping point unchanged.
Any v in it leads to a safe state again. So by induction, starting from a safe state (a reset
puts v = 0 inside the stroke), no output ever violates the stroke, speed or acceleration
limits, up to float round-off (~1e-16 m in position; the stroke is also clamped exactly).

Inside the interval it picks the speed nearest a reference: the command's own step speed,
plus, if the output lags the command (after a clip), the braking-limited speed B(|lag|)
towards it. A command sequence that respects the limits passes through unchanged; a jump is
followed as fast as the limits allow, without overshoot for a command that then holds still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sdhs.layout import Block, Layout, scalar
from sdhs.platform.geometry import GEO_BASE_AXIS, GEO_PLATE_AXIS, StewartGeometry
from sdhs.platform.kinematics import (
    INVERSE_CONDITION_WS,
    NWS,
    as_rotation,
    as_vector3,
    jacobian_inverse_condition,
    leg_jacobian,
)

LIM = Layout(
    "platform.lim",
    [
        scalar("length_min", "m", "shortest leg command (joint centre to joint centre)"),
        scalar("length_max", "m", "longest leg command; the end stops lie outside [length_min, length_max]"),
        scalar("speed_max", "m/s", "leg speed of the commands"),
        scalar("accel_max", "m/s^2", "leg acceleration of the commands"),
        scalar("base_joint_angle_max", "rad", "largest angle between a leg and its base joint's axis"),
        scalar("plate_joint_angle_max", "rad", "largest angle between a leg and its plate joint's axis"),
        scalar("inverse_condition_min", "-", "smaller inverse condition numbers count as near-singular"),
        scalar("dt", "s", "the loop step the limiter runs at"),
        scalar("stroke_margin", "m", "soft stroke: commands stay this far inside [length_min, length_max]"),
    ],
    doc="platform limits, built by PlatformLimits.as_array",
)
LIM_LENGTH_MIN = LIM.at("length_min")
LIM_LENGTH_MAX = LIM.at("length_max")
LIM_SPEED_MAX = LIM.at("speed_max")
LIM_ACCEL_MAX = LIM.at("accel_max")
LIM_BASE_JOINT_MAX = LIM.at("base_joint_angle_max")
LIM_PLATE_JOINT_MAX = LIM.at("plate_joint_angle_max")
LIM_INV_COND_MIN = LIM.at("inverse_condition_min")
LIM_DT = LIM.at("dt")
LIM_STROKE_MARGIN = LIM.at("stroke_margin")
NLIM = LIM.size

# ---- pose check ----------------------------------------------------------------------------
POSE_LENGTH_MIN = 1  #: a leg shorter than length_min + stroke_margin
POSE_LENGTH_MAX = 2  #: a leg longer than length_max - stroke_margin
POSE_BASE_JOINT = 4  #: a base joint angle above base_joint_angle_max
POSE_PLATE_JOINT = 8  #: a plate joint angle above plate_joint_angle_max
POSE_SINGULAR = 16  #: inverse condition below inverse_condition_min

POSE_VALUES = Layout(
    "platform.pose_values",
    [
        Block("lengths", 6, "m", "", "leg lengths"),
        Block("base_joint_angles", 6, "rad", "", "angle between each leg and its base joint's axis"),
        Block("plate_joint_angles", 6, "rad", "", "angle between each leg and its plate joint's axis"),
        scalar("inverse_condition", "-", "inverse condition number of the length-scaled Jacobian"),
    ],
    doc="values the pose check compares with the limits",
)
PV_LENGTH = POSE_VALUES.at("lengths")
PV_BASE_ANGLE = POSE_VALUES.at("base_joint_angles")
PV_PLATE_ANGLE = POSE_VALUES.at("plate_joint_angles")
PV_INV_COND = POSE_VALUES.at("inverse_condition")
NPV = POSE_VALUES.size

#: pose_check's scratch; jacobian_inverse_condition works in the first region meanwhile.
POSE_CHECK_WS = Layout(
    "platform.pose_check_ws",
    [
        Block("inverse_condition", INVERSE_CONDITION_WS.used, "-", "", "jacobian_inverse_condition's scratch"),
        Block("free", 4, "-", "", "unused"),
        Block("jacobian", 36, "-", "G", "leg Jacobian at the pose (6x6, row-major)"),
        Block("lengths", 6, "m", "", "leg lengths at the pose"),
    ],
    size=NWS,
    doc="scratch of pose_check",
)
PCW_JACOBIAN = POSE_CHECK_WS.at("jacobian")
PCW_LENGTHS = POSE_CHECK_WS.at("lengths")

# ---- limiter -------------------------------------------------------------------------------
LIMITER_STATE = Layout(
    "platform.limiter_state",
    [
        Block("y", 6, "m", "", "last output leg lengths"),
        Block("v", 6, "m/s", "", "last output speeds"),
        Block("cmd", 6, "m", "", "last commands"),
    ],
    doc="state of the leg command limiter, set by limiter_reset",
)
LS_Y = LIMITER_STATE.at("y")
LS_V = LIMITER_STATE.at("v")
LS_CMD = LIMITER_STATE.at("cmd")
NLS = LIMITER_STATE.size

LIM_STROKE = 1  #: the command was outside [length_min, length_max]
LIM_SPEED = 2  #: the output speed was set by speed_max
LIM_ACCEL = 4  #: ... by accel_max
LIM_BRAKE = 8  #: ... by the braking envelope of an end stop
LIM_UNSAFE = 16  #: the state was not safe (bad reset); the stroke still holds, speed/accel may not
LIM_INVALID = 32  #: a non-finite command, replaced by the previous command
LIM_OFFSET = 64  #: the output differs from the command by more than OFFSET_TOL

LIMITER_REPORT = Layout(
    "platform.limiter_report",
    [
        Block("offset", 6, "m", "", "command - output"),
        Block("flags", 6, "-", "", "per-leg LIM_* bits (small integers stored as float64)"),
    ],
    doc="what limiter_step changed, per leg",
)
REP_OFFSET = LIMITER_REPORT.at("offset")
REP_FLAGS = LIMITER_REPORT.at("flags")
NREP = LIMITER_REPORT.size

#: Output - command differences below this (m) do not raise LIM_OFFSET (round-off).
OFFSET_TOL = 1e-9
#: A reference speed beyond a bound by less than this (m/s) does not flag it (round-off).
_FLAG_TOL = 1e-12
#: An empty limit interval narrower than this (m/s) is round-off, not an unsafe state.
_FEAS_TOL = 1e-9

POSE_FLAG_TEXT = {
    POSE_LENGTH_MIN: "leg shorter than length_min",
    POSE_LENGTH_MAX: "leg longer than length_max",
    POSE_BASE_JOINT: "base joint angle above its limit",
    POSE_PLATE_JOINT: "plate joint angle above its limit",
    POSE_SINGULAR: "near a singularity (inverse condition below inverse_condition_min)",
}
LIMITER_FLAG_TEXT = {
    LIM_STROKE: "command outside the stroke",
    LIM_SPEED: "speed limit",
    LIM_ACCEL: "acceleration limit",
    LIM_BRAKE: "braking ahead of an end stop",
    LIM_UNSAFE: "unsafe limiter state",
    LIM_INVALID: "non-finite command",
    LIM_OFFSET: "output differs from the command",
}


@njit(cache=True, fastmath=False)
def _clamp_unit(c):
    if c > 1.0:
        return 1.0
    if c < -1.0:
        return -1.0
    return c


@njit(cache=True, fastmath=False)
def pose_check(geo, lim, p_GP_G, R_GP, ws, out_values):
    """Workspace check of a pose: returns POSE_* flags (0 = inside every limit).

    ``out_values`` (layout :data:`POSE_VALUES`): leg lengths (m), base and plate joint angles
    (rad), inverse condition. ``ws``: scratch of length :data:`sdhs.platform.kinematics.NWS`,
    regions :data:`POSE_CHECK_WS`.
    """
    J = ws[PCW_JACOBIAN : PCW_JACOBIAN + 36].reshape((6, 6))
    L = ws[PCW_LENGTHS : PCW_LENGTHS + 6]
    leg_jacobian(geo, p_GP_G, R_GP, L, J)
    flags = 0
    lo_len = lim[LIM_LENGTH_MIN] + lim[LIM_STROKE_MARGIN]
    hi_len = lim[LIM_LENGTH_MAX] - lim[LIM_STROKE_MARGIN]
    for i in range(6):
        out_values[PV_LENGTH + i] = L[i]
        if L[i] < lo_len:
            flags |= POSE_LENGTH_MIN
        if L[i] > hi_len:
            flags |= POSE_LENGTH_MAX
        cb = J[i, 0] * geo[GEO_BASE_AXIS + 3 * i] + J[i, 1] * geo[GEO_BASE_AXIS + 3 * i + 1] + J[i, 2] * geo[GEO_BASE_AXIS + 3 * i + 2]
        cp = 0.0
        for k in range(3):
            ak = (
                R_GP[k, 0] * geo[GEO_PLATE_AXIS + 3 * i]
                + R_GP[k, 1] * geo[GEO_PLATE_AXIS + 3 * i + 1]
                + R_GP[k, 2] * geo[GEO_PLATE_AXIS + 3 * i + 2]
            )
            cp += J[i, k] * ak
        ab = math.acos(_clamp_unit(cb))
        ap = math.acos(_clamp_unit(cp))
        out_values[PV_BASE_ANGLE + i] = ab
        out_values[PV_PLATE_ANGLE + i] = ap
        if ab > lim[LIM_BASE_JOINT_MAX]:
            flags |= POSE_BASE_JOINT
        if ap > lim[LIM_PLATE_JOINT_MAX]:
            flags |= POSE_PLATE_JOINT
    ic = jacobian_inverse_condition(geo, J, ws)
    out_values[PV_INV_COND] = ic
    if ic < lim[LIM_INV_COND_MIN]:
        flags |= POSE_SINGULAR
    return flags


@njit(cache=True, fastmath=False)
def pose_check_batch(geo, lim, p_GP_G, R_GP, ws, out_values, out_flags):
    """:func:`pose_check` over n poses: p_GP_G (n, 3), R_GP (n, 3, 3) -> out_values (n, NPV), out_flags (n,) int64."""
    for k in range(p_GP_G.shape[0]):
        out_flags[k] = pose_check(geo, lim, p_GP_G[k], R_GP[k], ws, out_values[k])


@njit(cache=True, fastmath=False)
def braking_speed(distance, accel_max, dt):
    """Largest speed v >= 0 (m/s) for the coming step such that moving v dt now and braking after
    (speed falling by accel_max dt per step, the last step to 0) covers at most ``distance`` m.

    In units h = accel_max dt^2 and w = v / (accel_max dt) the distance covered is
    h ((n + 1) w - n (n + 1) / 2) with n = floor(w), continuous and increasing in w; solved here
    in closed form. 0 for distance <= 0; equal to distance / dt while that is below accel_max dt.
    """
    if not distance > 0.0:
        return 0.0
    h = accel_max * dt * dt
    S = distance / h
    n = math.floor((math.sqrt(8.0 * S + 1.0) - 1.0) / 2.0)
    while (n + 1.0) * (n + 2.0) * 0.5 <= S:
        n += 1.0
    while n > 0.0 and n * (n + 1.0) * 0.5 > S:
        n -= 1.0
    return (S / (n + 1.0) + 0.5 * n) * accel_max * dt


@njit(cache=True, fastmath=False)
def limiter_reset(state, legs):
    """Limiter state (layout :data:`LIMITER_STATE`) at rest at leg lengths ``legs`` (6,) m (safe if inside the stroke)."""
    for i in range(6):
        state[LS_Y + i] = legs[i]
        state[LS_V + i] = 0.0
        state[LS_CMD + i] = legs[i]


@njit(cache=True, fastmath=False)
def limiter_step(lim, state, cmd, out_legs, out_report):
    """One loop step of the leg command limiter.

    ``cmd`` (6,) commanded leg lengths (m) -> ``out_legs`` (6,) limited lengths (m) that respect
    the stroke, speed and acceleration limits of ``lim`` given the previous output ``state``
    (layout :data:`LIMITER_STATE`, updated). ``out_report`` (layout :data:`LIMITER_REPORT`):
    command - output per leg (m) and the per-leg LIM_* flags. Returns the OR of all legs' flags (0 = passed through unchanged).
    The stroke here is the soft one, [length_min + stroke_margin, length_max - stroke_margin].
    """
    lo_len = lim[LIM_LENGTH_MIN] + lim[LIM_STROKE_MARGIN]
    hi_len = lim[LIM_LENGTH_MAX] - lim[LIM_STROKE_MARGIN]
    vmax = lim[LIM_SPEED_MAX]
    amax = lim[LIM_ACCEL_MAX]
    dt = lim[LIM_DT]
    dv = amax * dt
    all_flags = 0
    for i in range(6):
        y = state[LS_Y + i]
        v = state[LS_V + i]
        cp = state[LS_CMD + i]
        c = cmd[i]
        flags = 0
        if not math.isfinite(c):
            c = cp
            flags |= LIM_INVALID
        if c > hi_len or c < lo_len:
            flags |= LIM_STROKE
        if y > hi_len or y < lo_len:
            flags |= LIM_UNSAFE  # reset outside the stroke: the clamp below will jump
        # reference: the command's step speed, plus a braking-limited approach if lagging
        lag = cp - y
        if lag > 0.0:
            v_ref = (c - cp) / dt + braking_speed(lag, amax, dt)
        elif lag < 0.0:
            v_ref = (c - cp) / dt - braking_speed(-lag, amax, dt)
        else:
            v_ref = (c - cp) / dt
        up_brake = braking_speed(hi_len - y, amax, dt)
        dn_brake = -braking_speed(y - lo_len, amax, dt)
        # acceleration, then speed, then braking envelope; each intersection is non-empty
        # from a safe state (up to round-off, _FEAS_TOL); otherwise take the point of the
        # previous set nearest the next one and flag UNSAFE
        acc_lo = v - dv
        acc_hi = v + dv
        lo = max(acc_lo, -vmax)
        hi = min(acc_hi, vmax)
        if lo > hi:
            if lo - hi > _FEAS_TOL:
                flags |= LIM_UNSAFE
            if acc_lo > vmax:
                hi = acc_lo
                lo = acc_lo
            else:
                lo = acc_hi
                hi = acc_hi
        if lo > up_brake:
            if lo - up_brake > _FEAS_TOL:
                flags |= LIM_UNSAFE
            hi = lo
        elif hi < dn_brake:
            if dn_brake - hi > _FEAS_TOL:
                flags |= LIM_UNSAFE
            lo = hi
        else:
            lo = max(lo, dn_brake)
            hi = min(hi, up_brake)
        # clamp to [lo, hi]; flag the limits that set the output (the binding ones)
        if v_ref > hi + _FLAG_TOL:
            vn = hi
            if vmax <= hi + _FLAG_TOL:
                flags |= LIM_SPEED
            if acc_hi <= hi + _FLAG_TOL:
                flags |= LIM_ACCEL
            if up_brake <= hi + _FLAG_TOL:
                flags |= LIM_BRAKE
        elif v_ref < lo - _FLAG_TOL:
            vn = lo
            if -vmax >= lo - _FLAG_TOL:
                flags |= LIM_SPEED
            if acc_lo >= lo - _FLAG_TOL:
                flags |= LIM_ACCEL
            if dn_brake >= lo - _FLAG_TOL:
                flags |= LIM_BRAKE
        else:
            vn = min(max(v_ref, lo), hi)
        # keep the chosen speed as state (recomputing it from the rounded positions would
        # bias it by round-off step after step); the stroke is clamped exactly
        yn = y + vn * dt
        if yn > hi_len:
            yn = hi_len
            vn = (yn - y) / dt
        elif yn < lo_len:
            yn = lo_len
            vn = (yn - y) / dt
        if abs(c - yn) > OFFSET_TOL:
            flags |= LIM_OFFSET
        state[LS_Y + i] = yn
        state[LS_V + i] = vn
        state[LS_CMD + i] = c
        out_legs[i] = yn
        out_report[REP_OFFSET + i] = c - yn
        out_report[REP_FLAGS + i] = flags
        all_flags |= flags
    return all_flags


@njit(cache=True, fastmath=False)
def limiter_run(lim, state, cmds, out_legs, out_report):
    """:func:`limiter_step` over n steps: cmds (n, 6) -> out_legs (n, 6), out_report (n, NREP); returns the OR of all flags."""
    all_flags = 0
    for k in range(cmds.shape[0]):
        all_flags |= limiter_step(lim, state, cmds[k], out_legs[k], out_report[k])
    return all_flags


# ---- Python API ----------------------------------------------------------------------------


@dataclass(frozen=True)
class PlatformLimits:
    """Leg and joint limits of the platform (SI units, angles in rad); see the module doc."""

    length_min: float
    length_max: float
    speed_max: float
    accel_max: float
    base_joint_angle_max: float
    plate_joint_angle_max: float
    inverse_condition_min: float = 0.0
    stroke_margin: float = 0.0

    @property
    def soft_length_min(self) -> float:
        """The shortest leg command (m): length_min + stroke_margin."""
        return self.length_min + self.stroke_margin

    @property
    def soft_length_max(self) -> float:
        """The longest leg command (m): length_max - stroke_margin."""
        return self.length_max - self.stroke_margin

    def __post_init__(self):
        for name in ("length_min", "length_max", "speed_max", "accel_max", "base_joint_angle_max", "plate_joint_angle_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"limits.{name}: must be > 0 (got {value})")
        if not self.length_max > self.length_min:
            raise ValueError(f"limits.length_max: must be > length_min (got {self.length_max} <= {self.length_min})")
        for name in ("base_joint_angle_max", "plate_joint_angle_max"):
            if not getattr(self, name) < math.pi:
                raise ValueError(f"limits.{name}: must be < pi rad (got {getattr(self, name)})")
        if not 0.0 <= self.inverse_condition_min < 1.0:
            raise ValueError(f"limits.inverse_condition_min: must be in [0, 1) (got {self.inverse_condition_min})")
        if not (math.isfinite(self.stroke_margin) and 0.0 <= self.stroke_margin < 0.5 * (self.length_max - self.length_min)):
            raise ValueError(
                f"limits.stroke_margin: must be >= 0 m and below half the stroke {0.5 * (self.length_max - self.length_min):.6g} m "
                f"(got {self.stroke_margin})"
            )

    def as_array(self, dt: float) -> np.ndarray:
        """The kernels' ``lim`` array for loop step ``dt`` (s)."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt: must be > 0 s (got {dt})")
        lim = np.empty(NLIM)
        lim[LIM_LENGTH_MIN] = self.length_min
        lim[LIM_LENGTH_MAX] = self.length_max
        lim[LIM_SPEED_MAX] = self.speed_max
        lim[LIM_ACCEL_MAX] = self.accel_max
        lim[LIM_BASE_JOINT_MAX] = self.base_joint_angle_max
        lim[LIM_PLATE_JOINT_MAX] = self.plate_joint_angle_max
        lim[LIM_INV_COND_MIN] = self.inverse_condition_min
        lim[LIM_DT] = dt
        lim[LIM_STROKE_MARGIN] = self.stroke_margin
        return lim


@dataclass(frozen=True, eq=False)
class PoseCheck:
    """Result of :func:`check_pose`: ``ok`` iff ``flags`` == 0; ``reasons`` in words."""

    ok: bool
    flags: int
    lengths: np.ndarray
    base_joint_angles: np.ndarray
    plate_joint_angles: np.ndarray
    inverse_condition: float
    reasons: tuple[str, ...]


def describe_pose_flags(flags: int, values: np.ndarray, limits: PlatformLimits) -> tuple[str, ...]:
    """Human-readable reasons for POSE_* ``flags`` with the offending values (from pose_check)."""
    reasons = []
    L = values[POSE_VALUES.span("lengths")]
    if flags & POSE_LENGTH_MIN:
        i = int(np.argmin(L))
        reasons.append(f"leg {i} length {L[i]:.6g} m < length_min + stroke_margin {limits.soft_length_min:.6g} m")
    if flags & POSE_LENGTH_MAX:
        i = int(np.argmax(L))
        reasons.append(f"leg {i} length {L[i]:.6g} m > length_max - stroke_margin {limits.soft_length_max:.6g} m")
    for flag, block, lim_value, label in (
        (POSE_BASE_JOINT, "base_joint_angles", limits.base_joint_angle_max, "base"),
        (POSE_PLATE_JOINT, "plate_joint_angles", limits.plate_joint_angle_max, "plate"),
    ):
        if flags & flag:
            ang = values[POSE_VALUES.span(block)]
            i = int(np.argmax(ang))
            reasons.append(f"leg {i} {label} joint angle {math.degrees(ang[i]):.4g} deg > {math.degrees(lim_value):.4g} deg")
    if flags & POSE_SINGULAR:
        reasons.append(f"inverse condition {values[PV_INV_COND]:.4g} < inverse_condition_min {limits.inverse_condition_min:.4g}")
    return tuple(reasons)


def check_pose(geometry: StewartGeometry, limits: PlatformLimits, p_GP_G, R_GP) -> PoseCheck:
    """Is the pose (p_GP_G (3,) m in G, R_GP (3, 3)) inside the workspace? With the values checked."""
    values = np.empty(NPV)
    lim = limits.as_array(1.0)
    flags = int(pose_check(geometry.geo, lim, as_vector3("p_GP_G", p_GP_G), as_rotation("R_GP", R_GP), np.empty(NWS), values))
    return PoseCheck(
        flags == 0,
        flags,
        values[POSE_VALUES.span("lengths")].copy(),
        values[POSE_VALUES.span("base_joint_angles")].copy(),
        values[POSE_VALUES.span("plate_joint_angles")].copy(),
        float(values[PV_INV_COND]),
        describe_pose_flags(flags, values, limits),
    )


def limit_leg_commands(lim: np.ndarray, commands, initial_legs) -> tuple[np.ndarray, np.ndarray, int]:
    """Run the limiter over a command sequence (n, 6) m from rest at ``initial_legs`` (6,) m.

    Returns (outputs (n, 6) m, reports (n, NREP), OR of all flags).
    """
    cmds = np.ascontiguousarray(commands, dtype=np.float64)
    if cmds.ndim != 2 or cmds.shape[1] != 6:
        raise ValueError(f"commands: must have shape (n, 6) (got {cmds.shape})")
    state = np.empty(NLS)
    limiter_reset(state, np.ascontiguousarray(initial_legs, dtype=np.float64))
    out = np.empty_like(cmds)
    rep = np.empty((cmds.shape[0], NREP))
    flags = int(limiter_run(np.ascontiguousarray(lim, dtype=np.float64), state, cmds, out, rep))
    return out, rep, flags
