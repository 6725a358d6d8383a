"""The platform as one frozen object, and the paper-sized default platform.

:class:`Platform` bundles the geometry, limits, servo parameters, forward kinematics
options and home pose, with the flat float64 arrays the compiled kernels take (``geo``,
``lim``, ``servo_p``, ``fko``). It is built once from the scenario (``PlatformSpec.build()``) or
by :func:`paper_platform`.

The paper-sized defaults (docs/platform.md explains the numbers): the seed's docking moves
the plate from home to the first touch over >= 0.1 m along x_G, ending at 0.1 m/s, then
swings about 0.2 m along x_G, +-0.03 m along y_G and +-0.03 rad. The default platform covers
the box x_G in home +- 0.30 m, y_G and z_G +- 0.10 m, each rotation +- 5 deg (all at once)
inside every limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sdhs.platform.geometry import StewartGeometry, symmetric_geometry
from sdhs.platform.kinematics import NWS, FKOptions
from sdhs.platform.limits import NLS, PlatformLimits, check_pose, limiter_reset
from sdhs.platform.servo import ServoParams, servo_params, soft_stroke_margin

# ---- paper-sized defaults (single source for paper_platform() and the scenario schema) -----
PAPER_BASE_RADIUS = 1.0  #: m
PAPER_PLATE_RADIUS = 0.6  #: m
PAPER_BASE_PAIR_ANGLE_DEG = 20.0
PAPER_PLATE_PAIR_ANGLE_DEG = 20.0
PAPER_PLATE_JOINT_DEPTH = 0.1  #: m, plate joint centres below the plate's top surface
PAPER_BASE_JOINT_HEIGHT = 0.0  #: m
PAPER_HOME_HEIGHT = 1.8  #: m, x_G of P at home
PAPER_LENGTH_MIN = 1.38  #: m
PAPER_LENGTH_MAX = 2.28  #: m
PAPER_SPEED_MAX = 0.5  #: m/s, commands
PAPER_ACCEL_MAX = 10.0  #: m/s^2, commands
PAPER_BASE_JOINT_ANGLE_MAX_DEG = 30.0
PAPER_PLATE_JOINT_ANGLE_MAX_DEG = 30.0
PAPER_INVERSE_CONDITION_MIN = 0.1
PAPER_SERVO_BANDWIDTH_HZ = 15.0  #: -3 dB, assumed (typical hydraulic docking simulator: 10-20 Hz)
PAPER_SERVO_DAMPING_RATIO = 0.7  #: assumed
PAPER_SERVO_DELAY_MS = 2.0  #: assumed
PAPER_SERVO_SPEED_MAX = 0.6  #: m/s, valve saturation (above the command limit)
PAPER_END_STOP_MARGIN = 0.02  #: m, mechanical end stops beyond the command range
PAPER_SERVO_SUBSTEPS = 10
#: The workspace box the defaults are sized for: half-ranges about home.
PAPER_WORKSPACE_HALF_RANGE_M = (0.30, 0.10, 0.10)
PAPER_WORKSPACE_HALF_RANGE_DEG = 5.0


@dataclass(frozen=True, eq=False)
class Platform:
    """Constants of the Stewart platform, ready for the kernels (all SI, frames as in docs).

    ``home_p_GP_G`` (3,) m and ``home_R_GP`` (3, 3): the home pose; ``dt`` (s): the loop step
    the limiter and servo run at. Derived: ``geo``, ``lim``, ``servo_p``, ``fko`` flat arrays and
    ``home_legs`` (6,) m. Validated: the home pose lies inside the workspace, the servo's end
    stops lie outside the command range and the servo runs at ``dt``.
    """

    geometry: StewartGeometry
    limits: PlatformLimits
    servo: ServoParams
    fk_options: FKOptions
    home_p_GP_G: np.ndarray
    home_R_GP: np.ndarray
    dt: float
    lim: np.ndarray = field(init=False, repr=False)
    fko: np.ndarray = field(init=False, repr=False)
    home_legs: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        p = np.array(self.home_p_GP_G, dtype=np.float64)
        R = np.array(self.home_R_GP, dtype=np.float64)
        if abs(self.servo.dt - self.dt) > 1e-12:
            raise ValueError(f"servo.dt: must equal the loop step {self.dt} s (got {self.servo.dt})")
        if self.servo.end_stop_min > self.limits.length_min or self.servo.end_stop_max < self.limits.length_max:
            raise ValueError(
                "servo.end_stop_min: the end stops must lie outside the command range "
                f"(got [{self.servo.end_stop_min}, {self.servo.end_stop_max}] vs [{self.limits.length_min}, {self.limits.length_max}])"
            )
        chk = check_pose(self.geometry, self.limits, p, R)
        if not chk.ok:
            raise ValueError("home_height: the home pose is outside the workspace: " + "; ".join(chk.reasons))
        lim = self.limits.as_array(self.dt)
        fko = self.fk_options.as_array()
        for arr in (p, R, lim, fko, chk.lengths):
            arr.setflags(write=False)
        object.__setattr__(self, "home_p_GP_G", p)
        object.__setattr__(self, "home_R_GP", R)
        object.__setattr__(self, "lim", lim)
        object.__setattr__(self, "fko", fko)
        object.__setattr__(self, "home_legs", chk.lengths)

    @property
    def geo(self) -> np.ndarray:
        return self.geometry.geo

    @property
    def servo_p(self) -> np.ndarray:
        return self.servo.servo_p

    def new_limiter_state(self, legs=None) -> np.ndarray:
        """Limiter state at rest at ``legs`` (default: home)."""
        state = np.empty(NLS)
        limiter_reset(state, np.ascontiguousarray(self.home_legs if legs is None else legs, dtype=np.float64))
        return state

    def new_servo_state(self, legs=None) -> np.ndarray:
        """Servo state at rest at ``legs`` (default: home)."""
        return self.servo.new_state(self.home_legs if legs is None else legs)

    @staticmethod
    def new_workspace() -> np.ndarray:
        """Scratch array for the kinematics kernels."""
        return np.zeros(NWS)


def paper_limits() -> PlatformLimits:
    """The paper-sized default leg and joint limits (the PAPER_* constants; angles in rad; the soft
    stroke sized from the paper servo, as the scenario's ``stroke_margin: auto``)."""
    return PlatformLimits(
        length_min=PAPER_LENGTH_MIN,
        length_max=PAPER_LENGTH_MAX,
        speed_max=PAPER_SPEED_MAX,
        accel_max=PAPER_ACCEL_MAX,
        base_joint_angle_max=math.radians(PAPER_BASE_JOINT_ANGLE_MAX_DEG),
        plate_joint_angle_max=math.radians(PAPER_PLATE_JOINT_ANGLE_MAX_DEG),
        inverse_condition_min=PAPER_INVERSE_CONDITION_MIN,
        stroke_margin=soft_stroke_margin(PAPER_SERVO_BANDWIDTH_HZ, PAPER_SERVO_DAMPING_RATIO, PAPER_SERVO_SPEED_MAX, PAPER_SPEED_MAX),
    )


def paper_platform(dt: float = 1e-3) -> Platform:
    """The paper-sized default platform (the scenario's ``PlatformSpec()`` builds the same)."""
    geometry = symmetric_geometry(
        PAPER_BASE_RADIUS,
        PAPER_PLATE_RADIUS,
        PAPER_BASE_PAIR_ANGLE_DEG,
        PAPER_PLATE_PAIR_ANGLE_DEG,
        PAPER_HOME_HEIGHT,
        plate_joint_depth=PAPER_PLATE_JOINT_DEPTH,
        base_joint_height=PAPER_BASE_JOINT_HEIGHT,
    )
    servo = servo_params(
        PAPER_SERVO_BANDWIDTH_HZ,
        PAPER_SERVO_DAMPING_RATIO,
        PAPER_SERVO_DELAY_MS,
        PAPER_SERVO_SPEED_MAX,
        PAPER_LENGTH_MIN - PAPER_END_STOP_MARGIN,
        PAPER_LENGTH_MAX + PAPER_END_STOP_MARGIN,
        dt=dt,
        substeps=PAPER_SERVO_SUBSTEPS,
    )
    return Platform(
        geometry=geometry,
        limits=paper_limits(),
        servo=servo,
        fk_options=FKOptions(),
        home_p_GP_G=np.array([PAPER_HOME_HEIGHT, 0.0, 0.0]),
        home_R_GP=np.eye(3),
        dt=dt,
    )
