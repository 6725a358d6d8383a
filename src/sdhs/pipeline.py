"""Scenario -> simulation -> results folder, with a progress bar for long runs."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sdhs.config.scenario import Scenario

PROGRESS_AFTER_S = 2.0  #: show a progress bar once a run has taken this long


@dataclass
class Outcome:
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


def execute(spec: Scenario, out_dir: Path, t_start: float | None = None, quiet: bool = False) -> Outcome:
    from sdhs.runner import failure_of, run_ideal, summarize, write_results
    from sdhs.system import build_system

    system = build_system(spec)
    prepared = None
    if spec.run.loop != "hil":
        from sdhs.runner import prepare_ideal

        prepared = prepare_ideal(system)  # start-up: kernels loaded, buffers mapped, row thread started
    progress = _Progress(quiet)
    t_sim0 = time.perf_counter()
    try:
        if spec.run.loop == "hil":
            from sdhs.loops.hil import run_hil

            result = run_hil(system, progress)
        else:
            result = run_ideal(system, progress, prepared)
    finally:
        progress.close()
    startup = (t_sim0 - t_start) if t_start is not None else None
    summary = summarize(result, startup)
    if spec.run.loop == "hil":
        from sdhs.loops.hil import hil_summary

        summary["loop"] = "hil"
        summary["hil"] = hil_summary(result)
    failure = failure_of(result, summary)
    summary["verdict"] = "failed" if failure else "ok"
    summary["failure"] = failure
    paths = write_results(result, out_dir, summary)
    try:
        from sdhs.report import write_report
    except ImportError:  # pragma: no cover - report layer not installed
        write_report = None
    if write_report is not None:
        try:
            paths.update(write_report(out_dir))
        except Exception as e:  # the report never decides a run's outcome
            print(f"warning: report not written ({e})", file=sys.stderr)
    e = summary["energy"]
    mech = summary["mechanism"]
    cap = ""
    if "captured" in mech:
        cap = f"captured at {mech['capture_time_s']:.3f} s, " if mech["captured"] else "not captured, "
    headline = (
        f"{spec.name}: {summary['duration_s']:.3f} s simulated in {summary['wall_time_s']:.3f} s "
        f"({summary['realtime_factor']:.0f}x realtime), {result.end_reason}; {cap}"
        f"energy residual {e['residual_J']:.3e} J ({e['residual_rel'] or 0:.1e} relative)"
    )
    return Outcome(summary, paths, headline, failure)
