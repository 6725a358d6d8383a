"""The restitution benchmark: a 1-D head-on impact through the HIL loop and the ideal loop.

A sphere on the passive body (1.3 t) meets a plane on the active body (13 t) head on at
0.1 m/s (reduced mass 1181.8 kg), through a Kelvin-Voigt contact of stiffness k and damping
ratio zeta (c = 2 zeta sqrt(k m_red)). The ideal loop gives the reference coefficient of
restitution; the HIL loop closes through an ideal platform (the legs follow the commands
exactly, after ``delay_ms``) and an ideal sensor, so the only distortion is the loop's delay
(and its 1 ms sampling), with or without compensation. e = -v_after / v_before of the relative
velocity along the contact normal (the DCU's virtual bodies in the HIL run).
"""

from __future__ import annotations

from sdhs.config.loader import validate_scenario
from sdhs.loops.hil import hil_summary, run_hil
from sdhs.loops.ideal import run_ideal
from sdhs.model import build_model

import math

import numpy as np

M_ACTIVE = 13000.0
M_PASSIVE = 1300.0
M_RED = M_ACTIVE * M_PASSIVE / (M_ACTIVE + M_PASSIVE)
V0 = 0.1
PLANE_X_G = 2.0
SPHERE_R = 0.05


def impact_scenario(stiffness: float, damping_ratio: float = 0.1, delay_ms: float = 0.0, compensation: str = "none",
                    loop: str = "hil", step: float = 1e-3, passivity: str = "observer") -> dict:
    """The benchmark's scenario as a mapping (validate with sdhs.validate_scenario); ``passivity``
    as ``hil.passivity``."""
    c = 2.0 * damping_ratio * math.sqrt(stiffness * M_RED)
    t_contact = math.pi / math.sqrt(stiffness / M_RED)
    duration = (1.0 if loop == "hil" else 0.0) + 0.05 + 3.0 * t_contact + 0.1
    comp = {"method": compensation}
    if compensation == "force_correction":
        comp["stiffness"] = [stiffness, 0.0, 0.0, 0.0, 0.0, 0.0]
    return {
        "name": f"restitution-k{stiffness:.0f}-d{delay_ms:g}-{compensation}",
        "run": {"duration": duration, "step": step, "model": "exact", "integrator": "rk4", "loop": loop},
        "active": {"mass": M_ACTIVE, "inertia": [[2.0e4, 0, 0], [0, 6.0e4, 0], [0, 0, 6.0e4]]},
        "passive": {"mass": M_PASSIVE, "inertia": [[400.0, 0, 0], [0, 600.0, 0], [0, 0, 600.0]]},
        "mechanism": {
            "type": "plane_contact",
            "sphere_on": "passive",
            "sphere_center": [SPHERE_R, 0.0, 0.0],
            "sphere_radius": SPHERE_R,
            "plane_point": [PLANE_X_G, 0.0, 0.0],
            "plane_normal": [-1.0, 0.0, 0.0],
            "contact": {"law": "kelvin_voigt", "stiffness": stiffness, "damping": c, "friction": 0.0},
        },
        "initial": {"relative": {"lateral_offset": [0.0, 0.0], "cardan": [0.0, 0.0, 0.0],
                                  "approach_velocity": [V0, 0.0, 0.0], "gap": 0.005}},
        "hil": {"platform_model": "ideal", "delay_ms": delay_ms, "trigger_force": 1.0, "approach_time": 1.0,
                "cruise_time": 0.3, "compensation": comp, "passivity": passivity,
                "limits": {"enabled": False}},  # a benchmark of the loop's error: unstable loops run to the end
    }


def _restitution(res) -> float:
    v = res.col("v_AB_G_x")
    f = np.abs(res.col("F_B_G_x"))
    touching = np.flatnonzero(f > 0.0)
    if touching.size == 0:
        raise RuntimeError("restitution: no contact happened")
    i0, i1 = touching[0], touching[-1]
    if i1 + 1 >= v.size:
        raise RuntimeError("restitution: the bodies did not separate before the end of the run")
    return float(-v[i1 + 1] / v[max(i0 - 1, 0)])


def restitution_benchmark(stiffness: float, delay_ms: float, compensation: str = "none", damping_ratio: float = 0.1,
                          step: float = 1e-3, passivity: str = "observer") -> dict:
    """Run the impact through the ideal loop and the HIL loop (platform delay ``delay_ms``, ms;
    ``compensation`` as ``hil.compensation.method``, ``passivity`` as ``hil.passivity``) for
    contact stiffness ``stiffness`` (N/m), damping ratio ``damping_ratio`` and step ``step`` (s).

    Returns the inputs, the reduced mass (kg), the approach speed (m/s), both coefficients of
    restitution, the HIL one's relative error to the ideal one, the HIL run's loop energy
    ``E_loop_J`` (J), the energy the passivity controller removed ``removed_J`` (J), the energy
    the loop created by the model's own account ``energy_created_J`` (J) and the impact's kinetic
    energy ``impact_energy_J``. Raises RuntimeError if a run has no contact or the bodies have not
    separated by its end, ScenarioError if the inputs make an invalid scenario.
    """
    ideal = run_ideal(build_model(validate_scenario(impact_scenario(stiffness, damping_ratio, loop="ideal", step=step))))
    hil = run_hil(build_model(validate_scenario(impact_scenario(stiffness, damping_ratio, delay_ms, compensation, step=step,
                                                                passivity=passivity)), hil=True))
    hs = hil_summary(hil)
    e_ideal = _restitution(ideal)
    e_hil = _restitution(hil)
    return {
        "stiffness_N_per_m": stiffness,
        "delay_ms": delay_ms,
        "compensation": compensation,
        "passivity": passivity,
        "damping_ratio": damping_ratio,
        "reduced_mass_kg": M_RED,
        "approach_speed_m_s": V0,
        "step_s": step,
        "restitution_ideal": e_ideal,
        "restitution_hil": e_hil,
        "relative_error": (e_hil - e_ideal) / e_ideal,
        "E_loop_J": hil.extra["e_loop"],
        "removed_J": hs["passivity"]["removed_J"],
        "energy_created_J": hs.get("energy_created_J"),
        "impact_energy_J": 0.5 * M_RED * V0**2,
    }
