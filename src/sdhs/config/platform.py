"""Scenario schema of the ``platform`` section: the Stewart platform of the docking simulator.

Defaults are the paper-sized platform (:mod:`sdhs.platform.model`, docs/platform.md). The
layout is either the usual symmetric one (``type: symmetric``, radii and pair angles) or
explicit joint coordinates (``type: explicit``, ``base_G`` and ``plate_P``, each six points).
``build()`` validates the whole section and returns the frozen :class:`sdhs.platform.Platform`.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

from pydantic import Field, field_validator, model_validator

from sdhs.config.types import NonNegFloat, PosFloat, Strict, Vec3, number_or_word
from sdhs.platform import model as stewart_model

Points6 = Annotated[list[Vec3], Field(min_length=6, max_length=6)]
AngleDeg = Annotated[float, Field(gt=0.0, lt=180.0)]


class SymmetricLayoutSpec(Strict):
    """Semi-regular hexagon layout (sdhs.platform.symmetric_geometry); joint axes = leg directions at home."""

    type: Literal["symmetric"] = "symmetric"
    base_radius: PosFloat = stewart_model.PAPER_BASE_RADIUS
    plate_radius: PosFloat = stewart_model.PAPER_PLATE_RADIUS
    base_pair_angle_deg: Annotated[float, Field(gt=0.0, lt=120.0)] = stewart_model.PAPER_BASE_PAIR_ANGLE_DEG
    plate_pair_angle_deg: Annotated[float, Field(gt=0.0, lt=120.0)] = stewart_model.PAPER_PLATE_PAIR_ANGLE_DEG
    plate_joint_depth: NonNegFloat = stewart_model.PAPER_PLATE_JOINT_DEPTH
    base_joint_height: float = stewart_model.PAPER_BASE_JOINT_HEIGHT


class ExplicitLayoutSpec(Strict):
    """Six base joint centres in G and six plate joint centres in P (m); leg i joins base_G[i] to plate_P[i].

    Joint axes (unit vectors along the leg at the centre of each joint's range; base in G,
    plate in P) default to the leg directions at home.
    """

    type: Literal["explicit"] = "explicit"
    base_G: Points6
    plate_P: Points6
    base_axis_G: Points6 | None = None
    plate_axis_P: Points6 | None = None


class PlatformLimitsSpec(Strict):
    """Leg command limits and the workspace's joint-angle and conditioning limits."""

    length_min: PosFloat = stewart_model.PAPER_LENGTH_MIN
    length_max: PosFloat = stewart_model.PAPER_LENGTH_MAX
    speed_max: PosFloat = stewart_model.PAPER_SPEED_MAX
    accel_max: PosFloat = stewart_model.PAPER_ACCEL_MAX
    base_joint_angle_max_deg: AngleDeg = stewart_model.PAPER_BASE_JOINT_ANGLE_MAX_DEG
    plate_joint_angle_max_deg: AngleDeg = stewart_model.PAPER_PLATE_JOINT_ANGLE_MAX_DEG
    inverse_condition_min: Annotated[float, Field(ge=0.0, lt=1.0)] = stewart_model.PAPER_INVERSE_CONDITION_MIN
    #: the soft stroke: commands stay this far (m) inside [length_min, length_max]; "auto" = the
    #: servo's overshoot bound at the command speed limit (sdhs.platform.servo.overshoot_bound)
    stroke_margin: float | str = "auto"

    @field_validator("stroke_margin", mode="before")
    @classmethod
    def _margin(cls, v):
        return number_or_word(v, ("auto",), lambda x: x >= 0.0, "a length >= 0 (m) or auto")

    @model_validator(mode="after")
    def _check_range(self):
        if not self.length_max > self.length_min:
            raise ValueError(
                f"platform.limits.length_max: must be > length_min (got {self.length_max} <= {self.length_min})"
            )
        return self


class ServoSpec(Strict):
    """Hydraulic actuator servo model; bandwidth is the -3 dB frequency of each leg's closed loop."""

    bandwidth_hz: PosFloat = stewart_model.PAPER_SERVO_BANDWIDTH_HZ
    damping_ratio: PosFloat = stewart_model.PAPER_SERVO_DAMPING_RATIO
    delay_ms: NonNegFloat = stewart_model.PAPER_SERVO_DELAY_MS
    speed_max: PosFloat = stewart_model.PAPER_SERVO_SPEED_MAX
    end_stop_margin: NonNegFloat = stewart_model.PAPER_END_STOP_MARGIN
    substeps: Annotated[int, Field(ge=1, le=1000)] = stewart_model.PAPER_SERVO_SUBSTEPS


class ForwardKinematicsSpec(Strict):
    """Damped Newton forward kinematics (sdhs.platform.kinematics.fk_solve)."""

    max_iterations: Annotated[int, Field(ge=1)] = 50
    tol_length: PosFloat = 1e-12
    tol_step: PosFloat = 1e-10
    max_step_position: PosFloat = 0.05
    max_step_rotation: PosFloat = 0.05


Layout = Annotated[Union[SymmetricLayoutSpec, ExplicitLayoutSpec], Field(discriminator="type")]


class PlatformSpec(Strict):
    """The ``platform`` section. Home pose: R_GP = I, p_GP_G = (home_height, 0, 0)."""

    layout: Layout = Field(default_factory=SymmetricLayoutSpec)
    home_height: PosFloat = stewart_model.PAPER_HOME_HEIGHT
    limits: PlatformLimitsSpec = Field(default_factory=PlatformLimitsSpec)
    servo: ServoSpec = Field(default_factory=ServoSpec)
    forward_kinematics: ForwardKinematicsSpec = Field(default_factory=ForwardKinematicsSpec)

    @model_validator(mode="after")
    def _check_buildable(self):
        self.build()
        return self

    def build(self, dt_ns: int = 1_000_000) -> stewart_model.Platform:
        """The frozen :class:`sdhs.platform.Platform` for loop step ``dt_ns`` (ns).

        Raises ValueError with a message starting with the field path (``platform.…``).
        """
        import numpy as np

        from sdhs.platform.geometry import StewartGeometry, symmetric_geometry
        from sdhs.platform.kinematics import FKOptions
        from sdhs.platform.limits import PlatformLimits
        from sdhs.platform.servo import servo_params, soft_stroke_margin

        if int(dt_ns) != dt_ns or dt_ns <= 0:
            raise ValueError(f"dt_ns: must be a positive integer (got {dt_ns})")
        dt = dt_ns * 1e-9
        lay = self.layout
        try:
            if lay.type == "symmetric":
                geometry = symmetric_geometry(
                    lay.base_radius,
                    lay.plate_radius,
                    lay.base_pair_angle_deg,
                    lay.plate_pair_angle_deg,
                    self.home_height,
                    plate_joint_depth=lay.plate_joint_depth,
                    base_joint_height=lay.base_joint_height,
                )
            else:
                base = np.array(lay.base_G, dtype=float)
                plate = np.array(lay.plate_P, dtype=float)
                legs = np.array([self.home_height, 0.0, 0.0]) + plate - base
                norms = np.linalg.norm(legs, axis=1)
                if np.any(norms <= 0.0):
                    raise ValueError("geometry.plate_P: a leg has zero length at home")
                home_axes = legs / norms[:, None]
                geometry = StewartGeometry(
                    base,
                    plate,
                    base_axis_G=home_axes if lay.base_axis_G is None else lay.base_axis_G,
                    plate_axis_P=home_axes if lay.plate_axis_P is None else lay.plate_axis_P,
                )
        except ValueError as exc:
            raise ValueError("platform.layout." + str(exc).removeprefix("geometry.")) from None
        lm = self.limits
        sv = self.servo
        fk = self.forward_kinematics
        try:
            margin = lm.stroke_margin
            if margin == "auto":
                margin = soft_stroke_margin(sv.bandwidth_hz, sv.damping_ratio, sv.speed_max, lm.speed_max)
            limits = PlatformLimits(
                length_min=lm.length_min,
                length_max=lm.length_max,
                speed_max=lm.speed_max,
                accel_max=lm.accel_max,
                base_joint_angle_max=math.radians(lm.base_joint_angle_max_deg),
                plate_joint_angle_max=math.radians(lm.plate_joint_angle_max_deg),
                inverse_condition_min=lm.inverse_condition_min,
                stroke_margin=margin,
            )
            servo = servo_params(
                sv.bandwidth_hz,
                sv.damping_ratio,
                sv.delay_ms,
                sv.speed_max,
                lm.length_min - sv.end_stop_margin,
                lm.length_max + sv.end_stop_margin,
                dt=dt,
                substeps=sv.substeps,
            )
            fk_options = FKOptions(fk.max_iterations, fk.tol_length, fk.tol_step, fk.max_step_position, fk.max_step_rotation)
            return stewart_model.Platform(
                geometry=geometry,
                limits=limits,
                servo=servo,
                fk_options=fk_options,
                home_p_GP_G=np.array([self.home_height, 0.0, 0.0]),
                home_R_GP=np.eye(3),
                dt=dt,
            )
        except ValueError as exc:
            msg = str(exc)
            if msg.startswith("fk."):
                msg = "forward_kinematics." + msg.removeprefix("fk.")
            raise ValueError("platform." + msg) from None
