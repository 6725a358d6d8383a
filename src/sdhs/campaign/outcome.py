"""One campaign run: a scenario mapping in, one outcome row out (never raises).

The row (runs.parquet, docs/campaign.md): ``run_id``, each dispersed input under its key path,
then the outcome: ``captured``, ``first_contact_s``, ``capture_time_s``, ``final_phase``,
``failure``, ``peak_force_N`` and ``peak_force_time_s``, ``peak_torque_Nm`` and
``peak_torque_time_s`` (|F|, |M| at the sensor origin S), the interface loads (``compression_N``,
``tension_N``, ``shear_N``, ``bending_Nm``, ``torsion_Nm``: the sensor's wrench along and across
its x axis, the docking axis), ``max_buffer_stroke_m``, ``energy_residual_J``, one
``crit_<name>`` per criterion and ``passed`` (all of them), ``wall_s`` and ``error`` (None, or
the one-line reason the run could not be made).
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np

from sdhs.campaign.spec import SERIES, CampaignError, Criterion, set_key

OUTCOME_COLUMNS = (
    "captured", "first_contact_s", "capture_time_s", "final_phase", "failure", "end_reason",
    "peak_force_N", "peak_force_time_s", "peak_torque_Nm", "peak_torque_time_s",
    "compression_N", "tension_N", "shear_N", "bending_Nm", "torsion_Nm",
    "max_buffer_stroke_m", "energy_residual_J",
)


def interface_loads(columns: list[str], data: np.ndarray) -> dict[str, np.ndarray]:
    """The interface load series (N, N m) from the sensor's wrench at S in S: compression -F_x
    (the force pushing B back along the docking axis), tension F_x, shear |F_y, F_z|, bending
    |M_y, M_z|, torsion |M_x| (each >= 0)."""
    c = columns.index
    fx, fy, fz = (data[:, c(f"F_S_S_{a}")] for a in "xyz")
    mx, my, mz = (data[:, c(f"M_S_S_{a}")] for a in "xyz")
    return {
        "compression_N": np.maximum(-fx, 0.0),
        "tension_N": np.maximum(fx, 0.0),
        "shear_N": np.hypot(fy, fz),
        "bending_Nm": np.hypot(my, mz),
        "torsion_Nm": np.abs(mx),
    }


def time_above(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """The longest stretch of time (s) y stays above level (rows at the recorded times)."""
    above = y > level
    if not above.any():
        return 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], above.astype(np.int8), [0]])))
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    return float(max(t[min(b, t.size) - 1] - t[a] + dt for a, b in zip(edges[::2], edges[1::2])))


def verdict(c: Criterion, row: dict, series: dict | None) -> bool | None:
    """A criterion's verdict on a run (None if its quantity is undefined there)."""
    v = row.get(c.quantity)
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return None
    ok = v <= c.max
    if c.above is not None and series is not None:
        ok = ok and time_above(series["t"], series[c.quantity], c.above) <= c.for_s
    return bool(ok)


def empty_row(criteria: dict[str, Criterion]) -> dict:
    """An outcome row with every column None (a run that could not be made starts from it)."""
    row = {k: None for k in OUTCOME_COLUMNS}
    row.update({f"crit_{n}": None for n in criteria})
    row.update(passed=None, wall_s=None, error=None)
    return row


def run_case(base: dict, inputs: dict[str, float], criteria: dict[str, Criterion], seed: int = 0,
             keep: str | None = None) -> dict:
    """Run the base scenario with ``inputs`` (key path -> value) in this process and return its
    outcome row; ``keep``: a folder to write the run's normal results folder into (or None).
    Any error (an invalid scenario, a failed build, a raising run) is the row's ``error``."""
    from sdhs.config.loader import validate_scenario
    from sdhs.loops.ideal import run_ideal
    from sdhs.loops.summary import summarize
    from sdhs.model import build_model

    t0 = time.perf_counter()
    row = empty_row(criteria)
    try:
        data = copy.deepcopy(base)
        for k, v in inputs.items():
            set_key(data, k, float(v))
        data.setdefault("run", {})["seed"] = int(seed)
        spec = validate_scenario(data)
        if keep is not None:
            from sdhs.pipeline import execute

            out = execute(spec, keep, quiet=True)
            s = out.summary
            from sdhs.telemetry.results import read_run_folder

            rf = read_run_folder(keep)
            cols = list(rf.tel)
            arr = np.column_stack([rf.tel[k] for k in cols])
        else:
            r = run_ideal(build_model(spec))
            s = summarize(r)
            cols, arr = r.columns, r.data
        mech = s.get("mechanism", {})
        t = arr[:, cols.index("t")]
        loads = interface_loads(cols, arr)
        F = np.sqrt(sum(arr[:, cols.index(f"F_S_S_{a}")] ** 2 for a in "xyz"))
        M = np.sqrt(sum(arr[:, cols.index(f"M_S_S_{a}")] ** 2 for a in "xyz"))
        row.update(
            captured=bool(mech.get("captured", False)),
            first_contact_s=mech.get("first_contact_s"),
            capture_time_s=mech.get("capture_time_s"),
            final_phase=mech.get("final_phase"),
            failure=mech.get("failure"),
            end_reason=s["end"]["reason"],
            peak_force_N=float(F.max()), peak_force_time_s=float(t[int(F.argmax())]),
            peak_torque_Nm=float(M.max()), peak_torque_time_s=float(t[int(M.argmax())]),
            max_buffer_stroke_m=mech.get("max_buffer_stroke_m"),
            energy_residual_J=s["energy"]["residual_J"],
            **{k: float(v.max()) for k, v in loads.items()},
        )
        series = {"t": t, **loads}
        verdicts = {n: verdict(c, row, series) for n, c in criteria.items()}
        row.update({f"crit_{n}": v for n, v in verdicts.items()})
        row["passed"] = all(v is True for v in verdicts.values()) if criteria else None
    except (CampaignError, ValueError) as e:  # ScenarioError and ModelError are ValueErrors
        row["error"] = " ".join(str(e).split()) or type(e).__name__
    except Exception as e:  # a run that raises is a row, never the end of the campaign
        row["error"] = f"{type(e).__name__}: {' '.join(str(e).split())}"
    row["wall_s"] = time.perf_counter() - t0
    return row


assert set(SERIES) <= set(OUTCOME_COLUMNS)
