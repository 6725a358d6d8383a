"""Platform location -> leg commands: q = (p_GP_G, Phi) -> pose -> inverse kinematics -> limiter.

This is the SCU's per-step path. ``q`` (6,) is the DCU's platform location: p_GP_G (m, in G)
and Phi = (alpha, beta, gamma), the paper's Cardan angles of R_GP = Ry(beta) Rz(gamma) Rx(alpha)
(rad). The limiter (:mod:`sdhs.platform.limits`) guarantees the stroke, speed and acceleration
limits of the commands whatever q does, and reports what it changed.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sdhs.layout import Block, Layout, mat3
from sdhs.math.rotations import cardan_yzx_to_R
from sdhs.platform.kinematics import ik_lengths
from sdhs.platform.limits import NREP, limiter_step

LEG_COMMANDS_WS = Layout(
    "platform.leg_commands_ws",
    [
        Block("lengths", 6, "m", "", "leg lengths of the pose, before the limiter"),
        mat3("R_GP", "", "plate attitude from q's Cardan angles"),
    ],
    size=16,
    doc="scratch of location_to_leg_commands and pose_to_leg_commands",
)
LCW_LENGTHS = LEG_COMMANDS_WS.at("lengths")
LCW_R_GP = LEG_COMMANDS_WS.at("R_GP")
NLCW = LEG_COMMANDS_WS.size


@njit(cache=True, fastmath=False)
def pose_to_leg_commands(geo, lim, p_GP_G, R_GP, lim_state, ws, out_legs, out_report):
    """Pose (p_GP_G (3,) m, R_GP (3, 3)) -> limited leg commands ``out_legs`` (6,) m.

    ``lim_state`` the limiter state (updated), ``ws`` scratch (>= 6, region ``lengths`` of
    :data:`LEG_COMMANDS_WS`), ``out_report`` (NREP) as :func:`sdhs.platform.limits.limiter_step`;
    returns its flags (0 = not limited).
    """
    L = ws[LCW_LENGTHS : LCW_LENGTHS + 6]
    ik_lengths(geo, p_GP_G, R_GP, L)
    return limiter_step(lim, lim_state, L, out_legs, out_report)


@njit(cache=True, fastmath=False)
def location_to_leg_commands(geo, lim, q, lim_state, ws, out_legs, out_report):
    """Platform location q (6,) = (p_GP_G m, alpha, beta, gamma rad) -> limited leg commands (6,) m.

    ``ws`` scratch (>= :data:`NLCW`, regions :data:`LEG_COMMANDS_WS`). Returns the limiter's
    flags (0 = not limited).
    """
    R = ws[LCW_R_GP : LCW_R_GP + 9].reshape((3, 3))
    cardan_yzx_to_R(q[3], q[4], q[5], R)
    return pose_to_leg_commands(geo, lim, q[0:3], R, lim_state, ws, out_legs, out_report)


def leg_commands_from_location(platform, q, lim_state) -> tuple[np.ndarray, np.ndarray, int]:
    """Python convenience over :func:`location_to_leg_commands` for one step; returns (legs, report, flags)."""
    qa = np.ascontiguousarray(q, dtype=np.float64)
    if qa.shape != (6,):
        raise ValueError(f"q: must have shape (6,) (got {qa.shape})")
    legs = np.empty(6)
    report = np.empty(NREP)
    flags = int(location_to_leg_commands(platform.geo, platform.lim, qa, lim_state, np.empty(NLCW), legs, report))
    return legs, report, flags
