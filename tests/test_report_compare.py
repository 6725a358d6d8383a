"""`sdhs compare`: errors against a direct NumPy computation, time shift, alignment, energy, restitution, CLI."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sdhs.cli import main
from sdhs.report.compare import compare_runs, correlate_sums, time_shift
from sdhs.report.figures import FIG7_PANELS

DT = 1e-3


def read_tel(d: Path) -> dict:
    t = pq.read_table(d / "telemetry.parquet")
    return {n: np.array(t.column(n).to_numpy()) for n in t.column_names}


def fabricate(src: Path, dst: Path, t_shift: float = 0.0, every: int = 1, summary_edit=None) -> Path:
    """A copy of src with t shifted by t_shift, keeping every n-th row, summary edited in place."""
    dst.mkdir(parents=True)
    for f in ("scenario.yaml", "summary.json"):
        shutil.copy(src / f, dst / f)
    tel = read_tel(src)
    tel = {k: v[::every] for k, v in tel.items()}
    tel["t"] = tel["t"] + t_shift
    pq.write_table(pa.table(tel), dst / "telemetry.parquet")
    if summary_edit is not None:
        s = json.loads((dst / "summary.json").read_text())
        summary_edit(s)
        (dst / "summary.json").write_text(json.dumps(s))
    return dst


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Results folders of ideal runs (written by the run spine, without the report: not needed here)."""
    from sdhs.config.loader import load_scenario, scenario_yaml
    from sdhs.loops.ideal import run_ideal
    from sdhs.loops.summary import summarize
    from sdhs.model import build_model
    from sdhs.telemetry.results import write_results

    base = tmp_path_factory.mktemp("cmp")
    out = {}
    for name, preset, sets in (
        ("ff150", "free-flight-example", ["run.duration=2"]),
        ("ff100", "free-flight-example", ["run.duration=2", "mechanism.damping=100"]),
        ("paper", "paper", ["run.duration=3"]),
    ):
        out[name] = base / name
        spec = load_scenario(preset, sets)
        r = run_ideal(build_model(spec))
        assert r.end_code == 0
        write_results(out[name], scenario_yaml(spec), r.columns, r.data, summarize(r), {"scenario": spec.name})
    return out


def cmp(a, b, out, **kw):
    """compare_runs without the overlay figure (quick); the figure has its own tests."""
    return compare_runs(a, b, out_dir=out, draw=False, **kw)


def test_run_against_itself_has_zero_errors(runs, tmp_path):
    for name in ("ff150", "paper"):
        c = cmp(runs[name], runs[name], tmp_path / name)
        for key, p in c.doc["panels"].items():
            assert p["rms_error"] == 0.0 and p["peak_error"] == 0.0, (name, key)
            assert p["peak_a"] == p["peak_b"]
            assert abs(p["time_shift"]["shift_s"]) < 1e-9 and p["time_shift"]["correlation"] == pytest.approx(1.0, abs=1e-12)
        for term in c.doc["energy"]["terms_J"].values():
            assert term["b_minus_a"] == 0.0
        assert c.doc["restitution"]["b_minus_a"] in (0.0, None)
    assert c.doc["alignment"]["method"] == "first_contact" and c.doc["alignment"]["source"] == "summary"


def test_two_runs_errors_match_a_direct_numpy_computation(runs, tmp_path):
    a, b = read_tel(runs["ff100"]), read_tel(runs["ff150"])
    c = compare_runs(runs["ff100"], runs["ff150"], out_dir=tmp_path / "c")
    assert c.doc["alignment"]["method"] == "start"
    np.testing.assert_array_equal(a["t"], b["t"])
    for key, col, _, _ in FIG7_PANELS:
        p = c.doc["panels"][key]
        e = b[col] - a[col]  # same time base: no resampling
        assert p["rms_error"] > 0.0 and p["peak_error"] > 0.0
        assert p["rms_error"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-12)
        assert p["peak_error"] == pytest.approx(np.max(np.abs(e)), rel=1e-12)
        assert p["peak_a"]["value"] == a[col][np.argmax(np.abs(a[col]))]
        assert p["peak_b"]["value"] == b[col][np.argmax(np.abs(b[col]))]
        assert p["overlap_s"] == [0.0, pytest.approx(2.0)] and p["n_samples"] == a["t"].size
    s100 = json.loads((runs["ff100"] / "summary.json").read_text())
    s150 = json.loads((runs["ff150"] / "summary.json").read_text())
    d = c.doc["energy"]["terms_J"]["dissipated_J.link_damper"]
    assert d["a"] == s100["energy"]["dissipated_J"]["link_damper"] and d["b"] == s150["energy"]["dissipated_J"]["link_damper"]
    assert d["b_minus_a"] == pytest.approx(d["b"] - d["a"], rel=1e-15) and d["b_minus_a"] > 0
    assert c.doc["restitution"]["a"] is None and "no contact phase" in c.doc["restitution"]["reason"]
    on_disk = json.loads((tmp_path / "c" / "compare.json").read_text())
    assert on_disk["panels"]["a"]["rms_error"] == c.doc["panels"]["a"]["rms_error"]
    assert (tmp_path / "c" / "fig7_compare.png").is_file() and (tmp_path / "c" / "fig7_compare.pdf").is_file()
    html = (tmp_path / "c" / "compare.html").read_text()
    assert "data:image/png;base64," in html and "http" not in html
    # the overlay plots each run's column against its aligned time
    fr = c.figure
    for key, col, _, _ in FIG7_PANELS:
        np.testing.assert_array_equal(fr.data[key]["simulation"], a[col][fr.rows[key]["simulation"]])
        np.testing.assert_array_equal(fr.data[key]["test"], b[col][fr.rows[key]["test"]])


def test_resampling_on_a_coarser_later_time_base(runs, tmp_path):
    """B every 3rd row and 0.2 s later, aligned on t = 0: B interpolated onto A's samples in the overlap."""
    bdir = fabricate(runs["ff150"], tmp_path / "b", t_shift=0.2, every=3)
    a, b = read_tel(runs["ff100"]), read_tel(bdir)
    c = cmp(runs["ff100"], bdir, tmp_path / "c", max_lag_s=0.5)
    ta, tb = a["t"], b["t"]
    m = (ta >= tb[0]) & (ta <= ta[-1])
    for key, col, _, _ in FIG7_PANELS:
        # plain linear interpolation, written out
        x = ta[m]
        j = np.clip(np.searchsorted(tb, x, side="right") - 1, 0, tb.size - 2)
        w = (x - tb[j]) / (tb[j + 1] - tb[j])
        yb = (1 - w) * b[col][j] + w * b[col][j + 1]
        e = yb - a[col][m]
        p = c.doc["panels"][key]
        assert p["overlap_s"] == [pytest.approx(tb[0]), pytest.approx(ta[-1])]
        assert p["rms_error"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-9)
        assert p["peak_error"] == pytest.approx(np.max(np.abs(e)), rel=1e-9)
    # the shift of a 150 N s/m run delayed by 0.2 s against a 100 N s/m one: about 0.2 s
    assert c.doc["time_shift_s"] == pytest.approx(0.2, abs=0.05)


@pytest.mark.parametrize("shift", [0.05, -0.03, 0.0375])
def test_shifted_copy_gives_back_its_shift(runs, tmp_path, shift):
    bdir = fabricate(runs["ff150"], tmp_path / "b", t_shift=shift)
    c = cmp(runs["ff150"], bdir, tmp_path / "c")
    assert c.doc["alignment"]["method"] == "start"
    for key, p in c.doc["panels"].items():
        sh = p["time_shift"]
        assert sh["resolution_s"] == pytest.approx(DT)
        assert abs(sh["shift_s"] - shift) <= DT, key
        assert p["rms_error"] > 0.0
    assert abs(c.doc["time_shift_s"] - shift) <= DT


def test_alignment_on_first_contact(runs, tmp_path):
    """t shifted by 0.2 s: with the summary's contact time shifted too the runs line up; with
    it left alone the shift shows."""
    def move(s):
        s["mechanism"]["phase_times"]["contact"] += 0.2
        s["mechanism"]["first_contact_s"] += 0.2

    both = fabricate(runs["paper"], tmp_path / "both", t_shift=0.2, summary_edit=move)
    c = cmp(runs["paper"], both, tmp_path / "c1")
    al = c.doc["alignment"]
    assert al["method"] == "first_contact" and al["t0_b_s"] - al["t0_a_s"] == pytest.approx(0.2)
    peak = abs(c.doc["panels"]["a"]["peak_a"]["value"])
    assert c.doc["panels"]["a"]["rms_error"] < 1e-6 * peak
    assert abs(c.doc["time_shift_s"]) <= DT
    only_t = fabricate(runs["paper"], tmp_path / "only_t", t_shift=0.2)
    c = cmp(runs["paper"], only_t, tmp_path / "c2")
    assert abs(c.doc["time_shift_s"] - 0.2) <= DT
    # without the summary's times the phase column is used
    def drop(s):
        del s["mechanism"]

    no_mech = fabricate(runs["paper"], tmp_path / "no_mech", t_shift=0.2, summary_edit=drop)
    c = cmp(runs["paper"], no_mech, tmp_path / "c3")
    assert c.doc["alignment"]["method"] == "first_contact" and "telemetry" in c.doc["alignment"]["source"]
    assert abs(c.doc["time_shift_s"]) <= DT
    c = cmp(runs["paper"], only_t, tmp_path / "c4", align_mode="start")
    assert c.doc["alignment"]["method"] == "start" and abs(c.doc["time_shift_s"] - 0.2) <= DT


def test_restitution_from_summary_or_the_rebound(runs, tmp_path, capsys):
    def e(v):
        return lambda s: s.update(restitution=v)

    a = fabricate(runs["paper"], tmp_path / "a", summary_edit=e(0.4))
    b = fabricate(runs["paper"], tmp_path / "b", summary_edit=e(0.55))
    r = cmp(a, b, tmp_path / "c").doc["restitution"]
    assert r["method"].startswith("summary") and r["b_minus_a"] == pytest.approx(0.15)
    r = cmp(runs["paper"], runs["paper"], tmp_path / "d").doc["restitution"]
    assert r["method"].startswith("rebound")
    # reference: the first tip/rod contact from the tip and rod normal forces (not the phase column)
    tel = read_tel(runs["paper"])
    f = tel["F_tip_normal"] + tel["F_rod_normal"]
    i0 = int(np.flatnonzero(f > 0)[0])
    i1 = i0 + int(np.flatnonzero(f[i0:] == 0)[0])
    ref = -tel["v_AB_G_x"][i1] / tel["v_AB_G_x"][i0 - 1]
    assert r["a"] == pytest.approx(ref, rel=1e-12) and r["details"]["a"]["t_end"] == tel["t"][i1]
    assert r["details"]["a"]["v_before"] == pytest.approx(0.1, rel=1e-9)  # the approach speed of the preset
    # the paper's probe is caught: still closing when the first contact ends, so e < 0, and the
    # printed comparison says what a negative value means
    assert r["a"] < 0.0 and "< 0 still closing" in r["meaning"]
    capsys.readouterr()
    assert main(["compare", str(runs["paper"]), str(runs["paper"]), "--out", str(tmp_path / "e")]) == 0
    printed = capsys.readouterr().out
    assert "restitution (rebound" in printed and "< 0 still closing" in " ".join(printed.split())


def test_loop_energy_is_compared(runs, tmp_path):
    def hil(d: Path):
        tel = read_tel(d)
        tel["E_loop"] = 0.25 * tel["t"]
        pq.write_table(pa.table(tel), d / "telemetry.parquet")
        return d

    b = hil(fabricate(runs["paper"], tmp_path / "b"))
    lj = cmp(runs["paper"], b, tmp_path / "c").doc["energy"]["loop_injected_J"]
    assert lj["a"] is None and lj["b"] == pytest.approx(0.25 * 3.0) and lj["b_minus_a"] is None


def test_correlation_sums_against_a_direct_loop():
    rng = np.random.default_rng(1)
    u, w = rng.normal(size=37), rng.normal(size=37)
    nfft = 128
    c = correlate_sums(u, w, nfft)
    for L in range(-36, 37):
        ref = sum(u[k] * w[k + L] for k in range(37) if 0 <= k + L < 37)
        assert c[L % nfft] == pytest.approx(ref, abs=1e-12)


def test_time_shift_of_pulses_on_different_sample_rates():
    ta = np.arange(0.0, 4.0 + 1e-12, 1e-3)
    tb = np.arange(0.1, 4.1, 2e-3)

    def pulse(t, t0):
        return np.exp(-(((t - t0) / 0.08) ** 2)) - 0.4 * np.exp(-(((t - t0 - 0.3) / 0.05) ** 2))

    for s in (0.0123, -0.2071, 0.0):
        r = time_shift(ta, pulse(ta, 1.5), tb, pulse(tb, 1.5 + s))
        assert abs(r["shift_s"] - s) <= 1e-3 and r["resolution_s"] == pytest.approx(1e-3)
    r = time_shift(ta, np.ones_like(ta), tb, pulse(tb, 1.5))
    assert r["shift_s"] is None and "constant" in r["reason"]


def test_cli_compare(runs, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["compare", str(runs["ff100"]), str(runs["ff150"]), "--out", str(out), "--json", "--labels", "ideal,hil"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == json.loads((out / "compare.json").read_text())
    assert doc["a"]["label"] == "ideal" and doc["panels"]["b"]["rms_error"] > 0
    assert main(["compare", str(runs["ff100"]), str(runs["ff150"])]) == 0
    assert "(a) F_B_G_x" in capsys.readouterr().out
    assert (runs["ff150"] / "compare" / "compare.html").is_file()

    missing = tmp_path / "no_such_run"
    assert main(["compare", str(missing), str(runs["ff150"])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(missing) in err and err.startswith("error: RUN_DIR_A")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["compare", str(runs["ff150"]), str(empty)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"no telemetry.parquet in {empty}" in err
    assert main(["compare", str(runs["ff150"]), str(runs["ff150"]), "--labels", "one"]) == 2
    assert "--labels" in capsys.readouterr().err
    assert main(["compare", str(runs["ff150"]), str(runs["ff100"]), "--align", "contact"]) == 2
    assert "--align: no first-contact time" in capsys.readouterr().err
