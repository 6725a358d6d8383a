"""Figures of one run (docs/report.md): the paper's Fig. 7, wrench, buffer, energy, platform.

Every figure function takes the telemetry (column name -> float64 array, one row per recorded
step) and the summary.json mapping, writes ``<name>.png`` and ``<name>.pdf`` into ``fig_dir``
and returns a :class:`FigureResult` that holds, per panel and per curve, exactly the values
handed to matplotlib (read back from the line artists) and the telemetry rows they came from,
so a test can check a figure against its columns instead of its pixels. Curves are min/max
decimated to at most ``max_points`` points (:mod:`sdhs.report.decimation`); a panel whose
columns are missing says so in the panel and in ``notes``, and a figure with nothing to draw
writes no file.

matplotlib is used through its object API (``matplotlib.figure.Figure``), never pyplot: no
display, no global backend switch, nothing left open. Margins are fixed per figure (a
constrained layout is slower to draw, and the report must stay quick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdhs.report.decimation import MAX_POINTS, minmax_rows
from sdhs.report.metrics import E_DISS_PREFIX, LOOP_ENERGY, W_IN_PREFIX, diss_elements, drive_elements
from sdhs.report.phases import PhaseSegment, phase_segments

#: the paper's Fig. 7: panel key, column, title, unit
FIG7_PANELS = (
    ("a", "F_B_G_x", "(a) cushioning force along $x_G$", "N"),
    ("b", "p_AB_G_x", "(b) relative displacement along $x_G$", "m"),
    ("c", "phi_beta", "(c) relative angle about $y_G$", "rad"),
    ("d", "p_AB_G_y", "(d) relative displacement along $y_G$", "m"),
)
#: buffer figure: column, label, unit
BUFFER_PANELS = (
    ("buffer_stroke", "buffer stroke (compression > 0)", "m"),
    ("latch_closure", "latch closure", "-"),
    ("lateral_deflection", "lateral deflection of the probe head", "m"),
    ("axis_angle", "angle between probe and cone axes", "rad"),
)
WRENCH_AXES = ("F_x", "F_y", "F_z", "M_x", "M_y", "M_z")
N_LEGS = 6

PHASE_COLOURS = {
    "free": "#e6e6e6",
    "contact": "#fdd49e",
    "captured": "#fc8d59",
    "cushioning_aligning": "#9ecae1",
    "aligned": "#a1d99b",
    "bounced_off": "#bcbddc",
    "escaped": "#fa9fb5",
    "out_of_stroke": "#e34a33",
    "stalled": "#969696",
}
_SPARE_COLOURS = ("#c7e9c0", "#dadaeb", "#fdae6b", "#d9d9d9", "#c6dbef")
DPI = 110


@dataclass
class FigureResult:
    """What one figure drew.

    ``data[panel][curve]`` (n_points,) the plotted y values; ``time[panel][curve]`` the plotted
    t values (s); ``rows[panel][curve]`` the telemetry rows they were taken from (so
    ``data == tel[curve][rows]`` for a plain column). ``paths``: "png"/"pdf" -> file, empty if
    the figure was not drawn. ``notes``: panels or curves left out, and why.
    """

    name: str
    title: str
    paths: dict[str, Path] = field(default_factory=dict)
    data: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    time: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    rows: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    meta: dict = field(default_factory=dict)  #: other things drawn, e.g. "leg_limits": (min, max) in m

    @property
    def drawn(self) -> bool:
        return bool(self.paths)


class _Drawing:
    """A matplotlib Figure plus the bookkeeping of what was plotted on it."""

    def __init__(self, result: FigureResult, tel: dict, max_points: int, figsize):
        from matplotlib.figure import Figure

        self.r = result
        self.tel = tel
        self.t = tel["t"]
        self.max_points = max_points
        # fixed margins (_margins) rather than constrained layout, which is slower to draw
        self.fig = Figure(figsize=figsize)

    def line(self, ax, panel: str, curve: str, y: np.ndarray | None = None, label: str | None = None, **style):
        """Plot tel[curve] (or the derived series y) against t, decimated; record it under panel."""
        yy = self.tel[curve] if y is None else np.asarray(y, dtype=float)
        rows = minmax_rows(yy, self.max_points)
        (ln,) = ax.plot(self.t[rows], yy[rows], label=label if label is not None else curve, **style)
        self.r.data.setdefault(panel, {})[curve] = np.asarray(ln.get_ydata(orig=True), dtype=float)
        self.r.time.setdefault(panel, {})[curve] = np.asarray(ln.get_xdata(orig=True), dtype=float)
        self.r.rows.setdefault(panel, {})[curve] = rows
        return ln

    def missing(self, ax, what: str, note: str):
        ax.text(0.5, 0.5, what, transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4")
        self.r.notes.append(note)

    def save(self, fig_dir: Path) -> None:
        fig_dir.mkdir(parents=True, exist_ok=True)
        for ext in ("png", "pdf"):
            p = fig_dir / f"{self.r.name}.{ext}"
            self.fig.savefig(p, dpi=DPI)
            self.r.paths[ext] = p


def _phase_colour(name: str, code: int) -> str:
    return PHASE_COLOURS.get(name, _SPARE_COLOURS[code % len(_SPARE_COLOURS)])


def shade_phases(ax, segments: list[PhaseSegment]) -> None:
    """Shade each phase segment's time span t_start..t_end (s) on ``ax`` in its phase colour."""
    for s in segments:
        if s.t_end > s.t_start:
            ax.axvspan(s.t_start, s.t_end, color=_phase_colour(s.name, s.code), alpha=0.45, lw=0, zorder=0)


def phase_legend(fig, segments: list[PhaseSegment]) -> None:
    """A figure legend of the phases that occur, in code order."""
    from matplotlib.patches import Patch

    seen = {}
    for s in segments:
        seen.setdefault(s.code, s.name)
    if not seen:
        return
    handles = [Patch(color=_phase_colour(n, c), alpha=0.6, label=n.replace("_", " ")) for c, n in sorted(seen.items())]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=min(len(handles), 5), fontsize=8,
               title="docking phase", title_fontsize=8, frameon=False)


def _margins(height_in: float, left: float, right: float, hspace: float, wspace: float, legend: bool = True) -> dict:
    """Subplot margins for a figure height_in inches tall: room for the title at the top and
    the x label (and the phase legend, 1 in) at the bottom."""
    bottom = (0.55 + (0.8 if legend else 0.0)) / height_in
    top = 1.0 - 0.7 / height_in
    return dict(left=left, right=right, bottom=bottom, top=top, hspace=hspace, wspace=wspace)


def _time_axis(ax):
    spec = ax.get_subplotspec()
    if spec is None or spec.is_last_row():
        ax.set_xlabel("t (s)")
    ax.grid(True, lw=0.3, alpha=0.6)


def _run_title(summary: dict) -> str:
    name = summary.get("name")
    loop = summary.get("loop")
    parts = [str(p) for p in (name, f"{loop} loop" if loop else None) if p]
    return ", ".join(parts)


def _suptitle(fig, text: str, summary: dict) -> None:
    sub = _run_title(summary)
    fig.suptitle(f"{text}{': ' + sub if sub else ''}", fontsize=11)


def fig7(tel: dict, summary: dict, fig_dir: Path, max_points: int = MAX_POINTS) -> FigureResult:
    """The paper's Fig. 7: F_B_G_x (N), p_AB_G_x (m), phi_beta (rad), p_AB_G_y (m) against t,
    docking phases shaded (from the ``phase`` column). Panels "a".."d"."""
    r = FigureResult("fig7", "Fig. 7: cushioning force, relative displacement and angle")
    present = [c for _, c, _, _ in FIG7_PANELS if c in tel]
    if not present:
        r.notes.append("fig7: not drawn: none of " + ", ".join(c for _, c, _, _ in FIG7_PANELS) + " in the telemetry")
        return r
    d = _Drawing(r, tel, max_points, (10.0, 7.0))
    segs = phase_segments(tel, summary)
    if not segs:
        r.notes.append("fig7: no phase column, phases not shaded")
    axes = d.fig.subplots(2, 2, sharex=True, gridspec_kw=_margins(7.0, 0.1, 0.98, 0.3, 0.3)).ravel()
    for ax, (key, col, title, unit) in zip(axes, FIG7_PANELS):
        shade_phases(ax, segs)
        if col in tel:
            d.line(ax, key, col, color="C0", lw=1.0)
        else:
            d.missing(ax, f"{col} not in telemetry", f"fig7 panel ({key}): {col} not in the telemetry")
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(f"{col} ({unit})")
        _time_axis(ax)
    _suptitle(d.fig, "Fig. 7", summary)
    phase_legend(d.fig, segs)
    d.save(fig_dir)
    return r


def wrench(tel: dict, summary: dict, fig_dir: Path, max_points: int = MAX_POINTS) -> FigureResult:
    """The six wrench components at the sensor, F_S_S_* (N) and M_S_S_* (N m), in S; the
    measured ones (F_S_S_meas_*, M_S_S_meas_*) overlaid where present. Panels "F_x".."M_z"."""
    r = FigureResult("wrench", "Wrench at the force/torque sensor S, in S")
    cols = {k: f"{k[0]}_S_S_{k[2]}" for k in WRENCH_AXES}
    meas = {k: f"{k[0]}_S_S_meas_{k[2]}" for k in WRENCH_AXES}
    if not any(c in tel for c in list(cols.values()) + list(meas.values())):
        r.notes.append("wrench: not drawn: no F_S_S_* / M_S_S_* columns in the telemetry")
        return r
    d = _Drawing(r, tel, max_points, (11.0, 6.0))
    axes = d.fig.subplots(2, 3, sharex=True, gridspec_kw=_margins(6.0, 0.08, 0.98, 0.3, 0.4)).ravel()
    segs = phase_segments(tel, summary)
    n_meas = 0
    for ax, k in zip(axes, WRENCH_AXES):
        shade_phases(ax, segs)
        unit = "N" if k[0] == "F" else "N m"
        if cols[k] in tel:
            d.line(ax, k, cols[k], label="model", color="C0", lw=1.0)
        else:
            d.missing(ax, f"{cols[k]} not in telemetry", f"wrench panel {k}: {cols[k]} not in the telemetry")
        if meas[k] in tel:
            d.line(ax, k, meas[k], label="measured", color="C3", lw=0.8, ls="--")
            n_meas += 1
        ax.set_title(f"{k[0]} along {k[2]}_S" if k[0] == "F" else f"M about {k[2]}_S", fontsize=10)
        ax.set_ylabel(f"{cols[k]} ({unit})")
        _time_axis(ax)
        if cols[k] in tel and meas[k] in tel:
            ax.legend(fontsize=7, loc="upper right")
    if n_meas == 0:
        r.notes.append("wrench: no measured wrench (F_S_S_meas_*) in the telemetry, no overlay")
    _suptitle(d.fig, "Wrench at the sensor S", summary)
    phase_legend(d.fig, segs)
    d.save(fig_dir)
    return r


def buffer(tel: dict, summary: dict, fig_dir: Path, max_points: int = MAX_POINTS) -> FigureResult:
    """Docking mechanism states: buffer_stroke (m), latch_closure (-), lateral_deflection (m),
    axis_angle (rad), whichever exist. Panel key = column name."""
    r = FigureResult("buffer", "Buffer stroke, latch, lateral deflection, axis angle")
    present = [p for p in BUFFER_PANELS if p[0] in tel]
    missing = [p[0] for p in BUFFER_PANELS if p[0] not in tel]
    if not present:
        r.notes.append("buffer: not drawn: none of " + ", ".join(p[0] for p in BUFFER_PANELS) + " in the telemetry")
        return r
    if missing:
        r.notes.append("buffer: not in the telemetry, panels left out: " + ", ".join(missing))
    height = 1.5 + 1.8 * len(present)
    d = _Drawing(r, tel, max_points, (9.0, height))
    axes = np.atleast_1d(d.fig.subplots(len(present), 1, sharex=True, gridspec_kw=_margins(height, 0.1, 0.97, 0.45, 0.2)))
    segs = phase_segments(tel, summary)
    for ax, (col, label, unit) in zip(axes, present):
        shade_phases(ax, segs)
        d.line(ax, col, col, color="C0", lw=1.0)
        ax.set_title(label, fontsize=10)
        ax.set_ylabel(f"{col} ({unit})")
        _time_axis(ax)
    _suptitle(d.fig, "Docking mechanism", summary)
    phase_legend(d.fig, segs)
    d.save(fig_dir)
    return r


RESIDUAL = "E_total(t0) - E_total"
_ELEMENT_COLOURS = ("#1b9e77", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d", "#17becf", "#8c564b", "#bcbd22", "#666666")


def energy_residual(tel: dict, summary: dict) -> np.ndarray:
    """The residual E_total(t0) - E_total(t) from the balance's start t0 (summary.json's
    ``energy.from_s``: 0, or a HIL run's DCU start), NaN before it: at the last row, the
    summary's ``residual_J``."""
    e = tel["E_total"]
    t0 = (summary.get("energy") or {}).get("from_s") if isinstance(summary.get("energy"), dict) else None
    i0 = 0 if t0 is None else min(int(np.searchsorted(tel["t"], float(t0) - 1e-9)), e.size - 1)
    res = np.full(e.shape, np.nan)
    res[i0:] = e[i0] - e[i0:]
    return res


def energy(tel: dict, summary: dict, fig_dir: Path, max_points: int = MAX_POINTS) -> FigureResult:
    """The energy budget over time (J): E_kin, E_stored, each E_diss_<element> and each drive's
    work in W_in_<drive> (those that stay zero are listed, not drawn), E_diss, E_total; on a second
    axis the residual E_total(t0) - E_total = initial - now - dissipated + work in
    (:func:`energy_residual`; summary.json's ``residual_J`` at the last row) and, for hil runs, E_loop. Panels "energy" and "residual"."""
    r = FigureResult("energy", "Energy budget")
    main = [c for c in ("E_kin", "E_stored") if c in tel]
    elements = diss_elements(tel)
    drives = drive_elements(tel)
    if not main and not elements and "E_total" not in tel:
        r.notes.append("energy: not drawn: no E_kin / E_stored / E_diss_* / E_total columns in the telemetry")
        return r
    d = _Drawing(r, tel, max_points, (10.0, 5.5))
    ax = d.fig.subplots(gridspec_kw=_margins(5.5, 0.08, 0.62, 0.2, 0.2))
    segs = phase_segments(tel, summary)
    shade_phases(ax, segs)
    labels = {"E_kin": "kinetic", "E_stored": "stored (mechanism)", "E_diss": "dissipated (all)", "E_total": "total"}
    styles = {"E_kin": dict(color="C0", lw=1.4), "E_stored": dict(color="C1", lw=1.4)}
    for c in main:
        d.line(ax, "energy", c, label=f"{labels[c]} {c}", **styles[c])
    zero = []
    k = 0
    for e in elements:
        col = E_DISS_PREFIX + e
        if not np.any(tel[col]):
            zero.append(e)
            continue
        d.line(ax, "energy", col, label=f"dissipated: {e.replace('_', ' ')}", color=_ELEMENT_COLOURS[k % len(_ELEMENT_COLOURS)],
               lw=0.9, ls="-.")
        k += 1
    idle = []
    for e in drives:
        col = W_IN_PREFIX + e
        if not np.any(tel[col]):
            idle.append(e)
            continue
        d.line(ax, "energy", col, label=f"work in: {e.replace('_', ' ')}", color=_ELEMENT_COLOURS[k % len(_ELEMENT_COLOURS)],
               lw=0.9, ls=(0, (5, 2, 1, 2)))
        k += 1
    if zero:
        r.notes.append("energy: elements that dissipate nothing in this run (not drawn): " + ", ".join(zero))
    if idle:
        r.notes.append("energy: drives that put nothing in in this run (not drawn): " + ", ".join(idle))
    if "E_diss" in tel:
        d.line(ax, "energy", "E_diss", label=f"{labels['E_diss']} E_diss", color="0.35", lw=1.0, ls="--")
    ax.set_ylabel("energy (J)")
    _time_axis(ax)
    if "E_total" in tel:
        d.line(ax, "energy", "E_total", label=f"{labels['E_total']} E_total", color="k", lw=1.6)
        res = energy_residual(tel, summary)
        ax2 = ax.twinx()
        d.line(ax2, "residual", RESIDUAL, y=res, label="residual E_total(t0) - E_total, t0 the balance's start", color="C3", lw=0.9, ls=":")
        if LOOP_ENERGY in tel:
            d.line(ax2, "residual", LOOP_ENERGY, label="injected by the loop E_loop", color="C4", lw=0.9, ls="--")
        ax2.set_ylabel("residual, E_loop (J)" if LOOP_ENERGY in tel else "residual (J)", color="C3")
        ax2.tick_params(axis="y", colors="C3")
        ax2.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    else:
        ax2 = None
        r.notes.append("energy: no E_total column, no total or residual")
        if LOOP_ENERGY in tel:
            d.line(ax, "energy", LOOP_ENERGY, label="injected by the loop E_loop", color="C4", lw=0.9, ls="--")
    handles, lab = ax.get_legend_handles_labels()
    if ax2 is not None:
        h2, l2 = ax2.get_legend_handles_labels()
        handles, lab = handles + h2, lab + l2
    ax.legend(handles, lab, fontsize=7, loc="center left", bbox_to_anchor=(1.08, 0.5), frameon=False)
    ax.set_title("total = kinetic + stored + dissipated - work in; residual = initial - now - dissipated + work in", fontsize=9)
    _suptitle(d.fig, "Energy budget", summary)
    phase_legend(d.fig, segs)
    d.save(fig_dir)
    return r


def platform(tel: dict, summary: dict, fig_dir: Path, limits: tuple[float, float] | None = None,
             max_points: int = MAX_POINTS) -> FigureResult:
    """HIL runs: commanded (leg_cmd_i) and actual (leg_act_i) leg lengths (m), i = 0..5, with the
    length limits as horizontal lines when known. Panels "leg_0".."leg_5"."""
    r = FigureResult("platform", "Platform legs: commanded and actual")
    have = [i for i in range(N_LEGS) if f"leg_cmd_{i}" in tel or f"leg_act_{i}" in tel]
    if not have:
        r.notes.append("platform: not drawn: no leg_cmd_* / leg_act_* columns (not a hil run)")
        return r
    if limits is None:
        limits = stroke_limits(summary)
    if limits is None:
        r.notes.append("platform: no leg length limits in summary.json or scenario.yaml, none drawn")
    d = _Drawing(r, tel, max_points, (11.0, 6.0))
    axes = d.fig.subplots(2, 3, sharex=True, gridspec_kw=_margins(6.0, 0.07, 0.98, 0.3, 0.3, legend=False)).ravel()
    for i, ax in enumerate(axes):
        key = f"leg_{i}"
        cmd, act = f"leg_cmd_{i}", f"leg_act_{i}"
        if i not in have:
            d.missing(ax, f"no {cmd} / {act}", f"platform leg {i}: no {cmd} / {act} in the telemetry")
        if cmd in tel:
            d.line(ax, key, cmd, label="commanded", color="C0", lw=1.0, ls="--")
        if act in tel:
            d.line(ax, key, act, label="actual", color="C2", lw=1.0)
        if limits is not None:
            r.meta["leg_limits"] = limits
            for v in limits:
                ax.axhline(v, color="C3", lw=0.8, ls=":")
        ax.set_title(f"leg {i}", fontsize=10)
        ax.set_ylabel("length (m)")
        _time_axis(ax)
        if i == 0:
            ax.legend(fontsize=7, loc="best")
    _suptitle(d.fig, "Platform legs", summary)
    d.save(fig_dir)
    return r


_LIMIT_KEYS = (("leg_length_min", "leg_length_max"), ("length_min", "length_max"), ("stroke_min", "stroke_max"))


def stroke_limits(*documents) -> tuple[float, float] | None:
    """(min, max) leg length limits (m) from the first mapping that has them: the keys
    leg_length_min/max, length_min/max or stroke_min/max at its top or under ``platform``,
    ``limits`` or ``leg_limits`` (summary.json's ``platform``, scenario's ``platform.limits``)."""

    def find(doc, depth):
        if not isinstance(doc, dict) or depth > 3:
            return None
        for lo_k, hi_k in _LIMIT_KEYS:
            lo, hi = doc.get(lo_k), doc.get(hi_k)
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (lo, hi)) and hi > lo:
                return float(lo), float(hi)
        for k in ("platform", "limits", "leg_limits"):
            f = find(doc.get(k), depth + 1)
            if f:
                return f
        return None

    for doc in documents:
        f = find(doc, 0)
        if f:
            return f
    return None


def make_figures(tel: dict, summary: dict, fig_dir: Path, scenario: dict | None = None,
                 max_points: int = MAX_POINTS) -> list[FigureResult]:
    """All figures of a run (fig7, wrench, buffer, energy, platform), in that order."""
    return [
        fig7(tel, summary, fig_dir, max_points),
        wrench(tel, summary, fig_dir, max_points),
        buffer(tel, summary, fig_dir, max_points),
        energy(tel, summary, fig_dir, max_points),
        platform(tel, summary, fig_dir, stroke_limits(summary, scenario or {}), max_points),
    ]
