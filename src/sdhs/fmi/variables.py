"""What an sdhs FMU shows an importer: its variables, with name, unit and description.

Outputs are telemetry columns: their names, units and meanings come from the same layout
(:data:`sdhs.dynamics.outputs.ROW`) and mechanism type registry as docs/telemetry.md, so the
FMU and the results folders agree. Parameters are scenario keys (``active.mass``,
``mechanism.latch.max_speed``, ``initial.relative.gap``): a vector key is written out per
component (``passive.plate_x``, ``mechanism.cone.socket_y``), an inertia tensor as its six
distinct entries (``active.inertia_xy`` sets both off-diagonal entries). Units of the scenario
keys are listed here per schema class (:data:`PARAMETER_UNITS`); a schema field without an entry
is an error at export (a test walks every registered mechanism type).

Pure: no numba, no pythonfmu.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Callable

from pydantic import BaseModel

from sdhs.config.mechanisms import (
    AlignmentSpec,
    Buffer6Mechanism,
    BufferSpec,
    ConeSpec,
    ContactLaw,
    LatchSpec,
    LinkMechanism,
    NoMechanism,
    PlaneContactMechanism,
    ProbeConeMechanism,
    ProbeSpec,
    RelativeInitial,
    RetractionSpec,
)
from sdhs.config.scenario import InitialState, Scenario
from sdhs.dynamics.outputs import NBASE, NCOL, ROW, column_names
from sdhs.layout import AXES, QUAT
from sdhs.loops.ideal import EVENT_ROW
from sdhs.mechanism.interface import MechanismType

DCU = "dcu"
DOCKING = "docking"
KINDS = (DCU, DOCKING)

#: the wrench at the sensor, the DCU FMU's inputs (telemetry blocks of :data:`ROW`)
DCU_INPUT_BLOCKS = ("F_S_S", "M_S_S")
#: the DCU FMU's outputs: the bodies' inertial states, the relative pose and twist of B, the
#: location q (p_GP_G with phi), the applied wrench at B, kinetic energy and momenta
DCU_OUTPUT_BLOCKS = (
    "p_NA_N", "v_NA_N", "q_NA", "w_NA_A", "p_NB_N", "v_NB_N", "q_NB", "w_NB_B",
    "p_AB_G", "v_AB_G", "phi", "w_AB_B", "p_GP_G", "F_B_G", "M_B_G", "E_kin", "P_N", "L_N",
)
#: outputs of the FMUs that are not telemetry columns (docs/fmi.md)
CAPTURED = "captured"
END_CODE = "end_code"
OWN_OUTPUTS = {
    CAPTURED: "true once the mechanism has captured (its capture event has happened)",
    END_CODE: "0 while the docking runs; else the end code that stopped it (summary.json's end.code); "
    "the outputs then hold",
}
PHASE = "phase"  #: a mechanism column that the docking FMU gives as an Integer


@dataclass(frozen=True)
class Variable:
    """One FMU variable. ``type``: Real, Integer or Boolean; ``causality``: input, output or
    parameter; ``variability``: continuous, discrete, fixed or tunable; ``unit`` ("" for none);
    ``column``: for an output or input, its index in the telemetry row; ``targets``: for a
    parameter, the scenario paths it sets (keys and list indices); ``start``: its start value."""

    name: str
    type: str
    causality: str
    variability: str
    unit: str
    description: str
    column: int = -1
    targets: tuple[tuple, ...] = ()
    start: Any = None


def _describe(doc: str, frame: str) -> str:
    return f"{doc} (in {frame})" if frame else doc


def column_docs(kind: MechanismType) -> dict[str, tuple[str, str, str]]:
    """Every column of an ideal run of mechanism type ``kind`` that means something (unused
    slots left out): name -> (unit, frame, meaning), as docs/telemetry.md has them."""
    out: dict[str, tuple[str, str, str]] = {}
    for b in ROW.blocks:
        if ROW.at(b.name) >= NBASE:
            break
        for n in b.component_names():
            out[n] = (b.unit, b.frame, b.doc)
    for d in kind.dissipation:
        out[f"E_diss_{d}"] = ("J", "", f"energy taken out so far by the {d.replace('_', ' ')}")
    for d in kind.drives:
        out[f"W_in_{d}"] = ("J", "", f"work put in so far by the {d.replace('_', ' ')}")
    for c in kind.columns:
        out[c.name] = (c.unit, "", c.doc)
    return out


def _unit(u: str) -> str:
    return "" if u in ("-", "") else u


def _column_variable(name: str, index: int, unit: str, frame: str, doc: str, causality: str) -> Variable:
    if name == PHASE:
        return Variable(name, "Integer", causality, "discrete", "", _describe(doc, frame), index)
    return Variable(name, "Real", causality, "continuous", _unit(unit), _describe(doc, frame), index,
                    start=0.0 if causality == "input" else None)


def dcu_inputs() -> list[Variable]:
    """The DCU FMU's inputs: F_S_S_x..z, M_S_S_x..z (the wrench on B at the sensor, in S), each
    described as the telemetry column of that name; ``column``: its index in the wrench (6,)."""
    out = []
    for j, bname in enumerate(DCU_INPUT_BLOCKS):
        b = ROW.block(bname)
        for i, n in enumerate(b.component_names()):
            out.append(_column_variable(n, 3 * j + i, b.unit, b.frame, b.doc, "input"))
    return out


def dcu_outputs() -> list[Variable]:
    """The DCU FMU's outputs (:data:`DCU_OUTPUT_BLOCKS`), each the telemetry column of that name."""
    out = []
    for bname in DCU_OUTPUT_BLOCKS:
        b = ROW.block(bname)
        off = ROW.at(bname)
        for i, n in enumerate(b.component_names()):
            out.append(_column_variable(n, off + i, b.unit, b.frame, b.doc, "output"))
    return out


def docking_outputs(kind: MechanismType) -> list[Variable]:
    """The docking FMU's outputs: every telemetry column of an ideal run (time and unused slots
    left out; ``phase`` an Integer), then ``captured`` (if the type captures) and ``end_code``."""
    docs = column_docs(kind)
    names = column_names(kind.dissipation, kind.telemetry_names, kind.drives)
    out = []
    for i, n in enumerate(names):
        if n == "t" or n not in docs:
            continue
        unit, frame, doc = docs[n]
        out.append(_column_variable(n, i, unit, frame, doc, "output"))
    for b in EVENT_ROW.blocks:  # the ideal loop's own columns, after the DCU's row
        out.append(_column_variable(b.name, NCOL + EVENT_ROW.at(b.name), b.unit, b.frame, b.doc, "output"))
    if CAPTURED in kind.event_slots:
        out.append(Variable(CAPTURED, "Boolean", "output", "discrete", "", OWN_OUTPUTS[CAPTURED]))
    out.append(Variable(END_CODE, "Integer", "output", "discrete", "", OWN_OUTPUTS[END_CODE]))
    return out


# ---- parameters -----------------------------------------------------------------------------

Unit = str | Callable[[Any], str]

#: unit and meaning of each numeric or boolean field of the schema classes an FMU exposes (a
#: unit may depend on the section's other values: the contact stiffness's on its law)
PARAMETER_UNITS: dict[type, dict[str, tuple[Unit, str]]] = {
    RelativeInitial: {
        "lateral_offset": ("m", "offset of the probe tip centre from the cone axis at first touch (y_G, z_G)"),
        "cardan": ("rad", "Cardan y-z-x angles of R_GB at the start (the paper's Phi)"),
        "approach_velocity": ("m/s", "velocity of B relative to A at the start, in G"),
        "angular_velocity": ("rad/s", "angular velocity of B relative to A at the start, w_GB_G"),
        "gap": ("m", "distance B is backed off along the approach from the first-touch pose"),
    },
    InitialState: {
        "p_N": ("m", "centroid position at the start, in N"),
        "v_N": ("m/s", "centroid velocity at the start, in N"),
        "q_N": ("-", "attitude q_N at the start (scalar first; normalised)"),
        "w_B": ("rad/s", "body rate at the start, in the body frame"),
    },
    NoMechanism: {},
    LinkMechanism: {
        "attach_active": ("m", "attachment point on A, in A"),
        "attach_passive": ("m", "attachment point on B, in B"),
        "stiffness": ("N/m", "stiffness of the link"),
        "damping": ("N s/m", "damping of the link"),
        "rest_length": ("m", "rest length of the link"),
    },
    ContactLaw: {
        "stiffness": (lambda c: "N/m" if c.law == "kelvin_voigt" else f"N/m^{c.exponent:g}",
                      "contact stiffness (N/m for Kelvin-Voigt, N/m^exponent for Hunt-Crossley)"),
        "exponent": ("-", "exponent of the penetration in the Hunt-Crossley law"),
        "damping": ("N s/m", "contact damping of the Kelvin-Voigt law"),
        "restitution": ("-", "target coefficient of restitution of the Hunt-Crossley law"),
        "min_impact_speed": ("m/s", "least normal speed the Hunt-Crossley damping is scaled by"),
        "friction": ("-", "Coulomb friction coefficient"),
        "friction_speed": ("m/s", "sliding speed of the friction's regularisation"),
    },
    PlaneContactMechanism: {
        "sphere_center": ("m", "sphere centre on its body, in that body's frame"),
        "sphere_radius": ("m", "sphere radius"),
        "plane_point": ("m", "a point of the plane on its body, in that body's frame"),
        "plane_normal": ("-", "plane normal towards the free side (normalised)"),
    },
    Buffer6Mechanism: {
        "frame_active": ("m", "origin of the buffer's frame on A, in A"),
        "q_active": ("-", "orientation of the buffer's frame on A (scalar first)"),
        "frame_passive": ("m", "origin of the buffer's frame on B, in B"),
        "q_passive": ("-", "orientation of the buffer's frame on B (scalar first)"),
        "stiffness": ("N/m", "translational stiffness, diagonal in the active side's frame"),
        "damping": ("N s/m", "translational damping, diagonal in the active side's frame"),
        "rot_stiffness": ("N m/rad", "rotational stiffness, diagonal in the active side's frame"),
        "rot_damping": ("N m s/rad", "rotational damping, diagonal in the active side's frame"),
    },
    ConeSpec: {
        "socket": ("m", "socket point (where the latched tip centre sits) on the cone's body, in its frame"),
        "axis": ("-", "cone axis, mouth to socket, in its body's frame (normalised)"),
        "half_angle_deg": ("deg", "half angle of the cone"),
        "mouth_radius": ("m", "radius of the cone's mouth"),
        "flange_width": ("m", "width of the front face around the mouth"),
        "bore_radius": ("m", "radius of the bore (the cone's throat)"),
        "bore_depth": ("m", "depth of the bore from the throat to the socket point"),
        "bottom_gap": ("m", "gap from the latched tip's surface to the bore's bottom"),
    },
    ProbeSpec: {
        "base": ("m", "probe base point on its body, in its frame"),
        "axis": ("-", "probe axis, base to tip, in its body's frame (normalised)"),
        "length": ("m", "base to the tip-sphere centre, buffer at rest"),
        "rod_radius": ("m", "radius of the probe's rod"),
        "tip_radius": ("m", "radius of the probe's tip sphere"),
    },
    LatchSpec: {
        "pawl_width": ("m", "width of the latch pawls' bump in front of the socket"),
        "pawl_energy": ("J", "energy of the latch pawls' bump"),
        "pawl_damping": ("N s/m", "damping of the latch pawls"),
        "radial_tolerance": ("m", "capture tolerance: largest distance of the tip centre from the axis"),
        "max_speed": ("m/s", "capture tolerance: largest tip speed"),
        "closing_time": ("s", "time the latch's jaws take to close"),
        "joint_stiffness": ("N/m", "stiffness of the closed latch's spherical joint"),
        "joint_damping": ("N s/m", "damping of the closed latch's spherical joint"),
    },
    BufferSpec: {
        "axial_stiffness": ("N/m", "axial stiffness of the cushioning buffer"),
        "axial_damping": ("N s/m", "axial damping of the cushioning buffer"),
        "stroke_min": ("m", "end of the buffer's stroke on the extension side (<= 0)"),
        "stroke_max": ("m", "end of the buffer's stroke on the compression side"),
        "stop_stiffness": ("N/m", "stiffness of the stroke's end stops"),
        "lateral_stiffness": ("N/m", "lateral stiffness of the buffer on the head's deflection"),
        "lateral_damping": ("N s/m", "lateral damping of the buffer"),
        "aligning_stiffness": ("N m/rad", "aligning stiffness on the angle between probe and cone axes"),
        "aligning_damping": ("N m s/rad", "aligning damping on the bending rate"),
    },
    RetractionSpec: {
        "enabled": ("-", "retract the buffer's carriage after the latch has closed"),
        "speed": ("m/s", "retraction speed"),
        "travel": ("m", "retraction travel"),
        "delay": ("s", "delay of the retraction after the latch has closed"),
    },
    AlignmentSpec: {
        "angle_tolerance": ("rad", "aligned: largest angle between the axes"),
        "lateral_tolerance": ("m", "aligned: largest lateral deflection of the head"),
        "speed_tolerance": ("m/s", "aligned: largest head speed relative to the cone"),
        "rate_tolerance": ("rad/s", "aligned: largest bending rate"),
        "hold_time": ("s", "aligned: how long the tolerances must hold"),
    },
    ProbeConeMechanism: {
        "end_on_failure": ("-", "a failed docking (the tip gone, out of stroke, no capture in time) ends the run"),
        "end_on_aligned": ("-", "reaching the aligned state ends the run"),
        "escape_margin": ("m", "how far in front of the mouth an uncaptured tip counts as gone"),
        "capture_timeout": ("s", "no capture this long after the first contact is a failure (0: none)"),
    },
}

#: component names of vector fields whose components are not x, y, z / w, x, y, z
COMPONENTS = {
    (RelativeInitial, "lateral_offset"): ("y", "z"),
    (RelativeInitial, "cardan"): ("alpha", "beta", "gamma"),
}


class ParameterError(ValueError):
    """A scenario field an FMU would expose has no unit (:data:`PARAMETER_UNITS`)."""


def _section_parameters(section: BaseModel, prefix: str, path: tuple, variability: str) -> list[Variable]:
    """The parameters of a schema section (recursively): its numeric and boolean fields, vectors
    per component; string choices (``law``, ``probe_on``, ...) stay the scenario's."""
    cls = type(section)
    if cls not in PARAMETER_UNITS:
        raise ParameterError(f"{prefix.rstrip('.')}: the FMU has no units for {cls.__name__}")
    table = PARAMETER_UNITS[cls]
    out: list[Variable] = []
    for field in cls.model_fields:
        value = getattr(section, field)
        name = f"{prefix}{field}"
        if isinstance(value, BaseModel):
            out += _section_parameters(value, name + ".", path + (field,), variability)
            continue
        if isinstance(value, str):
            continue
        if field not in table:
            raise ParameterError(f"{name}: the FMU has no unit for this scenario key")
        unit, doc = table[field]
        unit = _unit(unit(section) if callable(unit) else unit)
        if isinstance(value, bool):
            out.append(Variable(name, "Boolean", "parameter", variability, "", doc, targets=(path + (field,),), start=value))
        elif isinstance(value, (int, float)):
            out.append(Variable(name, "Real", "parameter", variability, unit, doc, targets=(path + (field,),),
                                start=float(value)))
        elif isinstance(value, list):
            comps = COMPONENTS.get((cls, field)) or (AXES if len(value) == 3 else QUAT if len(value) == 4 else None)
            if comps is None or len(comps) != len(value):
                raise ParameterError(f"{name}: the FMU has no component names for {len(value)} values")
            for i, c in enumerate(comps):
                out.append(Variable(f"{name}_{c}", "Real", "parameter", variability, unit, f"{doc} ({c} component)",
                                    targets=(path + (field, i),), start=float(value[i])))
        else:
            raise ParameterError(f"{name}: the FMU cannot expose a {type(value).__name__}")
    return out


def _inertia(body: str, J) -> list[Variable]:
    out = []
    for a, b in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
        c = AXES[a] + AXES[b]
        targets = ((body, "inertia", a, b),) if a == b else ((body, "inertia", a, b), (body, "inertia", b, a))
        out.append(Variable(f"{body}.inertia_{c}", "Real", "parameter", "fixed", "kg m^2",
                            f"inertia tensor of {'A' if body == 'active' else 'B'} about its centroid, in its body frame "
                            f"({c} entry{'' if a == b else '; sets both off-diagonal entries'})",
                            targets=targets, start=float(J[a][b])))
    return out


def _vector(name: str, path: tuple, value, unit: str, doc: str, comps=AXES) -> list[Variable]:
    return [Variable(f"{name}_{c}", "Real", "parameter", "fixed", _unit(unit), f"{doc} ({c} component)",
                     targets=(path + (i,),), start=float(value[i])) for i, c in enumerate(comps)]


def dcu_parameters(spec: Scenario) -> list[Variable]:
    """The DCU FMU's parameters (fixed: set before initialisation): masses, inertias, the static
    frame G on A, the plate and the sensor frame on B, the step."""
    a, p = spec.active, spec.passive
    out = [Variable("active.mass", "Real", "parameter", "fixed", "kg", "mass of the active spacecraft A",
                    targets=(("active", "mass"),), start=float(a.mass))]
    out += _inertia("active", a.inertia)
    out += _vector("active.static_frame.p_A", ("active", "static_frame", "p_A"), a.static_frame.p_A, "m",
                   "origin of the static frame G on A, in A")
    out += _vector("active.static_frame.q_AG", ("active", "static_frame", "q_AG"), a.static_frame.q_AG, "-",
                   "orientation q_AG of the static frame G on A (scalar first; normalised)", QUAT)
    out.append(Variable("passive.mass", "Real", "parameter", "fixed", "kg", "mass of the passive spacecraft B",
                        targets=(("passive", "mass"),), start=float(p.mass)))
    out += _inertia("passive", p.inertia)
    out += _vector("passive.plate", ("passive", "plate"), p.plate, "m", "plate centre P on B, p_BP_B, in B")
    out += _vector("passive.sensor.p_B", ("passive", "sensor", "p_B"), p.sensor.p_B, "m",
                   "origin of the F/T sensor frame S on B, in B")
    out += _vector("passive.sensor.q_BS", ("passive", "sensor", "q_BS"), p.sensor.q_BS, "-",
                   "orientation q_BS of the sensor frame S on B (scalar first; normalised)", QUAT)
    out.append(Variable("run.step", "Real", "parameter", "fixed", "s",
                        "the DCU's step: each doStep takes communication step / run.step steps of it",
                        targets=(("run", "step"),), start=float(spec.run.step)))
    return out


def docking_parameters(spec: Scenario) -> list[Variable]:
    """The docking FMU's parameters: the initial conditions (fixed: ``initial.relative.*``, or
    both bodies' inertial ``active/passive.initial.*``) and the mechanism's (tunable: a change
    between two communication steps acts from the next step on)."""
    if spec.initial.relative is not None:
        out = _section_parameters(spec.initial.relative, "initial.relative.", ("initial", "relative"), "fixed")
    else:
        out = _section_parameters(spec.active.initial, "active.initial.", ("active", "initial"), "fixed")
        out += _section_parameters(spec.passive.initial, "passive.initial.", ("passive", "initial"), "fixed")
    return out + _section_parameters(spec.mechanism, "mechanism.", ("mechanism",), "tunable")


# ---- units ------------------------------------------------------------------------------------

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_SYMBOLS = {
    "kg": ({"kg": 1}, 1.0), "m": ({"m": 1}, 1.0), "s": ({"s": 1}, 1.0), "rad": ({"rad": 1}, 1.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0), "J": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0),
}
_TOKEN = re.compile(r"^([A-Za-z]+)(?:\^(-?\d+(?:\.\d+)?))?$")


def base_units(unit: str) -> tuple[dict[str, int], float] | None:
    """The SI base-unit exponents and factor of a unit written as sdhs writes them ("N m s/rad",
    "kg m^2", "m/s"); None if it has a non-integer exponent ("N/m^1.5") or an unknown symbol."""
    exps: dict[str, float] = {}
    factor = 1.0
    num, *dens = unit.split("/")
    for sign, part in [(1, num)] + [(-1, d) for d in dens]:
        for tok in part.split():
            m = _TOKEN.match(tok)
            if m is None or m.group(1) not in _SYMBOLS:
                return None
            e = float(m.group(2)) if m.group(2) else 1.0
            base, f = _SYMBOLS[m.group(1)]
            factor *= f ** (sign * e)
            for k, v in base.items():
                exps[k] = exps.get(k, 0.0) + sign * e * v
    if any(abs(v - round(v)) > 1e-12 for v in exps.values()):
        return None
    return {k: int(round(v)) for k, v in exps.items() if round(v) != 0}, factor


def unit_definitions(variables) -> list[tuple[str, dict[str, int] | None, float]]:
    """(unit name, base-unit exponents or None, factor) of every unit the variables use, sorted."""
    out = []
    for u in sorted({v.unit for v in variables if v.unit}):
        b = base_units(u)
        out.append((u, b[0] if b else None, b[1] if b else 1.0))
    return out
