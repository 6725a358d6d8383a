"""Crash-safe telemetry recording: an Arrow IPC stream flushed every 100 ms.

A Parquet file is readable only once its footer is written, so a recorder killed mid-run would
leave nothing. The recorder instead appends record batches to an Arrow IPC *stream* file
(``.arrows``) and flushes every ``flush_s`` (default 0.1 s): after a kill -9 of any process,
including the recorder itself, everything up to the last flush is on disk and
:func:`read_stream_file` reads it (a torn last batch is ignored). At a clean end the stream is
converted to ``telemetry.parquet``.

The flush runs in the realtime loop's thread, so it must be cheap whatever the number of
columns: each batch holds one column ``rows``, a fixed-size list of all the row's float64
values, built from the row buffer in two calls (the names are in the schema metadata
``sdhs.columns``; :func:`read_stream_file` returns the named columns). Measured on the 2-core
VM, cold (one flush per 100 ms, 100 rows of 90 columns): a batch of named columns cost 590 us
median and up to 10 ms of CPU time; the single list column about 130 us (40 us to build,
90 us to serialise), after a first write at start-up that takes milliseconds.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc


class StreamRecorder:
    """Append rows of a fixed schema; a batch is written and flushed every flush_s seconds."""

    def __init__(self, path: Path, columns: list[str], flush_s: float = 0.1, capacity: int = 4096, meta: dict | None = None):
        self.path = Path(path)
        self.columns = list(columns)
        self.flush_ns = int(flush_s * 1e9)
        md = {f"sdhs.{k}": str(v) for k, v in (meta or {}).items()}
        md["sdhs.columns"] = json.dumps(self.columns)
        self.schema = pa.schema([pa.field("rows", pa.list_(pa.float64(), len(self.columns)))], metadata=md)
        self._file = open(self.path, "wb")
        self._writer = ipc.new_stream(self._file, self.schema)
        self._buf = np.zeros((capacity, len(self.columns)))
        self._n = 0
        self.rows = 0
        self._write(0)  # an empty first batch: pyarrow's first write costs milliseconds, not in the loop
        self._next_flush = time.monotonic_ns() + self.flush_ns

    def append(self, values) -> None:
        if self._n == self._buf.shape[0]:
            self.flush()
        self._buf[self._n] = values
        self._n += 1
        self.rows += 1
        if time.monotonic_ns() >= self._next_flush:
            self.flush()

    def flush(self) -> None:
        self._next_flush = time.monotonic_ns() + self.flush_ns
        if self._n == 0:
            return
        self._write(self._n)
        self._n = 0

    def _write(self, n: int) -> None:
        flat = pa.array(self._buf[:n].reshape(-1))
        batch = pa.record_batch([pa.FixedSizeListArray.from_arrays(flat, len(self.columns))], schema=self.schema)
        self._writer.write_batch(batch)
        self._file.flush()

    def close(self) -> None:
        if self._writer is None:
            return
        self.flush()
        self._writer.close()
        self._file.close()
        self._writer = None


def read_stream_file(path: Path) -> pa.Table:
    """All complete batches of an Arrow IPC stream file, also one cut short by a crash."""
    batches = []
    schema = None
    with open(path, "rb") as f:
        try:
            reader = ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError):
            raise ValueError(f"{path}: no telemetry schema written (recording never started)") from None
        schema = reader.schema
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError, EOFError):
                break  # torn last batch after a crash
    table = pa.Table.from_batches(batches, schema=schema)
    md = schema.metadata or {}
    if b"sdhs.columns" not in md or schema.names != ["rows"]:
        return table
    names = json.loads(md[b"sdhs.columns"])
    rows = table.column("rows").combine_chunks()
    values = rows.flatten().to_numpy(zero_copy_only=False).reshape(-1, len(names)) if len(rows) else np.zeros((0, len(names)))
    keep = {k: v for k, v in md.items() if k != b"sdhs.columns"}
    return pa.table({n: values[:, i] for i, n in enumerate(names)}).replace_schema_metadata(keep)


def stream_to_parquet(stream_path: Path, parquet_path: Path) -> int:
    """Convert a (possibly truncated) recording to Parquet; returns the row count."""
    import pyarrow.parquet as pq

    table = read_stream_file(stream_path)
    pq.write_table(table, parquet_path)
    return table.num_rows
