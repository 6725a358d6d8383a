"""Stewart platform: geometry, inverse/forward kinematics, Jacobian, limits, servo model, planner.

Public API (Python, validating, allocating):

* :class:`StewartGeometry`, :func:`symmetric_geometry`
* :func:`inverse_kinematics`, :func:`forward_kinematics` (-> :class:`FKResult`), :class:`FKOptions`,
  :func:`jacobian`, :func:`inverse_condition`, :func:`leg_unit_vectors`
* :class:`PlatformLimits`, :func:`check_pose` (-> :class:`PoseCheck`), :func:`limit_leg_commands`
* :class:`ServoParams`, :func:`servo_params`
* :func:`plan_approach` (-> :class:`ApproachPlan`, raises :class:`PlanError`)
* :class:`Platform`, :func:`paper_platform`

The compiled kernels underneath (allocation-free, flat float64 arrays) live in the modules:
``kinematics`` (ik_lengths, ik_legs, leg_jacobian, jacobian_inverse_condition, fk_solve),
``limits`` (pose_check, limiter_reset, limiter_step), ``servo`` (servo_reset, servo_step),
``leg_commands`` (location_to_leg_commands, pose_to_leg_commands). Each flat array's layout
is a :class:`sdhs.layout.Layout` beside its kernels (``geometry.GEO``, ``kinematics.FKO``,
``limits.LIM``, ``servo.SERVO_PARAMS``, ...).
"""

from sdhs.platform.geometry import StewartGeometry, symmetric_geometry
from sdhs.platform.kinematics import (
    FKOptions,
    FKResult,
    forward_kinematics,
    inverse_condition,
    inverse_kinematics,
    jacobian,
    leg_unit_vectors,
)
from sdhs.platform.leg_commands import leg_commands_from_location
from sdhs.platform.limits import PlatformLimits, PoseCheck, check_pose, limit_leg_commands
from sdhs.platform.model import Platform, paper_platform
from sdhs.platform.planner import ApproachPlan, PlanError, plan_approach
from sdhs.platform.servo import ServoParams, servo_params

__all__ = [
    "ApproachPlan",
    "FKOptions",
    "FKResult",
    "Platform",
    "PlanError",
    "PlatformLimits",
    "PoseCheck",
    "ServoParams",
    "StewartGeometry",
    "check_pose",
    "forward_kinematics",
    "inverse_condition",
    "inverse_kinematics",
    "jacobian",
    "leg_commands_from_location",
    "leg_unit_vectors",
    "limit_leg_commands",
    "paper_platform",
    "plan_approach",
    "servo_params",
    "symmetric_geometry",
]
