"""`sdhs export` (CSV, HDF5, MATLAB .mat) read back by pandas, h5py and scipy.io; `sdhs columns`."""

import h5py
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import scipy.io

from sdhs.cli import main


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "run"
    assert main(["run", "free-flight-example", "--out", str(out), "--set", "run.duration=0.05", "-q"]) == 0
    return out


def _parquet(run_dir):
    t = pq.read_table(run_dir / "telemetry.parquet")
    return t.column_names, {n: t.column(n).to_numpy() for n in t.column_names}


def test_csv_reads_back_with_pandas(run_dir, capsys):
    assert main(["export", str(run_dir), "--format", "csv"]) == 0
    assert capsys.readouterr().out.strip() == f"csv: {run_dir / 'telemetry.csv'}"
    names, cols = _parquet(run_dir)
    df = pd.read_csv(run_dir / "telemetry.csv")
    assert list(df.columns) == names and len(df) == 51
    for n in names:
        np.testing.assert_array_equal(df[n].to_numpy(), cols[n], err_msg=n)


def test_hdf5_reads_back_with_h5py(run_dir, tmp_path):
    target = tmp_path / "t.h5"
    assert main(["export", str(run_dir), "--format", "hdf5", "--out", str(target)]) == 0
    names, cols = _parquet(run_dir)
    with h5py.File(target, "r") as f:
        assert sorted(f.keys()) == sorted(names)
        for n in names:
            np.testing.assert_array_equal(f[n][()], cols[n], err_msg=n)


def test_mat_reads_back_with_loadmat(run_dir, tmp_path):
    target = tmp_path / "t.mat"
    assert main(["export", str(run_dir), "--format", "mat", "--out", str(target)]) == 0
    names, cols = _parquet(run_dir)
    m = scipy.io.loadmat(target)
    assert [str(np.ravel(x)[0]) for x in np.ravel(m["columns"])] == names  # a cell array of names
    for n in names:
        assert m[n].shape == (51, 1), n
        np.testing.assert_array_equal(m[n][:, 0], cols[n], err_msg=n)


def test_export_bad_input_exits_2(run_dir, tmp_path, capsys):
    assert main(["export", str(run_dir), "--format", "xlsx"]) == 2
    assert "--format: must be csv, hdf5 or mat (got 'xlsx')" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nowhere"), "--format", "csv"]) == 2
    assert "no such folder" in capsys.readouterr().err
    a_file = tmp_path / "f"
    a_file.write_text("")
    assert main(["export", str(run_dir), "--format", "csv", "--out", str(a_file / "x.csv")]) == 2
    assert "lies under the file" in capsys.readouterr().err


def test_columns_describes_every_column(run_dir, capsys):
    assert main(["columns", str(run_dir)]) == 0
    lines = capsys.readouterr().out.splitlines()
    names, _ = _parquet(run_dir)
    assert lines[0].startswith(f"{len(names)} columns of ") and "mechanism: link" in lines[0]
    rows = {ln.split()[0]: ln for ln in lines[2:]}
    assert list(rows) == names
    assert not [n for n, ln in rows.items() if ln.rstrip().endswith("not described")]
    assert rows["p_NA_N_x"].split()[1:3] == ["m", "N"] and "A's centroid" in rows["p_NA_N_x"]
    assert rows["E_diss_link_damper"].split()[1] == "J"


def test_columns_of_a_hil_run_describes_every_column(tmp_path, capsys):
    out = tmp_path / "hil"
    assert main(["run", "paper", "--loop", "hil", "--out", str(out), "--set", "run.duration=0.2", "-q"]) in (0, 1)
    capsys.readouterr()
    assert main(["columns", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = pq.read_schema(out / "telemetry.parquet").names
    assert len(lines) == len(names) + 2 and "mechanism: probe_cone" in lines[0]
    assert not [ln for ln in lines[2:] if ln.rstrip().endswith("not described")]
    assert any(ln.split()[0] == "tip_penetration" for ln in lines[2:])


def test_report_remakes_figures_and_html(run_dir, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    shutil.rmtree(copy / "figures")
    (copy / "report.html").unlink()
    assert main(["report", str(copy)]) == 0
    assert capsys.readouterr().out.strip() == f"report: {copy / 'report.html'}"
    assert (copy / "figures" / "fig7.png").stat().st_size > 0
    assert "free-flight-example" in (copy / "report.html").read_text()
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert "no such folder" in capsys.readouterr().err
