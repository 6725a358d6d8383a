"""Scenario -> simulation -> results folder, with a progress bar for long runs."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sdhs.config.loader import scenario_yaml
from sdhs.config.scenario import Scenario
from sdhs.loops.hil import hil_summary, run_hil
from sdhs.loops.ideal import prepare_ideal, run_ideal
from sdhs.loops.summary import failure_of, summarize
from sdhs.model import build_model
from sdhs.report import write_report
from sdhs.telemetry.results import staged, write_results

PROGRESS_AFTER_S = 2.0  #: show a progress bar once a run has taken this long


@dataclass
class Outcome:
    """What :func:`execute` returns: ``summary`` (summary.json as written), ``paths`` (kind ->
    written file: results and report), ``headline`` (one line for the console) and
    ``failure``."""

    summary: dict
    paths: dict
    headline: str
    failure: str | None  #: set when the run failed its requirements (exit code 1)


class _Progress:
    """A rich progress bar that appears only once the run has taken PROGRESS_AFTER_S."""

    def __init__(self, quiet: bool):
        self.quiet = quiet or not sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.bar = None
        self.task = None

    def __call__(self, k: int, n: int) -> None:
        if self.quiet:
            return
        if self.bar is None:
            if time.perf_counter() - self.t0 < PROGRESS_AFTER_S or k >= n:
                return
            from rich.progress import BarColumn, Progress, TimeRemainingColumn

            self.bar = Progress("simulating", BarColumn(), "{task.percentage:>3.0f}%", TimeRemainingColumn(), transient=True)
            self.bar.start()
            self.task = self.bar.add_task("run", total=n)
        self.bar.update(self.task, completed=k)

    def close(self):
        if self.bar is not None:
            self.bar.stop()


def execute(spec: Scenario, out_dir: Path, t_start: float | None = None, quiet: bool = False,
            report: bool = True) -> Outcome:
    """Build the Model of a validated scenario, run its loop (``run.loop``), write the results
    folder (sdhs.telemetry.results) and, with ``report``, its report (figures/, report.html);
    ``t_start``: the process's start (for the summary's start-up time). The folder is written beside ``out_dir`` and moved there when
    complete, replacing an earlier one whole; an interrupted call leaves ``out_dir`` as it was."""
    hil = spec.run.loop == "hil"
    m = build_model(spec)
    prepared = None if hil else prepare_ideal(m)  # start-up: kernels loaded, buffers mapped
    progress = _Progress(quiet)
    t_sim0 = time.perf_counter()
    try:
        result = run_hil(m, progress) if hil else run_ideal(m, progress, prepared)
    finally:
        progress.close()
    startup = (t_sim0 - t_start) if t_start is not None else None
    summary = summarize(result, startup)
    if hil:
        summary["loop"] = "hil"
        summary["hil"] = hil_summary(result)
    failure = failure_of(result, summary)
    summary["verdict"] = "failed" if failure else "ok"
    summary["failure"] = failure
    with staged(out_dir) as stage:  # the folder appears at out_dir only when complete
        paths = write_results(stage, scenario_yaml(spec), result.columns, result.data, summary,
                              {"scenario": spec.name, "mechanism": spec.mechanism.type})
        try:
            if report:
                paths.update(write_report(stage))
        except Exception as e:  # the report never decides a run's outcome
            print(f"warning: report not written ({e})", file=sys.stderr)
    paths = {k: Path(out_dir) / Path(v).relative_to(stage) for k, v in paths.items()}
    e = summary["energy"]
    mech = summary["mechanism"]
    cap = ""
    if "captured" in mech:
        cap = f"captured at {mech['capture_time_s']:.3f} s, " if mech["captured"] else "not captured, "
    rel = "n/a" if e["residual_rel"] is None else f"{e['residual_rel']:.1e}"
    res = "n/a" if e["residual_J"] is None else f"{e['residual_J']:.3e} J"
    headline = (
        f"{spec.name}: {summary['duration_s']:.3f} s simulated in {summary['wall_time_s']:.3f} s "
        f"({summary['realtime_factor']:.0f}x realtime), {result.end_reason}; {cap}"
        f"energy residual {res} ({rel} relative)"
    )
    return Outcome(summary, paths, headline, failure)
