"""The virtual docking simulator ("rig") as a process: platform (servo model) -> FK ->
mechanism -> sensor, one :func:`sdhs.units.rig.rig_tick` per tick.

Receives the SCU's commands (through :mod:`sdhs.distributed.platform_adapter`, which runs the
platform state machine), sends each tick's sensor sample to the DCU as a sample frame
(:mod:`sdhs.net.sample`) and a status to the SCU.

``sdhs rig --hold-wrench`` instead serves a constant wrench as an ATI Net F/T box
(:func:`sdhs.net.rdt_server.serve_hold_wrench`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from sdhs._kernel_cache import freeze_kernels
from sdhs.distributed.faults import DelayLine, FaultLog
from sdhs.distributed.health import UnitHealth
from sdhs.distributed.links import ArrayDecoder, CommandMessage
from sdhs.distributed.platform_adapter import PlatformAdapter
from sdhs.distributed.safety import PlatformStateMachine
from sdhs.distributed.unit import (
    EXTRA_TICKS,
    UNIT_SETUP_NS,
    bind_udp,
    executive_summary,
    run_unit,
    sleep_until_ns,
    unit_executive,
    unit_model,
    wait_go,
    write_json,
)
from sdhs.dynamics import outputs
from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.mechanism import types as mechanism_types
from sdhs.mechanism.slots import NDISS, NTEL
from sdhs.model import Model, make_data, scenario_of
from sdhs.model.model import RIG_LEGDOT, RIG_LEGS, RIG_SENSOR, RWS_REL
from sdhs.net import packets
from sdhs.net import wire
from sdhs.net.sample import NSAMPLE, SAMPLE_SCHEMA, SM_P, SM_R, SM_REL, SM_SCU_STOPPING, SM_W, SOURCE_RIG
from sdhs.net.sequence import health_columns
from sdhs.platform.leg_commands import location_to_leg_commands
from sdhs.platform.limits import LIM_LENGTH_MAX, LIM_LENGTH_MIN, LIM_SPEED_MAX, LS_CMD, LS_V, LS_Y
from sdhs.realtime.timing import latency_stats
from sdhs.sensor.ft_sensor import SAT_ANY, SP_SAT
from sdhs.telemetry.recorder import StreamRecorder
from sdhs.telemetry.stream import Publisher
from sdhs.units.entry import entry_point
from sdhs.units.rig import check_legs, rig_row, rig_tick

LINKS = ("command",)  #: the links the rig receives (health columns, sdhs.distributed.health)
RIG_HEAD = ["k", "t", "code", "platform_state", "platform_fault_bits"]


def rig_mechanism_columns(m: Model) -> tuple[list[str], list[str]]:
    """Names of the mechanism's NDISS energy accumulators (dissipated, then the drives' work in)
    and its telemetry values (docs/telemetry.md)."""
    kind = mechanism_types.by_code(m.mech_code)
    names = outputs.column_names(kind.dissipation, kind.telemetry_names, kind.drives)
    return names[outputs.C_DISS : outputs.C_DISS + NDISS], names[outputs.C_TEL : outputs.C_TEL + NTEL]


def rig_record_columns(m: Model) -> list[str]:
    """The rig's row: tick, platform state, the mechanism's energy terms and telemetry (under
    the names of docs/telemetry.md: ``phase``, ``captured``, ...), actual and applied legs, the
    true wrench, the actual plate pose, flags, the end-to-end delay, then its health columns."""
    diss, tel = rig_mechanism_columns(m)
    return (
        RIG_HEAD + diss + ["stored"] + tel
        + [f"leg_act_{i}" for i in range(6)] + [f"legdot_act_{i}" for i in range(6)]
        + [f"leg_cmd_applied_{i}" for i in range(6)]
        + [f"F_S_S_true_{a}" for a in "xyz"] + [f"M_S_S_true_{a}" for a in "xyz"]
        + [f"p_GP_G_act_{a}" for a in "xyz"] + ["phi_act_alpha", "phi_act_beta", "phi_act_gamma"]
        + ["servo_flags", "sensor_flags", "e2e_delay_ns"]
        + health_columns(LINKS)
    )  # fmt: skip


def e2e_limit_ns(m: Model) -> int:
    """The end-to-end delay (sensor sample -> leg command applied) above which the rig alarms:
    ``hil.max_e2e_delay_ms``, default two steps (the loop's order has one: a sample sent in rig
    tick k drives the legs from rig tick k+1; docs/distributed.md)."""
    h = scenario_of(m).hil
    ms = h.max_e2e_delay_ms if h.max_e2e_delay_ms is not None else 2e3 * m.dt
    return int(round(ms * 1e6))


class E2eMonitor:
    """End-to-end delay of each newly applied command: recorded per tick, alarmed above the limit.

    An alarm episode starts at the first command over the limit (one log entry) and ends after
    ``quiet`` consecutive commands within it; at most ``max_entries`` entries are logged, every
    exceedance is counted.
    """

    def __init__(self, limit_ns: int, n_ticks: int, log, quiet: int = 1000, max_entries: int = 20):
        self.limit_ns = int(limit_ns)
        self.values = np.full(n_ticks, -1, dtype=np.int64)
        self.log = log
        self.quiet = quiet
        self.max_entries = max_entries
        self.over = 0
        self.entries = 0
        self._in_episode = False
        self._ok_run = 0
        self.last_ns = 0

    def applied(self, k: int, t: float, delay_ns: int) -> None:
        """Record the delay ``delay_ns`` (ns) of the command newly applied in tick k (time t, s);
        count it and log an alarm at the start of an episode if it is over the limit."""
        self.last_ns = delay_ns
        if 0 <= k < self.values.size:
            self.values[k] = delay_ns
        if delay_ns > self.limit_ns:
            self.over += 1
            self._ok_run = 0
            if not self._in_episode:
                self._in_episode = True
                if self.entries < self.max_entries:
                    self.entries += 1
                    self.log.alarm(t, f"end-to-end delay {delay_ns * 1e-6:.2f} ms > {self.limit_ns * 1e-6:.2f} ms "
                                      "(hil.max_e2e_delay_ms, the delay the stability analysis assumed)")
        else:
            self._ok_run += 1
            if self._ok_run >= self.quiet:
                self._in_episode = False

    def summary(self) -> dict:
        v = self.values[self.values >= 0]
        return {"limit_ns": self.limit_ns, "measured": int(v.size), "over_limit": int(self.over),
                "alarms_logged": int(self.entries), "stats_ns": latency_stats(v)}


def warm_rig(m: Model) -> None:
    """Call the rig's kernels once on a scratch Data (numba compiles or loads them)."""
    d = make_data(m)
    legs = np.array(m.home_legs, dtype=float)
    rig_tick(m, d, legs.copy(), np.zeros(6), m.dt)
    b = np.zeros(packets.STATUS.size, dtype=np.uint8)
    wire.pack_status(b, 0, 0, 0, 0, 0, 0, d.rig[RIG_LEGS : RIG_LEGS + 6], d.rig[RIG_LEGDOT : RIG_LEGDOT + 6])
    ArrayDecoder(wire.decode_command, CommandMessage)  # loads the decoder
    check_legs(legs, legs, 0.0, 1.0, -1.0)
    rig_row(m, d, np.zeros(len(rig_record_columns(m))), 0, 0.0, 0, 0, 0, 0, True, legs, np.zeros(NTEL))
    q = np.zeros(6)
    q[:3] = m.home_p
    location_to_leg_commands(m.geo, m.lim, q, d.lim_state.copy(), np.zeros(d.pws.size), legs, np.zeros(d.rep.size))


def run_rig(scenario_path, host: str, port: int, dcu_addr, scu_addr, pacing: str, record_path, final_path,
            faults: list[dict], wait_for_go: bool, publish_port: int | None = None, rt_priority: int = 0,
            scu_sample_addr=None) -> int:
    """Run the rig process on the resolved scenario YAML ``scenario_path``; returns 0.

    Receives the SCU's commands on ``host:port`` (through :class:`PlatformAdapter`), sends each
    tick's sensor sample to ``dcu_addr`` (and to ``scu_sample_addr`` if given: the SCU measures
    the mechanism's state for its safe stop) and the platform status to ``scu_addr`` (host, port) and
    publishes its rows on ``publish_port`` (None or 0: any free port). ``pacing``: "lockstep" or
    "realtime" (``rt_priority`` > 0: the OS tuning of
    :func:`sdhs.distributed.unit.unit_executive`). ``faults``: the faults injected here
    (the sensor's nan-sample and saturate, the sample link's delay and jitter; other kinds are
    ignored); ``wait_for_go``: wait for 'go T0' on stdin.
    On a platform fault it parks the legs itself. Records its rows to ``record_path`` and writes
    its final report (discrete mechanism state, end, executive timing, links, faults, alarms,
    end-to-end delays, platform states) to ``final_path``. TimeoutError if ``wait_for_go`` and no
    'go' comes.
    """
    m = unit_model(scenario_path)
    d = make_data(m)
    dt = m.dt
    re = m.record_every
    lockstep = pacing == "lockstep"
    rig = d.rig
    tel = np.zeros(NTEL)
    legs_cmd = np.array(m.home_legs, dtype=float)
    rates_cmd = np.zeros(6)
    park_state = d.lim_state.copy()
    park_ws = np.zeros(d.pws.size)
    park_rep = np.zeros(d.rep.size)
    home_q = np.zeros(6)
    home_q[:3] = m.home_p
    R_to_cardan_yzx(np.array(m.home_R, dtype=float), home_q[3:6])
    lim = m.lim
    cols = rig_record_columns(m)
    kind = mechanism_types.by_code(m.mech_code)
    pub = Publisher(cols, source=SOURCE_RIG, host=host, port=publish_port or 0,
                    meta={"mechanism": kind.name, "phase_names": list(kind.phases)})
    log = FaultLog("rig", pub)
    sm = PlatformStateMachine(float(lim[LIM_LENGTH_MIN]), float(lim[LIM_LENGTH_MAX]), float(lim[LIM_SPEED_MAX]), dt,
                              np.array(m.home_legs), log)
    sock = bind_udp(host, port)
    adapter = PlatformAdapter(sock, scu_addr, sm, lockstep=lockstep)
    out = bind_udp(host, 0)
    packer = packets.FramePacker(SAMPLE_SCHEMA, SOURCE_RIG, NSAMPLE)
    # the sample link's extra latency (delay, jitter) on the DCU's samples; the SCU's copy is the
    # safe stop's own measurement and goes out at once
    line = DelayLine("sample", faults, packer.size, int(round(dt * 1e9)), out, seed=34567, log=log)
    sample = np.zeros(NSAMPLE)
    n_ticks = m.n_steps + EXTRA_TICKS
    rec = StreamRecorder(record_path, cols, meta={"unit": "rig"}, rows=n_ticks)  # one row per tick
    row = np.zeros(len(cols))
    health = UnitHealth(LINKS, [adapter.rx])
    i_health = len(cols) - len(health.columns)
    assert i_health == rig_row(m, make_data(m), row, 0, 0.0, 0, 0, 0, 0, True, legs_cmd, tel), \
        "rig_row and rig_record_columns disagree"
    nan_t = min([f["t"] for f in faults if f["kind"] == "nan-sample"], default=math.inf)
    sat_t = min([f["t"] for f in faults if f["kind"] == "saturate"], default=math.inf)
    sat = np.array([v if math.isfinite(v) else 1e6 for v in m.sensor[SP_SAT : SP_SAT + 6]])
    e2e = E2eMonitor(e2e_limit_ns(m), n_ticks, log)
    last_drive = [-1]  # seq of the last applied command
    st = {"code": 0, "end": "ticks exhausted", "ticks": 0, "parking_from_fault": False, "t_last_tick": 0.0,
          "caught_up": 0}
    warm_rig(m)  # compile (or load) the kernels before 'ready'
    tick = entry_point(rig_tick, m, d, legs_cmd, rates_cmd, 0.0)  # typed once (sdhs.units.entry)
    record = entry_point(rig_row, m, d, row, 0, 0.0, 0, 0, 0, 0, True, legs_cmd, tel)
    freeze_kernels()
    t0 = wait_go(wait_for_go)
    sleep_until_ns(t0 - UNIT_SETUP_NS)

    def step(k):
        t = k * dt
        drive, done = adapter.receive(k, t, rig[RIG_LEGS : RIG_LEGS + 6], rig[RIG_LEGDOT : RIG_LEGDOT + 6])
        if drive is not None and drive.seq != last_drive[0]:  # newly applied (a held one keeps its seq)
            last_drive[0] = drive.seq
            if drive.t_origin_ns and not lockstep:  # applied now, held over this tick
                e2e.applied(k, t, time.monotonic_ns() - drive.t_origin_ns)
        if done:
            st["end"] = adapter.end_reason
            line.flush()
            ex.request_stop()
            return
        if sm.state == packets.PlatformState.FAULT:
            if not st["parking_from_fault"]:
                # the platform's own parking: from the last applied command at the actual leg speeds
                st["parking_from_fault"] = True
                park_state[LS_Y : LS_Y + 6] = legs_cmd
                park_state[LS_V : LS_V + 6] = rig[RIG_LEGDOT : RIG_LEGDOT + 6]
                park_state[LS_CMD : LS_CMD + 6] = legs_cmd
            location_to_leg_commands(m.geo, m.lim, home_q, park_state, park_ws, legs_cmd, park_rep)
            rates_cmd[:] = park_state[LS_V : LS_V + 6]
        elif drive is not None:
            legs_cmd[:] = drive.legs
            rates_cmd[:] = drive.rates
        # the virtual world never loses time: ticks the executive skipped (overruns) run here first,
        # with the command held
        code = 0
        for kc in range(st["ticks"], k):
            code = tick(m, d, legs_cmd, rates_cmd, float(kc * dt + dt))
            st["caught_up"] += 1
            if code != 0:
                break
        if code == 0:
            code = tick(m, d, legs_cmd, rates_cmd, float(t + dt))
        sm.check_actual(rig[RIG_LEGS : RIG_LEGS + 6], t + dt)
        sm.after_tick(rig[RIG_LEGS : RIG_LEGS + 6], rig[RIG_LEGDOT : RIG_LEGDOT + 6], t + dt)
        sample[0] = k
        sample[1] = code
        sample[2] = rig[RIG_SENSOR]
        sample[3] = sm.state
        sample[4] = sm.fault_bits
        sample[SM_W : SM_W + 6] = d.w_meas
        if t + dt >= nan_t:
            sample[SM_W : SM_W + 6] = math.nan
        elif t + dt >= sat_t:
            sample[SM_W : SM_W + 6] = sat
            sample[2] = SAT_ANY
        sample[SM_P : SM_P + 3] = d.rig_p
        sample[SM_R : SM_R + 9] = d.rig_R.ravel()
        sample[SM_REL : SM_REL + 12] = d.rws[RWS_REL : RWS_REL + 12]
        sample[SM_SCU_STOPPING] = 1.0 if adapter.scu_stopping else 0.0
        now = time.monotonic_ns()
        frame = packer.pack(k, now, now, sample)
        line.release(now)  # the held-back samples now due (delay, jitter)
        line.send(frame, dcu_addr, t, now)
        if code != 0:  # the rig's end code must reach the DCU: what is held goes out now
            line.flush(now)
        try:
            if scu_sample_addr is not None:
                out.sendto(frame, scu_sample_addr)
        except OSError:
            pass
        adapter.send_status(k, now, rig[RIG_LEGS : RIG_LEGS + 6], rig[RIG_LEGDOT : RIG_LEGDOT + 6])
        # own row (mechanism telemetry only on the rows the in-process loop records)
        kk = k + 1
        record(m, d, row, int(k), float(t + dt), int(code), int(sm.state), int(sm.fault_bits), int(e2e.last_ns),
               bool(kk % re == 0 or code != 0), legs_cmd, tel)
        health.fill(row, i_health, k)
        rec.append(row)
        pub.publish(row, now)
        st["ticks"] = k + 1
        st["t_last_tick"] = t + dt
        if code != 0:
            st["code"] = int(code)
            st["end"] = f"rig end code {int(code)}"
            ex.request_stop()

    ex = unit_executive(dt, n_ticks, lockstep, t0, rt_priority, health)
    summary = run_unit(ex, step, rec, pub)
    write_json(final_path, {
        "unit": "rig", "md": d.md.tolist(), "aux": d.aux.tolist(), "end": st, "executive": executive_summary(summary),
        "links": {"command": adapter.rx.stats(), "status_sent": adapter.status_sent, "sample_injected": line.stats()},
        "faults": log.faults, "alarms": log.alarms, "e2e_delay": e2e.summary(), "states": sm.history, "fault_bits": sm.fault_bits,
        "fault_names": packets.FaultBits.describe(sm.fault_bits), "final_state": packets.PlatformState.NAMES[sm.state],
    })
    return 0

