"""Rotations (quaternion wxyz, the paper's Cardan y-z-x), skew, wrench and twist transfer."""

from sdhs.math.rotations import (
    R_from_cardan,
    quat_product,
    R_from_quat,
    cardan_from_R,
    quat_from_R,
    skew_matrix,
)
from sdhs.math.wrench import velocity_transferred, moment_transferred

__all__ = [
    "R_from_cardan",
    "quat_product",
    "R_from_quat",
    "cardan_from_R",
    "quat_from_R",
    "skew_matrix",
    "velocity_transferred",
    "moment_transferred",
]
