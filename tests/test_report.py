"""Report layer: figures drawn from the columns they claim, report.html with the summary numbers.

Runs: the paper preset (probe/cone, 3 s: contact, capture, cushioning) and the free-flight
example (link, no phases), both through `sdhs run`; a hil-like folder is made from the paper run
by adding the columns a hil loop records (legs, measured wrench, E_loop).
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sdhs.cli import main
from sdhs.report import figures
from sdhs.report.decimation import minmax_rows
from sdhs.report.html import fmt_value, render_report, report_quantities, write_report
from sdhs.report.phases import first_entry_times, phase_segments
from sdhs.telemetry.results import RunFolderError, read_run_folder, read_telemetry_columns

LIMITS = (0.62, 0.98)


def read_tel(d: Path) -> dict:
    t = pq.read_table(d / "telemetry.parquet")
    return {n: np.array(t.column(n).to_numpy()) for n in t.column_names}


def write_tel(d: Path, tel: dict) -> None:
    pq.write_table(pa.table({k: np.asarray(v, float) for k, v in tel.items()}), d / "telemetry.parquet")


def make_hil_folder(src: Path, dst: Path) -> Path:
    """A copy of src with the columns of a hil run: legs, measured wrench, E_loop; loop "hil"."""
    shutil.copytree(src, dst)
    shutil.rmtree(dst / "figures", ignore_errors=True)
    tel = read_tel(src)
    t = tel["t"]
    rng = np.random.default_rng(7)
    for i in range(6):
        cmd = 0.8 + 0.05 * np.sin(2 * math.pi * 0.5 * t + i)
        tel[f"leg_cmd_{i}"] = cmd
        tel[f"leg_act_{i}"] = np.concatenate(([cmd[0]] * 3, cmd[:-3]))  # 3 ms behind
    for k in ("F", "M"):
        for a in "xyz":
            tel[f"{k}_S_S_meas_{a}"] = tel[f"{k}_S_S_{a}"] + rng.normal(0.0, 0.5, t.size)
    tel["E_loop"] = 0.01 * t**2
    write_tel(dst, tel)
    s = json.loads((src / "summary.json").read_text())
    s["loop"] = "hil"
    s["platform"] = {"stroke_min": LIMITS[0], "stroke_max": LIMITS[1]}
    (dst / "summary.json").write_text(json.dumps(s))
    return dst


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    paper, ff = base / "paper", base / "ff"
    assert main(["run", "paper", "--out", str(paper), "--set", "run.duration=3", "-q"]) == 0
    assert main(["run", "free-flight-example", "--out", str(ff), "--set", "run.duration=1", "-q"]) == 0
    for d in (paper, ff):
        if not (d / "report.html").is_file():  # the run pipeline normally writes it
            write_report(d)
    hil = make_hil_folder(paper, base / "hil")
    return {"paper": paper, "ff": ff, "hil": hil}


def check_figure_against_columns(fr: figures.FigureResult, tel: dict) -> int:
    """Every plotted curve is its column at the recorded rows, against the t column. Returns the count."""
    n = 0
    for panel, curves in fr.data.items():
        for curve, y in curves.items():
            rows = fr.rows[panel][curve]
            ref = tel[curve] if curve in tel else (figures.energy_residual(tel, {}) if curve == figures.RESIDUAL else None)
            assert ref is not None, f"{fr.name}/{panel}: {curve} is neither a column nor a known derived series"
            np.testing.assert_array_equal(y, ref[rows])
            np.testing.assert_array_equal(fr.time[panel][curve], tel["t"][rows])
            assert np.all(np.diff(rows) > 0) and rows[0] == 0 and rows[-1] == tel["t"].size - 1
            n += 1
    return n


def test_one_energy_convention_in_summary_figure_and_printout(runs, tmp_path, capsys):
    """residual = initial - final - dissipated + work in: summary.json, the energy figure's last
    point and the run's printed line give the same number, with the same sign; the drives (the
    latch closing, the retraction) are work in (>= 0 here), not negative dissipation."""
    d = runs["paper"]
    s = json.loads((d / "summary.json").read_text())
    e = s["energy"]
    assert set(e["work_in_J"]) == {"latch_closing", "retraction_drive"}
    assert not set(e["work_in_J"]) & set(e["dissipated_J"])
    assert all(v >= 0.0 for v in e["dissipated_J"].values())
    assert e["work_in_J"]["latch_closing"] > 0.0 and e["work_in_J"]["retraction_drive"] > 0.0  # 3 s: retracting
    want = (e["initial_kinetic_J"] + e["initial_stored_J"] - e["final_kinetic_J"] - e["final_stored_J"]
            - sum(e["dissipated_J"].values()) + sum(e["work_in_J"].values()))
    assert e["residual_J"] == pytest.approx(want, rel=1e-9, abs=1e-12)
    tel = read_tel(d)
    # the telemetry's own balance, row by row: E_total = E_kin + E_stored + E_diss - W_in
    w_in = tel["W_in_latch_closing"] + tel["W_in_retraction_drive"]
    np.testing.assert_allclose(tel["E_total"], tel["E_kin"] + tel["E_stored"] + tel["E_diss"] - w_in, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tel["E_diss"], sum(tel[f"E_diss_{n}"] for n in e["dissipated_J"]), rtol=0, atol=1e-12)
    fr = figures.energy(tel, s, tmp_path)
    res = fr.data["residual"][figures.RESIDUAL]
    assert res[-1] == pytest.approx(e["residual_J"], rel=1e-6, abs=1e-12)
    assert {"W_in_latch_closing", "W_in_retraction_drive"} <= set(fr.data["energy"])
    # the printed line: same number, same sign
    out = tmp_path / "again"
    assert main(["run", "paper", "--out", str(out), "--set", "run.duration=3"]) == 0
    line = capsys.readouterr().out
    printed = float(re.search(r"energy residual (\S+) J", line).group(1))
    assert printed == pytest.approx(e["residual_J"], rel=1e-3)
    assert re.search(r"\((\S+) relative\)", line).group(1) == f"{e['residual_rel']:.1e}"


def test_figures_plot_the_columns_they_claim(runs, tmp_path):
    rf = read_run_folder(runs["paper"])
    figs = {f.name: f for f in figures.make_figures(rf.tel, rf.summary, tmp_path)}
    # the paper's panels, each exactly one curve: its column
    assert {p: set(c) for p, c in figs["fig7"].data.items()} == {
        "a": {"F_B_G_x"}, "b": {"p_AB_G_x"}, "c": {"phi_beta"}, "d": {"p_AB_G_y"}
    }
    assert {p: set(c) for p, c in figs["wrench"].data.items()} == {
        f"{k}_{a}": {f"{k}_S_S_{a}"} for k in "FM" for a in "xyz"
    }
    assert set(figs["buffer"].data) == {"buffer_stroke", "latch_closure", "lateral_deflection", "axis_angle"}
    energy_curves = set(figs["energy"].data["energy"])
    assert {"E_kin", "E_stored", "E_diss", "E_total", "E_diss_buffer_dampers", "E_diss_tip_normal"} <= energy_curves
    assert "E_diss_rod_normal" not in energy_curves and any("rod_normal" in n for n in figs["energy"].notes)
    assert set(figs["energy"].data["residual"]) == {figures.RESIDUAL}
    assert sum(check_figure_against_columns(f, rf.tel) for f in figs.values()) >= 4 + 6 + 4 + 10
    assert not figs["platform"].drawn and "not a hil run" in figs["platform"].notes[0]
    for f in figs.values():
        if f.drawn:
            assert f.paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert f.paths["pdf"].read_bytes()[:5] == b"%PDF-"


def test_hil_figures_overlay_measured_wrench_legs_and_loop_energy(runs, tmp_path):
    rf = read_run_folder(runs["hil"])
    figs = {fn.__name__: fn(rf.tel, rf.summary, tmp_path) for fn in (figures.wrench, figures.energy)}
    figs["platform"] = figures.platform(rf.tel, rf.summary, tmp_path)
    w = figs["wrench"]
    assert set(w.data["F_y"]) == {"F_S_S_y", "F_S_S_meas_y"} and set(w.data["M_z"]) == {"M_S_S_z", "M_S_S_meas_z"}
    p = figs["platform"]
    assert p.drawn and set(p.data) == {f"leg_{i}" for i in range(6)}
    assert set(p.data["leg_3"]) == {"leg_cmd_3", "leg_act_3"}
    assert p.meta["leg_limits"] == LIMITS
    assert set(figs["energy"].data["residual"]) == {figures.RESIDUAL, "E_loop"}
    for f in figs.values():
        check_figure_against_columns(f, rf.tel)


def test_scenario_platform_limits_are_found():
    scen = {"platform": {"limits": {"length_min": 0.7, "length_max": 1.1, "speed_max": 0.3}}}
    assert figures.stroke_limits({}, scen) == (0.7, 1.1)
    assert figures.stroke_limits({"platform": {"stroke_min": 0.5, "stroke_max": 0.9}}, scen) == (0.5, 0.9)
    assert figures.stroke_limits({"platform": {"stroke_min": 0.9, "stroke_max": 0.5}}) is None  # inverted: ignored


def test_minmax_decimation_keeps_each_bucket_extremes():
    rng = np.random.default_rng(3)
    y = np.cumsum(rng.normal(size=30001))
    y[12345] = 1e3  # a one-sample spike
    rows = minmax_rows(y, 5000)
    assert rows.size <= 5000 and np.all(np.diff(rows) > 0) and rows[0] == 0 and rows[-1] == y.size - 1
    assert 12345 in rows and int(np.argmin(y)) in rows
    # plain reference: the bucket layout of the docstring, each bucket's min and max kept
    nb = (5000 - 2) // 2
    bs = math.ceil(y.size / nb)
    kept = set(rows.tolist())
    for s in range(0, y.size, bs):
        seg = y[s : s + bs]
        assert s + int(np.argmin(seg)) in kept and s + int(np.argmax(seg)) in kept
    np.testing.assert_array_equal(minmax_rows(y[:4000], 5000), np.arange(4000))


def test_phase_column_segments_match_the_mechanism_times(runs):
    rf = read_run_folder(runs["paper"])
    segs = phase_segments(rf.tel, rf.summary)
    names = [s.name for s in segs]
    assert names[:4] == ["free", "contact", "captured", "cushioning_aligning"]
    dt = rf.summary["step_s"]
    entered = first_entry_times(segs)
    for name in ("contact", "captured", "cushioning_aligning"):
        assert entered[name] == pytest.approx(rf.summary["mechanism"]["phase_times"][name], abs=1.01 * dt)
    for a, b in zip(segs, segs[1:]):
        assert a.row_end == b.row_start and a.t_end == b.t_start


def test_missing_columns_are_skipped_not_fatal(tmp_path):
    t = np.linspace(0.0, 1.0, 101)
    tel = {"t": t, "F_B_G_x": np.sin(t), "E_kin": 1.0 + 0 * t}
    figs = {f.name: f for f in figures.make_figures(tel, {}, tmp_path)}
    assert figs["fig7"].drawn and set(figs["fig7"].data) == {"a"}
    notes = " ".join(figs["fig7"].notes)
    for col in ("p_AB_G_x", "phi_beta", "p_AB_G_y"):
        assert col in notes
    assert "no phase column" in notes
    assert not figs["buffer"].drawn and not figs["platform"].drawn and not figs["wrench"].drawn
    assert figs["energy"].drawn and "no E_total" in " ".join(figs["energy"].notes)
    assert not (tmp_path / "buffer.png").exists() and (tmp_path / "fig7.pdf").exists()
    # a folder with only that telemetry (no summary, no scenario) still gets a report
    write_tel(tmp_path, tel)
    paths = write_report(tmp_path)
    page = paths["report"].read_text()
    assert "no summary.json" in page and "p_AB_G_x not in the telemetry" in page


def test_report_html_holds_the_summary_numbers(runs):
    d = runs["paper"]
    for n in ("fig7", "wrench", "buffer", "energy"):
        assert (d / "figures" / f"{n}.png").is_file() and (d / "figures" / f"{n}.pdf").is_file()
    assert not (d / "figures" / "platform.png").exists()
    page = (d / "report.html").read_text()
    s = json.loads((d / "summary.json").read_text())
    e, m = s["energy"], s["mechanism"]
    numbers = [e["initial_kinetic_J"], e["final_kinetic_J"], e["final_stored_J"], e["residual_J"], e["residual_rel"],
               *e["dissipated_J"].values(), m["capture_time_s"], m["peak_force_N"], m["peak_torque_Nm"],
               m["max_buffer_stroke_m"], m["settling_time_s"], s["momentum"]["P_drift_rel"], s["momentum"]["L_drift_rel"],
               *[v for v in m["phase_times"].values() if v is not None]]
    for v in numbers:
        assert f">{fmt_value(v)}<" in page, v
    tel = read_tel(d)
    assert f">{fmt_value(float(tel['F_B_G_x'].min()))}<" in page  # from every row
    total = sum(e["dissipated_J"].values())
    assert f">{fmt_value(total)}<" in page
    # self-contained: every figure embedded, nothing fetched
    assert len(re.findall(r'src="data:image/png;base64,', page)) == 4
    assert not re.search(r"(src|href)=\"(https?:)?//", page) and "<script" not in page and "<link" not in page
    assert 'href="figures/fig7.pdf"' in page
    assert "type: probe_cone" in page  # the resolved scenario


def test_report_computes_what_the_summary_lacks_from_every_row(runs, tmp_path):
    d = tmp_path / "bare"
    shutil.copytree(runs["paper"], d)
    s = json.loads((d / "summary.json").read_text())
    phase_times = s["mechanism"]["phase_times"]
    del s["mechanism"], s["energy"]
    (d / "summary.json").write_text(json.dumps(s))
    tel = read_tel(d)
    k = 2222
    tel["F_S_S_x"][k] = 5.0e3  # one-row spike: must be the peak, in the table and in the drawn curve
    write_tel(d, tel)
    rf = read_run_folder(d)  # the mechanism's type, configuration, comes from the folder's scenario
    tel = rf.tel
    q = {x.label: x for x in report_quantities(tel, rf.summary)}
    peak = math.sqrt(5.0e3**2 + tel["F_S_S_y"][k] ** 2 + tel["F_S_S_z"][k] ** 2)
    assert q["peak contact force |F| (at the sensor S)"].value == pytest.approx(peak, rel=1e-15)
    assert q["peak contact force |F| (at the sensor S)"].source == "telemetry"
    assert q["time of the peak force"].value == tel["t"][k]
    assert q["captured"].value is True and q["capture time"].value == pytest.approx(phase_times["captured"], abs=1.01e-3)
    assert q["maximum buffer stroke (compression)"].value == tel["buffer_stroke"].max()
    assert q["dissipated: buffer dampers"].value == tel["E_diss_buffer_dampers"][-1] - tel["E_diss_buffer_dampers"][0]
    res = tel["E_kin"][0] + tel["E_stored"][0] - tel["E_kin"][-1] - tel["E_stored"][-1] - sum(
        tel[c][-1] - tel[c][0] for c in tel if c.startswith("E_diss_")) + sum(
        tel[c][-1] - tel[c][0] for c in tel if c.startswith("W_in_"))
    assert q["residual (initial - final - dissipated + work in)"].value == pytest.approx(res, abs=1e-12)
    page = render_report(read_run_folder(d), [])
    assert f">{fmt_value(peak)}<" in page and ">telemetry<" in page
    fr = figures.wrench(tel, s, tmp_path / "w")
    assert fr.data["F_x"]["F_S_S_x"].max() == 5.0e3


def test_free_flight_report_says_what_it_left_out(runs):
    figs = runs["ff"] / "figures"
    assert not (figs / "buffer.png").exists() and (figs / "fig7.png").is_file() and (figs / "energy.pdf").is_file()
    page = (runs["ff"] / "report.html").read_text()
    assert "none of buffer_stroke" in page and "no phase column" in page
    s = json.loads((runs["ff"] / "summary.json").read_text())
    assert f">{fmt_value(s['energy']['dissipated_J']['link_damper'])}<" in page


def test_missing_folder_or_telemetry_is_one_line_naming_the_path(tmp_path):
    with pytest.raises(RunFolderError, match=re.escape(str(tmp_path / "nope"))):
        write_report(tmp_path / "nope")
    with pytest.raises(RunFolderError, match="no telemetry.parquet in " + re.escape(str(tmp_path))):
        write_report(tmp_path)
