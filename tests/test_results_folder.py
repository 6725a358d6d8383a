"""The results folder's rules (docs/telemetry.md): written beside --out and moved into place when
complete, an earlier sdhs results folder replaced whole, another non-empty folder refused unless
--force, and Ctrl-C leaving --out as it was (exit 130, one line)."""

import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from sdhs.cli import main

pytestmark = pytest.mark.slow

SHORT = ["--set", "run.duration=0.05", "-q"]


def _siblings(path):
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(f".{path.name}."))


def test_an_earlier_results_folder_is_replaced_whole(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "free-flight-example", "--out", str(out), *SHORT]) == 0
    (out / "figures" / "stale.png").write_bytes(b"old")
    (out / "compare").mkdir()
    (out / "compare" / "compare.json").write_text("{}")
    assert main(["run", "free-flight-example", "--out", str(out), *SHORT]) == 0
    assert not (out / "figures" / "stale.png").exists() and not (out / "compare").exists()
    assert {p.name for p in out.iterdir()} == {"figures", "report.html", "scenario.yaml", "summary.json", "telemetry.parquet"}
    assert _siblings(out) == []
    # --no-report: the same folder without the figures and the report, which `sdhs report` draws later
    assert main(["run", "free-flight-example", "--out", str(out), *SHORT, "--no-report"]) == 0
    assert {p.name for p in out.iterdir()} == {"scenario.yaml", "summary.json", "telemetry.parquet"}
    assert main(["report", str(out)]) == 0
    assert (out / "report.html").is_file() and (out / "figures" / "fig7.png").is_file()


def test_a_folder_of_other_files_is_refused_unless_force(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    assert main(["run", "free-flight-example", "--out", str(out), *SHORT]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out: ") and "--force" in err and err.count("\n") == 1
    assert (out / "notes.txt").read_text() == "keep"
    assert main(["hil", "free-flight-example", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and (out / "notes.txt").read_text() == "keep"
    assert main(["run", "free-flight-example", "--out", str(out), "--force", *SHORT]) == 0
    assert not (out / "notes.txt").exists() and (out / "summary.json").is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["run", "free-flight-example", "--out", str(empty), *SHORT]) == 0


def _cpu_s(pid):
    """CPU time (s) process ``pid`` has used; 0.0 while /proc has no full record of it."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _ctrl_c_default():
    """In the command's process before it starts: SIGINT as in a terminal's foreground job (a
    test suite started in the background inherits it ignored, and a command keeps it so)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_exits_130_and_leaves_out_as_it_was(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "free-flight-example", "--out", str(out), *SHORT]) == 0
    before = (out / "summary.json").read_bytes()
    # the CPU time a command needs to reach its body (its imports): measured on `sdhs --version`
    p = subprocess.Popen([sys.executable, "-m", "sdhs", "--version"], stdout=subprocess.DEVNULL)
    imports_cpu = 0.0
    while p.poll() is None:
        imports_cpu = max(imports_cpu, _cpu_s(p.pid))
        time.sleep(0.01)
    assert p.wait() == 0
    # a long run (1e8 steps): interrupted once it has spent its imports' CPU time and 1.5 s more
    p = subprocess.Popen([sys.executable, "-m", "sdhs", "run", "free-flight-example", "--out", str(out), "-q",
                          "--set", "run.duration=100000", "--set", "run.record_every=10000"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_ctrl_c_default)
    # its stderr read as it comes: a command that has to compile kernels first (another test
    # process may be compiling them into the shared cache right now) says so, and is interrupted
    # in its run, after "compiled N kernels"; a Ctrl-C inside numba's compile is not this test's
    err_lines: list[bytes] = []
    reader = threading.Thread(target=lambda: err_lines.extend(iter(p.stderr.readline, b"")), daemon=True)
    reader.start()
    deadline = time.monotonic() + 300
    cpu0, compiled = imports_cpu, False
    while p.poll() is None and time.monotonic() < deadline:
        text = b"".join(err_lines)
        if b"compiling sdhs kernels" in text:
            if not re.search(rb"compiled \d+ kernels? in", text):
                time.sleep(0.05)
                continue
            if not compiled:
                cpu0, compiled = _cpu_s(p.pid), True
        if _cpu_s(p.pid) >= cpu0 + 1.5:
            break
        time.sleep(0.05)
    if p.poll() is not None:
        pytest.fail(f"the run ended before it could be interrupted: rc {p.returncode}: {b''.join(err_lines).decode()[-2000:]}")
    p.send_signal(signal.SIGINT)
    p.wait(timeout=60)
    stdout = p.stdout.read()
    reader.join(timeout=10)
    stderr = b"".join(err_lines)
    stderr = b"\n".join(line for line in stderr.split(b"\n") if not line.startswith((b"compiling sdhs", b"  compiled", b"compiled ")))
    assert p.returncode == 130, stderr.decode()
    # one line, naming --out when the run had begun (the earliest Ctrl-C cannot know it yet)
    assert stderr.decode().splitlines()[-1] in (f"interrupted: no results written; {out} is as it was",
                                                "interrupted: no results written")
    assert "Traceback" not in stderr.decode() and stdout == b""
    assert (out / "summary.json").read_bytes() == before
    assert _siblings(out) == []


def test_ctrl_c_stops_a_distributed_run_and_writes_nothing(tmp_path):
    out = tmp_path / "h"
    p = subprocess.Popen([sys.executable, "-m", "sdhs", "hil", "paper", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_ctrl_c_default)
    deadline = time.monotonic() + 300
    stage = tmp_path / f".h.partial-{p.pid}"
    while p.poll() is None and time.monotonic() < deadline:  # the units have started
        if (stage / "units").is_dir() and any((stage / "units").iterdir()):
            break
        time.sleep(0.05)
    assert p.poll() is None, p.stderr.read().decode()
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr.decode()
    assert stderr.decode().splitlines()[-1] == f"interrupted: the units were stopped; no results written; {out} is as it was"
    assert not out.exists() and _siblings(out) == []
