"""The telemetry vocabulary the monitor's panels read, and where each panel finds its numbers.

The monitor is written against the stream, not against a unit: every panel names the columns
it shows, and shows those that some source publishes (a missing column is a blank, never an
error). Column names follow docs/telemetry.md; the ones below that docs/telemetry.md does not
list are the names a realtime unit publishes them under.

Pure: no sockets, clocks or files.
"""

from __future__ import annotations

import math
import re

from sdhs.mechanism.types import captured_phases_of, failure_phases_of, phase_names_of
from sdhs.net.sequence import LINK_COUNTERS

SOURCE_NAMES = {0: "results", 1: "dcu", 2: "scu", 3: "rig", 4: "supervisor"}

#: time column of a row (s, simulation time)
TIME = "t"

WRENCH_FORCE = ("F_S_S_x", "F_S_S_y", "F_S_S_z")  #: N, at the sensor origin S, in S
WRENCH_MOMENT = ("M_S_S_x", "M_S_S_y", "M_S_S_z")  #: N m
REL_POSITION = ("p_AB_G_x", "p_AB_G_y", "p_AB_G_z")  #: m, the paper's R21
CARDAN = ("phi_alpha", "phi_beta", "phi_gamma")  #: rad, the paper's Phi (Cardan y-z-x of R_GB)
PLATE_POSITION = ("p_GP_G_x", "p_GP_G_y", "p_GP_G_z")  #: m, eq. 14 (with Phi the platform location q)
LEG_CMD = tuple(f"leg_cmd_{i}" for i in range(6))  #: m, commanded leg lengths (SCU -> platform)
LEG_ACT = tuple(f"leg_act_{i}" for i in range(6))  #: m, actual leg lengths (platform status)

PHASE = "phase"  #: docking phase code (its names: the mechanism type's, sdhs.mechanism.types)
CAPTURED = "captured"  #: 1 once the capture latch holds
LATCH = "latch_closure"  #: latch closing, 0..1
DCU_STATE = "dcu_state"  #: 0 tracking, 1 frozen, 2 done (docs/protocols/links.md)
PLATFORM_STATE = "platform_state"  #: sdhs.net.packets.PlatformState code
PLATFORM_FAULT_BITS = "platform_fault_bits"  #: sdhs.net.packets.FaultBits
OVERRUNS = ("overruns", "overrun_count")  #: cumulative overruns of the unit's executive
SKIPPED = ("ticks_skipped", "skipped_ticks")  #: cumulative skipped ticks

#: timing quantities, shown in microseconds; accepted under any of these unit suffixes
TIMING = {
    "wake_latency": "wake latency",
    "compute": "compute time",
    "e2e_delay": "end-to-end delay (sample -> applied command)",
}
_UNIT_TO_US = {"_ns": 1e-3, "_us": 1.0, "_ms": 1e3, "_s": 1e6}

#: per-link counters published as link_<name>_<counter> (sdhs.net.sequence.SequenceTracker):
#: LINK_COUNTERS, as the units name them (sdhs.net.sequence)
_LINK_RE = re.compile(r"^link_([A-Za-z0-9]+(?:_[A-Za-z0-9]+)*?)_(" + "|".join(LINK_COUNTERS) + r")$")

DCU_STATE_NAMES = ("tracking", "frozen", "done")

#: the columns drawn as time series (sent as decimated history); everything else is shown as
#: its latest value only
CHART_COLUMNS = (
    WRENCH_FORCE
    + WRENCH_MOMENT
    + REL_POSITION
    + CARDAN
    + LEG_CMD
    + LEG_ACT
    + tuple(f"{k}{u}" for k in TIMING for u in _UNIT_TO_US)
    + (PHASE, CAPTURED)
)


def timing_column_scale(name: str) -> tuple[str, float] | None:
    """(quantity, factor to microseconds) for a timing column such as ``wake_latency_ns``."""
    for key in TIMING:
        for suffix, factor in _UNIT_TO_US.items():
            if name == key + suffix:
                return key, factor
    return None


def link_column(name: str) -> tuple[str, str] | None:
    """(link name, counter) for a column ``link_<name>_<counter>``, else None."""
    m = _LINK_RE.match(name)
    return (m.group(1), m.group(2)) if m else None


def phase_names(meta: dict | None = None) -> tuple[str, ...]:
    """Names of the docking phase codes: ``meta["phase_names"]`` if given, else those of the
    mechanism type ``meta["mechanism"]`` names (sdhs.mechanism.types), else none."""
    names = (meta or {}).get("phase_names")
    if isinstance(names, (list, tuple)) and all(isinstance(n, str) for n in names):
        return tuple(names)
    return phase_names_of((meta or {}).get("mechanism"))


def captured_phases(meta: dict | None = None) -> tuple[str, ...]:
    """The phases in which the mechanism (``meta["mechanism"]``) holds the bodies together."""
    return captured_phases_of((meta or {}).get("mechanism"))


def failure_phases(meta: dict | None = None) -> tuple[str, ...]:
    """The phases a failed docking of the mechanism (``meta["mechanism"]``) ends in."""
    return failure_phases_of((meta or {}).get("mechanism"))


def platform_state_names() -> tuple[str, ...]:
    """The platform states' names, indexed by state code (sdhs.net.packets.PlatformState)."""
    from sdhs.net.packets import PlatformState

    return tuple(PlatformState.NAMES)


def fault_bit_names() -> dict[int, str]:
    """The platform's fault bits: bit value -> name (sdhs.net.packets.FaultBits)."""
    from sdhs.net.packets import FaultBits

    return dict(FaultBits.NAMES)


_LIMIT_KEYS = (
    ("leg_length_min", "leg_length_max"),
    ("length_min", "length_max"),
    ("stroke_min", "stroke_max"),
)


def _find_limits(d, depth: int = 0):
    if not isinstance(d, dict) or depth > 3:
        return None
    for lo_key, hi_key in _LIMIT_KEYS:
        lo, hi = d.get(lo_key), d.get(hi_key)
        if isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and math.isfinite(lo) and math.isfinite(hi) and hi > lo:
            return float(lo), float(hi)
    for key in ("leg_limits", "limits", "platform"):
        found = _find_limits(d.get(key), depth + 1)
        if found:
            return found
    return None


def leg_stroke_limits(*documents) -> tuple[float, float] | None:
    """(length_min, length_max) in m of the platform legs, from the first document that has them.

    Looks in each mapping (schema meta, summary.json, the resolved scenario) for
    ``leg_length_min/max``, ``length_min/max`` or ``stroke_min/max``, at the top or under
    ``leg_limits``, ``limits`` or ``platform`` (e.g. the scenario's ``platform.limits``).
    """
    for doc in documents:
        found = _find_limits(doc)
        if found:
            return found
    return None


def json_safe(obj):
    """``obj`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def finite_or_none(values) -> list:
    """Values as a JSON-safe list (NaN and infinities become None)."""
    return [v if isinstance(v, (int, float)) and math.isfinite(v) else None for v in values]


def fault_from_event(payload: dict, source: int, severity: int, t_fallback: float | None) -> dict | None:
    """A fault-log entry for an event of kind "fault" or "alarm" (or severity 2), else None."""
    if not isinstance(payload, dict):
        return None
    if payload.get("kind") not in ("fault", "alarm") and severity < 2:
        return None
    t = payload.get("t")
    t = float(t) if isinstance(t, (int, float)) and math.isfinite(t) else t_fallback
    reason = payload.get("reason", payload.get("message", ""))
    return {
        "t": t,
        "source": SOURCE_NAMES.get(source, str(source)),
        "severity": int(severity),
        "reason": str(reason),
    }


def faults_from_summary(summary: dict) -> list[dict]:
    """The fault-log entries of a finished run: summary.json's ``faults`` (severity 2) and
    ``alarms`` (severity 1) lists, if present.

    Each entry may be a mapping (``t``, ``reason``, optional ``source``, ``severity``) or a
    plain string.
    """
    out = []
    items = [(it, 2) for it in summary.get("faults") or []] + [(it, 1) for it in summary.get("alarms") or []]
    for item, default_severity in items:
        if isinstance(item, str):
            out.append({"t": None, "source": "", "severity": default_severity, "reason": item})
        elif isinstance(item, dict):
            t = item.get("t")
            src = item.get("source", item.get("unit", ""))
            if isinstance(src, int):
                src = SOURCE_NAMES.get(src, str(src))
            out.append(
                {
                    "t": float(t) if isinstance(t, (int, float)) and math.isfinite(t) else None,
                    "source": str(src),
                    "severity": int(item.get("severity", default_severity)) if isinstance(item.get("severity", default_severity), int) else default_severity,
                    "reason": str(item.get("reason", item.get("message", ""))),
                }
            )
    out.sort(key=lambda f: (f["t"] is None, f["t"] if f["t"] is not None else 0.0))
    return out


def links_from_summary(summary: dict) -> dict[str, dict]:
    """Per-link counters of a finished run (summary.json ``links``: name -> SequenceTracker dict)."""
    links = summary.get("links")
    if not isinstance(links, dict):
        return {}
    return {str(k): v for k, v in links.items() if isinstance(v, dict)}
