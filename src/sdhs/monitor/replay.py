"""Replay of a finished run: a results folder (docs/telemetry.md) prepared for the page.

The page plays the run itself (play/pause, a time cursor, a speed), from two read-only GETs:
``/replay/meta.json`` (column names, summary.json, the fault list, stroke limits, geometry) and
``/replay/data.bin`` (the rows, little-endian float64, column-major). The server keeps no
playback state, so replay needs no control endpoint either.

Long runs are decimated by a whole stride so that at most ``max_cells`` numbers are sent; the
rows that are sent are the recorded rows themselves (no averaging), the last one included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdhs.monitor import columns as monitor_columns
from sdhs.telemetry.results import TELEMETRY_FILE, read_documents

MAX_CELLS = 3_000_000  #: numbers sent to the page at most (24 MB as float64)
VIEW_PREFIX = "_view_"  #: derived columns for the 3D view (plate joints in G), not telemetry


@dataclass
class ReplayData:
    """A results folder's telemetry (``data`` (n_columns, rows) float64) and its documents."""

    run_dir: Path
    columns: list[str]
    data: np.ndarray
    rows_total: int
    stride: int
    summary: dict
    scenario: dict | None
    table_meta: dict
    faults: list[dict] = field(default_factory=list)

    @property
    def rows(self) -> int:
        return int(self.data.shape[1])

    def meta_json(self, speed: float, autoplay: bool = True) -> dict:
        """The ``/replay/meta.json`` document (JSON-safe): columns, row counts and stride, time
        span (s), replay ``speed``, ``autoplay`` (the page starts playing when it opens), summary, faults, link statistics, leg stroke limits, the
        mechanism's phases (all, captured, failure), the platform states and fault bits, the 3D
        view's base joints."""
        from sdhs.monitor.platform_view import PlatformView

        view = PlatformView.from_documents(self.table_meta, self.scenario)
        mech = {"mechanism": self.table_meta.get("mechanism") or ((self.scenario or {}).get("mechanism") or {}).get("type")}
        t = self.data[self.columns.index(monitor_columns.TIME)]
        return monitor_columns.json_safe(
            {
                "type": "hello",
                "mode": "replay",
                "run_dir": str(self.run_dir),
                "name": self.summary.get("name", self.run_dir.name),
                "columns": self.columns,
                "rows": self.rows,
                "rows_total": self.rows_total,
                "stride": self.stride,
                "t_start": float(t[0]) if self.rows else 0.0,
                "t_end": float(t[-1]) if self.rows else 0.0,
                "speed": speed,
                "autoplay": bool(autoplay),
                "summary": self.summary,
                "faults": self.faults,
                "links": monitor_columns.links_from_summary(self.summary),
                "stroke": monitor_columns.leg_stroke_limits(self.table_meta, self.summary, self.scenario or {}),
                "phase_names": list(monitor_columns.phase_names({**self.table_meta, **mech})),
                "captured_phases": list(monitor_columns.captured_phases({**self.table_meta, **mech})),
                "failure_phases": list(monitor_columns.failure_phases({**self.table_meta, **mech})),
                "platform_state_names": list(monitor_columns.platform_state_names()),
                "fault_bits": {str(k): v for k, v in monitor_columns.fault_bit_names().items()},
                "platform": view.static(),
                "sources": {"0": {"name": "results", "columns": [c for c in self.columns if not c.startswith(VIEW_PREFIX)], "meta": self.table_meta}},
            }
        )

    def payload(self) -> bytes:
        """The rows as little-endian float64, column after column (NaN where not finite)."""
        return np.ascontiguousarray(self.data, dtype="<f8").tobytes()


def load_results(run_dir, max_cells: int = MAX_CELLS) -> ReplayData:
    """Read ``run_dir``/telemetry.parquet (+ summary.json, scenario.yaml) for the replay page.

    Raises ValueError ("run_dir: ...") for a folder without readable telemetry.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    run_dir = Path(run_dir)
    path = run_dir / TELEMETRY_FILE
    if not run_dir.is_dir():
        raise ValueError(f"run_dir: {run_dir} is not a folder")
    if not path.is_file():
        raise ValueError(f"run_dir: {run_dir} has no telemetry.parquet")
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as e:
        raise ValueError(f"run_dir: {path} is not readable Parquet ({e})") from None
    summary, scenario = read_documents(run_dir)
    table_meta = {}
    for k, v in (table.schema.metadata or {}).items():
        key = k.decode(errors="replace").removeprefix("sdhs.")
        table_meta[key] = v.decode(errors="replace")

    names = []
    arrays = []
    for i, name in enumerate(table.column_names):
        if name in names:
            continue  # a repeated name: the first column of that name is shown
        col = table.column(i)
        if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type) or pa.types.is_boolean(col.type)):
            continue
        names.append(name)
        arrays.append(col.to_numpy(zero_copy_only=False).astype(np.float64))
    n = table.num_rows
    if monitor_columns.TIME not in names:
        step = float(summary.get("step_s", 1.0)) * float((scenario or {}).get("run", {}).get("record_every", 1) or 1)
        names.insert(0, monitor_columns.TIME)
        arrays.insert(0, np.arange(n) * step)
    if n == 0:
        raise ValueError(f"run_dir: {path} has no rows")

    n_view = 21
    stride = max(1, math.ceil(n * (len(names) + n_view) / max_cells))
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    data = np.vstack([a[idx] for a in arrays])

    view_names, view_data = _view_columns(names, data, table_meta, scenario)
    if view_names:
        names = names + view_names
        data = np.vstack([data, view_data])
    return ReplayData(
        run_dir=run_dir,
        columns=names,
        data=data,
        rows_total=n,
        stride=stride,
        summary=summary,
        scenario=scenario,
        table_meta=table_meta,
        faults=monitor_columns.faults_from_summary(summary),
    )


def _view_columns(names, data, table_meta, scenario):
    """Plate joints (6 x 3) and the probe tip (3) in G per row, for the 3D view."""
    if not all(c in names for c in monitor_columns.PLATE_POSITION + monitor_columns.CARDAN):
        return [], None
    from sdhs.monitor.platform_view import PlatformView

    view = PlatformView.from_documents(table_meta, scenario)
    p = data[[names.index(c) for c in monitor_columns.PLATE_POSITION]]
    phi = data[[names.index(c) for c in monitor_columns.CARDAN]]
    rows = data.shape[1]
    out = np.full((21, rows), np.nan)
    for k in range(rows):
        pose = view.pose(p[:, k].tolist(), phi[:, k].tolist())
        if pose is not None:
            out[:18, k] = np.asarray(pose["plate_G"]).ravel()
            out[18:, k] = pose["probe_tip_G"]
    view_names = [f"{VIEW_PREFIX}plate_{i}_{a}" for i in range(6) for a in "xyz"] + [f"{VIEW_PREFIX}probe_tip_{a}" for a in "xyz"]
    return view_names, out
