"""The cases of a campaign: grid and Monte Carlo samples (fixed lists), and the two adaptive
methods, boundary bisection and worst-case search, which ask for cases round by round.

Every case is ``(run_id, inputs)``: ``inputs`` maps each dispersed key path to its value. A case's
inputs depend on the spec and its run id alone (Monte Carlo: a generator seeded by (seed,
run_id)), never on the worker count or the order of completion, so a campaign is reproducible
and can resume.
"""

from __future__ import annotations

import itertools
from typing import Callable

import numpy as np

from sdhs.campaign.spec import CampaignSpec, Linspace, Normal, Range, TruncNormal, Uniform, Values, grid_axis

Case = tuple[int, dict[str, float]]
#: evaluate(cases) -> rows (dicts with the outcome columns), in the order of cases
Evaluate = Callable[[list[Case]], list[dict]]


def grid_cases(spec: CampaignSpec) -> list[Case]:
    """Full factorial of the keys' axes, the last key varying fastest; run ids 0, 1, ..."""
    keys = list(spec.keys)
    axes = [grid_axis(spec.keys[k]) for k in keys]
    return [(i, dict(zip(keys, vals))) for i, vals in enumerate(itertools.product(*axes))]


def _unit(rng: np.random.Generator, edges: bool) -> float:
    """A uniform variate on (0, 1), or with ``edges`` the arcsine law (Beta(1/2, 1/2)), whose
    density is highest at the ends."""
    return float(rng.beta(0.5, 0.5)) if edges else float(rng.random())


def mc_inputs(spec: CampaignSpec, run_id: int) -> dict[str, float]:
    """The inputs of Monte Carlo run ``run_id``: one generator per run, seeded (seed, run_id)."""
    from scipy.stats import truncnorm

    mc = spec.monte_carlo
    rng = np.random.default_rng([mc.seed, run_id])
    out = {}
    for k, d in spec.keys.items():
        if isinstance(d, Uniform):
            out[k] = d.low + (d.high - d.low) * _unit(rng, mc.edges)
        elif isinstance(d, Normal):
            out[k] = d.mean + d.std * float(rng.standard_normal())
        elif isinstance(d, TruncNormal):
            a, b = (d.low - d.mean) / d.std, (d.high - d.mean) / d.std
            u = _unit(rng, mc.edges)
            out[k] = float(np.clip(truncnorm.ppf(u, a, b, loc=d.mean, scale=d.std), d.low, d.high))
        else:  # pragma: no cover (validated)
            raise TypeError(k)
    return out


def mc_cases(spec: CampaignSpec) -> list[Case]:
    """The Monte Carlo cases (run id, inputs) 0 .. n-1; each run's inputs depend on the seed and its id alone."""
    return [(i, mc_inputs(spec, i)) for i in range(spec.monte_carlo.n)]


def run_seed(seed: int, run_id: int) -> int:
    """The scenario's ``run.seed`` of a run: from the campaign's seed and the run id alone."""
    return int(np.random.SeedSequence([seed, run_id]).generate_state(1)[0])


# ---- boundary ------------------------------------------------------------------------------

MAX_BISECTIONS = 60  #: steps per ray at most (run ids: ray * RAY_IDS + step)
RAY_IDS = 64


def bisection_steps(low: float, high: float, tol: float) -> int:
    """Bisections that bring [low, high] to a bracket of width <= tol."""
    return max(0, int(np.ceil(np.log2((high - low) / tol))))


def boundary(spec: CampaignSpec, evaluate: Evaluate, success: Callable[[dict], bool | None]) -> list[dict]:
    """Locate where ``success`` (capture) changes along ``boundary.key``, for each value of
    ``boundary.across``: evaluate both ends, then bisect the bracket until it is narrower than
    ``tol``, all rays in parallel, one round at a time. Returns one record per ray: {across
    value(s), low, high (the final bracket), boundary (its midpoint), ok_at (which end succeeds),
    runs, reason (None, or why there is no boundary in the range)}."""
    b = spec.boundary
    r = spec.keys[b.key]
    assert isinstance(r, Range)
    fixed = {k: v.values[0] for k, v in spec.keys.items() if k != b.key}  # validated: one value each
    if b.across:
        (ak, av), = b.across.items()
        rays = [{**fixed, ak: x} for x in grid_axis(av)]
    else:
        ak, rays = None, [dict(fixed)]
    steps = min(bisection_steps(r.low, r.high, b.tol), MAX_BISECTIONS)
    lo = [r.low] * len(rays)
    hi = [r.high] * len(rays)
    rows = evaluate([(j * RAY_IDS + s, {**ray, b.key: x}) for j, ray in enumerate(rays) for s, x in ((0, r.low), (1, r.high))])
    ok_lo = [success(rows[2 * j]) for j in range(len(rays))]
    ok_hi = [success(rows[2 * j + 1]) for j in range(len(rays))]
    out = []
    live = []
    for j, ray in enumerate(rays):
        rec = {"ray": j, **({ak: ray[ak]} if ak else {}), "low": r.low, "high": r.high, "boundary": None,
               "ok_at": None, "runs": 2, "reason": None}
        if ok_lo[j] is None or ok_hi[j] is None:
            rec["reason"] = "a run at an end of the range failed to run (see its error)"
        elif ok_lo[j] == ok_hi[j]:
            rec["reason"] = f"{'captures' if ok_lo[j] else 'fails'} at both ends of the range: no boundary in it"
        else:
            rec["ok_at"] = "low" if ok_lo[j] else "high"
            live.append(j)
        out.append(rec)
    for s in range(steps):
        if not live:
            break
        cases = [(j * RAY_IDS + 2 + s, {**rays[j], b.key: 0.5 * (lo[j] + hi[j])}) for j in live]
        rows = evaluate(cases)
        still = []
        for (rid, inp), row, j in zip(cases, rows, live):
            ok = success(row)
            out[j]["runs"] += 1
            if ok is None:
                out[j]["reason"] = f"run {rid} at {b.key} = {inp[b.key]:.6g} failed to run: {row.get('error')}"
                continue
            x = inp[b.key]
            if ok == (out[j]["ok_at"] == "low"):
                lo[j] = x
            else:
                hi[j] = x
            still.append(j)
        live = still
    for j, rec in enumerate(out):
        if rec["ok_at"] is not None:
            rec.update(low=lo[j], high=hi[j], boundary=0.5 * (lo[j] + hi[j]))
    return out


# ---- worst case ----------------------------------------------------------------------------


def worst_case(spec: CampaignSpec, evaluate: Evaluate) -> dict:
    """scipy.optimize.differential_evolution over the keys' ranges, each generation's population
    evaluated at once (in parallel on the cluster). The objective is the named outcome quantity
    (maximised or minimised); a run without it (not run, or undefined) scores worst. Returns
    {quantity, sense, x (inputs), value, run_id, nfev, message}."""
    from scipy.optimize import differential_evolution

    w = spec.worst_case
    keys = list(spec.keys)
    bounds = [(spec.keys[k].low, spec.keys[k].high) for k in keys]
    q = w.maximise or w.minimise
    sign = -1.0 if w.maximise else 1.0
    counter = itertools.count()
    best: dict = {"value": None}

    def score(row: dict) -> float:
        v = row.get(q)
        if v is None or not np.isfinite(v):
            return 1e300
        return sign * float(v)

    def mapper(func, xs):
        xs = [np.asarray(x, float) for x in xs]
        cases = [(next(counter), dict(zip(keys, map(float, x)))) for x in xs]
        rows = evaluate(cases)
        out = []
        for (rid, inp), row in zip(cases, rows):
            f = score(row)
            if f < 1e300 and (best["value"] is None or f < sign * best["value"]):
                best.update(value=float(row[q]), x=inp, run_id=rid)
            out.append(f)
        return out

    res = differential_evolution(
        _unused, bounds, workers=mapper, updating="deferred", popsize=w.popsize, maxiter=w.maxiter,
        seed=w.seed, tol=w.tol, polish=False, init="latinhypercube",
    )
    return {"quantity": q, "sense": "max" if w.maximise else "min", "x": best.get("x"), "value": best["value"],
            "run_id": best.get("run_id"), "nfev": int(res.nfev), "message": str(res.message)}


def _unused(x):  # pragma: no cover (the mapper evaluates; differential_evolution needs a callable)
    raise RuntimeError("evaluated through the campaign's mapper")


__all__ = ["grid_cases", "mc_cases", "mc_inputs", "boundary", "worst_case", "run_seed", "Linspace", "Values"]
