"""`sdhs compare`: the paper's Fig. 7 overlay of two runs and its error metrics (docs/report.md)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, app, check_out_dir


def _labels(text: str) -> tuple[str, str]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise BadInput(f"--labels: must be two comma-separated names, e.g. simulation,test (got {text!r})")
    return parts[0], parts[1]


@app.command("compare")
def compare(
    run_a: Path = typer.Argument(..., metavar="RUN_DIR_A", help="reference results folder ('simulation', usually the ideal run)"),
    run_b: Path = typer.Argument(..., metavar="RUN_DIR_B", help="results folder compared with it ('test', usually the hil run)"),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="output folder (default: RUN_DIR_B/compare)"),
    labels: str = typer.Option("simulation,test", "--labels", metavar="A,B", help="names of the two runs in the figure and tables"),
    align: str = typer.Option("auto", "--align", help="time alignment: auto (first contact if both runs have one, else t = 0), contact, start"),
    max_lag: Optional[float] = typer.Option(None, "--max-lag", metavar="S", help="largest time shift searched, s (default: half the shorter run)"),
    json_out: bool = typer.Option(False, "--json", help="print compare.json instead of a table"),
) -> None:
    """Compare two runs on the paper's Fig 7 panels: RMS/peak errors, time shift, energy, restitution."""
    lab = _labels(labels)
    if max_lag is not None and not (math.isfinite(max_lag) and max_lag > 0):
        raise BadInput(f"--max-lag: must be > 0 (got {max_lag:g})")
    if align not in ("auto", "contact", "start"):
        raise BadInput(f"--align: must be auto, contact or start (got {align!r})")

    if out is not None:
        check_out_dir(out)
    from sdhs.report.compare import compare_runs
    from sdhs.telemetry.results import RunFolderError

    try:
        res = compare_runs(run_a, run_b, out_dir=out, labels=lab, align_mode=align, max_lag_s=max_lag)
    except RunFolderError as e:
        raise BadInput(str(e)) from None
    except ValueError as e:
        msg = str(e)
        for field, opt in (("align:", "--align:"), ("labels:", "--labels:"), ("max_lag_s:", "--max-lag:")):
            if msg.startswith(field):
                msg = opt + msg[len(field):]
        raise BadInput(msg) from None
    except OSError as e:
        raise BadInput(f"--out: cannot write {e.filename or out} ({e.strerror or e})") from None

    if json_out:
        print(json.dumps(res.doc, indent=2))
        return
    _print_table(res.doc)
    print(f"compare: {res.paths['compare.html'].parent}")


def _fmt(v, unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}{(' ' + unit) if unit else ''}"
    return str(v)


def _print_table(doc: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    la, lb = doc["a"]["label"], doc["b"]["label"]
    t = Table(title=f"Fig. 7: {la} (A) vs {lb} (B); {doc['alignment']['note']}")
    for c in ("panel", "RMS error", "peak error", f"peak {la}", f"peak {lb}", "time shift", "r"):
        t.add_column(c, justify="left" if c == "panel" else "right", no_wrap=True)
    for key, p in doc["panels"].items():
        if p.get("reason"):
            t.add_row(f"({key}) {p['column']}", p["reason"], "", "", "", "", "")
            continue
        u = p["unit"]
        sh = p.get("time_shift") or {}
        t.add_row(
            f"({key}) {p['column']}",
            _fmt(p.get("rms_error"), u),
            _fmt(p.get("peak_error"), u),
            _fmt((p.get("peak_a") or {}).get("value"), u),
            _fmt((p.get("peak_b") or {}).get("value"), u),
            _fmt(sh.get("shift_s"), "s") if sh.get("shift_s") is not None else (sh.get("reason") or "-"),
            "-" if sh.get("correlation") is None else f"{sh['correlation']:.4f}",
        )
    con = Console(width=None if sys.stdout.isatty() else 132)
    con.print(t)
    en = doc["energy"]["terms_J"]
    for k in ("initial_kinetic_J", "dissipated_total_J", "work_in_total_J", "final_kinetic_J", "residual_J"):
        v = en.get(k) or {}
        con.print(f"{k}: A {_fmt(v.get('a'), 'J')}, B {_fmt(v.get('b'), 'J')}, B - A {_fmt(v.get('b_minus_a'), 'J')}")
    lj = doc["energy"]["loop_injected_J"]
    if lj.get("a") is not None or lj.get("b") is not None:
        con.print(f"E_loop injected: A {_fmt(lj.get('a'), 'J')}, B {_fmt(lj.get('b'), 'J')}")
    rs = doc["restitution"]
    line = f"restitution ({rs['method']}): A {_fmt(rs.get('a'))}, B {_fmt(rs.get('b'))}, B - A {_fmt(rs.get('b_minus_a'))}"
    if rs.get("reason"):
        line += f" ({rs['reason']})"
    con.print(line)
    if rs.get("meaning"):
        con.print(f"  {rs['meaning']}")
