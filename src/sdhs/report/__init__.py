"""The report layer: figures and report.html of a results folder, and the comparison of two runs.

- :func:`write_report` (``sdhs.report.html``): RUN_DIR/figures/*.png|pdf and RUN_DIR/report.html.
- :func:`compare_runs` (``sdhs.report.compare``): the paper's Fig. 7 overlay of two runs,
  compare.json and compare.html (``sdhs compare``).
- ``sdhs.report.figures``: one function per figure, each returning the data it plotted.

docs/report.md describes the figures, the report and the comparison metrics.
"""

from __future__ import annotations

from sdhs.report.compare import Comparison, compare_runs
from sdhs.report.figures import FigureResult, make_figures
from sdhs.report.html import write_report
from sdhs.telemetry.results import RunFolder, RunFolderError, read_run_folder

__all__ = [
    "Comparison",
    "FigureResult",
    "RunFolder",
    "RunFolderError",
    "compare_runs",
    "make_figures",
    "read_run_folder",
    "write_report",
]
