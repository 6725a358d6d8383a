"""Telemetry files: Parquet (the results folder's format), with HDF5 and CSV exports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


def write_telemetry(path: Path, columns: list[str], data: np.ndarray, meta: dict | None = None) -> None:
    """One float64 column per name, one row per recorded step; meta goes into the schema metadata."""
    table = pa.table({name: data[:, i] for i, name in enumerate(columns)})
    if meta:
        table = table.replace_schema_metadata({f"sdhs.{k}": str(v) for k, v in meta.items()})
    pq.write_table(table, path)


def read_telemetry(path: Path) -> dict[str, np.ndarray]:
    """Every column of a telemetry Parquet file as a numpy array (n_rows,), in file order."""
    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}


def export_hdf5(parquet_path: Path, h5_path: Path) -> None:
    """The telemetry as an HDF5 file, one dataset per column (MATLAB: h5read(file, '/t'))."""
    import h5py

    cols = read_telemetry(parquet_path)
    with h5py.File(h5_path, "w") as f:
        for k, v in cols.items():
            f.create_dataset(k, data=v)


def export_csv(parquet_path: Path, csv_path: Path) -> None:
    """The telemetry as a CSV file: a header row of column names, one line per recorded step."""
    import pyarrow.csv as pcsv

    pcsv.write_csv(pq.read_table(parquet_path), csv_path)


def export_mat(parquet_path: Path, mat_path: Path) -> None:
    """The telemetry as a MATLAB file (scipy.io.savemat, format 5): one column vector per column
    (n_rows, 1) under its name, and ``columns``, the names in file order (MATLAB:
    ``load(file)`` or ``S = load(file); S.t``)."""
    from scipy.io import savemat

    cols = read_telemetry(parquet_path)
    bad = [k for k in cols if not (k.isidentifier() and len(k) <= 63 and k[0].isalpha())]
    if bad:
        raise ValueError(f"columns not usable as MATLAB names: {', '.join(bad)}")
    data = {k: np.asarray(v, dtype=np.float64).reshape(-1, 1) for k, v in cols.items()}
    data["columns"] = np.array(list(cols), dtype=object)
    savemat(mat_path, data, do_compression=True, oned_as="column")
