"""`sdhs fmu export`: a scenario as an FMI 2.0 co-simulation FMU, built by pythonfmu.

The FMU holds the modelDescription (every variable with unit and description), pythonfmu's
binaries (Linux x86-64, Windows x86-64), a two-line script naming the slave class of
:mod:`sdhs.fmi.slaves` and the resolved scenario (``resources/scenario.yaml``), so the FMU
reproduces the run it was made from. It does not hold sdhs: the machine that runs it needs a
Python with sdhs installed (docs/fmi.md).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from sdhs.config.scenario import Scenario
from sdhs.fmi.slaves import SCENARIO_FILE, SLAVES, resolved_scenario_text
from sdhs.fmi.variables import KINDS
from sdhs.model import build_model

MODEL_IDENTIFIERS = {kind: f"sdhs_{kind}" for kind in KINDS}  #: the FMU's modelIdentifier (and its binary's name)


def _script(kind: str) -> str:
    cls = SLAVES[kind]
    ident = MODEL_IDENTIFIERS[kind]
    return (
        f'"""The sdhs {kind} FMU\'s slave: {cls.__module__}.{cls.__name__} on resources/{SCENARIO_FILE}."""\n\n'
        f"from {cls.__module__} import {cls.__name__}, keep_namespace\n\n"
        "keep_namespace(globals())  # see sdhs.fmi.slaves.keep_namespace\n\n\n"
        f"class {ident}({cls.__name__}):\n"
        f'    """{cls.__name__} of the scenario in resources/{SCENARIO_FILE} (made by `sdhs fmu export`)."""\n'
    )


def export_fmu(spec: Scenario, kind: str, out: Path) -> Path:
    """Write the FMU of kind ``kind`` (``dcu`` or ``docking``) of a validated scenario to ``out``
    (a ``.fmu`` file, replaced whole if it exists); returns ``out``. ValueError for an unknown
    kind; :class:`sdhs.model.ModelError` if no Model can be built from the scenario; RuntimeError
    if pythonfmu has no binary for this platform."""
    from pythonfmu import FmuBuilder

    if kind not in KINDS:
        raise ValueError(f"--kind: must be {' or '.join(KINDS)} (got {kind!r})")
    if not FmuBuilder.has_binary():
        raise RuntimeError("pythonfmu has no FMU binary for this platform")
    build_model(spec)  # the scenario builds (ModelError names the field otherwise)
    out = Path(out)
    ident = MODEL_IDENTIFIERS[kind]
    with tempfile.TemporaryDirectory(prefix="sdhs-fmu-") as tmp:
        src = Path(tmp) / "src"
        src.mkdir()
        script = src / f"{ident}.py"
        script.write_text(_script(kind))
        scenario = src / SCENARIO_FILE
        scenario.write_text(resolved_scenario_text(spec))
        built = Path(tmp) / f"{ident}.fmu"
        path_before = list(sys.path)
        try:
            FmuBuilder.build_FMU(script, dest=built, project_files=[scenario],
                                 canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            sys.path[:] = path_before  # the builder puts the script's folder first
            sys.modules.pop(ident, None)  # the next export or import loads the FMU's own copy
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_name(f".{out.name}.partial-{os.getpid()}")
        partial.write_bytes(built.read_bytes())
        os.replace(partial, out)
    return out
