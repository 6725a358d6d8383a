"""Scenario section ``hil``: how the in-process HIL loop closes (docs/hil.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from sdhs.config.types import NonNegFloat, PosFloat, Strict, number_or_word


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


class SafeStopSpec(Strict):
    """The SCU's safe stop after contact (docs/distributed.md, "Safe stop"): hold the pose for
    ``hold_time``, unload by following the measured wrench with the damper admittance
    1 / ``unload_damping`` (at most ``unload_speed_max``) until |F| <= ``unloaded_force`` and |M| <=
    ``unloaded_torque`` for ``unloaded_dwell``, then retract towards home at ``retract_speed``;
    a pull above ``retract_force`` while retracting means the mechanism holds the plate
    (latched): the SCU then follows it compliantly and stays holding."""

    hold_time: NonNegFloat = Field(0.1, description="time the pose is held before unloading (s)")
    unload_damping: list[PosFloat] = Field(
        [1.0e4, 4.0e3], min_length=2, max_length=2,
        description="damping of the compliant following: translational N s/m, rotational N m s/rad",
    )
    unload_speed_max: list[PosFloat] = Field(
        [0.1, 0.1], min_length=2, max_length=2, description="largest plate speed while unloading: m/s, rad/s"
    )
    unloaded_force: PosFloat = Field(30.0, description="|F| at or below which the mechanism counts as unloaded (N)")
    unloaded_torque: PosFloat = Field(30.0, description="|M| at or below which it counts as unloaded (N m)")
    unloaded_dwell: NonNegFloat = Field(0.1, description="time both must stay at or below their limits (s)")
    unload_timeout: PosFloat = Field(10.0, description="unloading longer than this: stay holding, compliantly (s)")
    retract_speed: PosFloat = Field(0.05, description="speed of the compliant retraction towards home (m/s)")
    retract_distance: PosFloat = Field(0.05, description="retraction without a pull after which the mechanism is clear: park (m)")
    retract_force: PosFloat = Field(150.0, description="|F| while retracting that means the mechanism is latched (N)")


#: The IDSS soft-capture system's interface load limits (IDSS IDD, soft capture: compression,
#: tension, shear (N), bending, torsion (N m)): the rating of the soft-capture class of mechanism
#: the paper's probe/cone stands for, and the defaults of ``hil.limits`` (docs/hil.md).
IDSS_SOFT_CAPTURE_LOADS = {"compression_N": 3500.0, "tension_N": 3900.0, "shear_N": 3200.0, "bending_N_m": 2800.0,
                           "torsion_N_m": 1500.0}


class LimitsSpec(Strict):
    """Runaway detection (docs/hil.md, "Runaway detection"): the loop stops safely when a load of
    the measured wrench at S in S (compression -F_x, tension F_x, shear |F_y, F_z|, bending
    |M_y, M_z|, torsion |M_x|, as ``sdhs.campaign.outcome.interface_loads``) exceeds its limit, or
    the loop's energy E_loop (the passivity observer) exceeds ``energy_J``. null = that limit off;
    ``enabled: false`` = no detection at all."""

    enabled: bool = Field(True, description="detect runaways (false: none of the limits below)")
    compression_N: PosFloat | None = Field(IDSS_SOFT_CAPTURE_LOADS["compression_N"], description="largest compression -F_x (N)")
    tension_N: PosFloat | None = Field(IDSS_SOFT_CAPTURE_LOADS["tension_N"], description="largest tension F_x (N)")
    shear_N: PosFloat | None = Field(IDSS_SOFT_CAPTURE_LOADS["shear_N"], description="largest shear |F_y, F_z| (N)")
    bending_N_m: PosFloat | None = Field(IDSS_SOFT_CAPTURE_LOADS["bending_N_m"], description="largest bending |M_y, M_z| (N m)")
    torsion_N_m: PosFloat | None = Field(IDSS_SOFT_CAPTURE_LOADS["torsion_N_m"], description="largest torsion |M_x| (N m)")
    energy_J: float | str | None = Field(
        "auto", description="largest energy the loop may create, E_loop (J); auto: the approach's kinetic energy "
        "1/2 mu v^2 (mu the reduced mass), at least 1 J"
    )

    @field_validator("energy_J", mode="before")
    @classmethod
    def _energy(cls, v):
        return number_or_word(v, (None, "auto"), lambda x: x > 0.0, "a number > 0 (J), auto or null")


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
    passivity: Literal["observer", "controller", "off"] = Field(
        "observer",
        description="observer: the energy observer E_loop only; controller: the observer and the time-domain passivity "
        "controller (a damper on the virtual bodies that removes the energy the loop creates, its force at most the "
        "measured one); off: neither (E_loop not integrated, hil.limits.energy_J not checked) (docs/hil.md)",
    )
    safe_stop: SafeStopSpec = SafeStopSpec()
    limits: LimitsSpec = LimitsSpec()
    @field_validator("passivity", mode="before")
    @classmethod
    def _passivity_off(cls, v):
        # YAML 1.1 reads a bare `off` as false: that is the word meant
        return "off" if v is False else v

    max_e2e_delay_ms: PosFloat | None = Field(
        None,
        description="end-to-end delay (sensor sample -> leg command applied by the platform) that the loop's stability "
        "analysis assumed; the distributed units alarm above it (ms; default: two steps)",
    )
