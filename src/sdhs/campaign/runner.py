"""Running a campaign on Dask distributed: batches of runs per task, rows written as they come.

* The cluster: a LocalCluster of worker processes, one thread each, as many as CPUs (or
  ``workers``), or a running scheduler at ``scheduler`` (``dask scheduler`` / ``dask worker``).
  The kernels are compiled (or loaded from the numba cache) once in this process before the
  workers start; each worker then loads them once when it starts (:class:`WarmUp`).
* Each task runs a batch of cases (:func:`run_batch`) and returns their rows. A run that raises is
  a row with its error. A worker that dies has its tasks rerun by the scheduler elsewhere.
* The rows of every finished task go at once to ``parts/part-NNNNNN.parquet`` (written beside and
  renamed: a file is whole or absent), and ``runs.parquet`` (all rows, by run id) is rewritten
  from the parts every few seconds and at the end. So kill -9 loses at most the tasks in flight;
  ``resume`` reads the parts and runs only the cases that have no row.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sdhs.campaign.outcome import OUTCOME_COLUMNS, run_case
from sdhs.campaign.sampling import Case, run_seed
from sdhs.campaign.spec import CampaignError, CampaignSpec

PARTS = "parts"
RUNS = "runs.parquet"
CONSOLIDATE_EVERY_S = 5.0
_BOOL = ("captured", "passed")
_STR = ("final_phase", "failure", "end_reason", "error", "keep")


def schema(spec: CampaignSpec, extra_inputs: tuple[str, ...] = ()) -> pa.Schema:
    """runs.parquet's columns: run id and seed, the inputs, the outcome, the criteria, wall time, error."""
    fields = [pa.field("run_id", pa.int64()), pa.field("seed", pa.int64())]
    inputs = list(spec.keys) + [k for k in extra_inputs if k not in spec.keys]
    if spec.boundary is not None:
        inputs += [k for k in spec.boundary.across if k not in inputs]
    fields += [pa.field(k, pa.float64()) for k in inputs]
    for c in (*OUTCOME_COLUMNS, *[f"crit_{n}" for n in spec.criteria], "passed", "wall_s", "error", "keep"):
        t = pa.bool_() if (c in _BOOL or c.startswith("crit_")) else pa.string() if c in _STR else pa.float64()
        fields.append(pa.field(c, t))
    return pa.schema(fields)


def run_batch(base: dict, cases: list[Case], criteria: dict, seed: int, keep_dir: str | None, keep: str) -> list[dict]:
    """A task: run each case in this process; ``keep`` ("all", "failures", "none"): which runs
    also write a normal results folder under ``keep_dir/run-<id>``."""
    rows = []
    for rid, inputs in cases:
        s = run_seed(seed, rid)
        target = None
        if keep == "all" and keep_dir:
            target = str(Path(keep_dir) / f"run-{rid:06d}")
        row = run_case(base, inputs, criteria, seed=s, keep=target)
        if keep == "failures" and keep_dir and row["error"] is None and not (row["captured"] and row["passed"] is not False):
            target = str(Path(keep_dir) / f"run-{rid:06d}")
            row = run_case(base, inputs, criteria, seed=s, keep=target)  # rerun, writing its folder (deterministic)
        rows.append({"run_id": int(rid), "seed": s, **inputs, **row, "keep": target})
    return rows


from distributed.diagnostics.plugin import WorkerPlugin  # noqa: E402


class WarmUp(WorkerPlugin):
    """Worker plugin: load (or compile) the kernels of the base scenario once, when the worker starts."""

    name = "sdhs-warm-up"

    def __init__(self, base: dict):
        self.base = base

    def setup(self, worker=None):
        warm_up(self.base)


def warm_up(base: dict) -> float:
    """Load the kernels of the base scenario in this process: a 10-step run. Returns the seconds it took."""
    t0 = time.perf_counter()
    _tiny(base)
    return time.perf_counter() - t0


def _tiny(base: dict) -> None:
    import copy

    from sdhs.config.loader import validate_scenario
    from sdhs.loops.ideal import run_ideal
    from sdhs.model import build_model

    data = copy.deepcopy(base)
    run = data.setdefault("run", {})
    run["duration"] = 10 * float(run.get("step", 0.001))
    run["require_capture"] = False
    run_ideal(build_model(validate_scenario(data)))


@dataclass
class Store:
    """The campaign folder's rows: parts written as tasks finish, runs.parquet consolidated."""

    out: Path
    schema: pa.Schema
    rows: dict[int, dict] = field(default_factory=dict)
    seq: int = 0
    last_consolidated: float = 0.0

    @classmethod
    def open(cls, out: Path, schema: pa.Schema, resume: bool) -> "Store":
        """The store of ``out`` (parts/ created); with ``resume`` the rows of its parts read back."""
        st = cls(out, schema)
        parts = out / PARTS
        parts.mkdir(parents=True, exist_ok=True)
        if resume:
            for p in sorted(parts.glob("part-*.parquet")):
                for r in pq.read_table(p).to_pylist():
                    st.rows.setdefault(int(r["run_id"]), r)
                st.seq = max(st.seq, int(p.stem.split("-")[1]) + 1)
        return st

    def add(self, rows: list[dict]) -> None:
        """Write the rows not yet stored as one part file (beside, then renamed) and keep them;
        runs.parquet is consolidated if the last time is more than CONSOLIDATE_EVERY_S ago."""
        fresh = [r for r in rows if int(r["run_id"]) not in self.rows]
        if not fresh:
            return
        table = pa.Table.from_pylist([{f.name: r.get(f.name) for f in self.schema} for r in fresh], schema=self.schema)
        path = self.out / PARTS / f"part-{self.seq:06d}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        self.seq += 1
        for r in fresh:
            self.rows[int(r["run_id"])] = r
        if time.monotonic() - self.last_consolidated > CONSOLIDATE_EVERY_S:
            self.consolidate()

    def consolidate(self) -> Path:
        """Rewrite runs.parquet from every stored row, by run id (beside, then renamed)."""
        rows = [self.rows[k] for k in sorted(self.rows)]
        table = pa.Table.from_pylist([{f.name: r.get(f.name) for f in self.schema} for r in rows], schema=self.schema)
        path = self.out / RUNS
        tmp = self.out / (RUNS + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        self.last_consolidated = time.monotonic()
        return path


class _Progress:
    def __init__(self, quiet: bool):
        self.quiet = quiet or not sys.stderr.isatty()
        self.bar = None
        self.task = None
        self.t0 = time.perf_counter()
        self.done = 0
        self.total = 0

    def grow(self, n: int, done: int = 0) -> None:
        self.total += n
        self.done += done
        if self.quiet:
            return
        if self.bar is None:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress("runs", BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[rate]}"),
                                "ETA", TimeRemainingColumn(), transient=True)
            self.bar.start()
            self.task = self.bar.add_task("campaign", total=self.total, completed=self.done, rate="")
        self.bar.update(self.task, total=self.total, completed=self.done)

    def step(self, n: int) -> None:
        self.done += n
        if self.bar is not None:
            rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
            self.bar.update(self.task, completed=self.done, rate=f"{rate:.1f} runs/s")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@dataclass
class Engine:
    """Evaluates cases on the cluster, skipping those that already have a row (resume)."""

    client: object
    spec: CampaignSpec
    base: dict
    store: Store
    workers: int
    keep_dir: str | None
    keep: str
    progress: _Progress
    base_future: object = None

    def batch_size(self, n: int) -> int:
        if self.spec.batch:
            return self.spec.batch
        # a few tasks per worker, so that the last ones end together; at most 32 runs each
        return int(max(1, min(32, np.ceil(n / (4 * max(self.workers, 1))))))

    def __call__(self, cases: list[Case]) -> list[dict]:
        from distributed import as_completed

        todo = []
        for rid, inp in cases:
            old = self.store.rows.get(int(rid))
            if old is None:
                todo.append((rid, inp))
            elif any(not np.isclose(old.get(k), v, rtol=0, atol=0) for k, v in inp.items() if old.get(k) is not None):
                raise CampaignError(f"--resume: run {rid} has other inputs in {self.store.out} (the campaign changed); "
                                    "start it in a new folder")
        self.progress.grow(len(cases), done=len(cases) - len(todo))
        if todo:
            if self.base_future is None:
                self.base_future = self.client.scatter(self.base, broadcast=True)
            bs = self.batch_size(len(todo))
            futures = [
                self.client.submit(run_batch, self.base_future, todo[i : i + bs], self.spec.criteria,
                                   self.spec.monte_carlo.seed, self.keep_dir, self.keep, pure=False)
                for i in range(0, len(todo), bs)
            ]
            for fut in as_completed(futures):
                rows = fut.result()
                self.store.add(rows)
                self.progress.step(len(rows))
        return [self.store.rows[int(rid)] for rid, _ in cases]


def start_client(workers: int | None, scheduler: str | None, quiet: bool):
    """(client, cluster or None, worker count): a LocalCluster of ``workers`` processes (default:
    the CPU count), one thread each, on loopback; or a client of the scheduler at ``scheduler``."""
    import logging

    from distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, TimeoutError) as e:
            raise CampaignError(f"--scheduler: cannot reach {scheduler} ({' '.join(str(e).split())})") from None
        n = len(client.scheduler_info().get("workers", {}))
        if n == 0:
            client.wait_for_workers(1, timeout=60)
            n = len(client.scheduler_info().get("workers", {}))
        return client, None, n
    n = workers or os.cpu_count() or 1
    try:
        import bokeh  # noqa: F401

        dash = "127.0.0.1:0"
    except ImportError:  # pragma: no cover (bokeh is a dependency)
        dash = None
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=dash, silence_logs=logging.ERROR)
    return Client(cluster), cluster, n
