"""report.html and figures/ of a campaign folder: the capture envelope, the loads against their
limits, the input ranking (``sdhs campaign report DIR`` remakes them)."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import yaml

from sdhs.campaign.spec import CampaignError, parse_campaign

LABELS = {True: "captured", False: "not captured"}


def _load(out: Path):
    import pandas as pd

    from sdhs.campaign import CAMPAIGN_FILE, SUMMARY_FILE

    if not (out / CAMPAIGN_FILE).is_file() or not (out / "runs.parquet").is_file():
        raise CampaignError(f"campaign report: {out} is not a campaign folder (no {CAMPAIGN_FILE} or runs.parquet)")
    doc = yaml.safe_load((out / CAMPAIGN_FILE).read_text())
    doc.pop("base_scenario", None)
    spec = parse_campaign(doc)
    summary = json.loads((out / SUMMARY_FILE).read_text()) if (out / SUMMARY_FILE).is_file() else {}
    return spec, pd.read_parquet(out / "runs.parquet"), summary


def envelope_axes(spec, df, summary: dict | None = None, axes: list[str] | None = None) -> list[str]:
    """The two inputs the envelope is drawn over: ``axes`` if given (any two dispersed keys;
    CampaignError naming the keys if one is not), else the boundary's key and its sweep, else
    for a Monte Carlo or worst-case campaign the two inputs that matter most for capture (the
    sensitivity ranking of ``summary``), else the first two dispersed keys that vary (one if only
    one varies)."""
    from sdhs.campaign.analysis import inputs_of

    keys = inputs_of(spec)
    if axes:
        bad = [k for k in axes if k not in keys]
        if bad or len(axes) > 2 or len(set(axes)) != len(axes):
            raise CampaignError(f"--axes: give one or two distinct dispersed keys of this campaign, comma-separated "
                                f"(got {','.join(axes)}; keys: {', '.join(keys)})")
        return list(axes)
    if spec.method == "boundary":
        return [spec.boundary.key, *spec.boundary.across][:2]
    vary = [k for k in keys if k in df and df[k].nunique() > 1]
    if spec.method in ("monte_carlo", "worst_case") and summary and summary.get("sensitivity"):
        ranked = sorted((r for r in summary["sensitivity"] if r["input"] in vary and r.get("captured") is not None),
                        key=lambda r: -abs(r["captured"]))
        top = [r["input"] for r in ranked[:2]]
        return top + [k for k in vary if k not in top][: 2 - len(top)]
    return vary[:2]


def logistic_boundary(x: np.ndarray, y: np.ndarray, ok: np.ndarray):
    """A quadratic logistic model of capture over (x, y), fitted by maximum likelihood (scipy),
    for a Monte Carlo campaign's boundary curve: returns p(x, y) on arrays, or None if all runs agree."""
    from scipy.optimize import minimize

    if ok.all() or not ok.any() or x.size < 8:
        return None
    mx, sx, my, sy = x.mean(), x.std() or 1.0, y.mean(), y.std() or 1.0

    def feats(a, b):
        u, v = (a - mx) / sx, (b - my) / sy
        return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)

    X = feats(x, y)
    t = ok.astype(float)

    def nll(w):
        z = X @ w
        return float(np.sum(np.logaddexp(0.0, z) - t * z) + 1e-3 * w @ w)

    w = minimize(nll, np.zeros(X.shape[1]), method="BFGS").x
    return lambda a, b: 1.0 / (1.0 + np.exp(-(feats(a, b) @ w)))


def envelope_figure(spec, df, summary, fig_dir: Path, axes: list[str] | None = None) -> Path | None:
    """figures/envelope.png (and .pdf): capture over the inputs of :func:`envelope_axes`, runs as
    points; the boundary as a curve (bisection's points, a grid's interpolated 0.5 contour, or the
    0.5 level of a logistic fit for random samples); None if no input varies."""
    from matplotlib.figure import Figure

    axes = envelope_axes(spec, df, summary, axes)
    if not axes:
        return None
    fig = Figure(figsize=(7.5, 5.5))
    ax = fig.subplots()
    ran = df[df["error"].isna()]
    bad = df[df["error"].notna()]
    xk = axes[0]
    yk = axes[1] if len(axes) > 1 else None
    for val, colour, mark in ((True, "#1b9e77", "o"), (False, "#d95f02", "x")):
        sel = ran[ran["captured"] == val]
        ax.scatter(sel[xk], sel[yk] if yk else np.zeros(len(sel)), s=16, c=colour, marker=mark, label=f"{LABELS[val]} ({len(sel)})")
    if len(bad):
        ax.scatter(bad[xk], bad[yk] if yk else np.zeros(len(bad)), s=16, c="0.5", marker="s", label=f"did not run ({len(bad)})")
    if yk is not None:
        if spec.method == "boundary":
            recs = [r for r in summary.get("boundary", []) if r.get("boundary") is not None]
            if recs:
                bx = [r["boundary"] for r in recs]
                by = [r.get(yk, 0.0) for r in recs]
                ax.plot(bx, by, "k-", lw=1.4, label=f"boundary (bisection, tol {spec.boundary.tol:g})")
        elif spec.method == "grid" and ran[xk].nunique() > 1 and ran[yk].nunique() > 1:
            try:
                cs = ax.tricontour(ran[xk].to_numpy(float), ran[yk].to_numpy(float), ran["captured"].to_numpy(float),
                                   levels=[0.5], colors="k", linewidths=1.4)
                if cs.allsegs and any(len(s) for s in cs.allsegs[0]):
                    ax.plot([], [], "k-", lw=1.4, label="boundary (grid, interpolated)")
            except (ValueError, RuntimeError):
                pass
        else:
            p = logistic_boundary(ran[xk].to_numpy(float), ran[yk].to_numpy(float), ran["captured"].to_numpy(bool))
            if p is not None:
                gx = np.linspace(ran[xk].min(), ran[xk].max(), 80)
                gy = np.linspace(ran[yk].min(), ran[yk].max(), 80)
                GX, GY = np.meshgrid(gx, gy)
                ax.contour(GX, GY, p(GX, GY), levels=[0.5], colors="k", linewidths=1.4)
                ax.plot([], [], "k-", lw=1.4, label="boundary (logistic fit, p = 0.5)")
    elif spec.method == "boundary":
        for r in summary.get("boundary", []):
            if r.get("boundary") is not None:
                ax.axvline(r["boundary"], color="k", lw=1.4, label="boundary (bisection)")
    ax.set_xlabel(xk)
    ax.set_ylabel(yk or "")
    cap = summary.get("capture") or {}
    if cap.get("p") is not None:
        ax.set_title(f"capture {cap['captured']}/{cap['runs']} = {cap['p']:.3f} "
                     f"({100 * cap['confidence']:.0f} % interval {cap['low']:.3f} .. {cap['high']:.3f})", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    fig.suptitle(f"Capture envelope: {spec.name} ({spec.method})")
    fig_dir.mkdir(parents=True, exist_ok=True)
    path = fig_dir / "envelope.png"
    fig.savefig(path, dpi=110)
    fig.savefig(fig_dir / "envelope.pdf")
    return path


def loads_figure(spec, df, fig_dir: Path) -> Path | None:
    """figures/loads.png (and .pdf): each run's peak interface loads against the criteria's limits;
    None if no run ran."""
    from matplotlib.figure import Figure

    qs = ["compression_N", "tension_N", "shear_N", "bending_Nm", "torsion_Nm"]
    ran = df[df["error"].isna()]
    if ran.empty:
        return None
    fig = Figure(figsize=(10, 3.2))
    axs = fig.subplots(1, len(qs))
    for ax, q in zip(axs, qs):
        v = ran[q].to_numpy(float)
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=min(30, max(5, v.size // 5)), color="#7570b3")
        for name, c in spec.criteria.items():
            if c.quantity == q:
                ax.axvline(c.max, color="#d95f02", lw=1.2, ls="--")
                ax.text(c.max, ax.get_ylim()[1] * 0.95, f" {name}", color="#d95f02", fontsize=6, va="top")
        ax.set_title(q, fontsize=8)
        ax.tick_params(labelsize=6)
    fig.suptitle("Peak interface loads per run (sensor wrench at S), limits dashed", fontsize=9)
    fig.tight_layout()
    path = fig_dir / "loads.png"
    fig.savefig(path, dpi=110)
    fig.savefig(fig_dir / "loads.pdf")
    return path


def _table(rows: list[list], head: list[str]) -> str:
    e = html.escape
    out = ["<table><tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{e(_fmt(c))}</td>" for c in r) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def write_campaign_report(out: Path, axes: list[str] | None = None) -> Path:
    """figures/ and report.html of a campaign folder, from campaign.yaml, runs.parquet and
    summary.json; ``axes``: the one or two dispersed keys to draw the envelope over."""
    from sdhs.report.html import embedded_png, page

    out = Path(out)
    spec, df, summary = _load(out)
    fig_dir = out / "figures"
    figs = [p for p in (envelope_figure(spec, df, summary, fig_dir, axes), loads_figure(spec, df, fig_dir)) if p is not None]
    e = html.escape
    cap = summary.get("capture") or {}
    parts = [f"<h1>Campaign {e(spec.name)}</h1>", f"<p>{e(spec.description)}</p>" if spec.description else "",
             f"<p>method {e(spec.method)}, base scenario {e(spec.base)}; {summary.get('runs', len(df))} runs, "
             f"{summary.get('runs_errored', 0)} did not run; {summary.get('workers', '?')} workers.</p>"]
    if cap.get("p") is not None:
        parts.append(f"<p><b>Capture probability</b> {cap['p']:.4f} ({cap['captured']} of {cap['runs']}); "
                     f"{100 * cap['confidence']:.0f} % confidence interval {cap['low']:.4f} .. {cap['high']:.4f} "
                     "(Clopper-Pearson: the true capture probability over the sampled conditions lies in it with that "
                     "confidence; for a grid, the fraction of grid points).</p>")
    for p in figs:
        parts.append(f"<figure>{embedded_png(p, p.stem)}<figcaption>{e(p.stem)} "
                     f'(<a href="figures/{e(p.stem)}.pdf">PDF</a>)</figcaption></figure>')
    if summary.get("criteria"):
        rows = [[n, c["quantity"], c["max"], c.get("above"), c.get("for_s"), c["passed"], c["exceeded"], c["undefined"]]
                for n, c in summary["criteria"].items()]
        parts += ["<h2>Load limits</h2>", _table(rows, ["criterion", "quantity", "max", "above", "for (s)", "passed", "exceeded", "undefined"])]
    if summary.get("worst"):
        rows = [[q, w["value"], w["run_id"], ", ".join(f"{k} = {_fmt(v)}" for k, v in w["inputs"].items())]
                for q, w in summary["worst"].items()]
        parts += ["<h2>Worst cases</h2>", _table(rows, ["quantity", "value", "run", "inputs"])]
    if summary.get("sensitivity"):
        rows = [[s["input"], s.get("captured"), s.get("peak_force_N")] for s in summary["sensitivity"]]
        parts += ["<h2>Which inputs matter most</h2><p>Spearman rank correlation of each input with capture and "
                  "with the peak force, ranked by the larger |rho|.</p>", _table(rows, ["input", "captured", "peak force"])]
    if summary.get("boundary"):
        rows = [[r["ray"], *[r.get(k) for k in spec.boundary.across], r["boundary"], r["low"], r["high"], r["runs"], r["reason"]]
                for r in summary["boundary"]]
        parts += ["<h2>Boundary</h2>", _table(rows, ["ray", *spec.boundary.across, "boundary", "low", "high", "runs", "note"])]
    if summary.get("worst_case"):
        w = summary["worst_case"]
        parts += ["<h2>Worst case search</h2>",
                  f"<p>{e(w['sense'])} {e(w['quantity'])}: {_fmt(w['value'])} at run {w['run_id']} "
                  f"({e(', '.join(f'{k} = {_fmt(v)}' for k, v in (w.get('x') or {}).items()))}); "
                  f"{w['nfev']} runs; {e(w['message'])}</p>"]
    if summary.get("errors"):
        parts += ["<h2>Runs that did not run</h2><ul>" + "".join(f"<li>{e(x)}</li>" for x in summary["errors"]) + "</ul>"]
    path = out / "report.html"
    path.write_text(page(f"sdhs campaign {spec.name}", "\n".join(parts)))
    return path
