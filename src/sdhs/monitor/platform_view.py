"""Geometry of the schematic 3D view: the platform's base and plate joints, the legs, the probe axis.

The plate pose comes from the telemetry (``p_GP_G_*`` and the Cardan angles ``phi_*``; the plate
carries B with R_BP = I, so R_GP = R_GB, docs/conventions.md). The joint layout comes from the
source's schema meta (``platform_geometry``: ``{"base_G": 6x3, "plate_P": 6x3}``), else from a
resolved scenario's ``platform.layout``, else the paper-sized default platform. All in G, metres.
"""

from __future__ import annotations

import math

import numpy as np

PROBE_AXIS_LENGTH = 0.5  #: m, drawn from P along the plate normal x_P


class PlatformView:
    """Base joints ``base_G`` (6, 3) and plate joints ``plate_P`` (6, 3) of the drawn platform."""

    def __init__(self, base_G, plate_P, origin: str):
        self.base_G = np.asarray(base_G, dtype=np.float64).reshape(6, 3)
        self.plate_P = np.asarray(plate_P, dtype=np.float64).reshape(6, 3)
        self.origin = origin  #: where the layout came from (shown under the view)

    @classmethod
    def from_documents(cls, meta: dict | None = None, scenario: dict | None = None) -> "PlatformView":
        """The view of the first usable layout: the schema meta's ``platform_geometry``, else the
        resolved scenario's ``platform.layout`` (explicit, or symmetric at its ``home_height``),
        else the paper-sized default platform. A malformed layout is skipped, not raised."""
        geo = (meta or {}).get("platform_geometry")
        if isinstance(geo, dict):
            try:
                return cls(geo["base_G"], geo["plate_P"], "schema meta")
            except (KeyError, ValueError, TypeError):
                pass
        layout = ((scenario or {}).get("platform") or {}).get("layout")
        home = ((scenario or {}).get("platform") or {}).get("home_height")
        if isinstance(layout, dict):
            try:
                if layout.get("type") == "explicit":
                    return cls(layout["base_G"], layout["plate_P"], "scenario platform.layout")
                g = _symmetric(layout, home)
                return cls(g.base_G, g.plate_P, "scenario platform.layout")
            except (KeyError, ValueError, TypeError):
                pass
        g = _symmetric({}, None)
        return cls(g.base_G, g.plate_P, "paper-sized default platform")

    def plate_joints_G(self, p_GP_G, phi) -> np.ndarray | None:
        """Plate joint centres in G (6, 3) for plate position ``p_GP_G`` (3,) m and ``phi`` (3,) rad."""
        from sdhs.math.rotations import R_from_cardan

        vals = [*p_GP_G, *phi]
        if len(vals) != 6 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            return None
        R_GP = R_from_cardan(phi)
        return np.asarray(p_GP_G, dtype=np.float64) + self.plate_P @ R_GP.T

    def pose(self, p_GP_G, phi) -> dict | None:
        """JSON-ready drawing of one pose: plate joints, P, the probe axis tip (all in G)."""
        joints = self.plate_joints_G(p_GP_G, phi)
        if joints is None:
            return None
        from sdhs.math.rotations import R_from_cardan

        x_P_in_G = R_from_cardan(phi)[:, 0]
        p = np.asarray(p_GP_G, dtype=np.float64)
        return {
            "plate_G": joints.tolist(),
            "P_G": p.tolist(),
            "probe_tip_G": (p + PROBE_AXIS_LENGTH * x_P_in_G).tolist(),
        }

    def static(self) -> dict:
        return {"base_G": self.base_G.tolist(), "origin": self.origin}


def _symmetric(layout: dict, home_height):
    from sdhs.platform import model as stewart_model
    from sdhs.platform.geometry import symmetric_geometry

    return symmetric_geometry(
        float(layout.get("base_radius", stewart_model.PAPER_BASE_RADIUS)),
        float(layout.get("plate_radius", stewart_model.PAPER_PLATE_RADIUS)),
        float(layout.get("base_pair_angle_deg", stewart_model.PAPER_BASE_PAIR_ANGLE_DEG)),
        float(layout.get("plate_pair_angle_deg", stewart_model.PAPER_PLATE_PAIR_ANGLE_DEG)),
        float(home_height if home_height is not None else stewart_model.PAPER_HOME_HEIGHT),
        plate_joint_depth=float(layout.get("plate_joint_depth", stewart_model.PAPER_PLATE_JOINT_DEPTH)),
        base_joint_height=float(layout.get("base_joint_height", stewart_model.PAPER_BASE_JOINT_HEIGHT)),
    )
