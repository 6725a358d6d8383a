"""The package's layers and its acyclic imports, as import-linter contracts (pyproject.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_import_contracts_hold():
    """lint-imports checks every contract of pyproject.toml: the layers (a package imports only
    those below it, lazy imports inside functions included) and no cycle between the modules of
    any package."""
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert exe is not None, "import-linter is a test dependency (pip install -e '.[test]')"
    r = subprocess.run([exe, "--config", str(ROOT / "pyproject.toml")], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "2 kept, 0 broken" in r.stdout, r.stdout[-2000:]


def test_a_layer_violation_is_caught(tmp_path):
    """The layers contract fails when a lower package imports a higher one (here: the
    mechanism imports the loops), so the check above can fail."""
    import tomllib

    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    src = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "sdhs", src / "sdhs", ignore=shutil.ignore_patterns("__pycache__"))
    bad = src / "sdhs" / "mechanism" / "geometry.py"
    bad.write_text(bad.read_text() + "\n\ndef _bad():\n    from sdhs.loops import ideal  # noqa: F401\n")
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    contracts = [c for c in cfg["contracts"] if c["type"] == "layers"]
    lines = ["[importlinter]", "root_package = sdhs", "", "[importlinter:contract:layers]",
             f"name = {contracts[0]['name']}", "type = layers", "layers ="]
    lines += [f"    {layer}" for layer in contracts[0]["layers"]]
    (tmp_path / ".importlinter").write_text("\n".join(lines) + "\n")
    r = subprocess.run([exe, "--config", str(tmp_path / ".importlinter")], cwd=src, capture_output=True, text=True,
                       timeout=300, env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"})
    assert r.returncode != 0, r.stdout[-2000:]
    assert "sdhs.mechanism.geometry -> sdhs.loops.ideal" in r.stdout, r.stdout[-3000:]
