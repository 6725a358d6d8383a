"""Stewart platform geometry: a general 6-6 platform and the symmetric layout builder.

Frames (docs/conventions.md): the base is fixed in the static frame G, the moving plate is the
frame P with its origin at the centre of the plate's top surface. Leg i joins base joint
centre ``a_i`` (given in G) to plate joint centre ``b_i`` (given in P). At a pose
``(p_GP_G, R_GP)`` the leg vector is ``d_i = p_GP_G + R_GP b_i - a_i`` (in G), the leg length
``L_i = |d_i|`` and the leg direction ``u_i = d_i / L_i`` (base to plate).

Each joint also has an axis, a unit vector along the leg direction at the centre of the
joint's angular range (base axes in G, plate axes in P, both pointing from base towards
plate); the joint angle is the angle between the leg and that axis.

The compiled kernels take the geometry as one flat float64 array ``geo``, layout :data:`GEO`
(joint i, coordinate k of a block at ``block + 3*i + k``). Its characteristic length makes the
Jacobian's rotation columns commensurate with its translation columns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sdhs.layout import AXES, Block, Layout, scalar

#: Column suffixes of a (6, 3) joint block stored row-major: ``0x, 0y, 0z, 1x, ...``.
_JOINT_COMPONENTS = tuple(f"{i}{c}" for i in range(6) for c in AXES)

GEO = Layout(
    "platform.geo",
    [
        Block("base", 18, "m", "G", "base joint centres a_i (6x3, row-major)", _JOINT_COMPONENTS),
        Block("plate", 18, "m", "P", "plate joint centres b_i (6x3, row-major)", _JOINT_COMPONENTS),
        Block("base_axis", 18, "-", "G", "base joint axes, unit, base towards plate (6x3, row-major)", _JOINT_COMPONENTS),
        Block("plate_axis", 18, "-", "P", "plate joint axes, unit, base towards plate (6x3, row-major)", _JOINT_COMPONENTS),
        scalar("char_length", "m", "RMS distance of the plate joints from their centroid; scales the Jacobian's rotation columns"),
    ],
    doc="Stewart platform geometry, built by StewartGeometry",
)
GEO_BASE = GEO.at("base")
GEO_PLATE = GEO.at("plate")
GEO_BASE_AXIS = GEO.at("base_axis")
GEO_PLATE_AXIS = GEO.at("plate_axis")
GEO_CHAR_LENGTH = GEO.at("char_length")
NGEO = GEO.size

#: Two joint points closer than this fraction of the layout's size count as coincident.
DISTINCT_REL_TOL = 1e-6
#: A point set whose second principal extent is below this fraction of its first is collinear.
COLLINEAR_REL_TOL = 1e-6


def _as_points(name: str, value) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a (6, 3) array of numbers ({exc})") from None
    if arr.shape != (6, 3):
        raise ValueError(f"{name}: must have shape (6, 3) (got {arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite (got {arr.tolist()})")
    return arr


def _check_point_set(name: str, pts: np.ndarray) -> None:
    centred = pts - pts.mean(axis=0)
    size = float(np.max(np.linalg.norm(centred, axis=1)))
    if size <= 0.0:
        raise ValueError(f"{name}: all six points coincide")
    for i in range(6):
        for j in range(i + 1, 6):
            dist = float(np.linalg.norm(pts[i] - pts[j]))
            if dist <= DISTINCT_REL_TOL * size:
                raise ValueError(f"{name}: points {i} and {j} coincide (distance {dist:.3g} m)")
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] <= COLLINEAR_REL_TOL * sv[0]:
        raise ValueError(f"{name}: the six points are collinear (a degenerate platform)")


def _as_axes(name: str, value) -> np.ndarray:
    arr = _as_points(name, value)
    norms = np.linalg.norm(arr, axis=1)
    if np.any(norms < 1e-12):
        i = int(np.argmin(norms))
        raise ValueError(f"{name}: axis {i} has zero length")
    return arr / norms[:, None]


@dataclass(frozen=True, eq=False)
class StewartGeometry:
    """A general 6-6 Stewart platform: leg i joins ``base_G[i]`` to ``plate_P[i]``.

    ``base_G`` (6, 3): base joint centres in G (m). ``plate_P`` (6, 3): plate joint centres in
    P (m; P's origin is the centre of the plate's top surface). ``base_axis_G`` and
    ``plate_axis_P`` (6, 3): joint axes (normalised here; default +x, the plate normal).

    Validated on construction (shapes, finite, six distinct and not collinear points on each
    side); the arrays are read-only. ``geo`` is the flat array the compiled kernels take.
    """

    base_G: np.ndarray
    plate_P: np.ndarray
    base_axis_G: np.ndarray | None = None
    plate_axis_P: np.ndarray | None = None

    def __post_init__(self):
        base = _as_points("geometry.base_G", self.base_G)
        plate = _as_points("geometry.plate_P", self.plate_P)
        _check_point_set("geometry.base_G", base)
        _check_point_set("geometry.plate_P", plate)
        x_axes = np.tile([1.0, 0.0, 0.0], (6, 1))
        base_axis = x_axes if self.base_axis_G is None else _as_axes("geometry.base_axis_G", self.base_axis_G)
        plate_axis = x_axes if self.plate_axis_P is None else _as_axes("geometry.plate_axis_P", self.plate_axis_P)
        centred = plate - plate.mean(axis=0)
        char_length = float(np.sqrt(np.mean(np.sum(centred * centred, axis=1))))
        geo = np.empty(NGEO)
        geo[GEO.span("base")] = base.ravel()
        geo[GEO.span("plate")] = plate.ravel()
        geo[GEO.span("base_axis")] = base_axis.ravel()
        geo[GEO.span("plate_axis")] = plate_axis.ravel()
        geo[GEO_CHAR_LENGTH] = char_length
        for arr in (base, plate, base_axis, plate_axis, geo):
            arr.setflags(write=False)
        object.__setattr__(self, "base_G", base)
        object.__setattr__(self, "plate_P", plate)
        object.__setattr__(self, "base_axis_G", base_axis)
        object.__setattr__(self, "plate_axis_P", plate_axis)
        object.__setattr__(self, "char_length", char_length)
        object.__setattr__(self, "geo", geo)

    char_length: float = field(init=False, default=0.0)
    geo: np.ndarray = field(init=False, default=None, repr=False)

    def __repr__(self) -> str:
        return (
            "StewartGeometry(base_G=" + np.array2string(self.base_G, precision=4, separator=", ")
            + ", plate_P=" + np.array2string(self.plate_P, precision=4, separator=", ") + ")"
        )


def symmetric_layout_points(radius: float, pair_angle_deg: float, pair_centre_offset_deg: float, x: float, name: str) -> np.ndarray:
    """Six points in pairs on a circle of ``radius`` in the plane x = const.

    Pair k (k = 0, 1, 2) is centred at the polar angle ``120 k + pair_centre_offset_deg`` (deg,
    measured in the y-z plane from +y towards +z); its two points lie ``pair_angle_deg / 2`` on
    either side. Returned in the order (pair 0 -, pair 0 +, pair 1 -, pair 1 +, pair 2 -, pair 2 +).
    """
    if not radius > 0.0:
        raise ValueError(f"{name}: radius must be > 0 (got {radius})")
    pts = np.empty((6, 3))
    half = math.radians(pair_angle_deg) / 2.0
    for k in range(3):
        centre = math.radians(120.0 * k + pair_centre_offset_deg)
        for j, sign in enumerate((-1.0, 1.0)):
            ang = centre + sign * half
            pts[2 * k + j] = (x, radius * math.cos(ang), radius * math.sin(ang))
    return pts


def symmetric_geometry(
    base_radius: float,
    plate_radius: float,
    base_pair_angle_deg: float,
    plate_pair_angle_deg: float,
    home_height: float,
    plate_joint_depth: float = 0.0,
    base_joint_height: float = 0.0,
) -> StewartGeometry:
    """The usual semi-regular hexagon layout, plate normal along +x_G.

    Base joints: pairs centred at polar angles 0, 120, 240 deg (in G's y-z plane, from +y
    towards +z) on a circle of ``base_radius`` at x = ``base_joint_height``, the two joints of a
    pair ``base_pair_angle_deg`` apart. Plate joints: pairs centred at 60, 180, 300 deg on a
    circle of ``plate_radius`` at x_P = ``-plate_joint_depth`` (below the plate's top surface),
    ``plate_pair_angle_deg`` apart. Legs zig-zag: leg 2k joins the lower base joint of base pair
    k to the upper plate joint of plate pair k-1, leg 2k+1 the upper base joint of pair k to the
    lower plate joint of plate pair k.

    ``home_height`` (m): x of P's origin at home (R_GP = I). The joint axes are the leg
    directions at home, so that the joint angles are zero there.
    """
    if not 0.0 < base_pair_angle_deg < 120.0:
        raise ValueError(f"geometry.base_pair_angle_deg: must be in (0, 120) deg (got {base_pair_angle_deg})")
    if not 0.0 < plate_pair_angle_deg < 120.0:
        raise ValueError(f"geometry.plate_pair_angle_deg: must be in (0, 120) deg (got {plate_pair_angle_deg})")
    if plate_joint_depth < 0.0:
        raise ValueError(f"geometry.plate_joint_depth: must be >= 0 (got {plate_joint_depth})")
    if not home_height - plate_joint_depth > base_joint_height:
        raise ValueError(
            "geometry.home_height: the plate joints must lie above the base joints at home "
            f"(got home_height {home_height} - plate_joint_depth {plate_joint_depth} <= base_joint_height {base_joint_height})"
        )
    base = symmetric_layout_points(base_radius, base_pair_angle_deg, 0.0, base_joint_height, "geometry.base_radius")
    plate_pairs = symmetric_layout_points(plate_radius, plate_pair_angle_deg, 60.0, -plate_joint_depth, "geometry.plate_radius")
    plate = np.empty((6, 3))
    for k in range(3):
        plate[2 * k] = plate_pairs[2 * ((k - 1) % 3) + 1]  # upper joint of plate pair k-1
        plate[2 * k + 1] = plate_pairs[2 * k]  # lower joint of plate pair k
    p_home = np.array([home_height, 0.0, 0.0])
    legs = p_home + plate - base
    axes = legs / np.linalg.norm(legs, axis=1)[:, None]
    return StewartGeometry(base, plate, base_axis_G=axes, plate_axis_P=axes)
