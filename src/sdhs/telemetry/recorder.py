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
``sdhs.columns``; :func:`read_stream_file` returns the named columns). One list column costs
far less to build and serialise than one column per name; pyarrow's slow first write is done
at start-up, not in the loop.

A unit that knows its number of rows gives ``rows=N``: the recorder then writes, at start-up,
one batch of N rows of NaN and maps its values into memory (``mmap``, shared with the page
cache). Each ``append`` is a copy into that map, with no write, flush or allocation in the
loop, and a kill -9 of the writing process loses nothing: the kernel owns the pages. Column
0 (a tick or a time) is written last and must be finite, so a row is complete exactly when
its column 0 is not NaN; :func:`read_stream_file` drops the rows never written. Rows beyond N
go through the flushed batches above. A clean :meth:`close` rewrites the file with the written
rows only.
"""

from __future__ import annotations

import json
import mmap
import os
import struct
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc


PREALLOC_KEY = "sdhs.prealloc_rows"
_MARK_FIRST = 1.2345678901234567e300
_MARK_LAST = -7.654321098765432e299


def _rows_batch(values: np.ndarray, schema: pa.Schema) -> pa.RecordBatch:
    """The batch of a (rows, columns) float64 array: one fixed-size-list column ``rows``."""
    flat = pa.array(values.reshape(-1))
    return pa.record_batch([pa.FixedSizeListArray.from_arrays(flat, values.shape[1])], schema=schema)


class StreamRecorder:
    """Append rows of a fixed schema; a batch is written and flushed every flush_s seconds."""

    def __init__(self, path: Path, columns: list[str], flush_s: float = 0.1, capacity: int = 4096, meta: dict | None = None,
                 rows: int | None = None):
        self.path = Path(path)
        self.columns = list(columns)
        self.flush_ns = int(flush_s * 1e9)
        md = {f"sdhs.{k}": str(v) for k, v in (meta or {}).items()}
        md["sdhs.columns"] = json.dumps(self.columns)
        if rows is not None:
            if int(rows) <= 0:
                raise ValueError(f"recorder.rows: must be > 0 (got {rows})")
            md[PREALLOC_KEY] = str(int(rows))
        self.schema = pa.schema([pa.field("rows", pa.list_(pa.float64(), len(self.columns)))], metadata=md)
        self._file = open(self.path, "w+b")
        self._writer = ipc.new_stream(self._file, self.schema)
        self._buf = np.zeros((capacity, len(self.columns)))
        self._n = 0
        self.rows = 0
        self._write(0)  # an empty first batch: pyarrow's slow first write happens here, not in the loop
        self._map = None
        self._mapped = None  #: (rows, columns) float64 view of the preallocated batch's values
        self._n_mapped = 0
        if rows is not None:
            self._preallocate(int(rows))
        self._next_flush = time.monotonic_ns() + self.flush_ns

    def _preallocate(self, n: int) -> None:
        ncol = len(self.columns)
        fill = np.full((n, ncol), np.nan)
        fill[0, 0], fill[-1, -1] = _MARK_FIRST, _MARK_LAST  # find the values in the file by these
        self._writer.write_batch(_rows_batch(fill, self.schema))
        self._file.flush()
        size = os.fstat(self._file.fileno()).st_size
        self._map = mmap.mmap(self._file.fileno(), size, flags=mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0),
                              prot=mmap.PROT_READ | mmap.PROT_WRITE)
        nbytes = 8 * n * ncol
        off = self._map.rfind(struct.pack("<d", _MARK_FIRST), 0, size - nbytes + 8)
        if off < 0 or struct.unpack_from("<d", self._map, off + nbytes - 8)[0] != _MARK_LAST:
            raise RuntimeError(f"{self.path}: preallocated batch not found in the file")  # pyarrow changed its layout
        self._mapped = np.ndarray((n, ncol), dtype="<f8", buffer=self._map, offset=off)
        self._mapped[0, 0] = np.nan
        self._mapped[-1, -1] = np.nan

    def append(self, values) -> None:
        """Record one row, ``values`` (n_columns,) float64 with a finite column 0: into the
        preallocated map while it has room, else into the buffer, which is written and flushed
        when full or once ``flush_s`` has passed."""
        i = self._n_mapped
        if self._mapped is not None and i < self._mapped.shape[0]:
            r = self._mapped[i]
            r[1:] = values[1:]
            r[0] = values[0]  # last: the row counts as written from here on
            self._n_mapped = i + 1
            self.rows += 1
            return
        if self._n == self._buf.shape[0]:
            self.flush()
        self._buf[self._n] = values
        self._n += 1
        self.rows += 1
        if time.monotonic_ns() >= self._next_flush:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one batch and flush the file; restart the flush interval."""
        self._next_flush = time.monotonic_ns() + self.flush_ns
        if self._n == 0:
            return
        self._write(self._n)
        self._n = 0

    def _write(self, n: int) -> None:
        self._writer.write_batch(_rows_batch(self._buf[:n], self.schema))
        self._file.flush()

    def close(self) -> None:
        """Flush and close the stream; a preallocated recording is then rewritten with its
        written rows only. Idempotent."""
        if self._writer is None:
            return
        self.flush()
        self._writer.close()
        preallocated = self._map is not None
        if preallocated:
            self._mapped = None
            self._map.close()
            self._map = None
        self._file.close()
        self._writer = None
        if preallocated:
            _compact(self.path)


def _read(path: Path) -> tuple[pa.Schema, pa.Table]:
    """The schema and all complete batches of an Arrow IPC stream file, also one cut short by a crash."""
    batches = []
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
    return schema, pa.Table.from_batches(batches, schema=schema)


def _written_rows(schema: pa.Schema, table: pa.Table, ncol: int) -> np.ndarray:
    """A recorder's rows as a (rows, columns) array, without the preallocated ones never written."""
    rows = table.column("rows").combine_chunks()
    values = rows.flatten().to_numpy(zero_copy_only=False).reshape(-1, ncol) if len(rows) else np.zeros((0, ncol))
    if PREALLOC_KEY.encode() in (schema.metadata or {}) and len(values):
        values = values[~np.isnan(values[:, 0])]
    return values


def read_stream_file(path: Path) -> pa.Table:
    """All complete batches of an Arrow IPC stream file, also one cut short by a crash; a
    recorder's file (one list column, names in ``sdhs.columns``) as its named columns."""
    schema, table = _read(path)
    md = schema.metadata or {}
    if b"sdhs.columns" not in md or schema.names != ["rows"]:
        return table
    names = json.loads(md[b"sdhs.columns"])
    values = _written_rows(schema, table, len(names))
    keep = {k: v for k, v in md.items() if k not in (b"sdhs.columns", PREALLOC_KEY.encode())}
    return pa.table({n: values[:, i] for i, n in enumerate(names)}).replace_schema_metadata(keep)


def _compact(path: Path) -> None:
    """Rewrite a preallocated recording with its written rows only (one batch), atomically."""
    schema, table = _read(path)
    md = {k: v for k, v in (schema.metadata or {}).items() if k != PREALLOC_KEY.encode()}
    values = _written_rows(schema, table, schema.field("rows").type.list_size)
    schema = schema.with_metadata(md)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f, ipc.new_stream(f, schema) as w:
        w.write_batch(_rows_batch(values, schema))
    os.replace(tmp, path)


def stream_to_parquet(stream_path: Path, parquet_path: Path) -> int:
    """Convert a (possibly truncated) recording to Parquet; returns the row count."""
    import pyarrow.parquet as pq

    table = read_stream_file(stream_path)
    pq.write_table(table, parquet_path)
    return table.num_rows
