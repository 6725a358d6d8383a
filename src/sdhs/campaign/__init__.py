"""Campaigns: many runs of one docking scenario over dispersed initial conditions and parameters,
on Dask distributed, with the capture envelope as the result (docs/campaign.md).

From Python::

    import sdhs.campaign
    runs = sdhs.campaign.run("paper-lateral")          # a preset, a YAML file or a CampaignSpec
    runs[["initial.relative.lateral_offset[0]", "captured", "peak_force_N"]]
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from sdhs.campaign.spec import CampaignError, CampaignSpec, base_mapping, check_keys, load_campaign, resolved_yaml

CAMPAIGN_FILE = "campaign.yaml"
SUMMARY_FILE = "summary.json"
KEEP = ("none", "failures", "all")


def is_campaign_folder(p: Path) -> bool:
    """True if ``p`` holds a campaign (its campaign.yaml)."""
    return (p / CAMPAIGN_FILE).is_file()


def prepare_out(out: Path, resume: bool, force: bool) -> None:
    """Check ``--out`` before any work: a new or empty folder; an earlier campaign folder only with
    ``--resume`` (to finish it) or ``--force`` (replaced whole); another non-empty folder only
    with ``--force``. CampaignError naming the option otherwise."""
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out: {out} is a file, not a folder")
    for parent in out.parents:
        if parent.exists() and not parent.is_dir():
            raise CampaignError(f"--out: {parent} is a file, so {out} cannot be made")
        if parent.exists():
            break
    if resume:
        if not is_campaign_folder(out):
            raise CampaignError(f"--resume: {out} holds no campaign to finish (no {CAMPAIGN_FILE})")
        return
    if out.is_dir() and any(out.iterdir()):
        if not force:
            what = "an earlier campaign" if is_campaign_folder(out) else "files that are not a campaign"
            raise CampaignError(f"--out: {out} holds {what}; --resume finishes a campaign, --force replaces the folder")
        shutil.rmtree(out)


def run(spec: str | CampaignSpec, client=None, out: str | Path | None = None, *, workers: int | None = None,
        scheduler: str | None = None, resume: bool = False, force: bool = False, keep_telemetry: str = "none",
        quiet: bool = True, announce=None):
    """Run a campaign and return its runs as a pandas DataFrame (one row per run, by run id).

    ``spec``: a preset name, a YAML path or a :class:`CampaignSpec`. ``client``: a
    ``distributed.Client`` to use (else a LocalCluster of ``workers`` processes is started and
    closed, or ``scheduler``'s cluster is used). ``out``: the campaign folder (else a temporary
    one, removed). The DataFrame's ``attrs["summary"]`` is summary.json.
    """
    import tempfile

    import pandas as pd

    tmp = None
    if out is None:
        tmp = tempfile.mkdtemp(prefix="sdhs-campaign-")
        out = Path(tmp) / "campaign"
    try:
        summary = execute(spec, Path(out), client=client, workers=workers, scheduler=scheduler, resume=resume,
                          force=force, keep_telemetry=keep_telemetry, quiet=quiet, announce=announce)
        df = pd.read_parquet(Path(out) / "runs.parquet")
        df.attrs["summary"] = summary
        return df
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def execute(spec: str | CampaignSpec, out: Path, *, client=None, workers: int | None = None, scheduler: str | None = None,
            resume: bool = False, force: bool = False, keep_telemetry: str = "none", quiet: bool = False,
            announce=None, report: bool = True) -> dict:
    """The whole campaign into ``out``: checks, cluster, cases, rows, summary.json, report. Returns the summary."""
    from sdhs.campaign import sampling
    from sdhs.campaign.analysis import campaign_summary
    from sdhs.campaign.runner import Engine, Store, WarmUp, _Progress, schema, start_client, warm_up

    say = announce or (lambda line: None)
    folder = None
    if isinstance(spec, str):
        spec, folder = load_campaign(spec)
    if keep_telemetry not in KEEP:
        raise CampaignError(f"--keep-telemetry: must be one of {', '.join(KEEP)} (got {keep_telemetry!r})")
    base = base_mapping(spec, folder)
    check_keys(spec, base)
    text = resolved_yaml(spec, base)
    prepare_out(out, resume, force)
    if resume:
        old = (out / CAMPAIGN_FILE).read_text()
        if old != text:
            raise CampaignError(f"--resume: {out}/{CAMPAIGN_FILE} is another campaign (its spec or base scenario changed); "
                                "start it in a new folder")
    out.mkdir(parents=True, exist_ok=True)
    (out / CAMPAIGN_FILE).write_text(text)
    t_warm = warm_up(base)  # compile (or load) the kernels here once: the workers then load them
    own = client is None
    cluster = None
    if own:
        client, cluster, n = start_client(workers, scheduler, quiet)
    else:
        n = len(client.scheduler_info().get("workers", {})) or 1
    try:
        link = getattr(client, "dashboard_link", None)
        if link:
            say(f"dask dashboard: {link}")
        client.register_plugin(WarmUp(base), name="sdhs-warm-up")
        store = Store.open(out, schema(spec), resume)
        progress = _Progress(quiet)
        keep_dir = str(out / "telemetry") if keep_telemetry != "none" else None
        engine = Engine(client, spec, base, store, n, keep_dir, keep_telemetry, progress)
        t0 = time.perf_counter()
        done0 = len(store.rows)
        result = None
        try:
            if spec.method == "grid":
                engine(sampling.grid_cases(spec))
            elif spec.method == "monte_carlo":
                engine(sampling.mc_cases(spec))
            elif spec.method == "boundary":
                result = {"boundary": sampling.boundary(spec, engine, _captured)}
            else:
                result = {"worst_case": sampling.worst_case(spec, engine)}
        finally:
            progress.close()
            store.consolidate()
        wall = time.perf_counter() - t0
        summary = campaign_summary(spec, store.out / "runs.parquet", result or {}, wall=wall, workers=n,
                                   scheduler=scheduler or ("local" if own else "given client"),
                                   runs_new=len(store.rows) - done0, warm_up_s=t_warm)
        (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2, allow_nan=False, default=str))
        if report:
            from sdhs.campaign.report import write_campaign_report

            write_campaign_report(out)
        return summary
    finally:
        if own:
            client.close()
            if cluster is not None:
                cluster.close()


def _captured(row: dict):
    if row.get("error") is not None:
        return None
    return bool(row.get("captured"))


__all__ = ["run", "execute", "CampaignSpec", "CampaignError", "load_campaign"]
