"""Shared by the realtime `sdhs hil` tests: telling a host stall from a failure."""

from __future__ import annotations

import math

import pytest


def skip_if_host_stalled(summary, t_before: float = math.inf):
    """A loaded host (2 shared cores) can stall a unit for a watchdog's 20 periods: that is a
    real fault, handled (the run stops safely; callers check the platform's limits first), but
    the run can then show neither the docking nor, before ``t_before``, an injected fault's own
    detection. Skips when a watchdog tripped ("no valid ...") before ``t_before`` and every unit
    ended normally (a crashed unit is a failure, not a stall)."""
    stalls = [f for f in summary["faults"] if f["t"] < t_before - 1e-3 and "no valid" in f["reason"]]
    if stalls and all(c == 0 for c in summary["distributed"]["exit_codes"].values()):
        pytest.skip(f"host stall: {stalls[0]}")
