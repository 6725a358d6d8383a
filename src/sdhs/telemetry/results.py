"""The results folder (docs/telemetry.md): the one place that writes and reads it.

A run's folder holds ``scenario.yaml`` (the resolved scenario), ``telemetry.parquet`` (one row
per recorded step), ``summary.json``, and the report's ``figures/`` and ``report.html``.
:func:`write_results` writes the first three; :func:`read_run_folder` reads a folder back for
the report, the comparison and the monitor's replay.

A command writes its folder into a hidden sibling and moves it into place when it is complete
(:func:`staged`): an earlier results folder there is replaced whole, and an interrupted command
leaves the place as it was. :func:`out_dir_problem` says
before any work whether a folder may be written over.
"""

from __future__ import annotations

import json
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import yaml

from sdhs.telemetry.parquet import write_telemetry

SCENARIO_FILE = "scenario.yaml"
TELEMETRY_FILE = "telemetry.parquet"
SUMMARY_FILE = "summary.json"
FIGURES_DIR = "figures"
REPORT_FILE = "report.html"


class RunFolderError(ValueError):
    """A results folder that cannot be read: the message is one line naming the path."""


@dataclass
class RunFolder:
    """One results folder in memory.

    ``tel``: column name -> float64 array (n_rows,), one row per recorded step, SI units;
    ``summary``: summary.json (empty if the file is absent); ``scenario_text``: the resolved
    scenario.yaml as written (empty if absent); ``notes``: what was missing or unreadable.
    """

    path: Path
    tel: dict[str, np.ndarray]
    summary: dict
    scenario_text: str = ""
    notes: list[str] = field(default_factory=list)


def read_telemetry_columns(path: Path) -> dict[str, np.ndarray]:
    """The numeric columns of a telemetry Parquet file as float64 arrays (others are dropped)."""
    table = pq.read_table(path)
    out: dict[str, np.ndarray] = {}
    for name in table.column_names:
        try:
            out[name] = np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=float)
        except (TypeError, ValueError):
            continue
    return out


def read_run_folder(path: Path | str, what: str = "run folder") -> RunFolder:
    """Read telemetry.parquet (required), summary.json and scenario.yaml (optional) of a results folder.

    Raises RunFolderError (one line: ``<what>: <problem>: <path>``) if the folder or its
    telemetry is missing or unreadable, or the telemetry has no ``t`` column.
    """
    p = Path(path)
    if not p.exists():
        raise RunFolderError(f"{what}: no such folder: {p}")
    if not p.is_dir():
        raise RunFolderError(f"{what}: not a folder: {p}")
    tp = p / TELEMETRY_FILE
    if not tp.is_file():
        raise RunFolderError(f"{what}: no telemetry.parquet in {p}")
    try:
        tel = read_telemetry_columns(tp)
    except Exception as e:  # pyarrow raises several types for damaged files
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise RunFolderError(f"{what}: cannot read {tp} ({msg})") from None
    if "t" not in tel or tel["t"].size == 0:
        raise RunFolderError(f"{what}: no time column 't' (or no rows) in {tp}")
    notes: list[str] = []
    summary: dict = {}
    sp = p / SUMMARY_FILE
    if sp.is_file():
        try:
            loaded = json.loads(sp.read_text())
            summary = loaded if isinstance(loaded, dict) else {}
        except (OSError, ValueError) as e:
            notes.append(f"summary.json unreadable ({e}); summary numbers from the telemetry only")
    else:
        notes.append("no summary.json; summary numbers from the telemetry only")
    scen = p / SCENARIO_FILE
    scenario_text = ""
    if scen.is_file():
        try:
            scenario_text = scen.read_text()
        except OSError as e:
            notes.append(f"scenario.yaml unreadable ({e})")
    else:
        notes.append("no scenario.yaml in the folder")
    mech = summary.get("mechanism")
    if not isinstance(mech, dict) or not isinstance(mech.get("type"), str):
        kind = _mechanism_type(tp, scenario_text)
        if kind is not None:  # the type is configuration: known even where the summary lacks it
            summary["mechanism"] = {**(mech if isinstance(mech, dict) else {}), "type": kind}
    return RunFolder(p, tel, summary, scenario_text, notes)


def _mechanism_type(telemetry_path: Path, scenario_text: str) -> str | None:
    """The run's mechanism type name: the telemetry's schema metadata ``sdhs.mechanism``, else
    scenario.yaml's ``mechanism.type``; None if neither says."""
    try:
        meta = pq.read_schema(telemetry_path).metadata or {}
        kind = meta.get(b"sdhs.mechanism")
        if kind:
            return kind.decode()
    except Exception:  # already read once: a schema error here only loses the fallback
        pass
    try:
        doc = yaml.safe_load(scenario_text) if scenario_text else None
    except yaml.YAMLError:
        return None
    kind = ((doc or {}).get("mechanism") or {}).get("type") if isinstance(doc, dict) else None
    return kind if isinstance(kind, str) else None


def is_results_folder(path: Path | str) -> bool:
    """True if ``path`` is a folder an sdhs command wrote (it holds summary.json and scenario.yaml)."""
    p = Path(path)
    return p.is_dir() and (p / SUMMARY_FILE).is_file() and (p / SCENARIO_FILE).is_file()


def out_dir_problem(out_dir: Path | str, force: bool = False) -> str | None:
    """Why ``out_dir`` may not become a results folder (None if it may): a non-empty folder that is
    not an sdhs results folder is kept unless ``force``."""
    p = Path(out_dir)
    if p.is_dir() and not force and not is_results_folder(p) and any(p.iterdir()):
        return f"{p} is a folder that holds other files (not an sdhs results folder): choose another, or pass --force to replace it"
    return None


def staging_dir(out_dir: Path | str) -> Path:
    """A fresh hidden sibling of ``out_dir`` to write the folder into (its parents made)."""
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = out.parent / f".{out.name}.partial-{os.getpid()}"
    discard(stage)
    stage.mkdir()
    return stage


def publish(stage: Path, out_dir: Path | str) -> Path:
    """Move the complete folder ``stage`` to ``out_dir``, replacing what was there whole."""
    out = Path(out_dir)
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        discard(old)
        out.rename(old)
    stage.rename(out)
    if old is not None:
        discard(old)
    return out


@contextmanager
def staged(out_dir: Path | str):
    """``with staged(out_dir) as stage:`` write the folder into ``stage``; it becomes ``out_dir``
    (:func:`publish`) when the block ends, and is discarded if the block raises."""
    stage = staging_dir(out_dir)
    try:
        yield stage
    except BaseException:
        discard(stage)
        raise
    publish(stage, out_dir)


def discard(path: Path) -> None:
    """Remove a staging (or replaced) folder, if it is there."""
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists():
        path.unlink()


def write_results(out_dir: Path | str, scenario_text: str, columns: list[str], data: np.ndarray, summary: dict,
                  meta: dict | None = None) -> dict[str, Path]:
    """Write scenario.yaml (the resolved scenario's text), telemetry.parquet (``data`` (n_rows,
    n_cols) float64 under ``columns``, ``meta`` in its schema metadata) and summary.json into
    out_dir (made if missing); returns their paths by kind."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"scenario": out / SCENARIO_FILE, "telemetry": out / TELEMETRY_FILE, "summary": out / SUMMARY_FILE}
    paths["scenario"].write_text(scenario_text)
    write_telemetry(paths["telemetry"], columns, data, meta)
    paths["summary"].write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return paths


def read_documents(run_dir: Path | str) -> tuple[dict, dict | None]:
    """(summary.json, scenario.yaml as a mapping or None) of a results folder; ValueError
    (``run_dir: ...``) for a summary that is not a JSON object."""
    import yaml

    run_dir = Path(run_dir)
    summary_path = run_dir / SUMMARY_FILE
    summary = {}
    if summary_path.is_file():
        try:
            summary = json.loads(summary_path.read_text())
        except ValueError as e:
            raise ValueError(f"run_dir: {summary_path} is not JSON ({e})") from None
        if not isinstance(summary, dict):
            raise ValueError(f"run_dir: {summary_path} is not a JSON object")
    scenario = None
    scen_path = run_dir / SCENARIO_FILE
    if scen_path.is_file():
        try:
            loaded = yaml.safe_load(scen_path.read_text())
            scenario = loaded if isinstance(loaded, dict) else None
        except yaml.YAMLError:
            scenario = None
    return summary, scenario
