"""`sdhs hil`: the distributed HIL run. Starts the rig, SCU and DCU as processes, releases them
together, injects the process-level faults (kill-dcu), stops them with bounded waits, merges
their recordings into the results folder (docs/distributed.md).

Data flow per tick k (UDP, 127.0.0.1 by default)::

    rig --sample frame (ST01, source 3: the exact f64 sample and the plate state)--> DCU
    DCU --Location SQ01 (q, twist; t_origin = the sample's time)--> SCU
    SCU --Command SC01 (legs, rates)--> rig (platform adapter) --Status SS01--> SCU

Each unit records its own rows into a crash-safe Arrow stream (``units/<name>.arrows``) and
writes ``units/<name>.json`` (final state, link statistics, faults) at its end; the supervisor
merges the rows by tick into the in-process HIL loop's columns.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdhs.config.loader import scenario_yaml
from sdhs.distributed.dcu import PC_COLUMNS, run_dcu, warm_dcu
from sdhs.distributed.faults import describe_fault, fault_arg
from sdhs.distributed.rig import rig_mechanism_columns, run_rig, warm_rig
from sdhs.distributed.scu import run_scu, warm_scu
from sdhs.distributed.unit import READY_TIMEOUT_S
from sdhs.dynamics import outputs
from sdhs.loops import hil as hil_loop
from sdhs.loops.result import END_KILLED, END_LOCKSTEP_TIMEOUT, RunResult, end_reason
from sdhs.loops.summary import failure_of, summarize
from sdhs.mechanism import types as mechanism_types
from sdhs.mechanism.slots import D_DRIVES, END_OUT_OF_STROKE
from sdhs.model import Model, build_model, make_data, platform_of
from sdhs.telemetry.results import SCENARIO_FILE, write_results
from sdhs.telemetry.recorder import read_stream_file

STOP_GRACE_S = 5.0


SUPERVISE_POLL_S = 0.05  #: the supervisor checks its units this often during a run
GO_LEAD_NS = 200_000_000  #: 'go T0': tick 0 this long after the supervisor sends it


def wait_for_monitor_client(url: str, timeout_s: float) -> bool:
    """Block until a browser is connected to the monitor at ``url`` (its /status.json lists a
    client) or ``timeout_s`` passes; True if one is."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url.rstrip("/") + "/status.json", timeout=1.0) as r:
                if json.loads(r.read()).get("clients"):
                    return True
        except (OSError, ValueError):
            pass
        time.sleep(0.1)
    return False


def host_steal_s() -> float | None:
    """CPU time the host has taken from this machine's CPUs since boot ("steal" of /proc/stat:
    time a virtual CPU wanted to run and the hypervisor ran something else); None if unknown."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if fields[0] == "cpu" and len(fields) > 8 else None
    except (OSError, ValueError, IndexError):
        return None


# ---- the supervisor ------------------------------------------------------------------------


def free_udp_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct UDP ports on ``host`` that the OS reports free (bound at once, then released:
    another process may take one before a unit binds it)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@dataclass
class HilRunOutcome:
    """A distributed run's outcome: its summary (summary.json), the results folder, the failure
    text (None if the run passed), a one-line headline and the units' exit codes by name."""

    summary: dict
    out_dir: Path
    failure: str | None
    headline: str
    processes: dict = field(default_factory=dict)


def _spawn(args: list[str], log_path: Path) -> subprocess.Popen:
    """Start a unit as its own command, `sdhs UNIT ARGS` (launch="exec"), in a session of its own."""
    log = open(log_path, "wb")
    try:
        return subprocess.Popen(
            [sys.executable, "-m", "sdhs", *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
            start_new_session=True,
        )
    finally:
        log.close()


#: the `sdhs rig|scu|dcu` option of each runner argument (launch="exec")
_OPTIONS = {"scenario_path": "--scenario", "host": "--host", "pacing": "--pacing", "record_path": "--record",
            "final_path": "--final", "rt_priority": "--rt-priority", "port": "--port", "dcu_addr": "--dcu",
            "scu_addr": "--scu", "scu_sample_addr": "--scu-sample", "status_port": "--status-port",
            "sample_port": "--sample-port", "rig_addr": "--rig", "publish_port": "--publish-port"}


def _unit_args(name: str, kwargs: dict) -> list[str]:
    """The command line `sdhs NAME ...` that runs a unit with the runner arguments ``kwargs``."""
    args = [name]
    for key, value in kwargs.items():
        if key == "faults":
            for f in value:
                args += ["--fault", fault_arg(f)]
        elif key == "wait_for_go":
            if value:
                args.append("--wait-go")
        else:
            args += [_OPTIONS[key], f"{value[0]}:{value[1]}" if isinstance(value, tuple) else str(value)]
    return args


class ForkedUnit:
    """A unit forked from this process (launch="fork"): it starts with the modules imported and
    the kernels loaded here (a unit started as a command spends about 2 s of CPU importing them).
    The child runs ``runner(**kwargs)`` in a session of its own, stdin and stdout pipes to this
    process (the 'ready' / 'go' lines), stderr to ``log_path``, and exits with its code (1 and the
    traceback in the log on an exception); it never returns into this process's code. Offers the
    part of subprocess.Popen the supervisor uses: pid, stdin, stdout, returncode, poll, wait."""

    def __init__(self, runner, kwargs: dict, log_path: Path):
        r_in, w_in = os.pipe()
        r_out, w_out = os.pipe()
        log_fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the unit
            code = 1
            try:
                os.setsid()
                os.dup2(r_in, 0)
                os.dup2(w_out, 1)
                os.dup2(log_fd, 2)
                for fd in (r_in, w_in, r_out, w_out, log_fd):
                    os.close(fd)
                signal.signal(signal.SIGINT, signal.default_int_handler)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                sys.stdin = open(0, "r", closefd=False)
                sys.stdout = open(1, "w", closefd=False)
                sys.stderr = open(2, "w", closefd=False)
                code = int(runner(**kwargs) or 0)
            except SystemExit as e:
                code = 0 if e.code is None else e.code if isinstance(e.code, int) else 1
            except BaseException:
                import traceback

                traceback.print_exc()
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                finally:
                    os._exit(code)
        os.close(r_in)
        os.close(w_out)
        os.close(log_fd)
        self.pid = pid
        self.stdin = os.fdopen(w_in, "wb")
        self.stdout = os.fdopen(r_out, "rb")
        self.returncode = None

    def poll(self):
        """The unit's exit code (negative: the signal that ended it), None while it runs."""
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Wait (at most ``timeout`` s; subprocess.TimeoutExpired after) for the unit to end; its exit code."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"unit {self.pid}", timeout)
            time.sleep(0.01)
        return self.returncode


def _wait_ready(procs: dict, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    pending = dict(procs)
    while pending:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError(f"units not ready within {timeout_s:g} s: {', '.join(pending)}")
        r, _, _ = select.select([p.stdout for p in pending.values()], [], [], min(left, 1.0))
        for name, p in list(pending.items()):
            if p.poll() is not None:
                raise RuntimeError(f"{name} exited with code {p.returncode} before it was ready")
            if p.stdout in r:
                line = p.stdout.readline().decode(errors="replace").strip()
                if line == "ready":
                    del pending[name]


def _stop(p, timeout_s: float) -> int:
    if p.poll() is None:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=5)
    return p.returncode


def run_distributed(spec, out_dir: Path, pacing: str = "lockstep", faults: list[dict] | None = None,
                    monitor: bool = False, host: str = "127.0.0.1", quiet: bool = True, rt_priority: int = 0,
                    monitor_wait_s: float = 0.0, launch: str = "fork") -> HilRunOutcome:
    """Run a scenario (a validated Scenario) through the three unit processes; write the results folder.

    ``launch``: "fork" (the units forked from this process, its kernels loaded) or "exec" (each
    unit its own `sdhs rig|scu|dcu` command, as on separate machines)."""
    if launch not in ("fork", "exec"):
        raise ValueError(f"launch: 'fork' or 'exec' (got {launch!r})")
    faults = list(faults or [])
    out_dir = Path(out_dir)
    units_dir = out_dir / "units"
    units_dir.mkdir(parents=True, exist_ok=True)
    scen_path = out_dir / SCENARIO_FILE
    scen_path.write_text(scenario_yaml(spec))
    # build here first: compiles (and caches) the kernels once, and gives row 0 and the summary
    m = build_model(spec, hil=True)
    for warm in (warm_dcu, warm_scu, warm_rig):  # one compile here; forked units have the kernels, commands load the cache
        warm(m)
    initial_row(m)
    ports = free_udp_ports(8, host)
    p_rig, p_dcu, p_scu, p_status, pub_dcu, pub_scu, pub_rig, p_scu_sample = ports
    units = {  # each unit's runner and its arguments beyond the common ones
        "rig": (run_rig, {"port": p_rig, "dcu_addr": (host, p_dcu), "scu_addr": (host, p_status),
                          "scu_sample_addr": (host, p_scu_sample), "publish_port": pub_rig}),
        "scu": (run_scu, {"port": p_scu, "status_port": p_status, "sample_port": p_scu_sample, "rig_addr": (host, p_rig),
                          "publish_port": pub_scu}),
        "dcu": (run_dcu, {"port": p_dcu, "scu_addr": (host, p_scu), "publish_port": pub_dcu}),
    }
    procs = {}
    monitor_proc = None
    t_start = time.monotonic()
    steal0 = host_steal_s()
    try:
        for name, (runner, own) in units.items():
            kwargs = {"scenario_path": scen_path, "host": host, "pacing": pacing, "record_path": units_dir / f"{name}.arrows",
                      "final_path": units_dir / f"{name}.json", "faults": faults, "wait_for_go": True,
                      "rt_priority": int(rt_priority), **own}
            log = units_dir / f"{name}.log"
            procs[name] = ForkedUnit(runner, kwargs, log) if launch == "fork" else _spawn(_unit_args(name, kwargs), log)
        _wait_ready(procs, READY_TIMEOUT_S)
        if monitor:
            from sdhs.monitor import start_monitor_process  # the monitor is a layer above
            from sdhs.monitor.server import CHILD_NICE

            # units under SCHED_FIFO preempt it anyway; without that, a lower priority protects them
            monitor_proc, url = start_monitor_process([(host, pub_dcu), (host, pub_scu), (host, pub_rig)], host=host, port=0,
                                                      nice=0 if pacing == "realtime" and rt_priority > 0 else CHILD_NICE)
            print(f"monitor: {url}", flush=True)
            if monitor_wait_s > 0:
                print(f"monitor: waiting up to {monitor_wait_s:g} s for a browser", flush=True)
                wait_for_monitor_client(url, monitor_wait_s)
        t0 = time.monotonic_ns() + GO_LEAD_NS
        for p in procs.values():
            p.stdin.write(f"go {t0}\n".encode())
            p.stdin.flush()
        kill_t = [f["t"] for f in faults if f["kind"] == "kill-dcu"]
        killed = None
        limit_s = max(30.0, 3.0 * spec.run.duration + 20.0) if pacing == "lockstep" else spec.run.duration + 20.0
        deadline = time.monotonic() + limit_s
        kill_at = t0 + int(min(kill_t) * 1e9) if kill_t else None
        while time.monotonic() < deadline:
            if all(p.poll() is not None for p in procs.values()):
                break
            now = time.monotonic_ns()
            if kill_at is not None and killed is None and now >= kill_at:
                t_sent = time.monotonic_ns()  # the kill's time: this process may run late after it
                os.killpg(procs["dcu"].pid, signal.SIGKILL)
                killed = (t_sent - t0) / 1e9
            # wake rarely (each wake-up of this process on the units' CPUs costs them cache), but
            # on time for a pending kill
            nap = SUPERVISE_POLL_S if kill_at is None or killed is not None else min(SUPERVISE_POLL_S, max(0.0, (kill_at - now) * 1e-9))
            time.sleep(nap)
        codes = {name: _stop(p, STOP_GRACE_S) for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=5)
            for s in (p.stdin, p.stdout):
                try:
                    s.close()
                except Exception:
                    pass
        if monitor_proc is not None:
            from sdhs.monitor import stop_monitor_process

            stop_monitor_process(monitor_proc)
    wall = time.monotonic() - t_start
    steal1 = host_steal_s()
    steal = steal1 - steal0 if steal0 is not None and steal1 is not None else None
    return merge_run(m, out_dir, pacing, faults, codes, killed, wall, steal)


# ---- merging the units' recordings ---------------------------------------------------------


def _read_unit(units_dir: Path, name: str):
    """(columns dict of arrays or None, final json or None): tolerant of a killed unit."""
    rows = None
    try:
        t = read_stream_file(units_dir / f"{name}.arrows")
        rows = {c: t.column(c).to_numpy() for c in t.column_names}
    except (ValueError, OSError):
        rows = None
    final = None
    try:
        final = json.loads((units_dir / f"{name}.json").read_text())
    except (OSError, ValueError):
        final = None
    return rows, final


def initial_row(m: Model) -> np.ndarray:
    """Row 0 of the HIL telemetry, as the in-process driver writes it."""
    row = np.zeros(hil_loop.NCOL_HIL)
    hil_loop.hil_initial(m, make_data(m), row)
    return row


def _by_tick(rows, k):
    """Index of the row of tick k in a unit's rows (the nearest earlier one if missing), or None."""
    if rows is None or len(rows["k"]) == 0:
        return None
    ks = rows["k"]
    i = int(np.searchsorted(ks, k, side="right")) - 1
    return max(i, 0)


def merge_rows(m: Model, dcu, scu, rig) -> np.ndarray:
    """The in-process HIL loop's telemetry (n_rows, NCOL_HIL) from the three units' rows."""
    diss_names, tel_names = rig_mechanism_columns(m)
    n = 0 if dcu is None else len(dcu["k"])
    data = np.zeros((n + 1, hil_loop.NCOL_HIL))
    data[0] = initial_row(m)
    if n:
        for i, name in enumerate(outputs.BASE_COLUMNS):
            data[1:, i] = dcu[name]
        data[1:, hil_loop.H_ELOOP] = dcu["E_loop"]
        data[1:, hil_loop.H_ACTIVE] = dcu["dcu_active"]
        for i, name in enumerate(PC_COLUMNS):  # the passivity controller's, in HIL_ROW's order from E_pc
            data[1:, hil_loop.H_EPC + i] = dcu[name]
    for j in range(n):
        k = int(dcu["k"][j])
        r = data[j + 1]
        ir = _by_tick(rig, k)
        if ir is not None:
            ediss = win = 0.0
            for i, name in enumerate(diss_names):
                r[outputs.C_DISS + i] = rig[name][ir]
                if i < D_DRIVES:
                    ediss += rig[name][ir]
                else:
                    win += rig[name][ir]
            stored = rig["stored"][ir]
            r[outputs.C_ESTORED] = stored
            r[outputs.C_EDISS] = ediss
            r[outputs.C_ETOTAL] = r[outputs.C_EKIN] + stored + ediss - win
            for i, name in enumerate(tel_names):
                r[outputs.C_TEL + i] = rig[name][ir]
            for i in range(6):
                r[hil_loop.H_LACT + i] = rig[f"leg_act_{i}"][ir]
            for i, a in enumerate("xyz"):
                r[hil_loop.H_WTRUE + i] = rig[f"F_S_S_true_{a}"][ir]
                r[hil_loop.H_WTRUE + 3 + i] = rig[f"M_S_S_true_{a}"][ir]
                r[hil_loop.H_QACT + i] = rig[f"p_GP_G_act_{a}"][ir]
            for i, a in enumerate(("alpha", "beta", "gamma")):
                r[hil_loop.H_QACT + 3 + i] = rig[f"phi_act_{a}"][ir]
            r[hil_loop.H_FLAGS + 1] = rig["servo_flags"][ir]
            r[hil_loop.H_FLAGS + 2] = rig["sensor_flags"][ir]
        iscu = _by_tick(scu, k)
        if iscu is not None:
            for i in range(6):
                r[hil_loop.H_QCMD + i] = scu[f"q_cmd_{i}"][iscu]
                r[hil_loop.H_LCMD + i] = scu[f"leg_cmd_{i}"][iscu]
            r[hil_loop.H_FLAGS] = scu["limiter_flags"][iscu]
    return data


def _platform_check(m: Model, rig) -> dict:
    """The platform's safety figures of a run from the rig's rows.

    ``within_stroke``: every applied leg command inside the soft stroke (the limiter's
    guarantee: ``stroke_margin`` inside [length_min, length_max]) and every actual leg strictly
    inside the mechanical end stops, which lie ``servo.end_stop_*`` beyond the stroke. The servo
    follows its command with overshoot; the soft stroke's margin is its bound
    (docs/platform.md), so an actual leg stays inside the hard stroke [length_min, length_max]
    (``legs_within_hard_stroke``; how far one passed it: ``leg_beyond_stroke_m``, 0 if none).
    """
    plat = platform_of(m)
    lim = plat.limits
    servo = plat.servo
    if rig is None or len(rig["k"]) == 0:
        return {"rows": 0}
    legs = np.stack([rig[f"leg_act_{i}"] for i in range(6)], axis=1)
    rates = np.stack([rig[f"legdot_act_{i}"] for i in range(6)], axis=1)
    cmds = np.stack([rig[f"leg_cmd_applied_{i}"] for i in range(6)], axis=1)
    cmds_ok = bool(cmds.min() >= lim.soft_length_min - 1e-9 and cmds.max() <= lim.soft_length_max + 1e-9)
    legs_ok = bool(legs.min() > servo.end_stop_min and legs.max() < servo.end_stop_max)
    beyond = max(0.0, float(lim.length_min - legs.min()), float(legs.max() - lim.length_max))
    return {
        "rows": int(legs.shape[0]),
        "leg_min_m": float(legs.min()),
        "leg_max_m": float(legs.max()),
        "leg_cmd_min_m": float(cmds.min()),
        "leg_cmd_max_m": float(cmds.max()),
        "leg_speed_max_m_s": float(np.abs(rates).max()),
        "stroke_min_m": float(lim.length_min),
        "stroke_max_m": float(lim.length_max),
        "stroke_margin_m": float(lim.stroke_margin),
        "end_stop_min_m": float(servo.end_stop_min),
        "end_stop_max_m": float(servo.end_stop_max),
        "speed_limit_m_s": float(lim.speed_max),
        # the servo's speed for commands within the limit, held one tick each (a rig that caught
        # up skipped ticks applied one command over several: faster, up to the valve's limit)
        "leg_speed_bound_m_s": servo.speed_bound(float(lim.speed_max)),
        "servo_speed_max_m_s": float(servo.speed_max),
        "commands_within_stroke": cmds_ok,
        "legs_within_end_stops": legs_ok,
        "leg_beyond_stroke_m": beyond,
        "legs_within_hard_stroke": beyond == 0.0,
        "within_stroke": cmds_ok and legs_ok,
        "final_legs_m": [float(v) for v in legs[-1]],
        "home_legs_m": [float(v) for v in plat.home_legs],
    }


def _platform_at_rest(rig, rest_speed: float = 1e-3) -> bool:
    """True if every actual leg rate of the rig's last row is within ``rest_speed`` (m/s)."""
    if rig is None or len(rig["k"]) == 0:
        return False
    return all(abs(float(rig[f"legdot_act_{i}"][-1])) <= rest_speed for i in range(6))


def merge_run(m: Model, out_dir: Path, pacing: str, faults: list[dict], codes: dict, killed, wall: float,
              host_steal: float | None = None) -> HilRunOutcome:
    """Merge the units' recordings and final reports in ``out_dir/units`` into the results folder
    ``out_dir`` (telemetry in the in-process HIL loop's columns, summary with its ``distributed``
    section, faults, alarms, verdict) and return the outcome.

    ``codes``: the units' exit codes by name; ``killed``: time (s after tick 0) the DCU was
    killed, or None; ``wall``: the run's wall time (s); ``host_steal``: CPU time (s) the
    hypervisor took during the run, or None. A killed unit's missing rows or report are tolerated.
    """
    units_dir = Path(out_dir) / "units"
    dcu, dcu_f = _read_unit(units_dir, "dcu")
    scu, scu_f = _read_unit(units_dir, "scu")
    rig, rig_f = _read_unit(units_dir, "rig")
    data = merge_rows(m, dcu, scu, rig)
    cols = hil_loop.hil_columns(m)
    dcu_end = (dcu_f or {}).get("end", {})
    code = int(dcu_end.get("code", END_KILLED if dcu_f is None else 0))
    steps = int(dcu_end.get("steps", int(dcu["k"][-1]) + 1 if dcu is not None and len(dcu["k"]) else 0))
    kind = mechanism_types.by_code(m.mech_code)
    md = np.array(rig_f["md"]) if rig_f else m.md0.copy()
    dst = np.array(dcu_f["dst"]) if dcu_f else make_data(m).dst
    res = RunResult(m, cols, data, steps, code, end_reason(code, kind.end_reasons), wall,
                    {"md": md, "x": None, "dst": dst, "e_loop": float(dcu_end.get("e_loop", 0.0)),
                     "runaway": dcu_end.get("runaway")})
    summary = summarize(res)
    summary["loop"] = "distributed"
    summary["hil"] = hil_loop.hil_summary(res)
    all_faults = []
    for f in (dcu_f, scu_f, rig_f):
        if f:
            all_faults += f.get("faults", [])
    if killed is not None:
        all_faults.append({"t": killed, "source": "supervisor", "reason": "injected: DCU process killed"})
    all_faults.sort(key=lambda f: f["t"])
    alarms = sorted([dict(a, severity=1) for f in (dcu_f, scu_f, rig_f) if f for a in f.get("alarms", [])], key=lambda a: a["t"])
    plat = _platform_check(m, rig)
    scu_end = (scu_f or {}).get("end", {})
    links = {
        "sample_rig_to_dcu": {"sent": int((rig_f or {}).get("end", {}).get("ticks", 0)), **((dcu_f or {}).get("links", {}).get("sample", {})),
                              "injected": (rig_f or {}).get("links", {}).get("sample_injected", {})},
        "location_dcu_to_scu": {"sent": int(dcu_end.get("sent", 0)), **((scu_f or {}).get("links", {}).get("location", {})),
                                "injected": (dcu_f or {}).get("links", {}).get("location_injected", {})},
        "command_scu_to_rig": {"sent": int(scu_end.get("ticks", 0)), **((rig_f or {}).get("links", {}).get("command", {}))},
        "status_rig_to_scu": {"sent": int((rig_f or {}).get("links", {}).get("status_sent", 0)), **((scu_f or {}).get("links", {}).get("status", {}))},
    }
    for v in links.values():
        v.setdefault("received", 0)
    t_fault = all_faults[0]["t"] if all_faults else None
    t_park = scu_end.get("t_park")
    t_stop = scu_end.get("t_detect")
    stop = dict((scu_f or {}).get("safe_stop") or {})
    rig_code = int(((rig_f or {}).get("end") or {}).get("code", 0))
    mech_ok = rig_code != END_OUT_OF_STROKE
    rest = _platform_at_rest(rig)
    summary["distributed"] = {
        "pacing": pacing,
        "faults_injected": [dict(f, description=describe_fault(f)) for f in faults],
        "stalls": [dict(s, unit=name) for name, f in (("dcu", dcu_f), ("scu", scu_f)) for s in (f or {}).get("stalls", [])],
        "exit_codes": codes,
        "wall_time_s": wall,
        "host_steal_s": host_steal,  # CPU time the hypervisor took from this VM during the run (both CPUs)
        "timing": {name: (f or {}).get("executive") for name, f in (("dcu", dcu_f), ("scu", scu_f), ("rig", rig_f))},
        "overruns": {name: ((f or {}).get("executive") or {}).get("overruns") for name, f in (("dcu", dcu_f), ("scu", scu_f), ("rig", rig_f))},
        "e2e_delay": (rig_f or {}).get("e2e_delay"),
        "links": links,
        "ends": {"dcu": dcu_end, "scu": scu_end, "rig": (rig_f or {}).get("end")},
        "platform": plat,
        "platform_states": (rig_f or {}).get("states"),
        "platform_final_state": (rig_f or {}).get("final_state"),
        "platform_fault_bits": (rig_f or {}).get("fault_names"),
        "safe_stop": {"t_first_fault_s": t_fault, "t_stop_s": t_stop, "t_parking_s": t_park,
                      "action": stop.get("action", "none"), "description": stop.get("description"),
                      "states": stop.get("states", []), "contact_seen": stop.get("contact_seen"),
                      "unloaded": stop.get("unloaded"), "wrench_at_fault": stop.get("wrench_at_fault"),
                      "wrench_last": stop.get("wrench_last"), "held_because": stop.get("held_because"),
                      "settled": bool(scu_end.get("settled", False)) and rest,
                      "commands_settled": bool(scu_end.get("settled", False)), "platform_at_rest": rest,
                      "mechanism_within_stroke": mech_ok,
                      "latency_s": (t_stop - t_fault) if (t_stop is not None and t_fault is not None) else None},
    }
    summary["faults"] = all_faults
    summary["alarms"] = alarms
    failure = None
    if all_faults:
        if not plat.get("within_stroke", False):
            failure = ("unsafe: a leg command left the stroke" if not plat.get("commands_within_stroke", False)
                       else "unsafe: a leg reached its end stop")
            verdict = "unsafe"
        elif not mech_ok:
            failure = "unsafe: the mechanism's buffer left its stroke during the safe stop"
            verdict = "unsafe"
        elif t_stop is not None:
            what = stop.get("description") or "parked"
            if not rest:
                what += "; the platform was still moving at the end"
            verdict = f"safe stop: {all_faults[0]['source']}: {all_faults[0]['reason']} at t = {all_faults[0]['t']:.3f} s; {what}"
            failure = f"stopped on a fault: {all_faults[0]['source']}: {all_faults[0]['reason']}"
        else:
            verdict = f"fault: {all_faults[0]['source']}: {all_faults[0]['reason']} at t = {all_faults[0]['t']:.3f} s"
            failure = verdict
    else:
        failure = failure_of(res, summary)
        verdict = "failed" if failure else "ok"
    summary["verdict"] = verdict
    summary["failure"] = failure
    if all_faults:  # the fault ended the run: the end reason names it (the mechanism's end kept beside)
        f0 = all_faults[0]
        summary["end"]["mechanism_reason"] = summary["end"]["reason"]
        summary["end"]["reason"] = f"stopped on a fault: {f0['source']}: {f0['reason']} at t = {f0['t']:.3f} s"
    out_dir = Path(out_dir)
    name = summary["name"]
    write_results(out_dir, m.source.tobytes().decode(), cols, data, summary,
                  {"scenario": name, "loop": "distributed", "mechanism": mechanism_types.by_code(m.mech_code).name})
    lk = links["location_dcu_to_scu"]
    headline = (f"{name}: distributed {pacing}, {steps} ticks in {wall:.2f} s wall, {summary['end']['reason']}; "
                f"location link lost {lk.get('lost', 0)}, faults {len(all_faults)}; verdict: {verdict}")
    return HilRunOutcome(summary, out_dir, failure, headline, codes)
