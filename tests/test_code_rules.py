"""Rules of the code base that keep it one piece: generated docs equal their generator, written
telemetry equals the layout registry, every public function and class has a docstring, every
compiled kernel states its float semantics, the docs' Python examples run, and mechanism type
names live in the mechanism package alone."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "sdhs"


def _modules():
    return sorted(p for p in SRC.rglob("*.py"))


def _public(path: Path) -> bool:
    rel = path.relative_to(SRC)
    return not any(part.startswith("_") and part != "__init__.py" for part in rel.parts)


def test_telemetry_doc_tables_equal_the_generator():
    from sdhs.report.tables import replaced

    text = (ROOT / "docs" / "telemetry.md").read_text()
    assert replaced(text) == text, "docs/telemetry.md: run `python -m sdhs.report.tables --write`"


@pytest.mark.parametrize("loop", ["ideal", "hil"])
def test_written_telemetry_columns_equal_the_layout_registry(tmp_path, loop):
    from sdhs.cli import main
    from sdhs.config.loader import load_scenario
    from sdhs.dynamics.outputs import column_names
    from sdhs.loops.hil import hil_columns
    from sdhs.loops.ideal import EVENT_COLUMNS
    from sdhs.mechanism.types import by_name
    from sdhs.model import build_model

    out = tmp_path / "r"
    assert main(["run", "paper", "--loop", loop, "--out", str(out), "-q",
                 "--set", "run.duration=0.05", "--set", "run.require_capture=false"]) == 0
    spec = load_scenario("paper", ["run.duration=0.05", "run.require_capture=false"])
    t = by_name(spec.mechanism.type)
    if loop == "ideal":
        want = column_names(t.dissipation, t.telemetry_names, t.drives) + EVENT_COLUMNS
    else:
        want = hil_columns(build_model(spec, hil=True))
    table = pq.read_table(out / "telemetry.parquet")
    assert table.column_names == want
    assert all(table.column(c).type == "double" for c in want)
    assert np.isfinite(np.column_stack([table.column(c).to_numpy() for c in want])).all()


def _undocumented(tree: ast.Module):
    """Public module-level functions and classes, and public methods of public classes, without
    a docstring (properties, dunders and overload implementations excepted)."""
    missing = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            if ast.get_docstring(node) is None:
                missing.append(node.name)
            if isinstance(node, ast.ClassDef):
                for sub in node.body:
                    if (isinstance(sub, ast.FunctionDef) and not sub.name.startswith("_")
                            and not any(isinstance(d, ast.Name) and d.id in ("property", "staticmethod") or
                                        isinstance(d, ast.Attribute) and d.attr == "setter" for d in sub.decorator_list)
                            and ast.get_docstring(sub) is None and len(sub.body) > 2):
                        missing.append(f"{node.name}.{sub.name}")
    return missing


def test_every_public_function_and_class_has_a_docstring():
    missing = []
    for p in _modules():
        if not _public(p):
            continue
        tree = ast.parse(p.read_text())
        missing += [f"{p.relative_to(SRC)}: {n}" for n in _undocumented(tree)]
    assert not missing, "no docstring:\n" + "\n".join(missing)


def _compile_decorators(tree: ast.Module):
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            for d in node.decorator_list:
                call = d if isinstance(d, ast.Call) else None
                name = (call.func if call else d)
                name = name.attr if isinstance(name, ast.Attribute) else getattr(name, "id", "")
                if name in ("njit", "jit", "overload", "overload_method", "intrinsic", "generated_jit"):
                    yield node, name, call


def test_every_compiled_function_states_its_float_semantics():
    """numba inherits fastmath from a caller's flags in some paths: every kernel says its own
    (``fastmath=...`` on njit, ``jit_options={"fastmath": ...}`` on overload), or is inlined
    into its caller by design (``inline="always"``)."""
    loose = []
    for p in _modules():
        text = p.read_text()
        if "numba" not in text:
            continue
        for fn, kind, call in _compile_decorators(ast.parse(text)):
            if kind == "intrinsic":
                continue
            kw = {k.arg: k.value for k in (call.keywords if call else [])}
            ok = "fastmath" in kw
            if "jit_options" in kw and isinstance(kw["jit_options"], ast.Dict):
                ok = ok or any(isinstance(k, ast.Constant) and k.value == "fastmath" for k in kw["jit_options"].keys)
            if "inline" in kw and isinstance(kw["inline"], ast.Constant) and kw["inline"].value == "always":
                ok = True
            if not ok:
                loose.append(f"{p.relative_to(SRC)}:{fn.lineno} {fn.name} (@{kind})")
    assert not loose, "compiled without a stated fastmath:\n" + "\n".join(loose)


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.S)


@pytest.mark.parametrize("doc", ["docs/design.md", "README.md"])
def test_python_examples_of_the_docs_run(doc):
    blocks = _python_blocks(ROOT / doc)
    assert blocks, f"{doc}: no Python example"
    for code in blocks:
        scope: dict = {}
        exec(compile(code, doc, "exec"), scope)
        if "ok" in scope:  # the DCU step's examples end with its return value
            assert scope["ok"] and np.isfinite(scope["q"]).all()


#: where a mechanism type's name may appear outside the mechanism package and its scenario
#: schema: the shipped scenarios that use one, the restitution benchmark (a plane contact by
#: definition), the measured delay margins (a bilateral spring by definition) and the figures'
#: phase colours (a palette, with spare colours for other names)
_NAME_ALLOWED = {"presets/paper.yaml", "analysis/restitution.py", "analysis/margins.py", "report/figures.py"}


def test_mechanism_type_names_live_in_the_mechanism_package():
    from sdhs.mechanism.types import TYPES

    names = [t.name for t in TYPES if t.name not in ("none", "link")]  # words of their own elsewhere
    phases = {ph for t in TYPES for ph in t.phases if ph not in ("free", "contact", "captured", "aligned")}
    pattern = re.compile(r"\b(" + "|".join(map(re.escape, names + sorted(phases))) + r")\b")
    found = []
    for p in sorted(SRC.rglob("*")):
        if p.suffix not in (".py", ".js", ".html", ".yaml") or "__pycache__" in p.parts:
            continue
        rel = str(p.relative_to(SRC))
        if rel.startswith("mechanism/") or rel == "config/mechanisms.py" or rel in _NAME_ALLOWED:
            continue
        for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
            if pattern.search(line):
                found.append(f"{rel}:{i}: {line.strip()}")
    assert not found, "mechanism type names outside sdhs.mechanism:\n" + "\n".join(found)
