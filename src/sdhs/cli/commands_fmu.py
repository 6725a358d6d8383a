"""`sdhs fmu export`: the DCU or the full-digital docking of a scenario as an FMI 2.0 co-simulation FMU."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, app, check_out_dir

fmu_app = typer.Typer(help="FMI 2.0 co-simulation units (FMUs) of sdhs for other tools (docs/fmi.md).", no_args_is_help=True)
app.add_typer(fmu_app, name="fmu")

KINDS = ("dcu", "docking")


@fmu_app.command("export")
def fmu_export(
    scenario: str = typer.Argument("paper", metavar="SCENARIO", help="a scenario YAML file, or the name of a preset (default: paper)"),
    kind: str = typer.Option(..., "--kind", metavar="dcu|docking", help="dcu: the wrench at the sensor in, the bodies and the platform location q out; docking: the full-digital docking, no inputs"),
    out: Optional[Path] = typer.Option(None, "--out", metavar="FILE.fmu", help="the FMU file (default: NAME-KIND.fmu)"),
    set_: list[str] = typer.Option([], "--set", metavar="KEY=VALUE", help="override a scenario key: key.path=value (YAML value); repeatable"),
) -> None:
    """Write an FMI 2.0 co-simulation FMU of a scenario (built with pythonfmu; it carries the
    resolved scenario). Running it needs a Python with sdhs installed (docs/fmi.md)."""
    from sdhs.config.loader import ScenarioError, load_scenario

    if kind not in KINDS:
        raise BadInput(f"--kind: must be dcu or docking (got {kind!r})")
    try:
        spec = load_scenario(scenario, set_)
    except ScenarioError as e:
        raise BadInput(str(e)) from None
    target = out if out is not None else Path(f"{spec.name}-{kind}.fmu")
    if target.suffix != ".fmu":
        raise BadInput(f"--out: must be a .fmu file (got {target})")
    if target.is_dir():
        raise BadInput(f"--out: {target} is a folder, not a file")
    if not target.exists():
        check_out_dir(target)  # under a file, or in a folder that cannot be written

    from sdhs.fmi.export import export_fmu
    from sdhs.model import ModelError

    try:
        path = export_fmu(spec, kind, target)
    except ModelError as e:
        raise BadInput(str(e)) from None
    except OSError as e:
        raise BadInput(f"--out: cannot write {target} ({e.strerror or e})") from None
    print(f"fmu: {path} ({kind}, scenario {spec.name})")
