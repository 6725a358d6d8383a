"""`sdhs run` and `sdhs scenario`: run a scenario into a results folder; list and show presets."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, Interrupted, RunFailed, app, check_out_dir
from sdhs.cli.compiling import compile_notice

_T_IMPORT = time.perf_counter()

scenario_app = typer.Typer(help="List and show the scenario presets shipped with sdhs.", no_args_is_help=True)
app.add_typer(scenario_app, name="scenario")


@scenario_app.command("list")
def scenario_list() -> None:
    """Print the names of the presets (usable as SCENARIO in `sdhs run`)."""
    from sdhs.config.loader import preset_names, scenario_source

    for name in preset_names():
        data, _ = scenario_source(name)
        print(f"{name:28s} {data.get('description', '')}")


@scenario_app.command("show")
def scenario_show(name: str = typer.Argument(..., metavar="NAME", help="preset name or YAML path")) -> None:
    """Print a scenario resolved (every default written out) as YAML."""
    from sdhs.config.loader import ScenarioError, load_scenario, scenario_yaml

    try:
        print(scenario_yaml(load_scenario(name)), end="")
    except ScenarioError as e:
        raise BadInput(str(e)) from None


@app.command("run")
def run(
    scenario: str = typer.Argument(..., metavar="SCENARIO", help="a scenario YAML file, or the name of a preset (see `sdhs scenario list`)"),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="results folder (default: results/NAME)"),
    set_: list[str] = typer.Option([], "--set", metavar="KEY=VALUE", help="override a scenario key: key.path=value (YAML value); repeatable"),
    loop: Optional[str] = typer.Option(None, "--loop", metavar="ideal|hil", help="how to close the loop (overrides run.loop)"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="print only the results folder"),
    force: bool = typer.Option(False, "--force", help="replace --out even if it is a non-empty folder that is not an sdhs results folder"),
    report: bool = typer.Option(True, "--report/--no-report", help="draw figures/ and report.html (--no-report: not now; `sdhs report DIR` draws them later)"),
) -> None:
    """Run a scenario and write the results folder (scenario.yaml, telemetry.parquet, summary.json, ...).

    The folder appears when complete; an earlier results folder at --out is replaced whole."""
    from sdhs.config.loader import ScenarioError, load_scenario

    if loop is not None:
        if loop not in ("ideal", "hil"):
            raise BadInput(f"--loop: must be 'ideal' or 'hil' (got {loop!r})")
        set_ = list(set_) + [f"run.loop={loop}"]
    try:
        spec = load_scenario(scenario, set_)
    except ScenarioError as e:
        raise BadInput(str(e)) from None

    from sdhs.model import ModelError
    from sdhs.pipeline import execute

    out_dir = out if out is not None else Path("results") / spec.name
    check_out_dir(out_dir, force=force)
    try:
        with compile_notice(f"`sdhs run` with the {spec.run.loop} loop", "75 s" if spec.run.loop == "hil" else "35 s"):
            result = execute(spec, out_dir, t_start=_T_IMPORT, quiet=quiet, report=report)
    except ModelError as e:
        raise BadInput(str(e)) from None
    except KeyboardInterrupt:
        raise Interrupted(f"no results written; {out_dir} is as it was") from None
    if not quiet:
        print(result.headline)
    print(f"results: {out_dir}")
    if result.failure:
        raise RunFailed(result.failure)
