"""A pytest plugin: skips for a stalled host are counted, and too many fail the run.

Realtime tests skip when a loaded host stalled a unit past its watchdog (hil_runs.skip_if_host_stalled):
the run stopped safely, as designed, but shows nothing of what the test checks. One or two such
skips on a busy machine are weather; more than :data:`MAX_HOST_STALL_SKIPS` in one run would hide
a real regression as skips, so the run fails and says how many.
"""

from __future__ import annotations

MAX_HOST_STALL_SKIPS = 3
HOST_STALL = "host stall"

_skipped: list[str] = []


def pytest_runtest_logreport(report):
    if report.skipped and isinstance(report.longrepr, tuple) and HOST_STALL in str(report.longrepr[2]):
        _skipped.append(report.nodeid)


def pytest_sessionfinish(session, exitstatus):
    if len(_skipped) > MAX_HOST_STALL_SKIPS and session.exitstatus == 0:
        session.exitstatus = 1


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not _skipped:
        return
    n = len(_skipped)
    verdict = "FAILED: more than" if n > MAX_HOST_STALL_SKIPS else "within the"
    terminalreporter.write_line(
        f"host-stall skips: {n} ({verdict} {MAX_HOST_STALL_SKIPS} allowed): {', '.join(_skipped)}",
        red=n > MAX_HOST_STALL_SKIPS,
    )
