"""`sdhs dcu`, `sdhs scu`, `sdhs rig`, `sdhs hil`: the distributed HIL units and their supervisor."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, Interrupted, RunFailed, app, check_out_dir
from sdhs.cli.compiling import compile_notice

_PACING = "lockstep (wait for each tick's input) or realtime (1 kHz, newest input)"


def _pacing(p: str) -> str:
    if p not in ("lockstep", "realtime"):
        raise BadInput(f"--pacing: must be 'lockstep' or 'realtime' (got {p!r})")
    return p


def _faults(items):
    from sdhs.distributed.faults import parse_faults

    try:
        return parse_faults(list(items))
    except ValueError as e:
        raise BadInput(str(e)) from None


def _addr(text, name):
    from sdhs.distributed.unit import parse_address

    try:
        return parse_address(text, name)
    except ValueError as e:
        raise BadInput(str(e)) from None


def _rt(n: int) -> int:
    if not 0 <= n <= 99:
        raise BadInput(f"--rt-priority: must be 0 (none) or a SCHED_FIFO priority 1..99 (got {n})")
    return n


def _watchdog(n: int) -> int:
    if n < 1:
        raise BadInput(f"--watchdog: must be >= 1 (got {n})")
    return n


# options the three units share (one definition each, so their --help agrees)
_SCENARIO_OPT = typer.Option(None, "--scenario", metavar="YAML", help="resolved scenario (as `sdhs hil` writes it)")
_PACING_OPT = typer.Option("lockstep", "--pacing", help=_PACING)
_HOST_OPT = typer.Option("127.0.0.1", "--host", help="address to bind")
_PUBLISH_OPT = typer.Option(0, "--publish-port", help="telemetry publisher port (0: any)")
_WAIT_GO_OPT = typer.Option(False, "--wait-go", help="print 'ready', then wait for 'go T0_NS' on stdin")
_RT_OPT = typer.Option(0, "--rt-priority", metavar="N", help="realtime pacing: SCHED_FIFO priority 1..99, CPU wake-up latency 0 (/dev/cpu_dma_latency) and memory locked (mlockall) (0: none of them; refused -> reported)")


def _record_opt(unit: str):
    return typer.Option(Path(f"{unit}.arrows"), "--record", help=f"crash-safe recording of the {unit}'s rows")


def _final_opt(unit: str):
    return typer.Option(Path(f"{unit}.json"), "--final", help="final report (state, link statistics, faults)")


def _scenario_file(path: Optional[Path]) -> Path:
    if path is None:
        raise BadInput("--scenario: a resolved scenario YAML file is required (as `sdhs hil` writes it)")
    if not path.is_file():
        raise BadInput(f"--scenario: no such file {path}")
    return path


def _bind_error(e: OSError, rdt_port: int, http_port: int) -> str:
    """The one line for a port the virtual box could not bind, naming its option."""
    import errno

    text = e.strerror or str(e)
    option, port = ("--http-port", http_port) if "http_port" in text else ("--rdt-port", rdt_port)
    line = text.replace("rdt_server.http_port: ", "").replace("rdt_server.rdt_port: ", "")
    hint = ""
    if e.errno == errno.EACCES and 0 < port < 1024:
        hint = f"; ports below 1024 need root: choose {option} 8080 (any port from 1024 up), or 0 for a free one"
    elif e.errno == errno.EADDRINUSE:
        hint = f"; the port is in use: choose another with {option} (0: a free one)"
    return f"{option}: {line}{hint}"


@app.command("rig")
def rig_cmd(
    hold_wrench: Optional[str] = typer.Option(None, "--hold-wrench", metavar="FX,FY,FZ,TX,TY,TZ", help="serve this constant wrench (N, N m) as an ATI Net F/T box, platform at home"),
    host: str = _HOST_OPT,
    rdt_port: int = typer.Option(49152, "--rdt-port", help="RDT (UDP) port for --hold-wrench"),
    http_port: int = typer.Option(80, "--http-port", help="HTTP calibration port for --hold-wrench (0: any free port)"),
    counts_per_force: float = typer.Option(1e6, "--counts-per-force", help="RDT counts per N"),
    counts_per_torque: float = typer.Option(1e6, "--counts-per-torque", help="RDT counts per N m"),
    duration: Optional[float] = typer.Option(None, "--duration", metavar="S", help="stop after S seconds (default: until Ctrl-C)"),
    scenario: Optional[Path] = _SCENARIO_OPT,
    pacing: str = _PACING_OPT,
    port: int = typer.Option(49170, "--port", help="UDP port for the SCU's commands (HIL mode)"),
    dcu: str = typer.Option("127.0.0.1:49171", "--dcu", metavar="HOST:PORT", help="where the sensor samples go"),
    scu: str = typer.Option("127.0.0.1:49173", "--scu", metavar="HOST:PORT", help="where the platform status goes"),
    scu_sample: Optional[str] = typer.Option(None, "--scu-sample", metavar="HOST:PORT", help="where a copy of the sensor samples goes (the SCU's safe stop measures the mechanism's state)"),
    record: Path = _record_opt("rig"),
    final: Path = _final_opt("rig"),
    publish_port: int = _PUBLISH_OPT,
    fault: list[str] = typer.Option([], "--fault", metavar="KIND[=VALUE][@T[:S]]", help="faults the rig injects: nan-sample@T, saturate@T; on its samples to the DCU delay[-sample]=MS@T[:S], jitter[-sample]=MS[@T[:S]] (other kinds accepted and ignored)"),
    wait_go_: bool = _WAIT_GO_OPT,
    rt_priority: int = _RT_OPT,
) -> None:
    """The virtual docking simulator: --hold-wrench serves a constant wrench over RDT; with --scenario it is the HIL rig."""
    if hold_wrench is not None:
        from sdhs.net.rdt_server import serve_hold_wrench

        def ready(server):
            print(f"rig: ready rdt {server.rdt_port} http {server.http_port}", flush=True)

        try:
            serve_hold_wrench(hold_wrench, host=host, rdt_port=rdt_port, http_port=http_port, counts_per_force=counts_per_force,
                              counts_per_torque=counts_per_torque, duration_s=duration, on_ready=ready)
        except ValueError as e:
            raise BadInput(str(e)) from None
        except OSError as e:
            raise BadInput(_bind_error(e, rdt_port, http_port)) from None
        return
    from sdhs.distributed.rig import run_rig

    run_rig(_scenario_file(scenario), host, port, _addr(dcu, "--dcu"), _addr(scu, "--scu"), _pacing(pacing), record, final,
            _faults(fault), wait_go_, publish_port, _rt(rt_priority),
            None if scu_sample is None else _addr(scu_sample, "--scu-sample"))


@app.command("scu")
def scu_cmd(
    scenario: Optional[Path] = _SCENARIO_OPT,
    pacing: str = _PACING_OPT,
    host: str = _HOST_OPT,
    port: int = typer.Option(49172, "--port", help="UDP port for the DCU's locations"),
    status_port: int = typer.Option(49173, "--status-port", help="UDP port for the platform's status"),
    sample_port: int = typer.Option(49174, "--sample-port", help="UDP port for the sensor's samples (the safe stop's measurement)"),
    rig: str = typer.Option("127.0.0.1:49170", "--rig", metavar="HOST:PORT", help="where the commands go (platform)"),
    record: Path = _record_opt("scu"),
    final: Path = _final_opt("scu"),
    publish_port: int = _PUBLISH_OPT,
    fault: list[str] = typer.Option([], "--fault", metavar="KIND[=VALUE][@T[:S]]", help="faults the SCU injects: stall-scu=MS@T (other kinds accepted and ignored: `sdhs hil` passes each unit the whole list)"),
    watchdog: int = typer.Option(20, "--watchdog", help="missing periods that trip the location watchdog"),
    wait_go_: bool = _WAIT_GO_OPT,
    rt_priority: int = _RT_OPT,
) -> None:
    """The servo control unit: location -> IK -> limiter -> leg commands; stops safely on faults (parks, or holds and unloads after contact)."""
    from sdhs.distributed.scu import run_scu

    run_scu(_scenario_file(scenario), host, port, status_port, _addr(rig, "--rig"), _pacing(pacing), record, final,
            _faults(fault), wait_go_, publish_port, _watchdog(watchdog), _rt(rt_priority), sample_port)


@app.command("dcu")
def dcu_cmd(
    scenario: Optional[Path] = _SCENARIO_OPT,
    pacing: str = _PACING_OPT,
    host: str = _HOST_OPT,
    port: int = typer.Option(49171, "--port", help="UDP port for the rig's sensor samples"),
    scu: str = typer.Option("127.0.0.1:49172", "--scu", metavar="HOST:PORT", help="where the locations go"),
    record: Path = _record_opt("dcu"),
    final: Path = _final_opt("dcu"),
    publish_port: int = _PUBLISH_OPT,
    fault: list[str] = typer.Option([], "--fault", metavar="KIND[=VALUE][@T[:S]]", help="faults the DCU injects: on its locations packet-loss=F, outage=S@T, duplicate=F, reorder=F, corrupt=F, delay[-location]=MS@T[:S], jitter[-location]=MS[@T[:S]]; stall=MS@T (other kinds accepted and ignored)"),
    watchdog: int = typer.Option(20, "--watchdog", help="missing periods that trip the sensor watchdog"),
    wait_go_: bool = _WAIT_GO_OPT,
    rt_priority: int = _RT_OPT,
) -> None:
    """The dynamics calculation unit (DCU): sensor sample -> virtual bodies -> location q."""
    from sdhs.distributed.dcu import run_dcu

    run_dcu(_scenario_file(scenario), host, port, _addr(scu, "--scu"), _pacing(pacing), record, final, _faults(fault),
            wait_go_, publish_port, _watchdog(watchdog), _rt(rt_priority))


@app.command("hil")
def hil_cmd(
    scenario: str = typer.Argument(..., metavar="SCENARIO", help="a scenario YAML file or a preset name"),
    out: Optional[Path] = typer.Option(None, "--out", metavar="DIR", help="results folder (default: results/NAME-distributed)"),
    pacing: str = typer.Option("lockstep", "--pacing", help=_PACING),
    duration: Optional[float] = typer.Option(None, "--duration", metavar="S", help="override run.duration"),
    set_: list[str] = typer.Option([], "--set", metavar="KEY=VALUE", help="override a scenario key; repeatable"),
    fault: list[str] = typer.Option([], "--fault", metavar="KIND[=VALUE][@T_S[:S]]", help="packet-loss=F, outage=S@T, nan-sample@T, saturate@T, kill-dcu@T, duplicate=F, reorder=F, corrupt=F; delay=MS@T[:S] and jitter=MS[@T[:S]] (extra latency on the sample and location links; -sample, -location: one of them), stall=MS@T (the DCU; stall-scu: the SCU); repeatable (realtime pacing; docs/distributed.md)"),
    monitor: bool = typer.Option(False, "--monitor", help="start the live monitor on the units' telemetry"),
    monitor_wait: float = typer.Option(0.0, "--monitor-wait", metavar="S", help="with --monitor: hold the start until a browser has the page open, at most S seconds (<= 60)"),
    host: str = typer.Option("127.0.0.1", "--host", help="address of every unit"),
    rt_priority: int = typer.Option(80, "--rt-priority", metavar="N", help="realtime pacing: the units' SCHED_FIFO priority 1..99, with CPU wake-up latency 0 (/dev/cpu_dma_latency) and memory locked (mlockall) (0: none of them); what the OS refuses is reported in summary.json"),
    force: bool = typer.Option(False, "--force", help="replace --out even if it is a non-empty folder that is not an sdhs results folder"),
    report: bool = typer.Option(True, "--report/--no-report", help="draw figures/ and report.html (--no-report: not now; `sdhs report DIR` draws them later)"),
) -> None:
    """Distributed HIL: rig, SCU and DCU as processes over UDP; writes the results folder.

    The folder appears when the run has ended; an earlier results folder at --out is replaced whole."""
    from sdhs.config.loader import ScenarioError, load_scenario
    from sdhs.model import ModelError

    pacing = _pacing(pacing)
    faults = _faults(fault)
    if not 0.0 <= monitor_wait <= 60.0:
        raise BadInput(f"--monitor-wait: must be 0..60 seconds (got {monitor_wait:g})")
    if faults and pacing == "lockstep":
        raise BadInput("--fault: faults are injected with --pacing realtime (lockstep waits for every tick's input)")
    sets = list(set_)
    if duration is not None:
        if not duration > 0:
            raise BadInput(f"--duration: must be > 0 (got {duration})")
        sets.append(f"run.duration={duration}")
    try:
        spec = load_scenario(scenario, sets)
    except ScenarioError as e:
        raise BadInput(str(e)) from None
    from sdhs.distributed.supervisor import run_distributed

    out_dir = out if out is not None else Path("results") / f"{spec.name}-distributed"
    check_out_dir(out_dir, force=force)
    from sdhs.report import write_report
    from sdhs.telemetry.results import staged

    not_started = None
    try:
        with staged(out_dir) as stage:  # the folder appears at out_dir when the run has ended
            try:
                with compile_notice("`sdhs hil`", "85 s"):
                    res = run_distributed(spec, stage, pacing=pacing, faults=faults, monitor=monitor, host=host,
                                          rt_priority=_rt(rt_priority), monitor_wait_s=monitor_wait if monitor else 0.0)
            except TimeoutError as e:  # a unit did not start: its log in DIR/units/ says why (kept)
                not_started = e
            else:
                if report:
                    write_report(stage)  # figures/ and report.html, as `sdhs run` writes them
    except ModelError as e:
        raise BadInput(str(e)) from None
    except KeyboardInterrupt:
        raise Interrupted(f"the units were stopped; no results written; {out_dir} is as it was") from None
    if not_started is not None:
        raise RunFailed(f"{not_started}; see {out_dir / 'units'}")
    print(res.headline)
    print(f"results: {out_dir}")
    if res.failure:
        raise RunFailed(res.failure)
