"""The FMI 2.0 co-simulation slaves inside sdhs's FMUs (pythonfmu's ``Fmi2Slave``).

An FMU made by :func:`sdhs.fmi.export.export_fmu` holds a short script naming one of these
classes and the resolved scenario (``resources/scenario.yaml``); pythonfmu's binary starts (or
joins) a Python with sdhs installed and calls the class. Each slave builds the scenario's Model
once, at the end of initialisation (with the parameters the importer set), and advances it with
the same compiled kernels as sdhs's own loops:

- :class:`DcuSlave` (``--kind dcu``): one :func:`sdhs.units.dcu.dcu_step` per scenario step,
  the wrench inputs held over the communication step; the outputs are the DCU's telemetry row
  (as the distributed DCU records it) after the last sub-step.
- :class:`DockingSlave` (``--kind docking``): the ideal loop's :func:`sdhs.loops.ideal.simulate`
  over the communication step; the outputs are the telemetry row of its last state.

A communication step must be a whole number of scenario steps and start where the FMU's time
is: anything else is refused (doStep returns fmi2Discard, the step not taken, the reason logged
as an error) rather than interpolated. No Python exception leaves these classes: pythonfmu
0.7.0's binary releases the slave's objects when one does and releases them again when the
instance is freed, which crashes the importer's process. The FMU state (fmi2GetFMUstate /
SetFMUstate, serialisable) is every array of the Data, the step counters, the inputs and the
parameters.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np
import yaml
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from sdhs import __version__
from sdhs.config.loader import ScenarioError, scenario_yaml, validate_scenario
from sdhs.dynamics.outputs import NCOL, record_row
from sdhs.dynamics.two_body import Measured, evaluate_kernel
from sdhs.fmi.variables import (
    CAPTURED,
    DCU,
    DOCKING,
    END_CODE,
    PHASE,
    Variable,
    dcu_inputs,
    dcu_outputs,
    dcu_parameters,
    docking_outputs,
    docking_parameters,
    unit_definitions,
)
from sdhs.loops.ideal import C_EVENTS, C_T_EVENT, NCOL_IDEAL, simulate
from sdhs.loops.result import END_OK
from sdhs.mechanism import types as mechanism_types
from sdhs.model import Data, ModelError, build_model, make_data
from sdhs.model.model import EV_SINCE_ROW, EV_T_LAST
from sdhs.units.dcu import dcu_step
from sdhs.units.entry import entry_point

SCENARIO_FILE = "scenario.yaml"  #: the resolved scenario, in the FMU's resources folder
STEP_TOLERANCE = 1e-6  #: a communication step or point may miss a whole number of steps by this fraction of a step
NOT_INITIALISED = "doStep before the end of initialisation"


class FmuError(RuntimeError):
    """What the FMU refuses (the message goes to the importer's log as an error)."""


class _RealWithUnit(Real):
    """pythonfmu's Real with the ``unit`` attribute (declared in the modelDescription's UnitDefinitions)."""

    def __init__(self, name: str, unit: str = "", **kwargs):
        super().__init__(name, **kwargs)
        self._unit = unit

    def to_xml(self) -> Element:
        e = super().to_xml()
        if self._unit:
            e.find("Real").set("unit", self._unit)
        return e


_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output, "parameter": Fmi2Causality.parameter}
_VARIABILITY = {
    "continuous": Fmi2Variability.continuous,
    "discrete": Fmi2Variability.discrete,
    "fixed": Fmi2Variability.fixed,
    "tunable": Fmi2Variability.tunable,
}


def _set_path(data: dict, path: tuple, value) -> None:
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


class SdhsSlave(Fmi2Slave):
    """What both FMUs share: the scenario from the resources, the parameters, the time check,
    sub-stepping, the FMU state and the modelDescription's units."""

    KIND = ""
    NROW = NCOL  #: the outputs' row: the telemetry row of the loop the FMU runs

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        path = Path(self.resources or ".") / SCENARIO_FILE
        spec = validate_scenario(yaml.safe_load(path.read_text()))  # written by export_fmu: valid
        self.spec = spec
        self._raw = spec.model_dump(mode="json")
        self.version = __version__
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=spec.run.duration, step_size=spec.run.step)
        self.model = None
        self.data: Data | None = None
        self.row = np.zeros(self.NROW)
        self.k = 0  #: kernel steps taken since the start
        self.kt = 0  #: the FMU's time in steps since the start (k, or more once a docking has ended)
        self.t0 = 0.0
        self.dt = spec.run.step
        self.code = END_OK
        self.initialized = False
        self.failure: str | None = NOT_INITIALISED  #: set: every doStep is refused with this reason
        self._dirty = False
        self.variables: list[Variable] = []
        self.parameters = self._parameters()
        self._values = {v.name: v.start for v in self.parameters}
        self._applied = dict(self._values)
        for v in self.parameters:
            self._register(v, lambda n=v.name: self._values[n], self._parameter_setter(v))
        self._declare()

    # ---- declaration -----------------------------------------------------------------------

    def _parameters(self) -> list[Variable]:
        raise NotImplementedError

    def _declare(self) -> None:
        raise NotImplementedError

    def _register(self, v: Variable, getter, setter=None) -> None:
        kw = dict(causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability], description=v.description,
                  getter=getter, setter=setter)
        if v.type == "Real":
            var = _RealWithUnit(v.name, unit=v.unit, **kw)
        elif v.type == "Integer":
            var = Integer(v.name, **kw)
        else:
            var = Boolean(v.name, **kw)
        self.register_variable(var, nested=False)
        self.variables.append(v)

    def _parameter_setter(self, v: Variable):
        def setter(value):
            if self.initialized and v.variability == "fixed":
                self.log(f"{v.name}: a fixed parameter, set before the end of initialisation "
                         f"(the value {value!r} is ignored)", Fmi2Status.error)
                return
            self._values[v.name] = bool(value) if v.type == "Boolean" else float(value)
            if self.initialized:
                self._dirty = True

        return setter

    def to_xml(self, model_options=None) -> Element:
        """pythonfmu's modelDescription with the units declared (UnitDefinitions, with SI base-unit
        exponents where the unit has integer ones) and the outputs as initial unknowns."""
        root = super().to_xml(model_options or {})
        defs = Element("UnitDefinitions")
        for name, exps, factor in unit_definitions(self.variables):
            u = SubElement(defs, "Unit", name=name)
            if exps is not None:
                attrs = {k: str(e) for k, e in exps.items()}
                if factor != 1.0:
                    attrs["factor"] = repr(factor)
                SubElement(u, "BaseUnit", attrs)
        children = list(root)
        root.insert(children.index(root.find("CoSimulation")) + 1, defs)
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            initial = SubElement(structure, "InitialUnknowns")
            for u in outputs:
                SubElement(initial, "Unknown", index=u.get("index"))
        return root

    # ---- the model -------------------------------------------------------------------------

    def scenario_with(self, values: dict):
        """(scenario, Model) with the parameters ``values`` (name -> value) written in; FmuError
        naming the field if the result is not a valid scenario or Model."""
        raw = json.loads(json.dumps(self._raw))
        for v in self.parameters:
            for path in v.targets:
                _set_path(raw, path, values[v.name])
        try:
            spec = validate_scenario(raw)
            return spec, build_model(spec)
        except (ScenarioError, ModelError) as e:
            raise FmuError(str(e)) from None

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        """The FMU's time starts at ``start_time`` (the scenario's own time at 0)."""
        self.t0 = float(start_time or 0.0)

    def exit_initialization_mode(self):
        """Build the scenario's Model with the parameters set, its Data, and the first outputs.
        Parameters that make the scenario invalid are logged as an error and refuse every doStep."""
        try:
            spec, m = self.scenario_with(self._values)
        except FmuError as e:
            self.failure = f"the parameters do not make a valid scenario: {e}"
            self.log(self.failure, Fmi2Status.error)
            return
        try:
            self.spec = spec
            self.model = m
            self.dt = m.dt
            self.data = make_data(m)
            self.k = self.kt = 0
            self.code = END_OK
            self._applied = dict(self._values)
            self._start()
        except Exception as e:  # never out of the slave (module docstring): every doStep refused
            self.failure = f"the FMU could not start: {type(e).__name__}: {e}"
            self.log(self.failure, Fmi2Status.error)
            return
        self.initialized = True
        self.failure = None
        self._dirty = False

    def _start(self) -> None:
        raise NotImplementedError

    def _advance(self, n: int) -> None:
        raise NotImplementedError

    def substeps(self, current_time: float, step_size: float) -> int:
        """The number of scenario steps in a communication step; FmuError if it is not a whole
        number or the communication point is not the FMU's time."""
        dt = self.dt
        tol = STEP_TOLERANCE * dt
        expected = self.t0 + self.kt * dt
        if abs(current_time - expected) > tol:
            raise FmuError(f"doStep at t = {current_time!r} s, but the FMU is at t = {expected!r} s "
                           "(restore an FMU state to go back)")
        n = int(round(step_size / dt))
        if n < 1 or abs(step_size - n * dt) > tol:
            raise FmuError(f"communication step {step_size!r} s is not a whole number of the scenario's steps "
                           f"(run.step = {dt!r} s): use a multiple of it")
        return n

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance by one communication step (a whole number of scenario steps); False (the step
        not taken, the reason logged as an error) if it cannot be taken."""
        if self.failure is not None:
            self.log(self.failure, Fmi2Status.error)
            return False
        try:
            n = self.substeps(current_time, step_size)
            self._advance(n)
        except FmuError as e:
            self.log(str(e), Fmi2Status.error)
            return False
        except Exception as e:  # never out of the slave (module docstring): refuse this and every later step
            self.failure = f"the FMU stopped on an internal error at t = {current_time!r} s: {type(e).__name__}: {e}"
            self.log(self.failure, Fmi2Status.error)
            return False
        self.kt += n
        return True

    # ---- FMU state -------------------------------------------------------------------------

    def _extra_state(self) -> dict:
        return {}

    def _set_extra_state(self, arrays: dict) -> None:
        pass

    def _get_fmu_state(self) -> dict:
        arrays = {f"data.{f}": np.array(getattr(self.data, f)) for f in Data._fields} if self.data is not None else {}
        arrays["row"] = self.row.copy()
        arrays.update(self._extra_state())
        meta = {"k": self.k, "kt": self.kt, "code": int(self.code), "t0": self.t0, "initialized": self.initialized,
                "failure": self.failure, "values": dict(self._values), "applied": dict(self._applied)}
        return {"meta": meta, "arrays": arrays}

    def _set_fmu_state(self, state: dict) -> None:
        meta, arrays = state["meta"], state["arrays"]
        if meta["initialized"] != self.initialized:
            self.log("an FMU state is set in the mode it was got in (initialised or not); this one is ignored",
                     Fmi2Status.error)
            return
        if self.initialized and meta["applied"] != self._applied:
            try:
                self._apply(meta["applied"])
            except FmuError as e:
                self.log(f"the FMU state's parameters: {e}", Fmi2Status.error)
                return
        self._values = dict(meta["values"])
        if self.data is not None:
            for f in Data._fields:
                np.copyto(getattr(self.data, f), arrays[f"data.{f}"])
        self.row[:] = arrays["row"]
        self._set_extra_state(arrays)
        self.k, self.kt, self.code, self.t0 = int(meta["k"]), int(meta["kt"]), int(meta["code"]), float(meta["t0"])
        self.failure = meta["failure"]
        self._dirty = self._values != self._applied

    def _apply(self, values: dict) -> None:
        """Tunable parameters changed after initialisation (only the docking has them)."""
        raise FmuError("this FMU has no tunable parameters")

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        buf = io.BytesIO()
        meta = np.frombuffer(json.dumps(state["meta"]).encode(), dtype=np.uint8)
        np.savez(buf, __meta__=meta, **state["arrays"])
        return buf.getvalue()

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict:
        with np.load(io.BytesIO(bytes(data)), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files if k != "__meta__"}
            meta = json.loads(z["__meta__"].tobytes().decode())
        return {"meta": meta, "arrays": arrays}


class DcuSlave(SdhsSlave):
    """The DCU as an FMU: the wrench at the sensor in (F_S_S, M_S_S), the DCU's virtual bodies
    advanced one :func:`~sdhs.units.dcu.dcu_step` per scenario step, from the scenario's initial
    state; out: the location q (p_GP_G, phi), the relative pose and twist of B, both bodies'
    inertial states, the applied wrench at B, kinetic energy and momenta."""

    KIND = DCU

    def _parameters(self) -> list[Variable]:
        return dcu_parameters(self.spec)

    def _declare(self) -> None:
        self.description = (f"sdhs dynamics calculation unit (DCU) of scenario {self.spec.name!r}: "
                            "the wrench at the F/T sensor in, the two spacecraft and the platform location q out")
        self.w_S = np.zeros(6)
        self.q = np.zeros(6)
        for v in dcu_inputs():
            self._register(v, lambda i=v.column: self.w_S[i], lambda x, i=v.column: self.w_S.__setitem__(i, x))
        for v in dcu_outputs():
            self._register(v, lambda i=v.column: self.row[i])

    def _start(self) -> None:
        m, d = self.model, self.data
        self._src = Measured(self.w_S)
        self._step = entry_point(dcu_step, m, d, self.w_S, self.q)
        self._eval = entry_point(evaluate_kernel, m.dynamics, m.body, self._src, d.x, d.md, d.kbuf[-1], d.ws, d.wm, d.mws)
        self._row = entry_point(record_row, m.dynamics, m.body, self._src, d.x, d.md, 0.0, 0.0, d.ws, d.wm, d.mws, d.xi,
                                d.out, self.row)
        self._refresh()

    def _advance(self, n: int) -> None:
        m, d, step, w, q = self.model, self.data, self._step, self.w_S, self.q
        for _ in range(n):
            if not step(m, d, w, q):
                self._refresh()
                self.failure = (f"the DCU's state became non-finite at t = {self.t0 + (self.k + 1) * self.dt!r} s "
                                "(check the wrench and the parameters)")
                raise FmuError(self.failure)
            self.k += 1
        self._refresh()

    def _refresh(self) -> None:
        m, d = self.model, self.data
        stored = self._eval(m.dynamics, m.body, self._src, d.x, d.md, d.kbuf[-1], d.ws, d.wm, d.mws)
        self._row(m.dynamics, m.body, self._src, d.x, d.md, self.k * self.dt, stored, d.ws, d.wm, d.mws, d.xi, d.out,
                  self.row)

    def _extra_state(self) -> dict:
        return {"w_S": self.w_S.copy()}

    def _set_extra_state(self, arrays: dict) -> None:
        self.w_S[:] = arrays["w_S"]


class DockingSlave(SdhsSlave):
    """The full-digital docking as an FMU: no inputs; the initial conditions (fixed) and the
    mechanism's parameters (tunable) as parameters; the ideal loop's telemetry row as outputs
    (the Fig. 7 signals, the contact wrench, energies, the mechanism's own values, the phase as
    an Integer), ``captured`` and ``end_code``. After the mechanism ends the run (a failure, or
    aligned with ``end_on_aligned``) the outputs hold and ``end_code`` says why."""

    KIND = DOCKING
    NROW = NCOL_IDEAL  # the ideal loop's row: its located-event columns after the DCU's

    def _parameters(self) -> list[Variable]:
        return docking_parameters(self.spec)

    def _declare(self) -> None:
        self.mech_type = mechanism_types.by_name(self.spec.mechanism.type)
        self.description = (f"sdhs full-digital docking of scenario {self.spec.name!r} "
                            f"({self.mech_type.doc or self.mech_type.name}): the ideal loop's telemetry as outputs")
        self._captured_slot = self.mech_type.event_slots.get(CAPTURED, -1)
        for v in docking_outputs(self.mech_type):
            if v.name == CAPTURED:
                self._register(v, lambda: self.data is not None and self.data.md[self._captured_slot] >= 0.0)
            elif v.name == END_CODE:
                self._register(v, lambda: int(self.code))
            elif v.name == PHASE:
                self._register(v, lambda i=v.column: int(self.row[i]))
            else:
                self._register(v, lambda i=v.column: self.row[i])

    def _start(self) -> None:
        m, d = self.model, self.data
        self._rec = np.zeros((0, NCOL_IDEAL))
        self._sim = entry_point(simulate, m, d, 0, 0, self._rec)
        self._eval = entry_point(evaluate_kernel, m.dynamics, m.body, m.mech, d.x, d.md, d.kbuf[-1], d.ws, d.wm, d.mws)
        self._row = entry_point(record_row, m.dynamics, m.body, m.mech, d.x, d.md, 0.0, 0.0, d.ws, d.wm, d.mws, d.xi,
                                d.out, self.row)
        self._refresh()

    def _apply(self, values: dict) -> None:
        """The mechanism's constants rebuilt with the tuned parameters; the state carries on."""
        _, m2 = self.scenario_with(values)
        old, new = self.model.mech, m2.mech

        def layout(p):
            return type(p), tuple((a.shape, a.dtype) if isinstance(a, np.ndarray) else type(a) for a in p)

        if layout(old) != layout(new):
            raise FmuError("the tuned mechanism parameters change the mechanism's layout: set them before initialisation")
        self.model = self.model._replace(mech=new)
        self._applied = dict(values)

    def _advance(self, n: int) -> None:
        if self._dirty:
            self._dirty = False
            try:
                self._apply(self._values)
            except FmuError as e:
                self._values = dict(self._applied)
                raise FmuError(f"tuned parameters refused, the earlier values kept: {e}") from None
        if self.code == END_OK:
            done, code = self._sim(self.model, self.data, self.k, n, self._rec)
            self.k += done
            self.code = int(code)
        self._refresh()

    def _refresh(self) -> None:
        m, d = self.model, self.data
        stored = self._eval(m.dynamics, m.body, m.mech, d.x, d.md, d.kbuf[-1], d.ws, d.wm, d.mws)
        self._row(m.dynamics, m.body, m.mech, d.x, d.md, self.k * self.dt, stored, d.ws, d.wm, d.mws, d.xi, d.out, self.row)
        # the located events since the previous row, here the previous communication point (as
        # the ideal loop's row: the count restarts)
        self.row[C_EVENTS] = d.ev[EV_SINCE_ROW]
        self.row[C_T_EVENT] = d.ev[EV_T_LAST]
        d.ev[EV_SINCE_ROW] = 0.0


SLAVES = {DCU: DcuSlave, DOCKING: DockingSlave}

_NAMESPACES: list[dict] = []


def keep_namespace(namespace: dict) -> None:
    """Hold one more reference to an FMU script's module namespace; the script calls it each
    time it runs. pythonfmu 0.7.0's binary, when it instantiates a slave, runs the script once
    more in the module's namespace and then releases one reference to that namespace that it
    never took (``Py_DECREF`` of ``PyModule_GetDict``'s borrowed reference): without this, the
    second instance in a process finds the module empty and the interpreter crashes at exit.
    Each run of the script adds the reference that the following release takes."""
    _NAMESPACES.append(namespace)


def resolved_scenario_text(spec) -> str:
    """The text an FMU carries as ``resources/scenario.yaml``: the resolved scenario."""
    return scenario_yaml(spec)
