"""`sdhs export` and `sdhs columns`: a results folder's telemetry for other tools, and what each column means."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, app, check_out_dir

_SUFFIX = {"csv": ".csv", "hdf5": ".h5", "mat": ".mat"}


def _run_folder(run_dir: Path):
    from sdhs.telemetry.results import RunFolderError, read_run_folder

    try:
        return read_run_folder(run_dir, "RUN_DIR")
    except RunFolderError as e:
        raise BadInput(str(e)) from None


@app.command("export")
def export(
    run_dir: Path = typer.Argument(..., metavar="RUN_DIR", help="a results folder (from `sdhs run` or `sdhs hil`)"),
    fmt: str = typer.Option(..., "--format", metavar="csv|hdf5|mat", help="csv (a header row), hdf5 (one dataset per column) or mat (MATLAB, one variable per column)"),
    out: Optional[Path] = typer.Option(None, "--out", metavar="FILE", help="output file (default: RUN_DIR/telemetry.csv, .h5 or .mat)"),
) -> None:
    """Write a results folder's telemetry as CSV, HDF5 or a MATLAB .mat file."""
    if fmt not in _SUFFIX:
        raise BadInput(f"--format: must be csv, hdf5 or mat (got {fmt!r})")
    _run_folder(run_dir)
    target = out if out is not None else run_dir / f"telemetry{_SUFFIX[fmt]}"
    if target.is_dir():
        raise BadInput(f"--out: {target} is a folder, not a file")
    if not target.exists():
        check_out_dir(target)  # under a file, or in a folder that cannot be written
    from sdhs.telemetry import parquet

    write = {"csv": parquet.export_csv, "hdf5": parquet.export_hdf5, "mat": parquet.export_mat}[fmt]
    try:
        write(run_dir / "telemetry.parquet", target)
    except ValueError as e:
        raise BadInput(f"--format {fmt}: {e}") from None
    except OSError as e:
        raise BadInput(f"--out: cannot write {target} ({e.strerror or e})") from None
    print(f"{fmt}: {target}")


@app.command("columns")
def columns(
    run_dir: Path = typer.Argument(..., metavar="RUN_DIR", help="a results folder (from `sdhs run` or `sdhs hil`)"),
) -> None:
    """List a results folder's telemetry columns with unit, frame and meaning (docs/telemetry.md)."""
    import pyarrow.parquet as pq

    from sdhs.report.tables import column_descriptions

    rf = _run_folder(run_dir)
    kind = (rf.summary.get("mechanism") or {}).get("type")
    known = column_descriptions(kind)
    names = pq.read_schema(run_dir / "telemetry.parquet").names
    width = max(len(n) for n in names)
    print(f"{len(names)} columns of {run_dir / 'telemetry.parquet'} (mechanism: {kind or 'unknown'})")
    print(f"{'column':{width}s}  {'unit':8s} {'frame':5s} meaning")
    for n in names:
        unit, frame, doc = known.get(n, ("?", "?", "not described"))
        print(f"{n:{width}s}  {unit or '-':8s} {frame or '-':5s} {doc}")


@app.command("report")
def report(
    run_dir: Path = typer.Argument(..., metavar="RUN_DIR", help="a results folder (from `sdhs run` or `sdhs hil`)"),
) -> None:
    """(Re)make a results folder's figures/ and report.html from its telemetry and summary."""
    _run_folder(run_dir)
    from sdhs.report import write_report

    try:
        paths = write_report(run_dir)
    except OSError as e:
        raise BadInput(f"RUN_DIR: cannot write in {run_dir} ({e.strerror or e})") from None
    print(f"report: {paths['report']}")
