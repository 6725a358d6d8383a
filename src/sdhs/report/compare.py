"""Two runs side by side: the paper's Fig. 7 overlay and its error metrics (docs/report.md).

Run A is the reference ("simulation", usually the ideal loop), run B the one compared with it
("test", usually the hil loop). Definitions:

- **alignment**: each run's time is shifted by its own t0, ``tau = t - t0``. t0 is the
  first-contact time when both runs have one (summary.json ``mechanism.phase_times.contact``
  or ``first_contact_s``, else the first row whose ``phase`` leaves "free"), else 0.
- **resampling**: B is linearly interpolated onto A's samples inside the overlap
  ``[max(tau_A[0], tau_B[0]), min(tau_A[-1], tau_B[-1])]``; rows with a non-finite value are
  dropped first.
- **errors**: ``e = y_B(tau_A) - y_A`` on those samples; RMS error ``sqrt(mean(e^2))``, peak
  error ``max |e|`` (and its time); peak values: the signed value of largest magnitude of each
  run in the overlap, on its own samples.
- **time shift**: the lag L that maximises the normalised cross-correlation (Pearson's r of the
  overlapping parts) of A and B resampled on a common uniform grid of step
  ``dt = min(median step of A, of B)``, for ``|L| <= max_lag``, refined below one step by a
  parabola through the three values around the peak. Positive: B lags A, ``y_B(tau) ~
  y_A(tau - shift)``. Resolution dt (sub-sample by the parabola).
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdhs.report.decimation import MAX_POINTS, minmax_rows
from sdhs.report.figures import DPI, FIG7_PANELS, FigureResult
from sdhs.report.metrics import energy_budget, loop_energy, rebound_ratio, restitution_value
from sdhs.report.phases import first_contact_time, telemetry_contact_time
from sdhs.report.values import json_safe, number
from sdhs.telemetry.results import RunFolder, RunFolderError, read_run_folder

ALIGN_MODES = ("auto", "contact", "start")
DEFAULT_LABELS = ("simulation", "test")
FORCE_PANEL = "a"  #: the panel whose time shift is the comparison's headline shift
MIN_OVERLAP_FRACTION = 0.5  #: a lag counts only if the runs overlap over this share of the shorter one

SHIFT_METHOD = (
    "lag maximising the normalised cross-correlation (Pearson r over the overlap) of A and B "
    "resampled on a common uniform grid, parabolic sub-sample refinement; positive = B lags A"
)
RESAMPLING = "B linearly interpolated onto A's samples within the overlap of the aligned time ranges"


@dataclass
class Alignment:
    """How the runs were aligned: ``tau = t - t0_a`` for A, ``t - t0_b`` for B (s); ``note``
    says so in words for the report."""

    method: str  #: "first_contact" or "start"
    t0_a: float
    t0_b: float
    source: str | None = None  #: where the contact times came from
    note: str = ""


@dataclass
class Comparison:
    """``doc``: the compare.json document; ``paths``: written files; ``figure``: the overlay's data."""

    doc: dict
    paths: dict[str, Path] = field(default_factory=dict)
    figure: FigureResult | None = None


def _contact_time(rf: RunFolder) -> tuple[float | None, str | None]:
    t = first_contact_time(rf.summary)
    if t is not None:
        return t, "summary"
    t = telemetry_contact_time(rf.tel, rf.summary)
    if t is not None:
        return t, "telemetry phase column"
    return None, None


def align(a: RunFolder, b: RunFolder, mode: str = "auto") -> Alignment:
    """The time offsets of the two runs (see the module docstring)."""
    if mode not in ALIGN_MODES:
        raise ValueError(f"align: must be one of {', '.join(ALIGN_MODES)} (got {mode!r})")
    if mode == "start":
        return Alignment("start", 0.0, 0.0, None, "aligned on t = 0 (requested)")
    ta, sa = _contact_time(a)
    tb, sb = _contact_time(b)
    if ta is not None and tb is not None:
        src = sa if sa == sb else f"A: {sa}, B: {sb}"
        return Alignment("first_contact", ta, tb, src, f"aligned on the first contact (A at {ta:.6g} s, B at {tb:.6g} s)")
    missing = [n for n, t in (("A", ta), ("B", tb)) if t is None]
    if mode == "contact":
        raise ValueError(f"align: no first-contact time in run {' and '.join(missing)} (use start)")
    return Alignment("start", 0.0, 0.0, None, f"aligned on t = 0: no first-contact time in run {' and '.join(missing)}")


def _clean(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite rows, in increasing and unique time."""
    ok = np.isfinite(t) & np.isfinite(y)
    t, y = t[ok], y[ok]
    if t.size > 1 and not np.all(np.diff(t) > 0):
        t, i = np.unique(t, return_index=True)
        y = y[i]
    return t, y


def _signed_peak(t: np.ndarray, y: np.ndarray) -> dict:
    i = int(np.argmax(np.abs(y)))
    return {"value": float(y[i]), "time_s": float(t[i])}


def panel_errors(ta: np.ndarray, ya: np.ndarray, tb: np.ndarray, yb: np.ndarray) -> dict:
    """RMS and peak error of B resampled on A, and both peaks, on the overlap (aligned times)."""
    ta, ya = _clean(ta, ya)
    tb, yb = _clean(tb, yb)
    out = {"overlap_s": None, "n_samples": 0, "rms_error": None, "peak_error": None, "peak_error_time_s": None,
           "peak_a": None, "peak_b": None, "reason": None}
    if ta.size < 2 or tb.size < 2:
        out["reason"] = "fewer than two finite samples"
        return out
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if not hi > lo:
        out["reason"] = "the aligned time ranges do not overlap"
        return out
    ma = (ta >= lo) & (ta <= hi)
    mb = (tb >= lo) & (tb <= hi)
    if ma.sum() < 1 or mb.sum() < 1:
        out["reason"] = "no samples in the overlap"
        return out
    e = np.interp(ta[ma], tb, yb) - ya[ma]
    k = int(np.argmax(np.abs(e)))
    out.update(
        overlap_s=[float(lo), float(hi)],
        n_samples=int(ma.sum()),
        rms_error=float(np.sqrt(np.mean(e * e))),
        peak_error=float(abs(e[k])),
        peak_error_time_s=float(ta[ma][k]),
        peak_a=_signed_peak(ta[ma], ya[ma]),
        peak_b=_signed_peak(tb[mb], yb[mb]),
    )
    return out


def correlate_sums(u: np.ndarray, w: np.ndarray, nfft: int) -> np.ndarray:
    """C[L] = sum_k u[k] w[k+L] (zero outside the arrays), L = 0..n-1 at C[L], L < 0 at C[nfft+L]."""
    return np.fft.irfft(np.conj(np.fft.rfft(u, nfft)) * np.fft.rfft(w, nfft), nfft)


def median_step(t: np.ndarray) -> float | None:
    """Median of the positive finite steps of the times ``t`` (n,) (s); None if there are none."""
    d = np.diff(t)
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.median(d)) if d.size else None


def time_shift(ta: np.ndarray, ya: np.ndarray, tb: np.ndarray, yb: np.ndarray, max_lag_s: float | None = None) -> dict:
    """The lag of B behind A (s) that maximises their normalised cross-correlation.

    Both series are resampled (linear interpolation) on the grid ``g0 + k dt`` with
    ``dt = min(median step of A, of B)``, each over its own span; r(L) is Pearson's correlation
    of ``A[k]`` and ``B[k+L]`` over the k where both exist, computed for every lag at once from
    six FFT correlation sums. Lags with an overlap of fewer than MIN_OVERLAP_FRACTION of the
    shorter series, or beyond max_lag_s (default: half the shorter duration), are excluded.
    Returns {shift_s, lag_samples, correlation, resolution_s, max_lag_s, reason}.
    """
    out = {"shift_s": None, "lag_samples": None, "correlation": None, "resolution_s": None, "max_lag_s": None,
           "reason": None}
    ta, ya = _clean(ta, ya)
    tb, yb = _clean(tb, yb)
    if ta.size < 3 or tb.size < 3:
        out["reason"] = "fewer than three finite samples"
        return out
    da, db = median_step(ta), median_step(tb)
    dt = min(da, db)
    out["resolution_s"] = dt
    g0, g1 = min(ta[0], tb[0]), max(ta[-1], tb[-1])
    n = int(math.floor((g1 - g0) / dt + 1e-9)) + 1
    g = g0 + dt * np.arange(n)
    tol = 1e-9 * dt
    ma = (g >= ta[0] - tol) & (g <= ta[-1] + tol)
    mb = (g >= tb[0] - tol) & (g <= tb[-1] + tol)
    A = np.where(ma, np.interp(g, ta, ya), 0.0)
    B = np.where(mb, np.interp(g, tb, yb), 0.0)
    A[ma] -= A[ma].mean()
    B[mb] -= B[mb].mean()
    var_a, var_b = float(np.mean(A[ma] ** 2)), float(np.mean(B[mb] ** 2))
    scale_a, scale_b = float(np.max(np.abs(ya))), float(np.max(np.abs(yb)))
    if var_a <= (1e-12 * scale_a) ** 2 or var_b <= (1e-12 * scale_b) ** 2 or var_a == 0.0 or var_b == 0.0:
        out["reason"] = "a signal is constant, its correlation is undefined"
        return out
    fa, fb = ma.astype(float), mb.astype(float)
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    N = correlate_sums(fa, fb, nfft)
    Sab = correlate_sums(A, B, nfft)
    Sa = correlate_sums(A, fb, nfft)
    Sb = correlate_sums(fa, B, nfft)
    Saa = correlate_sums(A * A, fb, nfft)
    Sbb = correlate_sums(fa, B * B, nfft)
    lag_max_s = 0.5 * min(ta[-1] - ta[0], tb[-1] - tb[0]) if max_lag_s is None else float(max_lag_s)
    out["max_lag_s"] = lag_max_s
    lmax = min(int(math.floor(lag_max_s / dt + 1e-9)), n - 1)
    lags = np.arange(-lmax, lmax + 1)
    idx = lags % nfft
    Nl, Sabl, Sal, Sbl, Saal, Sbbl = (x[idx] for x in (N, Sab, Sa, Sb, Saa, Sbb))
    Nl = np.rint(Nl)
    n_min = max(3, MIN_OVERLAP_FRACTION * min(ma.sum(), mb.sum()))
    den_a = Nl * Saal - Sal * Sal
    den_b = Nl * Sbbl - Sbl * Sbl
    good = (Nl >= n_min) & (den_a > 1e-12 * Nl * Nl * var_a) & (den_b > 1e-12 * Nl * Nl * var_b)
    if not good.any():
        out["reason"] = "no lag with enough overlap"
        return out
    r = np.full(lags.size, -np.inf)
    r[good] = (Nl[good] * Sabl[good] - Sal[good] * Sbl[good]) / np.sqrt(den_a[good] * den_b[good])
    k = int(np.argmax(r))
    frac = 0.0
    if 0 < k < lags.size - 1 and good[k - 1] and good[k + 1]:
        r0, rm, rp = r[k], r[k - 1], r[k + 1]
        curv = rm - 2.0 * r0 + rp
        if curv < 0.0:
            frac = float(np.clip(0.5 * (rm - rp) / curv, -0.5, 0.5))
    # rounded to 1e-12 s: the parabola's rounding noise for identical series is ~1e-13 s
    out.update(shift_s=round(float((lags[k] + frac) * dt), 12) + 0.0, lag_samples=int(lags[k]),
               correlation=float(min(r[k], 1.0)))
    return out


def _energy_terms(e: dict) -> dict[str, float | None]:
    out = {}
    for k in ("initial_kinetic_J", "initial_stored_J", "final_kinetic_J", "final_stored_J", "residual_J"):
        out[k] = number(e.get(k))
    diss = e.get("dissipated_J") if isinstance(e.get("dissipated_J"), dict) else {}
    vals = [number(v) for v in diss.values()]
    out["dissipated_total_J"] = float(sum(vals)) if diss and all(v is not None for v in vals) else None
    for name, v in diss.items():
        out[f"dissipated_J.{name}"] = number(v)
    work = e.get("work_in_J") if isinstance(e.get("work_in_J"), dict) else {}
    wvals = [number(v) for v in work.values()]
    out["work_in_total_J"] = float(sum(wvals)) if e and all(v is not None for v in wvals) else None
    for name, v in work.items():
        out[f"work_in_J.{name}"] = number(v)
    return out


def _diff(a, b):
    return None if a is None or b is None else b - a


def energy_comparison(a: RunFolder, b: RunFolder) -> dict:
    """Energy terms of both runs (summary.json, else telemetry) and E_loop, with B - A."""
    ea, src_a = energy_budget(a.tel, a.summary)
    eb, src_b = energy_budget(b.tel, b.summary)
    ta, tb = _energy_terms(ea), _energy_terms(eb)
    keys = list(ta) + [k for k in tb if k not in ta]
    terms = {k: {"a": ta.get(k), "b": tb.get(k), "b_minus_a": _diff(ta.get(k), tb.get(k))} for k in keys}

    def total_change(rf):
        c = rf.tel.get("E_total")
        return None if c is None or c.size == 0 else number(float(c[-1] - c[0]))

    la, lb = loop_energy(a.tel), loop_energy(b.tel)
    ca, cb = total_change(a), total_change(b)
    return {
        "source": {"a": src_a, "b": src_b},
        "terms_J": terms,
        "loop_injected_J": {"a": la, "b": lb, "b_minus_a": _diff(la, lb),
                            "note": "E_loop[-1] - E_loop[0]; null where the run has no E_loop column"},
        "total_change_J": {"a": ca, "b": cb, "b_minus_a": _diff(ca, cb), "note": "E_total[-1] - E_total[0]"},
    }


#: what the rebound ratio's value says, printed with it
REBOUND_MEANING = (
    "e = -v_AB_G_x after / before the first contact, v_AB_G_x the closing speed along G's x: 1 elastic, "
    "0 the bodies leave the contact together, < 0 still closing when the contact force ends (the "
    "probe slid on or was caught), > 1 energy gained"
)
SUMMARY_MEANING = "the coefficient the runs' summary.json give (its own definition)"


def restitution_comparison(a: RunFolder, b: RunFolder) -> dict:
    """Restitution of both runs: summary.json's coefficient if both give one, else the rebound
    velocity ratio of the first contact (:func:`sdhs.report.metrics.rebound_ratio`). Returns
    {method, meaning, a, b, b_minus_a, reason} (and ``details`` for the rebound ratio)."""
    ra, rb = restitution_value(a.summary), restitution_value(b.summary)
    if ra is not None and rb is not None:
        return {"method": "summary.json restitution", "meaning": SUMMARY_MEANING, "a": ra, "b": rb,
                "b_minus_a": rb - ra, "reason": None}
    ea, eb = rebound_ratio(a.tel, a.summary), rebound_ratio(b.tel, b.summary)
    out = {
        "method": "rebound velocity ratio -v_AB_G_x(after) / v_AB_G_x(before) of the first contact",
        "meaning": REBOUND_MEANING,
        "a": ea["value"], "b": eb["value"], "b_minus_a": _diff(ea["value"], eb["value"]), "reason": None,
        "details": {"a": ea, "b": eb},
    }
    if ea["value"] is None or eb["value"] is None:
        why = [f"{n}: {e['reason']}" for n, e in (("A", ea), ("B", eb)) if e["value"] is None]
        out["reason"] = "; ".join(why)
        if ra is not None or rb is not None:
            out["reason"] += " (only one run has a summary.json restitution)"
    return out


def _aligned(rf: RunFolder, t0: float) -> np.ndarray:
    return rf.tel["t"] - t0


def overlay_figure(a: RunFolder, b: RunFolder, al: Alignment, labels: tuple[str, str], out_dir: Path,
                   max_points: int = MAX_POINTS) -> FigureResult:
    """fig7_compare.png/.pdf: Fig. 7's four panels, A solid and B dashed, against aligned time.
    ``data[panel][label]`` holds the plotted values (``time`` the aligned times)."""
    from matplotlib.figure import Figure

    r = FigureResult("fig7_compare", f"Fig. 7: {labels[0]} (A) and {labels[1]} (B)")
    fig = Figure(figsize=(10.0, 7.0))
    axes = fig.subplots(2, 2, sharex=True, gridspec_kw=dict(left=0.1, right=0.98, bottom=0.13, top=0.9, hspace=0.3,
                                                            wspace=0.3)).ravel()
    for ax, (key, col, title, unit) in zip(axes, FIG7_PANELS):
        for rf, t0, lab, style in ((a, al.t0_a, labels[0], dict(color="C0", lw=1.1)),
                                   (b, al.t0_b, labels[1], dict(color="C3", lw=1.0, ls="--"))):
            if col not in rf.tel:
                r.notes.append(f"fig7_compare panel ({key}): {col} not in run {lab}")
                continue
            y = rf.tel[col]
            rows = minmax_rows(y, max_points)
            (ln,) = ax.plot(_aligned(rf, t0)[rows], y[rows], label=lab, **style)
            r.data.setdefault(key, {})[lab] = np.asarray(ln.get_ydata(orig=True), dtype=float)
            r.time.setdefault(key, {})[lab] = np.asarray(ln.get_xdata(orig=True), dtype=float)
            r.rows.setdefault(key, {})[lab] = rows
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(f"{col} ({unit})")
        ax.grid(True, lw=0.3, alpha=0.6)
        if ax.get_subplotspec().is_last_row():
            ax.set_xlabel("t - t0 (s), first contact at 0" if al.method == "first_contact" else "t (s)")
        if key == "a":
            ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"Fig. 7: {labels[0]} vs {labels[1]}", fontsize=11)
    fig.text(0.5, 0.02, al.note, ha="center", fontsize=8, color="0.35")
    out_dir.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        p = out_dir / f"{r.name}.{ext}"
        fig.savefig(p, dpi=DPI)
        r.paths[ext] = p
    return r


def compare_runs(run_a: Path | str, run_b: Path | str, out_dir: Path | str | None = None,
                 labels: tuple[str, str] = DEFAULT_LABELS, align_mode: str = "auto",
                 max_lag_s: float | None = None, max_points: int = MAX_POINTS, draw: bool = True) -> Comparison:
    """Compare run B with run A: fig7_compare.png/.pdf (unless draw is False), compare.json,
    compare.html in out_dir (default RUN_B/compare/). Raises RunFolderError for a missing folder
    or telemetry and ValueError (message starting with the argument's name) for a bad argument."""
    if len(labels) != 2 or not all(isinstance(x, str) and x.strip() for x in labels):
        raise ValueError(f"labels: must be two non-empty names (got {list(labels)!r})")
    if max_lag_s is not None and not (math.isfinite(max_lag_s) and max_lag_s > 0):
        raise ValueError(f"max_lag_s: must be > 0 (got {max_lag_s!r})")
    a = read_run_folder(run_a, "RUN_DIR_A")
    b = read_run_folder(run_b, "RUN_DIR_B")
    out = Path(out_dir) if out_dir is not None else b.path / "compare"
    al = align(a, b, align_mode)

    panels = {}
    for key, col, title, unit in FIG7_PANELS:
        entry = {"column": col, "unit": unit, "title": title.replace("$", "")}
        miss = [n for n, rf in (("A", a), ("B", b)) if col not in rf.tel]
        if miss:
            entry["reason"] = f"{col} not in run {' and '.join(miss)}"
            panels[key] = entry
            continue
        ta, tb = _aligned(a, al.t0_a), _aligned(b, al.t0_b)
        entry.update(panel_errors(ta, a.tel[col], tb, b.tel[col]))
        sh = time_shift(ta, a.tel[col], tb, b.tel[col], max_lag_s)
        entry["time_shift"] = sh
        panels[key] = entry

    head = panels.get(FORCE_PANEL, {}).get("time_shift", {})
    doc = {
        "a": {"path": str(a.path), "label": labels[0], "name": a.summary.get("name"), "loop": a.summary.get("loop"),
              "rows": int(a.tel["t"].size)},
        "b": {"path": str(b.path), "label": labels[1], "name": b.summary.get("name"), "loop": b.summary.get("loop"),
              "rows": int(b.tel["t"].size)},
        "alignment": {"method": al.method, "source": al.source, "t0_a_s": al.t0_a, "t0_b_s": al.t0_b, "note": al.note},
        "resampling": RESAMPLING,
        "errors": "e = y_B(tau_A) - y_A; rms_error = sqrt(mean(e^2)), peak_error = max|e|; peaks: signed value of "
                  "largest magnitude in the overlap",
        "time_shift_method": SHIFT_METHOD,
        "time_shift_s": head.get("shift_s"),
        "time_shift_resolution_s": head.get("resolution_s"),
        "panels": panels,
        "energy": energy_comparison(a, b),
        "restitution": restitution_comparison(a, b),
        "notes": [f"A: {n}" for n in a.notes] + [f"B: {n}" for n in b.notes],
    }
    out.mkdir(parents=True, exist_ok=True)
    paths = {"compare.json": out / "compare.json", "compare.html": out / "compare.html"}
    fig = None
    if draw:
        fig = overlay_figure(a, b, al, tuple(labels), out, max_points)
        doc["notes"] += fig.notes
        paths.update({"fig7_compare.png": fig.paths["png"], "fig7_compare.pdf": fig.paths["pdf"]})
    doc["files"] = {k: str(v) for k, v in paths.items()}
    doc = json_safe(doc)
    paths["compare.json"].write_text(json.dumps(doc, indent=2) + "\n")
    paths["compare.html"].write_text(render_compare(doc, fig), encoding="utf-8")
    return Comparison(doc, paths, fig)


def _f(v, unit: str = "") -> str:
    from sdhs.report.html import fmt_value

    s = fmt_value(v)
    return f"{s} {unit}".strip() if v is not None and unit else s


def _num_td(text: str) -> str:
    return f'<td class="num">{html.escape(text)}</td>'


def render_compare(doc: dict, fig: FigureResult | None) -> str:
    """compare.html from the compare.json document ``doc``: panel errors, the overlay figure
    (embedded, if drawn), energy and restitution tables, notes."""
    from sdhs.report.html import embedded_png, page

    la, lb = doc["a"]["label"], doc["b"]["label"]
    e = html.escape
    parts = [f"<h1>sdhs comparison: {e(la)} (A) vs {e(lb)} (B)</h1>",
             f'<p class="muted">A: {e(doc["a"]["path"])}<br>B: {e(doc["b"]["path"])}<br>{e(doc["alignment"]["note"])}</p>']
    parts.append("<h2>Fig. 7 panels</h2><table><tr><th>panel</th><th>column</th><th>RMS error</th><th>peak error</th>"
                 f"<th>peak {e(la)}</th><th>peak {e(lb)}</th><th>time shift</th><th>r at the shift</th><th>overlap</th></tr>")
    for key, p in doc["panels"].items():
        u = p.get("unit", "")
        if p.get("reason"):
            parts.append(f"<tr><td>({e(key)})</td><td>{e(p['column'])}</td><td colspan=\"7\">{e(p['reason'])}</td></tr>")
            continue
        sh = p.get("time_shift") or {}
        ov = p.get("overlap_s") or [None, None]
        pa, pb = p.get("peak_a") or {}, p.get("peak_b") or {}
        shift = _f(sh.get("shift_s"), "s") if sh.get("shift_s") is not None else (sh.get("reason") or "-")
        cells = [_f(p.get("rms_error"), u), _f(p.get("peak_error"), u), _f(pa.get("value"), u), _f(pb.get("value"), u),
                 shift, _f(sh.get("correlation")), f"{_f(ov[0])} .. {_f(ov[1])} s"]
        parts.append(f"<tr><td>({e(key)})</td><td>{e(p['column'])}</td>" + "".join(_num_td(c) for c in cells) + "</tr>")
    parts.append("</table>")
    parts.append(f'<p class="muted">Errors: {e(doc["errors"])}; {e(doc["resampling"])}. Time shift: '
                 f'{e(doc["time_shift_method"])}; resolution {e(_f(doc.get("time_shift_resolution_s"), "s"))}.</p>')
    if fig is not None:
        parts.append(f"<figure>{embedded_png(fig.paths['png'], fig.title)}<figcaption>{e(fig.title)}. "
                     f'<a href="{e(fig.paths["pdf"].name)}">PDF</a></figcaption></figure>')
    en = doc["energy"]
    parts.append(f"<h2>Energy</h2><table><tr><th>term</th><th>{e(la)}</th><th>{e(lb)}</th><th>B - A</th></tr>")
    rows = list(en["terms_J"].items()) + [("loop_injected_J (E_loop)", en["loop_injected_J"]),
                                          ("total_change_J (E_total end - start)", en["total_change_J"])]
    for k, v in rows:
        cells = [_f(v.get(x), "J") for x in ("a", "b", "b_minus_a")]
        parts.append(f"<tr><td>{e(k)}</td>" + "".join(_num_td(c) for c in cells) + "</tr>")
    parts.append("</table>")
    rs = doc["restitution"]
    parts.append("<h2>Restitution</h2>")
    parts.append(f"<p>{e(rs['method'])}: {e(la)} {e(_f(rs.get('a')))}, {e(lb)} {e(_f(rs.get('b')))}, "
                 f"B - A {e(_f(rs.get('b_minus_a')))}.{(' ' + e(rs['reason'])) if rs.get('reason') else ''}</p>")
    if rs.get("meaning"):
        parts.append(f'<p class="muted">{e(rs["meaning"])}.</p>')
    if doc.get("notes"):
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in doc["notes"]) + "</ul>")
    return page(f"sdhs comparison: {la} vs {lb}", "\n".join(parts))


__all__ = ["Comparison", "RunFolderError", "compare_runs", "time_shift", "panel_errors", "align"]
