"""`sdhs campaign`: many runs over dispersed initial conditions on Dask; the capture envelope."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, Interrupted, app

ACTIONS = ("list", "show", "report")


@app.command("campaign")
def campaign(
    target: str = typer.Argument(..., metavar="SPEC|list|show|report", help="a campaign YAML file or preset name to run; "
                                 "`list` the presets; `show NAME` one preset; `report DIR` remake a campaign folder's report"),
    name: Optional[str] = typer.Argument(None, metavar="[NAME|DIR]", help="for show: the preset; for report: the campaign folder"),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="the campaign folder (default: campaigns/NAME)"),
    workers: Optional[int] = typer.Option(None, "--workers", metavar="N", help="worker processes of the local cluster (default: one per CPU)"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS", help="use a running Dask cluster (tcp://HOST:PORT) instead of a local one"),
    resume: bool = typer.Option(False, "--resume", help="finish the campaign in --out: run only what has no row yet"),
    force: bool = typer.Option(False, "--force", help="replace a non-empty --out (an earlier campaign or other files)"),
    keep_telemetry: str = typer.Option("none", "--keep-telemetry", metavar="failures|all|none",
                                       help="also keep a normal results folder (telemetry/run-ID) of these runs"),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="no progress bar"),
    axes: Optional[str] = typer.Option(None, "--axes", metavar="KEY[,KEY]",
                                       help="for report: the one or two dispersed keys to draw the envelope over"),
) -> None:
    """Run a campaign: a base scenario, dispersed keys and a sampling method (grid, monte_carlo,
    boundary, worst_case), on a Dask LocalCluster or a running cluster (docs/campaign.md).

    Writes DIR/runs.parquet (one row per run, as the runs finish), campaign.yaml, summary.json,
    report.html and figures/. Exit 0 when every run ran (captured or not), 1 when some could not run.
    """
    from sdhs.campaign.spec import CampaignError, preset_names, preset_text

    if target in ACTIONS:
        if axes is not None and target != "report":
            raise BadInput(f"--axes: goes with `campaign report DIR`, not `campaign {target}`")
        if out is not None or workers is not None or scheduler or resume or force:
            raise BadInput(f"campaign {target}: takes no --out/--workers/--scheduler/--resume/--force")
        if target == "list":
            for n in preset_names():
                print(n)
            return
        if name is None:
            raise BadInput(f"campaign {target}: give {'a preset NAME' if target == 'show' else 'the campaign folder DIR'}")
        if target == "show":
            try:
                print(preset_text(name), end="")
            except CampaignError as e:
                raise BadInput(str(e)) from None
            return
        from sdhs.campaign.report import write_campaign_report

        try:
            print(f"report: {write_campaign_report(Path(name), axes.split(',') if axes else None)}")
        except CampaignError as e:
            raise BadInput(str(e)) from None
        return
    if axes is not None:
        raise BadInput("--axes: goes with `campaign report DIR` (remake the report of a finished campaign)")
    if name is not None:
        raise BadInput(f"campaign: unexpected argument {name!r} after the spec (options go with --)")
    if workers is not None and workers < 1:
        raise BadInput(f"--workers: must be >= 1 (got {workers})")
    if workers is not None and scheduler:
        raise BadInput("--workers: a --scheduler's cluster has its own workers; give one of them")
    from sdhs.campaign import execute
    from sdhs.campaign.spec import load_campaign

    try:
        spec, _folder = load_campaign(target)
    except CampaignError as e:
        raise BadInput(str(e)) from None
    out_dir = out if out is not None else Path("campaigns") / spec.name
    try:
        summary = execute(target, out_dir, workers=workers, scheduler=scheduler, resume=resume, force=force,
                          keep_telemetry=keep_telemetry, quiet=quiet, announce=print)
    except CampaignError as e:
        raise BadInput(str(e)) from None
    except KeyboardInterrupt:
        raise Interrupted(f"the rows so far are in {out_dir}/parts; --resume finishes the campaign") from None
    cap = summary["capture"]
    line = f"{spec.name}: {summary['runs']} runs ({summary['runs_this_session']} new) in {summary['wall_time_s']:.1f} s"
    if summary.get("runs_per_s"):
        line += f" ({summary['runs_per_s']:.1f} runs/s on {summary['workers']} workers)"
    if cap.get("p") is not None:
        line += (f"; captured {cap['captured']}/{cap['runs']} = {cap['p']:.3f} "
                 f"({100 * cap['confidence']:.0f} % interval {cap['low']:.3f}..{cap['high']:.3f})")
    if summary["runs_errored"]:
        line += f"; {summary['runs_errored']} did not run"
    print(line)
    print(f"results: {out_dir}")
    if summary["runs_errored"]:
        raise typer.Exit(1)
