"""Campaigns (`sdhs campaign`, sdhs.campaign): specs, sampling, the Dask engine, results that
survive a kill, and the capture boundary (docs/campaign.md).

One LocalCluster of two worker processes serves the module; the external-cluster and kill tests
start their own `dask scheduler` / `dask worker` or `sdhs campaign` processes, all on 127.0.0.1.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import yaml

from sdhs.campaign import execute
from sdhs.campaign.analysis import capture_probability
from sdhs.campaign.runner import run_batch
from sdhs.campaign.sampling import bisection_steps, boundary, mc_inputs, run_seed
from sdhs.campaign.spec import CampaignError, base_mapping, check_keys, load_campaign, parse_campaign, preset_names
from sdhs.cli import main

BIN = Path(sys.executable).parent
OFFSET = "initial.relative.lateral_offset[0]"
#: columns that differ between two runs of the same case (timing) or name the output folder
VOLATILE = ("wall_s", "keep")

#: the paper's docking, short: offset 0 captures at 1.31 s, 0.1 is still in contact, 0.3 misses
SHORT = {"run.duration": 1.6, "run.require_capture": False}


def spec_file(tmp_path: Path, doc: dict, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def grid_doc(**extra) -> dict:
    doc = {"name": "g", "base": "paper", "set": dict(SHORT), "method": "grid",
           "keys": {OFFSET: {"values": [0.0, 0.1, 0.3]}},
           "criteria": {"shear": {"quantity": "shear_N", "max": 900.0}}}
    doc.update(extra)
    return doc


def rows_of(folder: Path) -> pd.DataFrame:
    return pd.read_parquet(folder / "runs.parquet").drop(columns=list(VOLATILE))


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=40)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def grid_run(client, tmp_path_factory):
    """The 3-point grid on the module's cluster, telemetry kept for the failures."""
    tmp = tmp_path_factory.mktemp("grid")
    out = tmp / "out"
    summary = execute(str(spec_file(tmp, grid_doc())), out, client=client, quiet=True, keep_telemetry="failures")
    return out, summary


# ---- rows -----------------------------------------------------------------------------------


def test_grid_rows_are_the_single_runs_of_sdhs_run(grid_run, tmp_path, capsys):
    out, summary = grid_run
    df = pd.read_parquet(out / "runs.parquet")
    assert list(df["run_id"]) == [0, 1, 2] and list(df[OFFSET]) == [0.0, 0.1, 0.3]
    assert summary["runs"] == 3 and summary["runs_errored"] == 0
    assert df["error"].isna().all()
    assert list(df["captured"]) == [True, False, False]
    for _, row in df.iterrows():
        run_dir = tmp_path / f"run{row.run_id}"
        args = ["run", "paper", "--out", str(run_dir), "--set", f"initial.relative.lateral_offset=[{float(row[OFFSET])!r}, 0.028]",
                "--set", f"run.seed={row.seed}"] + [a for k, v in SHORT.items() for a in ("--set", f"{k}={str(v).lower()}")]
        assert main(args) == 0
        s = json.loads((run_dir / "summary.json").read_text())
        tel = pq.read_table(run_dir / "telemetry.parquet").to_pandas()
        m = s["mechanism"]
        assert row.captured == m["captured"] and row.final_phase == m["final_phase"]
        assert row.first_contact_s == m["first_contact_s"]
        assert (row.capture_time_s == m["capture_time_s"]) or (m["capture_time_s"] is None and math.isnan(row.capture_time_s))
        assert row.max_buffer_stroke_m == m["max_buffer_stroke_m"]
        assert row.energy_residual_J == s["energy"]["residual_J"]
        F = np.sqrt(tel.F_S_S_x**2 + tel.F_S_S_y**2 + tel.F_S_S_z**2)
        M = np.sqrt(tel.M_S_S_x**2 + tel.M_S_S_y**2 + tel.M_S_S_z**2)
        assert row.peak_force_N == F.max() and row.peak_force_time_s == tel.t[F.idxmax()]
        assert row.peak_torque_Nm == M.max() and row.peak_torque_time_s == tel.t[M.idxmax()]
        # the interface loads: the sensor's wrench along (compression, tension, torsion) and across its x axis
        assert row.compression_N == max(0.0, (-tel.F_S_S_x).max()) and row.tension_N == max(0.0, tel.F_S_S_x.max())
        assert row.shear_N == np.hypot(tel.F_S_S_y, tel.F_S_S_z).max()
        assert row.bending_Nm == np.hypot(tel.M_S_S_y, tel.M_S_S_z).max()
        assert row.torsion_Nm == tel.M_S_S_x.abs().max()
        assert row.crit_shear == (row.shear_N <= 900.0) and row.passed == row.crit_shear
    # the head-on case shears the cone by more than the limit, the one that misses does not
    assert list(df["crit_shear"]) == [False, True, True]
    assert summary["criteria"]["shear"]["exceeded"] == 1


def test_kept_telemetry_of_the_failures_is_a_results_folder(grid_run):
    out, _ = grid_run
    df = pd.read_parquet(out / "runs.parquet")
    kept = sorted(p.name for p in (out / "telemetry").iterdir())
    # not captured (runs 1, 2) or a criterion exceeded (run 0): all three failed here
    assert kept == ["run-000000", "run-000001", "run-000002"]
    assert list(df["keep"]) == [str(out / "telemetry" / k) for k in kept]
    for k in kept:
        assert (out / "telemetry" / k / "summary.json").is_file() and (out / "telemetry" / k / "telemetry.parquet").is_file()


def test_results_folder_summary_and_report(grid_run, capsys):
    out, summary = grid_run
    saved = json.loads((out / "summary.json").read_text())
    assert saved == summary
    assert saved["capture"]["captured"] == 1 and saved["capture"]["runs"] == 3
    assert saved["worst"]["peak_force_N"]["run_id"] == 2
    resolved = yaml.safe_load((out / "campaign.yaml").read_text())
    assert resolved["base_scenario"]["run"]["duration"] == 1.6 and resolved["keys"][OFFSET] == {"values": [0.0, 0.1, 0.3]}
    assert (out / "report.html").is_file() and (out / "figures" / "envelope.png").is_file()
    (out / "report.html").unlink()
    assert main(["campaign", "report", str(out)]) == 0
    assert (out / "report.html").is_file() and "report:" in capsys.readouterr().out


def test_the_envelope_is_drawn_over_any_two_keys_and_by_default_the_ones_that_matter(grid_run, capsys):
    from sdhs.campaign.report import envelope_axes

    spec = parse_campaign(mc_doc(40))
    vel, roll = "initial.relative.approach_velocity[0]", "initial.relative.cardan[0]"
    rng = np.random.default_rng(0)
    df = pd.DataFrame({OFFSET: rng.uniform(size=40), vel: rng.uniform(size=40), roll: rng.uniform(size=40)})
    ranked = {"sensitivity": [{"input": OFFSET, "captured": 0.1}, {"input": vel, "captured": -0.2},
                              {"input": roll, "captured": 0.7}]}
    assert envelope_axes(spec, df, ranked) == [roll, vel]  # by |rho| with capture
    assert envelope_axes(spec, df) == [OFFSET, vel]  # no ranking: the first two that vary
    assert envelope_axes(spec, df, ranked, [OFFSET, roll]) == [OFFSET, roll]
    for bad in (["initial.relative.cardan[1]"], [OFFSET, OFFSET], [OFFSET, vel, roll]):
        with pytest.raises(CampaignError, match="--axes"):
            envelope_axes(spec, df, ranked, bad)
    out, _ = grid_run
    assert main(["campaign", "report", str(out), "--axes", OFFSET]) == 0
    capsys.readouterr()
    assert main(["campaign", "report", str(out), "--axes", "initial.relative.cardan[0]"]) == 2
    err = capsys.readouterr().err
    assert "--axes" in err and OFFSET in err and len(err.strip().splitlines()) == 1
    assert main(["campaign", "list", "--axes", OFFSET]) == 2


def test_capture_probability_is_the_exact_binomial_interval():
    # no capture in n runs: the upper end is 1 - (alpha/2)^(1/n) (Clopper-Pearson, closed form)
    c = capture_probability(np.zeros(20, bool))
    assert c["p"] == 0.0 and c["low"] == 0.0 and c["high"] == pytest.approx(1 - 0.025 ** (1 / 20), rel=1e-12)
    c = capture_probability(np.ones(20, bool))
    assert c["low"] == pytest.approx(0.025 ** (1 / 20), rel=1e-12) and c["high"] == 1.0


# ---- errors are rows, bad specs are exit 2 -------------------------------------------------


def test_a_run_that_cannot_be_made_is_a_row_and_the_campaign_goes_on(client, tmp_path, capsys):
    doc = grid_doc(keys={"mechanism.probe.tip_radius": {"values": [0.03, -0.01]}}, criteria={})
    addr = client.scheduler.address
    rc = main(["campaign", str(spec_file(tmp_path, doc)), "--out", str(tmp_path / "o"), "--scheduler", addr, "-q"])
    assert rc == 1  # some runs could not be made
    df = pd.read_parquet(tmp_path / "o" / "runs.parquet")
    assert df["error"].isna().tolist() == [True, False]
    assert "mechanism" in df["error"][1] and "tip_radius" in df["error"][1]
    assert bool(df["captured"][0]) and df["wall_s"].notna().all()
    assert "1 did not run" in capsys.readouterr().out


def test_a_run_that_raises_is_a_row(monkeypatch):
    import sdhs.loops.ideal

    def boom(model):
        raise RuntimeError("kernel blew up")

    monkeypatch.setattr(sdhs.loops.ideal, "run_ideal", boom)
    spec = parse_campaign(grid_doc())
    rows = run_batch(base_mapping(spec, None), [(7, {OFFSET: 0.0})], spec.criteria, 3, None, "none")
    assert rows[0]["run_id"] == 7 and rows[0]["error"] == "RuntimeError: kernel blew up"
    assert rows[0]["captured"] is None and rows[0]["wall_s"] > 0


BAD = [
    ({"method": "grids"}, "method"),
    ({"keys": {OFFSET: {"values": []}}}, "values"),
    ({"keys": {OFFSET: {"linspace": [0, 1, 0]}}}, "linspace"),
    ({"keys": {OFFSET: {"dist": "uniform", "low": 0, "high": 1}}}, f"keys.{OFFSET}"),
    ({"keys": {OFFSET: {"values": [0.1, float("nan")]}}}, "values"),
    ({"keys": {"initial.relative.lateral_ofset[0]": {"values": [0.1]}}}, "lateral_ofset"),
    ({"keys": {"initial.relative.lateral_offset[5]": {"values": [0.1]}}}, "index 5"),
    ({"keys": {"run.durations": {"values": [1.0]}}}, "durations"),
    ({"set": {"run.duration": -1}}, "run.duration"),
    ({"base": "no-such-scenario"}, "base"),
    ({"criteria": {"c": {"quantity": "peak_forces", "max": 1}}}, "quantity"),
    ({"critera": {}}, "critera"),
    ({"method": "boundary"}, "boundary"),
    ({"method": "monte_carlo", "keys": {OFFSET: {"dist": "uniform", "low": 1, "high": 0}}}, "high"),
    ({"method": "worst_case", "keys": {OFFSET: {"low": 0, "high": 0.3}}}, "worst_case"),
]


@pytest.mark.parametrize("patch,needle", BAD, ids=[n for _, n in BAD])
def test_bad_specs_exit_2_with_the_key_named(tmp_path, capsys, patch, needle):
    doc = grid_doc(**patch)
    rc = main(["campaign", str(spec_file(tmp_path, doc)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "o").exists()  # refused before any work


def test_bad_options_exit_2(tmp_path, capsys):
    spec = str(spec_file(tmp_path, grid_doc()))
    (tmp_path / "file").write_text("x")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "mine.txt").write_text("x")
    cases = [
        (["campaign", spec, "--workers", "0"], "--workers"),
        (["campaign", spec, "--out", str(tmp_path / "file")], "--out"),
        (["campaign", spec, "--out", str(tmp_path / "file" / "x")], "--out"),
        (["campaign", spec, "--out", str(tmp_path / "other")], "--force"),
        (["campaign", spec, "--out", str(tmp_path / "none"), "--resume"], "--resume"),
        (["campaign", spec, "--keep-telemetry", "some"], "--keep-telemetry"),
        (["campaign", "no-such-preset"], "no-such-preset"),
        (["campaign", "show", "nope"], "nope"),
        (["campaign", "report", str(tmp_path / "other")], "campaign"),
    ]
    for args, needle in cases:
        rc = main(args)
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and needle in err, (args, err)
    assert (tmp_path / "other" / "mine.txt").is_file()


def test_presets_list_show_and_validate(capsys):
    assert main(["campaign", "list"]) == 0
    assert capsys.readouterr().out.split() == preset_names() == ["idss", "paper-lateral"]
    assert main(["campaign", "show", "idss"]) == 0
    doc = yaml.safe_load(capsys.readouterr().out)
    assert doc["method"] == "monte_carlo" and len(doc["keys"]) == 11 and doc["monte_carlo"]["edges"] is True
    # the IDSS soft-capture loads: compression 3500 N static / 6500 N up to 0.1 s, tension 3900 N,
    # shear 3200 N, bending 2800 N m, torsion 1500 N m
    c = doc["criteria"]
    assert (c["compression"]["max"], c["compression"]["above"], c["compression"]["for_s"]) == (6500, 3500, 0.1)
    assert [c[k]["max"] for k in ("tension", "shear", "bending", "torsion")] == [3900, 3200, 2800, 1500]
    for name in preset_names():
        spec, folder = load_campaign(name)
        check_keys(spec, base_mapping(spec, folder))


def test_the_interval_loads_are_checked_over_time():
    from sdhs.campaign.outcome import time_above, verdict
    from sdhs.campaign.spec import Criterion

    t = np.arange(0, 1.0, 0.001)
    y = np.where((t >= 0.2) & (t < 0.28), 5000.0, 1000.0)  # 80 ms above 3500 N
    assert time_above(t, y, 3500.0) == pytest.approx(0.08, abs=1e-12)
    c = Criterion(quantity="compression_N", max=6500, above=3500, for_s=0.1)
    assert verdict(c, {"compression_N": 5000.0}, {"t": t, "compression_N": y}) is True
    y2 = np.where((t >= 0.2) & (t < 0.32), 5000.0, 1000.0)  # 120 ms above: exceeded
    assert verdict(c, {"compression_N": 5000.0}, {"t": t, "compression_N": y2}) is False
    assert verdict(c, {"compression_N": 7000.0}, {"t": t, "compression_N": y}) is False


# ---- sampling -------------------------------------------------------------------------------


def mc_doc(n: int, **extra) -> dict:
    doc = {"name": "mc", "base": "paper", "set": dict(SHORT), "method": "monte_carlo",
           "monte_carlo": {"n": n, "seed": 11},
           "keys": {OFFSET: {"dist": "uniform", "low": -0.05, "high": 0.05},
                    "initial.relative.approach_velocity[0]": {"dist": "truncnorm", "mean": 0.08, "std": 0.02, "low": 0.05, "high": 0.1},
                    "initial.relative.cardan[0]": {"dist": "normal", "mean": 0.0, "std": 0.01}}}
    doc.update(extra)
    return doc


def test_monte_carlo_inputs_depend_on_the_run_id_alone():
    small, big = parse_campaign(mc_doc(5)), parse_campaign(mc_doc(5000))
    assert [mc_inputs(small, i) for i in range(5)] == [mc_inputs(big, i) for i in range(5)]
    assert run_seed(11, 3) == run_seed(11, 3) != run_seed(11, 4)
    from scipy import stats

    x = np.array([[*mc_inputs(big, i).values()] for i in range(5000)])
    # each key's law, by Kolmogorov-Smirnov against scipy's distribution (fixed seed: deterministic)
    assert stats.kstest(x[:, 0], stats.uniform(-0.05, 0.1).cdf).pvalue > 1e-3
    a, b = (0.05 - 0.08) / 0.02, (0.1 - 0.08) / 0.02
    assert stats.kstest(x[:, 1], stats.truncnorm(a, b, loc=0.08, scale=0.02).cdf).pvalue > 1e-3
    assert x[:, 1].min() >= 0.05 and x[:, 1].max() <= 0.1
    assert stats.kstest(x[:, 2], stats.norm(0.0, 0.01).cdf).pvalue > 1e-3


def test_edges_weight_the_range_ends_as_the_arcsine_law():
    doc = mc_doc(4000)
    doc["monte_carlo"]["edges"] = True
    spec = parse_campaign(doc)
    x = np.array([mc_inputs(spec, i)[OFFSET] for i in range(4000)])
    u = (x + 0.05) / 0.1
    from scipy import stats

    assert stats.kstest(u, stats.beta(0.5, 0.5).cdf).pvalue > 1e-3
    # the outer tenth of the range at each end holds (2/pi) asin(sqrt(0.1)) * 2 = 41 % of the cases (uniform: 20 %)
    outer = np.mean((u < 0.1) | (u > 0.9))
    assert outer == pytest.approx(4 / np.pi * np.arcsin(np.sqrt(0.1)), abs=0.025)


def test_monte_carlo_rows_are_the_same_whatever_the_batching_and_workers(client, tmp_path):
    doc = mc_doc(4, batch=1)
    out = tmp_path / "mc"
    execute(str(spec_file(tmp_path, doc)), out, client=client, quiet=True, report=False)
    spec = parse_campaign(doc)
    local = run_batch(base_mapping(spec, None), [(i, mc_inputs(spec, i)) for i in range(4)], spec.criteria, 11, None, "none")
    expect = pd.DataFrame(local)[list(rows_of(out).columns)]
    pd.testing.assert_frame_equal(rows_of(out), expect.astype(rows_of(out).dtypes.to_dict()), check_exact=True)


def test_bisection_finds_a_closed_form_boundary_to_tol_with_few_runs():
    """A synthetic outcome (capture iff x < 0.1037 + 0.05 a): each ray's bracket holds its boundary,
    is at most tol wide, and costs 2 + ceil(log2(range / tol)) runs, against range/tol + 1 for a
    grid of the same resolution."""
    doc = {"name": "b", "base": "paper", "method": "boundary",
           "keys": {OFFSET: {"low": 0.0, "high": 0.4}, "run.duration": {"values": [1.0]}},
           "boundary": {"key": OFFSET, "tol": 0.001, "across": {"initial.relative.cardan[0]": {"values": [0.0, 1.0, 2.0, 9.0]}}}}
    spec = parse_campaign(doc)
    truth = lambda a: 0.1037 + 0.05 * a  # noqa: E731
    calls = []

    def evaluate(cases):
        calls.append(len(cases))
        return [{"captured": inp[OFFSET] < truth(inp["initial.relative.cardan[0]"]), "error": None} for _, inp in cases]

    res = boundary(spec, evaluate, lambda r: r["captured"])
    steps = bisection_steps(0.0, 0.4, 0.001)
    assert steps == 9
    for rec in res[:3]:
        a = rec["initial.relative.cardan[0]"]
        assert rec["low"] <= truth(a) < rec["high"] and rec["high"] - rec["low"] <= 0.001
        assert abs(rec["boundary"] - truth(a)) <= 0.0005 and rec["ok_at"] == "low" and rec["runs"] == 2 + steps
    assert res[3]["boundary"] is None and "both ends" in res[3]["reason"]  # 0.5537: captures over the whole range
    assert sum(r["runs"] for r in res) == 4 * 2 + 3 * steps < 4 * (0.4 / 0.001 + 1)
    assert calls == [8] + [3] * steps  # one round per bisection, all live rays together


def test_the_capture_boundary_moves_with_the_cone_mouth(client, tmp_path):
    """The paper's docking, lateral offset bisected over [0, 0.4] m to 4 mm for two cone mouth
    radii (the other offset 0.028 m, 12 s): the tip centre must land inside the mouth, so the
    boundary lies within the mouth radius, and moves with it: the wider mouth's boundary is
    0.1 m further out (measured 0.2297 and 0.1297 m), in 9 runs a ray instead of 101."""
    doc = {"name": "b", "base": "paper", "set": {"run.duration": 12.0, "run.require_capture": False},
           "method": "boundary", "keys": {OFFSET: {"low": 0.0, "high": 0.4}},
           "boundary": {"key": OFFSET, "tol": 0.004, "across": {"mechanism.cone.mouth_radius": {"values": [0.15, 0.25]}}}}
    out = tmp_path / "b"
    s = execute(str(spec_file(tmp_path, doc)), out, client=client, quiet=True, report=False)
    narrow, wide = s["boundary"]
    for rec, mouth in ((narrow, 0.15), (wide, 0.25)):
        assert rec["ok_at"] == "low" and rec["high"] - rec["low"] <= 0.004 and rec["runs"] == 9
        assert mouth - 0.05 < rec["boundary"] < mouth
    assert wide["boundary"] - narrow["boundary"] == pytest.approx(0.1, abs=0.008)
    df = pd.read_parquet(out / "runs.parquet")
    assert len(df) == 18 and df["error"].isna().all()
    # the bracket's ends are runs of the table: captured at low, not at high
    for rec, mouth in ((narrow, 0.15), (wide, 0.25)):
        ray = df[df["mechanism.cone.mouth_radius"] == mouth]
        assert bool(ray[ray[OFFSET] == rec["low"]]["captured"].iloc[0])
        assert not bool(ray[ray[OFFSET] == rec["high"]]["captured"].iloc[0])


def test_worst_case_finds_the_largest_peak_force_of_its_runs(client, tmp_path):
    doc = {"name": "w", "base": "paper", "set": {"run.duration": 0.3, "run.require_capture": False},
           "method": "worst_case", "keys": {OFFSET: {"low": 0.0, "high": 0.3}},
           "worst_case": {"maximise": "peak_force_N", "popsize": 5, "maxiter": 2, "seed": 1}}
    out = tmp_path / "w"
    s = execute(str(spec_file(tmp_path, doc)), out, client=client, quiet=True, report=False)
    w = s["worst_case"]
    df = pd.read_parquet(out / "runs.parquet")
    assert len(df) == w["nfev"] and df["error"].isna().all()
    i = df["peak_force_N"].idxmax()
    assert w["value"] == df.at[i, "peak_force_N"] and w["run_id"] == df.at[i, "run_id"]
    assert w["x"][OFFSET] == df.at[i, OFFSET] and 0.0 <= w["x"][OFFSET] <= 0.3


# ---- the engine: external cluster, dead workers, kill -9 and resume -------------------------


def wait_for(pred, what: str, timeout: float = 120.0):
    for _ in range(int(timeout / 0.1)):
        if pred():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def external_cluster(tmp_path):
    """`dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays dead)."""
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        wait_for(sched_file.is_file, "the scheduler file")
        addr = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([str(BIN / "dask"), "worker", addr, "--nthreads", "1", "--no-nanny",
                                           "--no-dashboard", "--host", "127.0.0.1"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield addr, procs[1:]
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=30)


def test_an_external_cluster_gives_the_same_table_and_a_dead_worker_loses_nothing(grid_run, external_cluster, tmp_path):
    addr, workers = external_cluster
    spec = spec_file(tmp_path, grid_doc())
    out = tmp_path / "ext"
    r = subprocess.run([str(BIN / "sdhs"), "campaign", str(spec), "--out", str(out), "--scheduler", addr, "-q",
                        "--keep-telemetry", "failures"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    a, b = rows_of(grid_run[0]), rows_of(out)
    pd.testing.assert_frame_equal(a, b, check_exact=True)  # bit for bit, whatever the cluster

    # n runs of 12 s, one per task (about 30 ms each); kill one worker once rows come in, while
    # most are still to run: its tasks run on the other
    n = 100
    doc = grid_doc(set={"run.duration": 12.0, "run.require_capture": False}, batch=1,
                   keys={OFFSET: {"linspace": [0.0, 0.3, n]}}, criteria={})  # 0.3: past the mouth, a miss
    out2 = tmp_path / "killed"
    p = subprocess.Popen([str(BIN / "sdhs"), "campaign", str(spec_file(tmp_path, doc, "k.yaml")), "--out", str(out2),
                          "--scheduler", addr, "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: len(list((out2 / "parts").glob("part-*.parquet"))) >= 1 or p.poll() is not None, "a first row")
        workers[0].kill()
        stdout, stderr = p.communicate(timeout=600)
    finally:
        p.kill()
    assert p.returncode == 0, stderr
    assert workers[0].wait(timeout=30) != 0
    df = pd.read_parquet(out2 / "runs.parquet")
    assert list(df["run_id"]) == list(range(n)) and df["error"].isna().all()
    assert f"{n} runs ({n} new)" in stdout
    captured = df["captured"].tolist()
    assert captured[0] and not captured[-1]


def test_kill_9_loses_only_the_runs_in_flight_and_resume_redoes_none(tmp_path):
    n = 100  # one run per task, about 30 ms each: the kill comes while most are still to run
    doc = grid_doc(set={"run.duration": 12.0, "run.require_capture": False}, batch=1,
                   keys={OFFSET: {"linspace": [0.0, 0.22, n]}}, criteria={})
    spec = spec_file(tmp_path, doc)
    out = tmp_path / "c"
    cmd = [str(BIN / "sdhs"), "campaign", str(spec), "--out", str(out), "--workers", "1", "-q"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_for(lambda: len(list((out / "parts").glob("part-*.parquet"))) >= 3 or p.poll() is not None, "three rows")
        os.killpg(p.pid, signal.SIGKILL)  # the campaign and its cluster, at once
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    parts = sorted((out / "parts").glob("part-*.parquet"))
    before = pd.concat([pd.read_parquet(x) for x in parts]).set_index("run_id")
    assert 3 <= len(before) < n, "killed after the campaign ended: no resume to test"
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--resume" in r.stderr  # an earlier campaign is not overwritten silently
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == n and s["runs_this_session"] == n - len(before)  # none redone
    df = pd.read_parquet(out / "runs.parquet").set_index("run_id")
    assert list(df.index) == list(range(n)) and df["error"].isna().all()
    pd.testing.assert_frame_equal(df.loc[before.index], before, check_exact=True)  # the rows from before, kept as they were
    # a resumed campaign's rows are those of a campaign run at once (one of them vs an in-process run)
    spec_obj = parse_campaign(doc)
    rid = max(set(range(n)) - set(before.index))  # one the resumed session ran
    again = run_batch(base_mapping(spec_obj, None), [(rid, {OFFSET: float(df.at[rid, OFFSET])})], {}, 0, None, "none")[0]
    for k in ("captured", "peak_force_N", "first_contact_s", "max_buffer_stroke_m", "energy_residual_J"):
        assert again[k] == df.at[rid, k] or (again[k] is None and pd.isna(df.at[rid, k])), k
