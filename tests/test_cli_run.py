"""`sdhs run` / `sdhs scenario`: results folder, exit codes and one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from sdhs.cli import main

SDHS = [sys.executable, "-m", "sdhs"]


def write(tmp_path, data, name="s.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_run_writes_results_folder(tmp_path, free_flight, capsys):
    free_flight["run"]["duration"] = 0.5
    out = tmp_path / "out"
    assert main(["run", str(write(tmp_path, free_flight)), "--out", str(out), "--set", "run.duration=0.2"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 200 and summary["duration_s"] == pytest.approx(0.2)
    for k in ("wall_time_s", "energy", "momentum"):
        assert k in summary
    resolved = yaml.safe_load((out / "scenario.yaml").read_text())
    assert resolved["run"]["duration"] == 0.2 and resolved["run"]["integrator"] == "rk4"
    table = pq.read_table(out / "telemetry.parquet")
    assert table.num_rows == 201
    cols = set(table.column_names)
    for X in "AB":
        for n in (f"p_N{X}_N_x", f"v_N{X}_N_z", f"q_N{X}_w", f"w_N{X}_{X}_y"):
            assert n in cols
    for n in ("t", "p_AB_G_x", "phi_alpha", "phi_beta", "phi_gamma", "p_GP_G_z", "F_B_G_x", "F_S_S_x", "M_S_S_z"):
        assert n in cols
    assert table.column("t").to_numpy()[-1] == pytest.approx(0.2)


def test_preset_by_name_and_scenario_commands(tmp_path, capsys):
    assert main(["scenario", "list"]) == 0
    assert "free-flight-example" in capsys.readouterr().out
    assert main(["scenario", "show", "free-flight-example"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["mechanism"]["type"] == "link" and shown["mechanism"]["stiffness"] == 2000.0
    assert main(["run", "free-flight-example", "--out", str(tmp_path / "r"), "--set", "run.duration=0.05", "-q"]) == 0


BAD = [
    ({"active": {"mass": -1.0}}, "active.mass"),
    ({"passive": {"inertia": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}}, "passive.inertia"),
    ({"passive": {"inertia": [[1, 0, 0], [0, 1, 0], [0, 0, 5]]}}, "triangle"),
    ({"active": {"inertia": [[1, 0, 0], [0, 1, 0]]}}, "active.inertia"),
    ({"run": {"model": "magic"}}, "run.model"),
    ({"run": {"integrator": "euler"}}, "'rk4' or 'rk6'"),
    ({"mechanism": {"type": "link", "stiffness": 1.0, "attach_active": [0, 0, 0], "attach_passive": [0, 0], "colour": 1}}, "mechanism"),
    ({"bogus_key": 1}, "bogus_key"),
    ({"passive": {"initial": {"p_N": [1, 2]}}}, "passive.initial.p_N"),
    ({"run": {"duration": float("inf")}}, "run.duration: Input should be a finite number"),
    ({"passive": {"initial": {"v_N": [0.1, float("nan"), 0.0]}}}, "passive.initial.v_N.1: Input should be a finite number"),
    ({"active": {"inertia": [[1, 0, 0], [0, float("inf"), 0], [0, 0, 1]]}}, "active.inertia.1.1"),
    ({"run": {"duration": 1e9}}, "GiB, more than this machine's"),
    ({"run": {"durration": 3.0, "step": -1.0}}, "run.durration: unknown key"),
]


def deep_update(d, u):
    for k, v in u.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict) and k != "mechanism":
            deep_update(d[k], v)
        else:
            d[k] = v
    return d


@pytest.mark.parametrize("patch,needle", BAD)
def test_bad_scenarios_exit_2_with_field_named(tmp_path, free_flight, capsys, patch, needle):
    p = write(tmp_path, deep_update(free_flight, patch))
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ")
    assert needle in err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_bad_arguments_and_missing_files_exit_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["run", "no-such-preset"]) == 2
    assert "presets:" in capsys.readouterr().err
    assert main(["run", "free-flight-example", "--set", "run.duration"]) == 2
    assert "key.path=value" in capsys.readouterr().err
    assert main(["run", "free-flight-example", "--bogus"]) == 2
    assert main(["run", "free-flight-example", "--set", "run.step=-1"]) == 2
    assert "run.step" in capsys.readouterr().err


def test_subprocess_exit_code_and_one_line(tmp_path):
    p = subprocess.run(
        [Path(sys.executable).parent / "sdhs", "run", "free-flight-example", "--set", "active.mass=0"],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [p.stderr.strip()]
    assert "active.mass" in p.stderr and "greater than 0" in p.stderr


def test_kernel_cache_digest_covers_the_kernel_sources_only():
    from pathlib import Path

    import sdhs
    from sdhs._kernel_cache import kernel_sources

    pkg = Path(sdhs.__file__).resolve().parent
    names = {str(p.relative_to(pkg)) for p in kernel_sources(pkg)}
    # the kernels' modules and the pure modules whose constants they freeze
    for must in ("dynamics/two_body.py", "dynamics/state.py", "dynamics/bodies.py", "mechanism/slots.py",
                 "mechanism/probe_cone.py", "model/model.py", "units/dcu.py", "units/scu.py", "units/rig.py",
                 "platform/kinematics.py"):
        assert must in names, must
    # nothing that only Python code reads
    assert not any(n.startswith(("monitor/", "cli/", "report/")) for n in names), sorted(names)
    # the unit processes' and the run spine's Python glue calls kernels but compiles none
    assert not any(n.startswith("distributed/") for n in names), sorted(names)
    assert "pipeline.py" not in names, sorted(names)


def test_kernel_cache_directory_is_inherited_not_nested(tmp_path, monkeypatch):
    """A unit process inherits NUMBA_CACHE_DIR from `sdhs hil` (already the digest directory):
    it must use that directory, where the supervisor compiled the kernels, not a nested one."""
    import os

    import numba

    from sdhs import _kernel_cache

    kept = numba.config.CACHE_DIR  # configure() points this process's numba there too: restore it
    try:
        monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
        first = _kernel_cache.configure()
        assert first.startswith(str(tmp_path)) and os.path.basename(first).startswith("sdhs-")
        assert os.environ["NUMBA_CACHE_DIR"] == first
        assert _kernel_cache.configure() == first  # the child's view: the same directory
        monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
        assert _kernel_cache.configure() == str(tmp_path / "elsewhere" / os.path.basename(first))
    finally:
        numba.config.CACHE_DIR = kept


def test_a_preset_name_wins_over_a_directory_of_that_name(tmp_path, monkeypatch):
    from sdhs.config.loader import ScenarioError, scenario_source

    (tmp_path / "paper").mkdir()
    monkeypatch.chdir(tmp_path)
    assert scenario_source("paper")[1] == "preset paper"
    (tmp_path / "mine").mkdir()
    import pytest

    with pytest.raises(ScenarioError, match="file mine not found"):
        scenario_source("mine")


def test_version_and_bare_commands_print_help(capsys):
    import tomllib

    import sdhs

    assert main(["--version"]) == 0
    pyproject = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert capsys.readouterr().out.strip() == f"sdhs {pyproject['project']['version']}" == f"sdhs {sdhs.__version__}"
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "Usage:" in out and "--version" in out
    for command in ("run", "hil", "scenario", "compare", "monitor"):
        assert f"  {command} " in out, command
    assert main(["scenario"]) == 0
    out = capsys.readouterr().out
    assert "Usage:" in out and "  list " in out and "  show " in out


def test_a_telemetry_too_large_names_duration_and_record_every(tmp_path, free_flight, capsys):
    free_flight["run"]["duration"] = 1e9
    assert main(["run", str(write(tmp_path, free_flight)), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "run.duration" in err and "run.record_every" in err and "1e+12 telemetry rows" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", [["run", "free-flight-example"], ["hil", "free-flight-example"]])
def test_a_bad_out_exits_2_before_running(tmp_path, capsys, command):
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me")
    for out, needle in ((a_file, "is a file, not a folder"), (a_file / "sub", "lies under the file")):
        assert main(command + ["--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: --out: ") and needle in err and err.count("\n") == 1
    assert a_file.read_text() == "keep me"


def test_compiling_is_announced_once_with_progress(capsys):
    from numba import njit

    from sdhs.cli.compiling import compile_notice

    @njit(cache=False)
    def twice(x):
        return 2.0 * x

    with compile_notice("this test"):
        assert twice(1.5) == 3.0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("compiling sdhs kernels for this machine, once (about") and "this test" in err[0]
    assert any(line.startswith("  compiled ") and "twice" in line for line in err[1:-1])
    assert err[-1].startswith("compiled 1 kernel in ")
    with compile_notice("this test"):  # compiled already: nothing to say
        assert twice(2.0) == 4.0
    assert capsys.readouterr().err == ""


def test_ctrl_c_inside_a_compile_stops_the_command_when_the_compile_ends(capsys):
    """numba calls back into Python from its compile's C code, and a KeyboardInterrupt raised in
    such a callback is dropped: here a ctypes callback inside the compile delivers the Ctrl-C."""
    import ctypes
    import signal

    from numba import njit
    from numba.extending import overload

    from sdhs.cli.compiling import compile_notice

    def poke(x):
        pass

    @overload(poke)
    def _poke(x):
        ctypes.CFUNCTYPE(None)(lambda: signal.raise_signal(signal.SIGINT))()  # Ctrl-C inside the compile
        return lambda x: x

    @njit(cache=False)
    def interrupted_kernel(x):
        return poke(x) + 1.0

    ran = []
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a command (a background job ignores it)
    try:
        with pytest.raises(KeyboardInterrupt):
            with compile_notice("this test"):
                interrupted_kernel(1.0)
                ran.append(True)
        assert ran == [] and len(interrupted_kernel.signatures) == 1  # compiled, never run
        err = capsys.readouterr().err.splitlines()
        assert any(line.startswith("interrupt: stopping once ")
                   and line.endswith("interrupted_kernel has compiled (a compile cannot be interrupted)") for line in err)
        assert err[-1].startswith("compiled 1 kernel in ")
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler restored
        with pytest.raises(KeyboardInterrupt):  # outside a compile a Ctrl-C is raised where it comes
            with compile_notice("this test"):
                signal.raise_signal(signal.SIGINT)
                ran.append(True)
        assert ran == []
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # an ignored Ctrl-C stays ignored
        with compile_notice("this test"):
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, outer)


def test_a_port_the_virtual_box_cannot_bind_names_its_option(capsys):
    import errno
    import socket

    from sdhs.cli.commands_units import _bind_error

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["rig", "--hold-wrench", "1,2,3,0,0,0", "--rdt-port", "0", "--http-port", str(port), "--duration", "0.2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --http-port: cannot bind TCP 127.0.0.1:{port}") and "in use" in err and err.count("\n") == 1
    # as a normal user port 80 is refused (this suite may run as root, so the message is built directly)
    denied = OSError(errno.EACCES, "rdt_server.http_port: cannot bind TCP 127.0.0.1:80 (Permission denied)")
    line = _bind_error(denied, 49152, 80)
    assert line.startswith("--http-port: cannot bind TCP 127.0.0.1:80") and "--http-port 8080" in line


def test_an_unknown_relative_residual_prints_n_a(tmp_path, capsys):
    out = tmp_path / "hil"
    assert main(["run", "paper", "--loop", "hil", "--out", str(out), "--set", "run.duration=0.2"]) in (0, 1)
    line = capsys.readouterr().out.splitlines()[0]
    summary = json.loads((out / "summary.json").read_text())
    # the DCU never started (first touch is at 2 s): no energy balance, printed n/a, not 0
    assert summary["energy"]["residual_rel"] is None and summary["energy"]["residual_J"] is None
    assert line.endswith("energy residual n/a (n/a relative)"), line
