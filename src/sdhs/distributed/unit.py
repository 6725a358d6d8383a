"""What the three unit processes share: their Model, executive, sockets, start and end.

Each unit (sdhs.distributed.dcu, scu, rig) reads the resolved scenario the supervisor wrote,
builds the same Model (:func:`unit_model`), prints ``ready`` and waits (bounded) for ``go T0``
on stdin (:func:`wait_go`), runs its step under its executive (:func:`unit_executive`,
:func:`run_unit`) and writes its final report (:func:`write_json`).
"""

from __future__ import annotations

import json
import os
import select
import socket
import sys
import time
from pathlib import Path

from sdhs.config.loader import load_scenario
from sdhs.model import Model, build_model
from sdhs.realtime.executive import Executive, ExecutiveConfig
from sdhs.realtime.os_tuning import OsTuning

READY_TIMEOUT_S = 120.0

#: The SCU's and the rig's bound on ticks beyond the scenario's steps (they normally end on the
#: DCU's "done" flag, which travels with the location and the command).
EXTRA_TICKS = 3000
UNIT_SETUP_NS = 50_000_000  #: a unit wakes this long before its tick 0 to set up its executive (OS tuning, memory lock)


def unit_model(scenario_path) -> Model:
    """The Model (with its HIL parts) of a resolved scenario YAML: every unit builds the same."""
    return build_model(load_scenario(str(scenario_path)), hil=True)


def executive_summary(summary: dict) -> dict:
    """The parts of an executive's summary a unit reports (its timing)."""
    keep = ("pacing", "period_ns", "n_ticks", "ticks_run", "ticks_skipped", "overruns", "overruns_by_compute", "halt_reason",
            "elapsed_ns", "release_latency_ns", "compute_ns", "cpu_ns", "os_tuning")
    return {k: summary.get(k) for k in keep}


def unit_executive(dt: float, n_ticks: int, lockstep: bool, t0_ns: int, rt_priority: int, health):
    """A unit's executive: ``afap`` in lockstep (the waits are in the step), else realtime with
    tick 0 at the absolute time ``t0_ns`` (the unit's phase) and, for ``rt_priority`` > 0,
    SCHED_FIFO at that priority, /dev/cpu_dma_latency held at 0 (idle CPUs poll, so a unit
    wakes with warm caches) and its memory locked as it is touched (mlockall with MCL_ONFAULT:
    nothing the loop uses can be paged out); what the OS refuses is reported in its summary; ``health``
    (:class:`sdhs.distributed.health.UnitHealth`) reads its per-tick record."""
    tuning = OsTuning() if lockstep or rt_priority <= 0 else OsTuning(fifo_priority=int(rt_priority), cpu_dma_latency_us=0,
                                                                       mlockall=True, mlock_on_fault=True)
    cfg = ExecutiveConfig(period_ns=int(round(dt * 1e9)), pacing="afap" if lockstep else "realtime",
                          start_at_ns=None if lockstep else t0_ns, freeze_gc=False, os_tuning=tuning)
    ex = Executive(cfg, n_ticks)
    health.bind(ex)
    return ex


def run_unit(ex, step, *resources) -> dict:
    """Run a unit's executive with its step; close its resources (recorder, publisher) however
    the run ends, so the recording stays readable."""
    try:
        return ex.run(step)
    finally:
        for r in resources:
            r.close()


def parse_address(text: str, field_name: str) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port); ValueError naming the option."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise ValueError(f"{field_name}: expected HOST:PORT (got {text!r})")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{field_name}: port must be an integer (got {port!r})") from None
    if not 0 < p < 65536:
        raise ValueError(f"{field_name}: port must be 1..65535 (got {p})")
    return host, p


def bind_udp(host: str, port: int) -> socket.socket:
    """A UDP socket bound to ``host:port`` (0: any free port) with a 1 MiB receive buffer; OSError if it cannot bind."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    s.bind((host, port))
    return s


def wait_go(wait: bool, timeout_s: float = READY_TIMEOUT_S) -> int:
    """Print 'ready' and, if ``wait``, block (bounded) for 'go T0_NS' on stdin; returns T0 (monotonic ns)."""
    print("ready", flush=True)
    if not wait:
        return time.monotonic_ns() + 10_000_000
    r, _, _ = select.select([sys.stdin], [], [], timeout_s)
    if not r:
        raise TimeoutError("no 'go' from the supervisor")
    line = sys.stdin.readline().split()
    if len(line) != 2 or line[0] != "go":
        raise RuntimeError(f"unexpected start line {line!r}")
    return int(line[1])


def sleep_until_ns(t_ns: int) -> None:
    """Sleep until the monotonic clock reaches ``t_ns`` (ns), in naps of at most 0.05 s; returns at once if it has."""
    while True:
        left = t_ns - time.monotonic_ns()
        if left <= 0:
            return
        time.sleep(min(left / 1e9, 0.05))


def write_json(path, data) -> None:
    """Write ``data`` as JSON to ``path`` atomically (a temporary file beside it, then renamed);
    values json cannot write (numpy scalars) are converted with ``float``."""
    p = Path(path)
    tmp = p.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=float))
    os.replace(tmp, p)
