"""Numbers of a run for the report: summary.json first, the full-rate telemetry where it is silent.

Peaks are taken from every recorded row (never from the decimated curves of the figures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdhs.report.phases import (
    captured_phases,
    first_contact_time,
    first_entry_times,
    phase_segments,
    summary_phase_times,
)
from sdhs.report.values import number
from sdhs.loops.summary import energy_balance

E_DISS_PREFIX = "E_diss_"
W_IN_PREFIX = "W_in_"
LOOP_ENERGY = "E_loop"  #: energy injected by a HIL loop so far (J), hil runs only


@dataclass(frozen=True)
class Quantity:
    """One row of the report's summary table. ``value`` is a float, int, bool, str or None."""

    section: str
    label: str
    value: object
    unit: str = ""
    source: str = "summary"  #: "summary" (summary.json) or "telemetry" (computed from the columns)


def finite_min(y: np.ndarray | None) -> float | None:
    """Smallest finite value of ``y`` (n,); None if ``y`` is None or has no finite value."""
    y = None if y is None else y[np.isfinite(y)]
    return None if y is None or y.size == 0 else float(y.min())


def finite_max(y: np.ndarray | None) -> float | None:
    """Largest finite value of ``y`` (n,); None if ``y`` is None or has no finite value."""
    y = None if y is None else y[np.isfinite(y)]
    return None if y is None or y.size == 0 else float(y.max())


def vector_columns(tel: dict, prefix: str) -> list[str] | None:
    """The column names ``prefix_x``, ``prefix_y``, ``prefix_z`` if ``tel`` has all three, else None."""
    cols = [f"{prefix}_{a}" for a in "xyz"]
    return cols if all(c in tel for c in cols) else None


def peak_norm(tel: dict, prefix: str) -> tuple[float, float] | None:
    """(max over rows of |prefix_{x,y,z}|, its time) from every row, or None if a column is missing."""
    cols = vector_columns(tel, prefix)
    if cols is None or "t" not in tel or tel["t"].size == 0:
        return None
    n = np.sqrt(sum(tel[c] ** 2 for c in cols))
    if not np.isfinite(n).any():
        return None
    i = int(np.argmax(np.where(np.isfinite(n), n, -np.inf)))
    return float(n[i]), float(tel["t"][i])


def diss_elements(tel: dict) -> list[str]:
    """Names of the dissipative elements with an ``E_diss_<name>`` column, in column order."""
    return [c[len(E_DISS_PREFIX):] for c in tel if c.startswith(E_DISS_PREFIX)]


def drive_elements(tel: dict) -> list[str]:
    """Names of the drives with a ``W_in_<name>`` column (work put in), in column order."""
    return [c[len(W_IN_PREFIX):] for c in tel if c.startswith(W_IN_PREFIX)]


def energy_budget(tel: dict, summary: dict) -> tuple[dict, str]:
    """(energy budget in summary.json's ``energy`` layout, source). From summary.json if it has
    one, else from the telemetry's first and last rows (``E_kin``, ``E_stored``, ``E_diss_*``,
    ``W_in_*``), by :func:`sdhs.loops.summary.energy_balance`'s convention."""
    e = summary.get("energy")
    if isinstance(e, dict) and e:
        return e, "summary"
    if not all(c in tel for c in ("E_kin", "E_stored")) or tel["E_kin"].size == 0:
        return {}, "telemetry"
    k0, k1 = float(tel["E_kin"][0]), float(tel["E_kin"][-1])
    s0, s1 = float(tel["E_stored"][0]), float(tel["E_stored"][-1])
    diss = {n: float(tel[E_DISS_PREFIX + n][-1] - tel[E_DISS_PREFIX + n][0]) for n in diss_elements(tel)}
    work = {n: float(tel[W_IN_PREFIX + n][-1] - tel[W_IN_PREFIX + n][0]) for n in drive_elements(tel)}
    return energy_balance(k0, s0, k1, s1, diss, work), "telemetry"


def loop_energy(tel: dict) -> float | None:
    """Energy the HIL loop injected over the run, E_loop[-1] - E_loop[0] (J), or None."""
    if LOOP_ENERGY not in tel or tel[LOOP_ENERGY].size == 0:
        return None
    return number(float(tel[LOOP_ENERGY][-1] - tel[LOOP_ENERGY][0]))


def docking_numbers(tel: dict, summary: dict) -> dict:
    """Capture, phase times, peaks, stroke and settling, each as (value, source).

    Keys: captured, capture_time_s, first_contact_s, phase_times (name -> s), peak_force_N,
    peak_force_time_s, peak_torque_Nm, peak_force_B_N, peak_torque_B_Nm, max_buffer_stroke_m,
    min_buffer_stroke_m, settling_time_s; a key is absent when neither source has it.
    """
    mech = summary.get("mechanism") or {}
    out: dict[str, tuple[object, str]] = {}
    segs = phase_segments(tel, summary)
    tel_times = first_entry_times(segs)

    pt = summary_phase_times(summary)
    if pt:
        out["phase_times"] = (pt, "summary")
    elif tel_times:
        out["phase_times"] = (tel_times, "telemetry")

    if isinstance(mech.get("captured"), bool):
        out["captured"] = (mech["captured"], "summary")
    elif segs:
        out["captured"] = (any(s.name in captured_phases(summary) for s in segs), "telemetry")
    cap = number(mech.get("capture_time_s"))
    if cap is not None:
        out["capture_time_s"] = (cap, "summary")
    elif segs:
        ts = [tel_times[n] for n in captured_phases(summary) if n in tel_times]
        if ts:
            out["capture_time_s"] = (min(ts), "telemetry")
    fc = first_contact_time(summary)
    if fc is not None:
        out["first_contact_s"] = (fc, "summary")
    elif "contact" in tel_times:
        out["first_contact_s"] = (tel_times["contact"], "telemetry")

    def from_summary_or(key, computed):
        v = number(mech.get(key))
        if v is not None:
            out[key] = (v, "summary")
        elif computed is not None:
            out[key] = (computed, "telemetry")

    pf = peak_norm(tel, "F_S_S") or peak_norm(tel, "F_B_G")
    pm = peak_norm(tel, "M_S_S")
    from_summary_or("peak_force_N", pf[0] if pf else None)
    from_summary_or("peak_force_time_s", pf[1] if pf else None)
    from_summary_or("peak_torque_Nm", pm[0] if pm else None)
    pmb = peak_norm(tel, "M_B_G")
    if pmb is not None:
        out["peak_torque_B_Nm"] = (pmb[0], "telemetry")
    fx = tel.get("F_B_G_x")
    if finite_min(fx) is not None:
        out["F_B_G_x_min_N"] = (finite_min(fx), "telemetry")
        out["F_B_G_x_max_N"] = (finite_max(fx), "telemetry")
    s = tel.get("buffer_stroke")
    from_summary_or("max_buffer_stroke_m", finite_max(s))
    from_summary_or("min_buffer_stroke_m", finite_min(s))

    if "settling_time_s" in mech:
        out["settling_time_s"] = (number(mech.get("settling_time_s")), "summary")
        band = number(mech.get("settling_band_N"))
        if band is not None:
            out["settling_band_N"] = (band, "summary")
    elif out.get("captured", (False,))[0] and "capture_time_s" in out and pf is not None:
        from sdhs.loops.summary import settling_time

        F = np.sqrt(sum(tel[c] ** 2 for c in (vector_columns(tel, "F_S_S") or vector_columns(tel, "F_B_G"))))
        band = SETTLING_BAND * pf[0]
        out["settling_time_s"] = (settling_time(tel["t"], F, out["capture_time_s"][0], band), "telemetry")
        out["settling_band_N"] = (band, "telemetry")
    return out


SETTLING_BAND = 0.02  #: settling band as a fraction of the peak contact force (as the run summary)


def rebound_ratio(tel: dict, summary: dict) -> dict:
    """Rebound velocity ratio of the first contact, e = -v_AB_G_x(after) / v_AB_G_x(before).

    The first contact starts at the first row whose ``phase`` is "contact" and ends at the first
    later row where the contact force |F_B_G| is zero again (below 1e-9 of its peak); "before" is
    the row before the start, "after" the row at the end. Returns {value, v_before, v_after,
    t_start, t_end, reason}; value None with a reason when there is no contact phase, no
    v_AB_G_x or F_B_G column, or the contact never ends.
    """
    res = {"value": None, "v_before": None, "v_after": None, "t_start": None, "t_end": None, "reason": None}
    segs = phase_segments(tel, summary)
    seg = next((s for s in segs if s.name == "contact"), None)
    if seg is None:
        res["reason"] = "no contact phase in the telemetry"
        return res
    if "v_AB_G_x" not in tel:
        res["reason"] = "no v_AB_G_x column"
        return res
    fcols = vector_columns(tel, "F_B_G") or vector_columns(tel, "F_S_S")
    if fcols is None:
        res["reason"] = "no contact force columns (F_B_G_* or F_S_S_*)"
        return res
    t, v = tel["t"], tel["v_AB_G_x"]
    F = np.sqrt(sum(tel[c] ** 2 for c in fcols))
    i0 = seg.row_start
    peak = finite_max(F) or 0.0
    free = np.flatnonzero(F[i0 + 1:] <= 1e-9 * peak)
    if peak <= 0.0 or free.size == 0:
        res["reason"] = "the first contact does not end within the run (no rebound)"
        return res
    i1 = i0 + 1 + int(free[0])
    ib = max(i0 - 1, 0)
    vb, va = float(v[ib]), float(v[i1])
    res.update(v_before=vb, v_after=va, t_start=float(t[i0]), t_end=float(t[i1]))
    if vb == 0.0:
        res["reason"] = "zero approach velocity before the contact"
        return res
    res["value"] = -va / vb
    return res


def restitution_value(summary: dict) -> float | None:
    """A restitution coefficient given in summary.json (``restitution`` at the top or under
    ``mechanism``; a number, or a mapping with ``value``), else None."""
    for v in (summary.get("restitution"), (summary.get("mechanism") or {}).get("restitution")):
        if isinstance(v, dict):
            v = v.get("value")
        x = number(v)
        if x is not None:
            return x
    return None
