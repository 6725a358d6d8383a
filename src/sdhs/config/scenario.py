"""The typed scenario schema (pydantic v2). Unknown keys are errors everywhere.

A scenario is one YAML document::

    name: free-flight-example
    run: {duration: 10.0, step: 0.001, model: exact, integrator: rk4}
    active:  {mass: 13000.0, inertia: [[...], [...], [...]], initial: {p_N: [...], v_N: [...], q_N: [...], w_B: [...]}}
    passive: {mass: 1300.0, inertia: ..., initial: ...}
    mechanism: {type: link, ...}

See docs/scenario.md for every key.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from sdhs.config.mechanisms import MechanismSpec, NoMechanism, RelativeInitial
from sdhs.config.hil import HilSpec
from sdhs.config.platform import PlatformSpec
from sdhs.config.sensor import SensorSpec
from sdhs.config.types import Mat3, PosFloat, Quat, Strict, Vec3
from sdhs.math.inertia import validate_inertia

def _unit_quat(q):
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError("quaternion must be non-zero (w, x, y, z)")
    return [float(v) / n for v in q]


class RunSpec(Strict):
    """How to run: duration and step (s), dynamics model, integrator, recording."""

    duration: PosFloat = 10.0
    step: PosFloat = 0.001
    model: Literal["exact", "paper"] = "exact"
    integrator: Literal["rk4", "rk6"] = "rk4"
    record_every: int = Field(1, ge=1)
    seed: int = 0
    require_capture: bool = Field(False, description="the run fails (exit 1) unless the mechanism captures")
    loop: Literal["ideal", "hil"] = Field("ideal", description="ideal: full-digital; hil: through platform and sensor models")
    locate_events: bool = Field(
        True,
        description="the ideal loop finds the mechanism's events (contact onsets and releases, latch, stroke limits, "
        "retraction) inside the step and restarts the step there; the HIL loops sample at their tick",
    )

    @field_validator("step")
    @classmethod
    def _step_small(cls, v):
        if v > 0.1:
            raise ValueError(f"must be <= 0.1 s (got {v})")
        return v


class InitialState(Strict):
    """Inertial state of one body: position and velocity of its centroid in N, attitude q_NX, body rate in X."""

    p_N: Vec3 = [0.0, 0.0, 0.0]
    v_N: Vec3 = [0.0, 0.0, 0.0]
    q_N: Quat = [1.0, 0.0, 0.0, 0.0]
    w_B: Vec3 = [0.0, 0.0, 0.0]

    _q = field_validator("q_N")(lambda cls, v: _unit_quat(v))


class StaticFrame(Strict):
    """The static frame G on the active body: origin p_A (in A) and orientation q_AG."""

    p_A: Vec3 = [0.0, 0.0, 0.0]
    q_AG: Quat = [1.0, 0.0, 0.0, 0.0]

    _q = field_validator("q_AG")(lambda cls, v: _unit_quat(v))


class SensorMount(Strict):
    """The force/torque sensor's origin p_B and orientation q_BS on the passive body."""

    p_B: Vec3 = [0.0, 0.0, 0.0]
    q_BS: Quat = [1.0, 0.0, 0.0, 0.0]

    _q = field_validator("q_BS")(lambda cls, v: _unit_quat(v))


class _Body(Strict):
    mass: PosFloat
    inertia: Mat3
    initial: InitialState = InitialState()

    @field_validator("inertia")
    @classmethod
    def _inertia(cls, v):
        validate_inertia(v, "")
        return v


class ActiveSpec(_Body):
    """The active spacecraft (body A, centroid O1) and where the static frame G sits on it."""

    static_frame: StaticFrame = StaticFrame()


class PassiveSpec(_Body):
    """The passive spacecraft (body B, centroid O2), the plate centre P and the sensor on it."""

    plate: Vec3 = Field([0.0, 0.0, 0.0], description="p_BP_B: plate centre on B, in B (m)")
    sensor: SensorMount = SensorMount()


class InitialSpec(Strict):
    """Initial conditions given relative to the active body (overrides active/passive.initial)."""

    relative: RelativeInitial | None = None


class Scenario(Strict):
    """A whole scenario (docs/scenario.md): its name (letters, digits, ``_ . -``), the run, the
    two bodies, the mechanism, initial conditions, sensor, platform and HIL settings."""

    name: str = Field(..., min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")
    description: str = ""
    run: RunSpec = RunSpec()
    active: ActiveSpec
    passive: PassiveSpec
    mechanism: MechanismSpec = NoMechanism()
    initial: InitialSpec = InitialSpec()
    sensor: SensorSpec = SensorSpec()
    platform: PlatformSpec = PlatformSpec()
    hil: HilSpec = HilSpec()
