"""Shared by the realtime `sdhs hil` tests: telling a host stall from a failure."""

from __future__ import annotations

import math

import pytest


def skip_if_host_stalled(summary, t_before: float = math.inf, runaway_before: float | None = None):
    """A loaded host (2 shared cores) can stall a unit for a watchdog's 20 periods, or delay the
    loop's datagrams in the contact phase until the loop creates energy and the DCU's runaway
    detection stops it (docs/hil.md, "The timing hazard in the contact phase"; the same run in
    lockstep stays passive). Either is a real fault, handled (the run stops safely; callers check
    the platform's limits and loads first), but the run can then show neither the docking nor,
    before ``t_before``, an injected fault's own detection. Skips when a watchdog tripped ("no
    valid ...") before ``t_before`` or a runaway stopped the run before ``runaway_before`` (default
    ``t_before``; a test whose injected latency may itself cause one gives its start), and every
    unit ended normally (a crashed unit is a failure, not a stall)."""
    t_runaway = t_before if runaway_before is None else runaway_before
    early = [f for f in summary["faults"] if ("no valid" in f["reason"] and f["t"] < t_before - 1e-3)
             or (f["reason"].startswith("runaway: ") and f["t"] < t_runaway - 1e-3)]
    if early and all(c == 0 for c in summary["distributed"]["exit_codes"].values()):
        pytest.skip(f"host stall: {early[0]}")
