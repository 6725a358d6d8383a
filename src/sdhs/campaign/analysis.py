"""The envelope of a campaign from its runs: capture probability and its confidence interval,
the worst cases, which inputs matter most, load-limit exceedances (summary.json, report.html)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sdhs.campaign.spec import CampaignSpec

CONFIDENCE = 0.95
WORST = ("peak_force_N", "peak_torque_Nm", "compression_N", "max_buffer_stroke_m")


def _finite(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def capture_probability(captured: np.ndarray, confidence: float = CONFIDENCE) -> dict:
    """Captures k of n runs: the estimate k/n and its exact (Clopper-Pearson) interval at
    ``confidence`` (scipy.stats.binomtest): the range that holds the mechanism's true capture
    probability over the sampled conditions with that confidence. A grid's runs are not a random
    sample, so for a grid this is the fraction of grid points, its interval only indicative."""
    from scipy.stats import binomtest

    n = int(captured.size)
    k = int(captured.sum())
    if n == 0:
        return {"runs": 0, "captured": 0, "p": None, "low": None, "high": None, "confidence": confidence}
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return {"runs": n, "captured": k, "p": k / n, "low": float(ci.low), "high": float(ci.high), "confidence": confidence}


def sensitivity(df, inputs: list[str], outcomes=("captured", "peak_force_N")) -> list[dict]:
    """Which inputs matter most: Spearman's rank correlation of each input with each outcome
    (scipy.stats.spearmanr) over the runs that ran, ranked by the largest |rho|."""
    from scipy.stats import spearmanr

    ok = df[df["error"].isna()]
    out = []
    for k in inputs:
        x = ok[k].to_numpy(float)
        rec = {"input": k}
        best = 0.0
        for o in outcomes:
            y = ok[o].to_numpy(float)
            m = np.isfinite(x) & np.isfinite(y)
            if m.sum() < 3 or np.ptp(x[m]) == 0 or np.ptp(y[m]) == 0:
                rec[o] = None
                continue
            rho = float(spearmanr(x[m], y[m]).statistic)
            rec[o] = rho
            best = max(best, abs(rho))
        rec["max_abs_rho"] = best
        out.append(rec)
    return sorted(out, key=lambda r: -r["max_abs_rho"])


def inputs_of(spec: CampaignSpec) -> list[str]:
    """The input columns of the runs table: the dispersed keys, then the boundary's ``across`` keys."""
    keys = list(spec.keys)
    if spec.boundary is not None:
        keys += [k for k in spec.boundary.across if k not in keys]
    return keys


def campaign_summary(spec: CampaignSpec, runs_path: Path, result: dict, *, wall: float, workers: int, scheduler: str,
                     runs_new: int, warm_up_s: float) -> dict:
    """summary.json of a campaign (docs/campaign.md)."""
    import pandas as pd

    df = pd.read_parquet(runs_path)
    ran = df[df["error"].isna()]
    inputs = inputs_of(spec)
    cap = capture_probability(ran["captured"].to_numpy(bool))
    worst = {}
    for q in WORST:
        if q in ran and ran[q].notna().any():
            i = ran[q].astype(float).idxmax()
            worst[q] = {"value": float(ran.at[i, q]), "run_id": int(ran.at[i, "run_id"]),
                        "inputs": {k: _finite(ran.at[i, k]) for k in inputs}}
    crit = {}
    for n in spec.criteria:
        col = ran[f"crit_{n}"]
        crit[n] = {"passed": int((col == True).sum()), "exceeded": int((col == False).sum()),  # noqa: E712
                   "undefined": int(col.isna().sum()), **spec.criteria[n].model_dump()}
    summary = {
        "name": spec.name,
        "method": spec.method,
        "runs": int(len(df)),
        "runs_ran": int(len(ran)),
        "runs_errored": int(df["error"].notna().sum()),
        "runs_this_session": int(runs_new),
        "capture": cap,
        "passed_all_criteria": int((ran["passed"] == True).sum()) if spec.criteria else None,  # noqa: E712
        "criteria": crit,
        "worst": worst,
        "sensitivity": sensitivity(df, inputs) if len(ran) >= 3 else [],
        "errors": sorted(set(df.loc[df["error"].notna(), "error"].astype(str)))[:20],
        "workers": workers,
        "scheduler": scheduler,
        "wall_time_s": wall,
        "runs_per_s": runs_new / wall if wall > 0 and runs_new else None,
        "warm_up_s": warm_up_s,
    }
    summary.update(result)
    return _json_safe(summary)


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
