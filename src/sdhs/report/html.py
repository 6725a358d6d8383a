"""report.html of a results folder: scenario, summary table with units, figures (docs/report.md).

The page is self-contained: the figures are embedded as base64 PNG (the PDFs are linked
relatively, ``figures/<name>.pdf``), the style sheet is inline, and nothing is loaded from
anywhere else.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from sdhs.report.decimation import MAX_POINTS
from sdhs.report.figures import FigureResult, make_figures
from sdhs.report.metrics import Quantity, docking_numbers, energy_budget, loop_energy
from sdhs.report.values import number
from sdhs.telemetry.results import RunFolder, read_run_folder

REPORT_FILE = "report.html"
FIGURES_DIR = "figures"

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 1.5em auto;
       max-width: 1150px; color: #222; line-height: 1.35; padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.0em; margin: 1em 0 0.3em; }
table { border-collapse: collapse; margin: 0.3em 0 0.8em; font-size: 0.9em; }
td, th { border: 1px solid #ddd; padding: 2px 8px; text-align: left; vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: ui-monospace, Menlo, Consolas, monospace; }
th { background: #f3f3f3; } td.src { color: #777; font-size: 0.85em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.85em; color: #444; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; font-size: 0.82em; border: 1px solid #e5e5e5; }
.muted { color: #777; } .ok { color: #1a7f37; } .bad { color: #b42318; }
"""


def fmt_value(v) -> str:
    """The text a number, flag or string is shown as in the report: floats with 6 significant
    digits (``format(v, ".6g")``), booleans yes/no, None as a dash."""
    if v is None:
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return format(float(v), ".6g")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt_value(x) for x in v) + "]"
    return str(v)


def report_quantities(tel: dict, summary: dict) -> list[Quantity]:
    """The rows of the summary table: run, docking, energy budget, momentum."""
    q: list[Quantity] = []

    def add(section, label, value, unit="", source="summary"):
        q.append(Quantity(section, label, value, unit, source))

    s = summary
    end = s.get("end") if isinstance(s.get("end"), dict) else {}
    for key, label, unit in (
        ("name", "scenario", ""), ("loop", "loop", ""), ("model", "dynamics model", ""), ("integrator", "integrator", ""),
        ("step_s", "step", "s"), ("duration_s", "simulated time", "s"), ("steps", "steps", ""), ("rows", "telemetry rows", ""),
    ):
        if key in s:
            add("run", label, s[key], unit)
    if end:
        add("run", "end", end.get("reason"))
    for key, label, unit in (
        ("verdict", "verdict", ""), ("failure", "failure", ""), ("wall_time_s", "wall time of the loop", "s"),
        ("realtime_factor", "realtime factor", "x"), ("us_per_step", "time per step", "µs"), ("startup_s", "start-up", "s"),
    ):
        if key in s:
            add("run", label, s[key], unit)
    if "rows" not in s and "t" in tel:
        add("run", "telemetry rows", int(tel["t"].size), "", "telemetry")

    mech = s.get("mechanism") if isinstance(s.get("mechanism"), dict) else {}
    if mech.get("type") is not None:
        add("docking", "mechanism", mech.get("type"))
    if mech.get("final_phase") is not None:
        add("docking", "final phase", mech.get("final_phase"))
    dn = docking_numbers(tel, s)
    for key, label, unit in (("captured", "captured", ""), ("first_contact_s", "first contact", "s"),
                             ("capture_time_s", "capture time", "s")):
        if key in dn:
            add("docking", label, dn[key][0], unit, dn[key][1])
    if "phase_times" in dn:
        times, src = dn["phase_times"]
        for name, t in times.items():
            add("docking", f"phase time: {name.replace('_', ' ')}", t, "s", src)
    for key, label, unit in (
        ("peak_force_N", "peak contact force |F| (at the sensor S)", "N"),
        ("peak_force_time_s", "time of the peak force", "s"),
        ("peak_torque_Nm", "peak contact torque |M_S_S| (about S)", "N m"),
        ("peak_torque_B_Nm", "peak torque |M_B_G| (about B's centroid)", "N m"),
        ("F_B_G_x_min_N", "cushioning force F_B_G_x, minimum", "N"),
        ("F_B_G_x_max_N", "cushioning force F_B_G_x, maximum", "N"),
        ("max_buffer_stroke_m", "maximum buffer stroke (compression)", "m"),
        ("min_buffer_stroke_m", "minimum buffer stroke (extension < 0)", "m"),
        ("settling_time_s", "settling time after capture", "s"),
        ("settling_band_N", "settling band on |F|", "N"),
    ):
        if key in dn:
            add("docking", label, dn[key][0], unit, dn[key][1])

    e, src = energy_budget(tel, s)
    if e:
        add("energy", "initial kinetic", e.get("initial_kinetic_J"), "J", src)
        add("energy", "initial stored", e.get("initial_stored_J"), "J", src)
        diss = e.get("dissipated_J") if isinstance(e.get("dissipated_J"), dict) else {}
        for name, v in diss.items():
            add("energy", f"dissipated: {name.replace('_', ' ')}", v, "J", src)
        vals = [number(v) for v in diss.values()]
        if diss and all(v is not None for v in vals):
            add("energy", "dissipated: all elements", float(sum(vals)), "J", src)
        work = e.get("work_in_J") if isinstance(e.get("work_in_J"), dict) else {}
        for name, v in work.items():
            add("energy", f"work in: {name.replace('_', ' ')}", v, "J", src)
        add("energy", "final stored", e.get("final_stored_J"), "J", src)
        add("energy", "final kinetic", e.get("final_kinetic_J"), "J", src)
        add("energy", "residual (initial - final - dissipated + work in)", e.get("residual_J"), "J", src)
        add("energy", "residual, relative to initial + work in", e.get("residual_rel"), "", src)
    el = loop_energy(tel)
    if el is not None:
        add("energy", "injected by the loop (E_loop, end - start)", el, "J", "telemetry")

    mom = s.get("momentum") if isinstance(s.get("momentum"), dict) else {}
    for key, label in (("P_drift_rel", "linear momentum drift, relative"), ("L_drift_rel", "angular momentum drift, relative")):
        if key in mom:
            add("momentum", label, mom[key])
    return q


_SECTION_TITLES = {"run": "Run", "docking": "Docking", "energy": "Energy budget", "momentum": "Momentum"}


def _quantity_tables(qs: list[Quantity]) -> str:
    out = []
    for sec, title in _SECTION_TITLES.items():
        rows = [x for x in qs if x.section == sec]
        if not rows:
            continue
        out.append(f"<h3>{title}</h3>\n<table>\n<tr><th>quantity</th><th>value</th><th>unit</th><th>from</th></tr>")
        for x in rows:
            out.append(
                f"<tr><td>{html.escape(x.label)}</td><td class=\"num\">{html.escape(fmt_value(x.value))}</td>"
                f"<td>{html.escape(x.unit)}</td><td class=\"src\">{html.escape(x.source)}</td></tr>"
            )
        out.append("</table>")
    return "\n".join(out)


def embedded_png(path: Path, alt: str) -> str:
    """An ``<img>`` tag with the PNG file at ``path`` inlined as a base64 data URI."""
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def figure_block(fr: FigureResult, rel_dir: str) -> str:
    """A ``<figure>`` of a drawn figure: its PNG embedded, a caption with the columns drawn and
    a link to its PDF under ``rel_dir`` (relative to the page)."""
    cols = sorted({c for panel in fr.data.values() for c in panel})
    cap = (
        f"<b>{html.escape(fr.title)}</b>. Columns drawn: {html.escape(', '.join(cols))}. "
        f'<a href="{html.escape(rel_dir)}/{html.escape(fr.paths["pdf"].name)}">PDF</a>'
    )
    return f"<figure>{embedded_png(fr.paths['png'], fr.title)}<figcaption>{cap}</figcaption></figure>"


def page(title: str, body: str) -> str:
    """A complete self-contained HTML document: ``title``, the inline style sheet, ``body`` (HTML)."""
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>{html.escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n"
    )


def render_report(rf: RunFolder, figures: list[FigureResult]) -> str:
    """report.html of a results folder: the summary table, the drawn figures, what was left
    out, the resolved scenario.yaml, summary.json and the telemetry column names."""
    s = rf.summary
    name = s.get("name") or rf.path.name
    parts = [f"<h1>sdhs run report: {html.escape(str(name))}</h1>"]
    desc = []
    if s.get("loop"):
        desc.append(f"{html.escape(str(s['loop']))} loop")
    if isinstance(s.get("end"), dict) and s["end"].get("reason"):
        desc.append(html.escape(str(s["end"]["reason"])))
    if s.get("verdict"):
        cls = "ok" if s["verdict"] == "ok" else "bad"
        desc.append(f'<span class="{cls}">{html.escape(str(s["verdict"]))}</span>')
    n_rows = int(rf.tel["t"].size)
    desc.append(f"{n_rows} telemetry rows, {len(rf.tel)} columns")
    parts.append(f'<p class="muted">{"; ".join(desc)}. Folder: {html.escape(str(rf.path))}</p>')

    parts.append("<h2>Summary</h2>")
    parts.append(
        '<p class="muted">"from": summary.json (summary) or computed here from every telemetry row (telemetry). '
        "Peaks are over all rows, not over the plotted points.</p>"
    )
    parts.append(_quantity_tables(report_quantities(rf.tel, s)))

    parts.append("<h2>Figures</h2>")
    drawn = [f for f in figures if f.drawn]
    for fr in drawn:
        parts.append(figure_block(fr, FIGURES_DIR))
    notes = list(rf.notes) + [n for f in figures for n in f.notes]
    if notes:
        parts.append("<h3>Left out</h3>\n<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>")

    parts.append("<h2>Scenario (resolved scenario.yaml)</h2>")
    if rf.scenario_text:
        parts.append(f"<pre>{html.escape(rf.scenario_text)}</pre>")
    else:
        parts.append('<p class="muted">no scenario.yaml in the folder</p>')
    if s:
        parts.append("<details><summary>summary.json</summary>"
                     f"<pre>{html.escape(json.dumps(s, indent=2, default=str))}</pre></details>")
    parts.append("<details><summary>telemetry columns</summary>"
                 f"<pre>{html.escape(', '.join(rf.tel))}</pre></details>")
    return page(f"sdhs report: {name}", "\n".join(parts))


def _scenario_mapping(text: str) -> dict:
    if not text:
        return {}
    try:
        import yaml

        d = yaml.safe_load(text)
    except Exception:  # a damaged scenario.yaml only costs the platform limits
        return {}
    return d if isinstance(d, dict) else {}


def write_report(run_dir: Path, max_points: int = MAX_POINTS) -> dict[str, Path]:
    """Figures (RUN_DIR/figures/<name>.png and .pdf) and RUN_DIR/report.html of a results folder.

    Reads telemetry.parquet (required) and summary.json, scenario.yaml (optional). Returns
    {"report": report.html, "<figure>.png": ..., "<figure>.pdf": ...} for the figures drawn.
    Raises :class:`sdhs.telemetry.results.RunFolderError` if the folder or its telemetry is
    missing.
    """
    run_dir = Path(run_dir)
    rf = read_run_folder(run_dir)
    figures = make_figures(rf.tel, rf.summary, run_dir / FIGURES_DIR, _scenario_mapping(rf.scenario_text), max_points)
    out: dict[str, Path] = {}
    for fr in figures:
        for ext, p in fr.paths.items():
            out[f"{fr.name}.{ext}"] = p
    rp = run_dir / REPORT_FILE
    rp.write_text(render_report(rf, figures), encoding="utf-8")
    out["report"] = rp
    return out
