"""The FMUs of `sdhs fmu export`, checked by an independent importer (fmpy): they validate, their
variables carry the telemetry docs' names, units and meanings, the DCU FMU driven by a wrench
table reproduces sdhs's own DCU steps, the docking FMU reproduces the ideal loop's run, FMU
states roll back, and bad input is refused (exit 2, one line)."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from sdhs.cli import main
from sdhs.config.loader import load_scenario, scenario_yaml
from sdhs.dynamics.outputs import NCOL, record_row
from sdhs.dynamics.two_body import Measured, evaluate_kernel
from sdhs.loops.ideal import run_ideal, simulate
from sdhs.model import build_model, make_data
from sdhs.units.dcu import dcu_step

ROOT = Path(__file__).resolve().parents[1]
REL = 1e-12  #: agreement asked of every signal, as a fraction of its largest magnitude


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """Each kind's FMU of the paper scenario, exported once through the command line."""
    d = tmp_path_factory.mktemp("fmu")
    out = {}
    for kind in ("dcu", "docking"):
        out[kind] = d / f"paper-{kind}.fmu"
        assert main(["fmu", "export", "paper", "--kind", kind, "--out", str(out[kind])]) == 0
    return out


def _instance(path: Path, tmp_path: Path, name: str = "inst"):
    md = read_model_description(path)
    unzipdir = extract(path, unzipdir=tmp_path / name)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def _close(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    err = float(np.max(np.abs(a - b)))
    assert err <= REL * scale, f"{what}: max error {err:.3g} against scale {scale:.3g}"


# ---- the modelDescription -------------------------------------------------------------------


def test_both_fmus_pass_fmpy_validation(fmus):
    for kind, path in fmus.items():
        assert validate_fmu(str(path)) == [], kind
        md = read_model_description(path, validate=True)
        assert md.fmiVersion == "2.0" and md.coSimulation is not None and md.modelExchange is None
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def _telemetry_doc() -> dict[str, tuple[str, str]]:
    """docs/telemetry.md's column tables: column -> (unit, description as the FMUs give it)."""
    out = {}
    for line in (ROOT / "docs" / "telemetry.md").read_text().splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) not in (3, 4) or not cells[0].startswith("`"):
            continue
        names, unit = cells[0], cells[1]
        frame = cells[2] if len(cells) == 4 else ""
        doc = cells[-1].replace("\\|", "|")
        m = re.fullmatch(r"`(\w+?)_\{([\w,]+)\}`", names)
        cols = [f"{m.group(1)}_{c}" for c in m.group(2).split(",")] if m else [names.strip("`")]
        for c in cols:
            out[c] = (unit, f"{doc} (in {frame})" if frame else doc)
    return out


def test_variables_carry_the_telemetry_docs_names_units_and_meanings(fmus):
    docs = _telemetry_doc()
    fmi_doc = (ROOT / "docs" / "fmi.md").read_text()
    for kind, path in fmus.items():
        md = read_model_description(path)
        defined = {u.name for u in md.unitDefinitions}
        n_columns = 0
        for v in md.modelVariables:
            assert v.description, v.name
            assert v.unit is None or v.unit in defined, (v.name, v.unit)
            if v.causality == "parameter":
                assert v.start is not None, v.name
                continue
            if v.name in ("captured", "end_code"):
                assert f"`{v.name}`" in fmi_doc, f"docs/fmi.md does not describe {v.name}"
                continue
            assert v.name in docs, f"{kind}: {v.name} is not a telemetry column of docs/telemetry.md"
            unit, desc = docs[v.name]
            assert (v.unit or "-") == unit, (v.name, v.unit, unit)
            assert v.description == desc, (v.name, v.description, desc)
            n_columns += 1
        assert n_columns > 40
    dcu = {v.name: v for v in read_model_description(fmus["dcu"]).modelVariables}
    inputs = [n for n, v in dcu.items() if v.causality == "input"]
    assert inputs == ["F_S_S_x", "F_S_S_y", "F_S_S_z", "M_S_S_x", "M_S_S_y", "M_S_S_z"]
    for n in ("p_GP_G_x", "phi_alpha", "phi_gamma", "p_AB_G_z", "v_AB_G_x", "w_AB_B_y", "p_NA_N_x", "q_NB_w", "w_NB_B_z"):
        assert dcu[n].causality == "output", n
    for n in ("active.mass", "passive.inertia_xy", "passive.sensor.p_B_x", "passive.plate_x",
              "active.static_frame.q_AG_w", "run.step"):
        assert dcu[n].causality == "parameter" and dcu[n].variability == "fixed", n
    assert dcu["active.mass"].unit == "kg" and float(dcu["active.mass"].start) == 13000.0
    dock = {v.name: v for v in read_model_description(fmus["docking"]).modelVariables}
    assert not [n for n, v in dock.items() if v.causality == "input"]
    for n in ("F_B_G_x", "p_AB_G_x", "phi_beta", "p_AB_G_y", "M_B_G_z", "F_S_S_x"):  # Fig. 7 and the contact wrench
        assert dock[n].causality == "output" and dock[n].type == "Real", n
    assert dock["phase"].type == "Integer" and dock["captured"].type == "Boolean" and dock["end_code"].type == "Integer"
    assert dock["initial.relative.approach_velocity_x"].variability == "fixed"
    assert dock["initial.relative.approach_velocity_x"].unit == "m/s"
    assert dock["mechanism.buffer.axial_damping"].variability == "tunable"
    assert dock["mechanism.buffer.axial_damping"].unit == "N s/m"
    assert dock["mechanism.retraction.enabled"].type == "Boolean"
    units = {u.name: u.baseUnit for u in read_model_description(fmus["docking"]).unitDefinitions}
    assert (units["N s/m"].kg, units["N s/m"].m, units["N s/m"].s) == (1, 0, -1)
    assert units["deg"].rad == 1 and units["deg"].factor == pytest.approx(np.pi / 180, rel=1e-15)


def test_the_fmu_carries_the_resolved_scenario(fmus):
    want = scenario_yaml(load_scenario("paper"))
    for path in fmus.values():
        with zipfile.ZipFile(path) as z:
            assert z.read("resources/scenario.yaml").decode() == want


def test_every_mechanism_type_has_units_for_its_parameters(free_flight):
    """A mechanism type whose schema gains a field without a unit fails here (and at export)."""
    from sdhs.config.loader import validate_scenario
    from sdhs.fmi.variables import docking_parameters
    from sdhs.mechanism.types import TYPES

    for t in TYPES:
        data = dict(free_flight)
        if t.name != "link":
            data["mechanism"] = {"type": t.name}
        params = docking_parameters(validate_scenario(data))
        assert all(p.description for p in params), t.name
        assert [p for p in params if p.name.startswith("mechanism.")] or t.name == "none", t.name


# ---- the DCU FMU -----------------------------------------------------------------------------

WRENCH = ["F_S_S_x", "F_S_S_y", "F_S_S_z", "M_S_S_x", "M_S_S_y", "M_S_S_z"]


def test_dcu_fmu_driven_by_a_wrench_table_reproduces_the_dcu_steps(fmus):
    """fmpy drives the DCU FMU with a piecewise-constant wrench table, three scenario steps per
    communication step; every output equals sdhs's own dcu_step sequence (the distributed DCU's
    row after each step) to 1e-12 of the signal's largest magnitude."""
    spec = load_scenario("paper")
    m = build_model(spec)
    sub, n = 3, 150
    h = sub * m.dt
    rng = np.random.default_rng(7)
    w = np.column_stack([rng.uniform(-400, 100, n), rng.uniform(-80, 80, (n, 2)), rng.uniform(-30, 30, (n, 3))])
    table = np.zeros(2 * n, dtype=[("time", float)] + [(c, float) for c in WRENCH])
    for i in range(n):
        table[2 * i]["time"], table[2 * i + 1]["time"] = i * h, (i + 1) * h
        for j, c in enumerate(WRENCH):
            table[2 * i][c] = table[2 * i + 1][c] = w[i, j]
    res = simulate_fmu(str(fmus["dcu"]), start_time=0.0, stop_time=n * h, step_size=h, output_interval=h, input=table)
    assert res.shape[0] == n + 1
    np.testing.assert_allclose(res["time"], np.arange(n + 1) * h, rtol=0, atol=1e-12)

    # the reference: the DCU step itself, and the row the distributed DCU records
    d = make_data(m)
    q = np.zeros(6)
    ref = np.zeros((n + 1, NCOL))
    ws = np.zeros(6)
    src = Measured(ws)

    def row(k, out):
        stored = evaluate_kernel(m.dynamics, m.body, src, d.x, d.md, d.kbuf[-1], d.ws, d.wm, d.mws)
        record_row(m.dynamics, m.body, src, d.x, d.md, k * m.dt, stored, d.ws, d.wm, d.mws, d.xi, d.out, out)

    ws[:] = w[0]  # fmpy sets the inputs before the end of initialisation: the first row's wrench
    row(0, ref[0])
    for i in range(n):
        ws[:] = w[i]
        for _ in range(sub):
            assert dcu_step(m, d, ws, q)
        row((i + 1) * sub, ref[i + 1])
        _close(q[:3], ref[i + 1, _col("p_GP_G_x") : _col("p_GP_G_x") + 3], "location q")
    outputs = [v.name for v in read_model_description(fmus["dcu"]).modelVariables if v.causality == "output"]
    for name in outputs:
        _close(res[name], ref[:, _col(name)], name)
    # the wrench moved B, and it is internal: the total momentum stays
    assert np.ptp(res["v_NB_N_x"]) > 1e-3
    for c in ("P_N_x", "P_N_y", "P_N_z"):
        assert np.max(np.abs(res[c] - res[c][0])) <= 1e-9 * spec.passive.mass * np.max(np.abs(res["v_NB_N_x"])), c


def _col(name: str) -> int:
    from sdhs.dynamics.outputs import ROW

    return ROW.columns().index(name)


def test_dcu_fmu_refuses_a_communication_step_that_is_not_whole_steps(fmus, tmp_path):
    """A communication step that is not a whole number of scenario steps and a communication
    point that is not the FMU's time are refused (fmi2Discard, the step not taken), a fixed
    parameter set after initialisation is ignored; the reason is in the importer's log."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)

    logged = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message: logged.append(message))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    md = read_model_description(fmus["dcu"])
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmus["dcu"], unzipdir=tmp_path / "u"),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="refuse")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        x0 = fmu.getReal([vr["p_AB_G_x"]])
        with pytest.raises(FMICallException) as e:
            fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.0015)
        assert e.value.status == 2  # fmi2Discard
        assert fmu.getReal([vr["p_AB_G_x"]]) == x0  # not taken
        text = b" ".join(logged).decode()
        assert "not a whole number of the scenario's steps" in text and "run.step = 0.001" in text, text
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.002)  # two whole steps: accepted
        with pytest.raises(FMICallException):  # a communication point that is not the FMU's time
            fmu.doStep(currentCommunicationPoint=0.001, communicationStepSize=0.001)
        assert "but the FMU is at t = 0.002 s" in b" ".join(logged).decode()
        fmu.setReal([vr["active.mass"]], [100.0])  # a fixed parameter after initialisation
        assert "active.mass: a fixed parameter" in b" ".join(logged).decode()
        assert fmu.getReal([vr["active.mass"]]) == [13000.0]
        fmu.doStep(currentCommunicationPoint=0.002, communicationStepSize=0.001)  # and the FMU goes on
        assert fmu.getReal([vr["p_AB_G_x"]]) != x0
        fmu.terminate()
    finally:
        fmu.freeInstance()
    bad = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmus["dcu"], unzipdir=tmp_path / "b"),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    bad.instantiate(callbacks=callbacks, loggingOn=True)
    try:  # a parameter that makes the scenario invalid: every doStep refused, the field named
        bad.setupExperiment(startTime=0.0)
        bad.setReal([vr["passive.mass"]], [-5.0])
        bad.enterInitializationMode()
        bad.exitInitializationMode()
        with pytest.raises(FMICallException):
            bad.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.001)
        assert "the parameters do not make a valid scenario: passive.mass" in b" ".join(logged).decode()
        bad.terminate()
    finally:
        bad.freeInstance()


def test_an_internal_error_is_logged_and_refuses_the_steps_not_raised(fmus, tmp_path, monkeypatch):
    """No Python exception leaves a slave (pythonfmu's binary would crash the importer): an
    unexpected error in a step is logged, that step and every later one refused."""
    from pythonfmu.enums import Fmi2Status

    from sdhs.fmi.slaves import DcuSlave

    with zipfile.ZipFile(fmus["dcu"]) as z:
        z.extract("resources/scenario.yaml", tmp_path)
    slave = DcuSlave(instance_name="direct", resources=str(tmp_path / "resources"))
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    assert slave.do_step(0.0, 0.002) and slave.k == 2

    def broken(n):
        raise ZeroDivisionError("on purpose")

    monkeypatch.setattr(slave, "_advance", broken)
    assert slave.do_step(0.002, 0.001) is False
    monkeypatch.undo()
    assert slave.do_step(0.002, 0.001) is False and slave.k == 2  # refused from then on
    errors = [m.msg for m in slave.log_queue if m.status == Fmi2Status.error]
    assert errors and all("internal error at t = 0.002 s: ZeroDivisionError: on purpose" in m for m in errors), errors
    assert len(errors) == 2


def test_fmu_states_roll_back(fmus, tmp_path):
    """getFMUstate / setFMUstate and their serialised form: stepping again from a saved state
    gives the same outputs, bit for bit."""
    for kind in ("dcu", "docking"):
        fmu, vr = _instance(fmus[kind], tmp_path, kind)
        outs = [vr[n] for n in ("p_AB_G_x", "p_AB_G_y", "F_B_G_x", "phi_beta", "v_NB_N_x")]
        try:
            t = 0.0
            if kind == "dcu":
                fmu.setReal([vr["F_S_S_x"], vr["M_S_S_y"]], [-150.0, 12.0])
            for _ in range(20):
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.01)
                t += 0.01
            state = fmu.getFMUstate()
            blob = fmu.serializeFMUstate(state)
            ys = []
            for _ in range(3):
                tt = t
                for _ in range(30):
                    fmu.doStep(currentCommunicationPoint=tt, communicationStepSize=0.01)
                    tt += 0.01
                ys.append(fmu.getReal(outs))
                fmu.setFMUstate(state) if len(ys) == 1 else fmu.setFMUstate(fmu.deSerializeFMUstate(blob))
            assert ys[0] == ys[1] == ys[2], kind
            assert ys[0] != fmu.getReal(outs), kind  # the roll back moved the outputs back
            fmu.freeFMUstate(state)
        finally:
            fmu.terminate()
            fmu.freeInstance()


# ---- the docking FMU -------------------------------------------------------------------------


def test_docking_fmu_reproduces_sdhs_run(fmus, tmp_path):
    """fmpy simulates the docking FMU through first touch and capture, five scenario steps per
    communication step; every output equals the telemetry that `sdhs run` of the same scenario
    writes (its results folder) at the communication points to 1e-12 of the signal's largest
    magnitude; phase, captured and the energy balance too."""
    from sdhs.telemetry.results import read_run_folder

    t_end, sub = 3.0, 5
    run_dir = tmp_path / "run"
    assert main(["run", "paper", "--set", f"run.duration={t_end}", "--out", str(run_dir), "--quiet"]) == 0
    folder = read_run_folder(run_dir)
    columns = list(folder.tel)
    rows = np.column_stack([folder.tel[c] for c in columns])[::sub]
    h = sub * folder.summary["step_s"]
    res = simulate_fmu(str(fmus["docking"]), stop_time=t_end, step_size=h, output_interval=h)
    assert res.shape[0] == rows.shape[0] == 601
    np.testing.assert_allclose(res["time"], rows[:, 0], rtol=0, atol=1e-12)
    md = read_model_description(fmus["docking"])
    # the outputs are the run's columns, every one that is named (unused slots left out)
    named = [c for c in columns if c != "t" and not re.fullmatch(r"(diss|drive|mech)_\d+", c)]
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.name not in ("captured", "end_code")]
    assert outputs == named
    assert {"W_in_latch_closing", "W_in_retraction_drive", "E_diss_buffer_dampers"} <= set(outputs)
    # `events`: located since the previous row, the FMU's rows every `sub` steps: the run's
    # counts summed over each communication step (the first row: the initial state's)
    every = np.column_stack([folder.tel[c] for c in columns])
    ev = every[:, columns.index("events")]
    windows = np.concatenate([[ev[0]], np.add.reduceat(ev[1:], np.arange(0, ev.size - 1, sub))])
    assert windows.sum() == ev.sum() >= 10  # the paper run's touch, bounces and latch were located
    rows[:, columns.index("events")] = windows
    for v in md.modelVariables:
        if v.causality != "output" or v.name in ("captured", "end_code"):
            continue
        ref = rows[:, columns.index(v.name)]
        if v.type == "Integer":
            np.testing.assert_array_equal(res[v.name], ref.astype(int), err_msg=v.name)
        else:
            _close(res[v.name], ref, v.name)
    t_cap = folder.summary["mechanism"]["capture_time_s"]
    assert 0.0 < t_cap < t_end
    np.testing.assert_array_equal(res["captured"], res["time"] >= t_cap - 1e-9)
    assert (res["end_code"] == 0).all()
    assert np.max(np.abs(res["F_B_G_x"])) > 100.0  # the contact happened
    # the energy balance in the FMU's outputs: E_total = E_kin + E_stored + E_diss - W_in, the
    # drives' work booked in (the latch closed and the retraction drove within the 3 s)
    w_in = res["W_in_latch_closing"] + res["W_in_retraction_drive"]
    assert res["W_in_latch_closing"][-1] > 0.1 and res["W_in_retraction_drive"][-1] > 0.1
    _close(res["E_total"], res["E_kin"] + res["E_stored"] + res["E_diss"] - w_in, "E_total")
    assert np.ptp(res["E_total"]) < 1e-3 * res["E_total"][0]


def test_docking_fmu_parameters_initial_conditions_and_a_tuned_mechanism(fmus, tmp_path):
    """An initial condition set before initialisation gives the run of that scenario; a
    mechanism parameter tuned between two communication steps acts from the next step on
    (the ideal loop continued with the tuned constants)."""
    spec = load_scenario("paper", ["initial.relative.approach_velocity=[0.08, 0.0, 0.0]"])
    m = build_model(spec)
    fmu, vr = _instance_with(fmus["docking"], tmp_path, {"initial.relative.approach_velocity_x": 0.08})
    names = ("p_AB_G_x", "p_AB_G_y", "F_B_G_x", "phi_beta", "buffer_stroke")
    try:
        t, n1, n2 = 0.0, 200, 150  # communication steps of 0.01 s: tuned at 2.0 s (captured), compared at 3.5 s
        for _ in range(n1):
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.01)
            t += 0.01
        fmu.setReal([vr["mechanism.buffer.axial_damping"]], [2.0e4])
        for _ in range(n2):
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.01)
            t += 0.01
        got = fmu.getReal([vr[n] for n in names])
    finally:
        fmu.terminate()
        fmu.freeInstance()
    d = make_data(m)
    rec = np.zeros((0, NCOL))
    assert simulate(m, d, 0, n1 * 10, rec) == (n1 * 10, 0)
    m2 = m._replace(mech=build_model(load_scenario("paper", [
        "initial.relative.approach_velocity=[0.08, 0.0, 0.0]", "mechanism.buffer.axial_damping=2.0e4"])).mech)
    assert simulate(m2, d, n1 * 10, n2 * 10, rec) == (n2 * 10, 0)
    row = np.zeros(NCOL)
    stored = evaluate_kernel(m2.dynamics, m2.body, m2.mech, d.x, d.md, d.kbuf[-1], d.ws, d.wm, d.mws)
    record_row(m2.dynamics, m2.body, m2.mech, d.x, d.md, (n1 + n2) * 10 * m.dt, stored, d.ws, d.wm, d.mws, d.xi, d.out, row)
    cols = run_ideal(build_model(load_scenario("paper", ["run.duration=0.01"]))).columns
    want = [row[cols.index(n)] for n in names]
    for n, a, b in zip(names, got, want):
        assert abs(a - b) <= REL * max(abs(b), 1e-3), (n, a, b)
    # and the untuned run differs (the tuning acted)
    d0 = make_data(m)
    simulate(m, d0, 0, (n1 + n2) * 10, rec)
    assert abs(d0.x[0] - d.x[0]) + abs(d0.x[7] - d.x[7]) > 0.0


def test_docking_fmu_ends_where_the_run_ends_and_holds(fmus):
    """A mechanism parameter given as a start value (a capture timeout far shorter than the
    capture): the run ends in a failure; the FMU's end_code is the run's end code from the
    communication point of the end on, and its outputs hold the run's last row."""
    ref = run_ideal(build_model(load_scenario("paper", ["run.duration=1.0", "mechanism.capture_timeout=0.2"])))
    assert ref.end_code > 0 and ref.steps < 1000
    res = simulate_fmu(str(fmus["docking"]), stop_time=1.0, step_size=0.01, output_interval=0.01,
                       start_values={"mechanism.capture_timeout": 0.2})
    t_end = ref.steps * ref.model.dt
    after = res["time"] >= t_end - 1e-9
    assert after.any() and not after.all()
    np.testing.assert_array_equal(res["end_code"][after], ref.end_code)
    assert (res["end_code"][~after] == 0).all()
    for name in ("p_AB_G_x", "F_B_G_x", "phi_beta"):
        _close(res[name][after], np.full(after.sum(), ref.data[-1, ref.columns.index(name)]), name)
    assert not res["captured"].any()


def _instance_with(path: Path, tmp_path: Path, values: dict):
    md = read_model_description(path)
    unzipdir = extract(path, unzipdir=tmp_path / "inst-params")
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="p")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.setReal([vr[k] for k in values], list(values.values()))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, vr


# ---- the command line ------------------------------------------------------------------------


@pytest.mark.parametrize("args, field", [
    (["fmu", "export", "no-such-scenario", "--kind", "dcu"], "scenario: no preset named 'no-such-scenario'"),
    (["fmu", "export", "paper", "--kind", "docking", "--set", "passive.mass=-1"], "passive.mass"),
    (["fmu", "export", "paper", "--kind", "scu"], "--kind: must be dcu or docking"),
    (["fmu", "export", "paper"], "--kind"),
    (["fmu", "export", "paper", "--kind", "dcu", "--out", "x.zip"], "--out: must be a .fmu file"),
])
def test_bad_input_is_one_line_and_exit_2(args, field, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and field in err, err
    assert not list(tmp_path.iterdir())
