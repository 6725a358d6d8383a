"""Scenario section ``hil``: how the in-process HIL loop closes (docs/hil.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from sdhs.config.types import NonNegFloat, PosFloat, Strict


class CompensationSpec(Strict):
    """Delay compensation (docs/hil.md, "Delay compensation").

    ``prediction``: the SCU commands the pose the DCU will have ``horizon_ms`` later
    (second-order extrapolation of the DCU's motion). ``force_correction``: the DCU adds
    ``-K (p_dcu - p_actual)`` to the measured wrench while in contact, with the estimated
    contact stiffness ``stiffness`` (translational N/m along x, y, z of G, rotational N m/rad).
    """

    method: Literal["none", "prediction", "force_correction"] = "none"
    horizon_ms: NonNegFloat | None = Field(None, description="prediction horizon; default: the loop's known delay")
    stiffness: list[NonNegFloat] = Field([0.0] * 6, min_length=6, max_length=6)


class HilSpec(Strict):
    """The in-process HIL loop: DCU -> SCU -> platform -> mechanism -> sensor -> DCU."""

    platform_model: Literal["servo", "ideal"] = Field(
        "servo", description="servo: the hydraulic servo model; ideal: legs follow the commands exactly, after delay_ms"
    )
    delay_ms: NonNegFloat = Field(0.0, description="transport delay of the ideal platform (ms)")
    trigger_force: PosFloat = Field(5.0, description="|F| at the sensor that triggers the DCU at first touch (N)")
    approach_time: PosFloat = Field(3.0, description="time the planner takes from home to the initial pose (s)")
    cruise_time: PosFloat = Field(0.5, description="constant-velocity end of the approach (s)")
    compensation: CompensationSpec = CompensationSpec()
    max_e2e_delay_ms: PosFloat | None = Field(
        None,
        description="end-to-end delay (sensor sample -> leg command applied by the platform) that the loop's stability "
        "analysis assumed; the distributed units alarm above it (ms; default: two steps)",
    )
