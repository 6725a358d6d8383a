"""Docking phases of a run, from the telemetry's ``phase`` column and summary.json.

The ``phase`` column holds the phase code as a float; its names come from summary.json
(``mechanism.phase_names``), else from the mechanism type's registry record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdhs.mechanism.types import captured_phases_of, phase_names_of
from sdhs.report.values import number

PHASE_COLUMN = "phase"


@dataclass(frozen=True)
class PhaseSegment:
    """Rows [row_start, row_end) of one phase; t_start..t_end (s), t_end = start of the next."""

    code: int
    name: str
    row_start: int
    row_end: int
    t_start: float
    t_end: float


def phase_names(summary: dict) -> tuple[str, ...]:
    """The phase names of a run: summary.json's ``mechanism.phase_names``, else its mechanism
    type's (sdhs.mechanism.types), else none."""
    mech = summary.get("mechanism") or {}
    names = mech.get("phase_names")
    if isinstance(names, (list, tuple)) and names and all(isinstance(n, str) for n in names):
        return tuple(names)
    return phase_names_of(mech.get("type"))


def phase_name(code: int, names: tuple[str, ...]) -> str:
    """The name of phase ``code`` in ``names``; "phase <code>" for a code outside them."""
    return names[code] if 0 <= code < len(names) else f"phase {code}"


def phase_segments(tel: dict[str, np.ndarray], summary: dict) -> list[PhaseSegment]:
    """The runs of constant phase code, in time order (empty without a ``phase`` column)."""
    if PHASE_COLUMN not in tel or "t" not in tel:
        return []
    t = tel["t"]
    ph = tel[PHASE_COLUMN]
    ok = np.isfinite(ph)
    if t.size == 0 or not ok.any():
        return []
    code = np.where(ok, np.rint(np.where(ok, ph, 0.0)), -1).astype(int)
    starts = np.concatenate(([0], np.flatnonzero(np.diff(code)) + 1))
    ends = np.concatenate((starts[1:], [t.size]))
    names = phase_names(summary)
    out = []
    for a, b in zip(starts, ends):
        c = int(code[a])
        if c < 0:
            continue
        t_end = float(t[b]) if b < t.size else float(t[-1])
        out.append(PhaseSegment(c, phase_name(c, names), int(a), int(b), float(t[a]), t_end))
    return out


def first_entry_times(segments: list[PhaseSegment]) -> dict[str, float]:
    """Phase name -> the time (s) the run first entered it, in order of entry."""
    out: dict[str, float] = {}
    for s in segments:
        out.setdefault(s.name, s.t_start)
    return out


def summary_phase_times(summary: dict) -> dict[str, float | None]:
    """``mechanism.phase_times`` of summary.json with negative / non-numeric values as None."""
    pt = (summary.get("mechanism") or {}).get("phase_times")
    if not isinstance(pt, dict):
        return {}
    out = {}
    for k, v in pt.items():
        x = number(v)
        out[str(k)] = x if (x is not None and x >= 0.0) else None
    return out


def first_contact_time(summary: dict) -> float | None:
    """First-contact time (s) from summary.json: ``mechanism.phase_times.contact``, else
    ``first_contact_s`` (under ``mechanism`` or at the top); None if absent."""
    mech = summary.get("mechanism") or {}
    for v in (summary_phase_times(summary).get("contact"), mech.get("first_contact_s"), summary.get("first_contact_s")):
        x = number(v)
        if x is not None and x >= 0.0:
            return x
    return None


def telemetry_contact_time(tel: dict[str, np.ndarray], summary: dict) -> float | None:
    """The first time the ``phase`` column leaves the first phase ("free"), or None."""
    segs = phase_segments(tel, summary)
    for s in segs:
        if s.name != "free" and s.code != 0:
            return s.t_start
    return None


def captured_phases(summary: dict) -> tuple[str, ...]:
    """The phases of the run's mechanism type in which it holds the bodies together."""
    return captured_phases_of((summary.get("mechanism") or {}).get("type"))
