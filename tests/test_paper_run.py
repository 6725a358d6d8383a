"""`sdhs run paper`: the full-digital docking of the seed's experiment (Fig. 7)."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from sdhs import build_model, load_scenario, run_ideal
from sdhs.cli import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["run", "paper", "--out", str(out), "-q"]) == 0
    return out


def test_paper_run_captures_and_matches_fig7_ranges(paper_dir):
    s = json.loads((paper_dir / "summary.json").read_text())
    m = s["mechanism"]
    assert m["captured"] and m["final_phase"] == "aligned" and s["verdict"] == "ok"
    t_cap = m["capture_time_s"]
    tel = pq.read_table(paper_dir / "telemetry.parquet").to_pydict()
    t = np.array(tel["t"])
    after = (t >= t_cap) & (t <= t_cap + 8.0)
    fx = np.array(tel["F_B_G_x"])[after]
    # Fig. 7 (a): cushioning force along x_G about -600 N .. +400 N
    assert -700 < fx.min() < -500 and 300 < fx.max() < 500
    # (b): the probe base swings by about 0.2 m along x_G (-0.45 .. -0.25 m)
    xb = np.array(tel["probe_base_x"])[after]
    assert 0.15 < np.ptp(xb) < 0.25
    # (c), (d): angle about y_G within about 0.02 rad, displacement along y_G within about 0.01 m
    assert np.abs(np.array(tel["phi_beta"])[after]).max() < 0.02
    yb = np.array(tel["probe_base_y"])[after]
    assert np.abs(yb).max() < 0.01
    # converged within about 8 s of the capture
    assert m["phase_times"]["aligned"] - t_cap < 8.0
    for name in ("phase_times", "peak_force_N", "peak_torque_Nm", "max_buffer_stroke_m", "settling_time_s"):
        assert name in m
    assert (paper_dir / "figures" / "fig7.png").exists() and (paper_dir / "figures" / "fig7.pdf").exists()
    assert (paper_dir / "report.html").exists()


def test_paper_energy_budget_closes_and_momentum_is_conserved():
    """Integration accuracy, the events located: 2.5e-7 of the 5.9 J at 1 ms, 3e-9 at 0.25 ms."""
    r = run_ideal(build_model(load_scenario("paper", ["run.step=0.00025", "run.record_every=4"])))
    e = r.col("E_total")
    assert abs(e[-1] - e[0]) / e[0] <= 1e-6
    P = np.column_stack([r.col(f"P_N_{a}") for a in "xyz"])
    L = np.column_stack([r.col(f"L_N_{a}") for a in "xyz"])
    p_scale = 13000 * np.abs(r.col("v_NA_N_x")[0]) + 1300 * np.abs(r.col("v_NB_N_x")[0])
    assert np.abs(P - P[0]).max() / p_scale <= 1e-10
    assert np.abs(L - L[0]).max() / max(np.linalg.norm(L[0]), p_scale * 1.0) <= 1e-10


def test_offset_beyond_the_mouth_fails_to_capture(tmp_path, capsys):
    code = main(["run", "paper", "--out", str(tmp_path / "o"), "-q", "--set", "initial.relative.lateral_offset=[0.3,0.0]"])
    assert code == 1
    err = capsys.readouterr().err
    assert "escaped" in err or "no capture" in err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert not s["mechanism"]["captured"] and s["verdict"] == "failed"


def test_too_fast_approach_bottoms_out_the_buffer(tmp_path, capsys):
    code = main(["run", "paper", "--out", str(tmp_path / "o"), "-q", "--set", "initial.relative.approach_velocity=[0.4,0,0]"])
    assert code == 1
    assert "out of stroke" in capsys.readouterr().err
