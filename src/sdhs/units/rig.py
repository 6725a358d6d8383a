"""The virtual docking simulator ("rig") as a process: platform (servo model) -> FK ->
mechanism -> sensor, one :func:`sdhs.units.kernels.rig_tick` per tick.

Receives the SCU's commands (through :mod:`sdhs.units.platform_adapter`, which runs the
platform state machine), sends each tick's sensor sample to the DCU as a sample frame (ST01,
source 3, :data:`SAMPLE_COLUMNS`: the exact float64 sample, not int32 counts, so that the
distributed lockstep run equals the in-process one) and a status to the SCU.

``sdhs rig --hold-wrench`` instead serves a constant wrench as an ATI Net F/T box
(:func:`sdhs.net.rdt_server.serve_hold_wrench`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from sdhs.net import packets as P

SOURCE_RIG = 3
SAMPLE_COLUMNS = (
    ["k", "code", "sensor_flags", "state", "fault_bits"] + [f"w_meas_{i}" for i in range(6)]
    + [f"rig_p_{i}" for i in range(3)] + [f"rig_R_{i}" for i in range(9)] + [f"rel_{i}" for i in range(12)]
)  # fmt: skip
NSAMPLE = len(SAMPLE_COLUMNS)
SAMPLE_SCHEMA = P.schema_id_of(SAMPLE_COLUMNS)
SM_W = 5
SM_P = 11
SM_R = 14
SM_REL = 23


def decode_sample(data):
    f = P.unpack_frame(data)
    if f.source != SOURCE_RIG or f.schema_id != SAMPLE_SCHEMA or len(f.values) != NSAMPLE:
        raise P.PacketError("value", "sample: wrong source or schema")
    return f


LINKS = ("command",)  #: the links the rig receives (health columns, sdhs.units.health)
RIG_HEAD = ["k", "t", "code", "platform_state", "platform_fault_bits"]


def rig_mechanism_columns(mech) -> tuple[list[str], list[str]]:
    """Names of the mechanism's dissipation accumulators and telemetry values (docs/telemetry.md)."""
    from sdhs.dynamics import outputs as O
    from sdhs.mechanism.kernel import NDISS, NTEL

    names = O.column_names(mech.diss_names, mech.tel_names)
    return names[O.C_DISS : O.C_DISS + NDISS], names[O.C_TEL : O.C_TEL + NTEL]


def rig_record_columns(mech) -> list[str]:
    """The rig's row: tick, platform state, the mechanism's energy terms and telemetry (under
    the names of docs/telemetry.md: ``phase``, ``captured``, ...), actual and applied legs, the
    true wrench, the actual plate pose, flags, the end-to-end delay, then its health columns."""
    from sdhs.units.health import health_columns

    diss, tel = rig_mechanism_columns(mech)
    return (
        RIG_HEAD + diss + ["stored"] + tel
        + [f"leg_act_{i}" for i in range(6)] + [f"legdot_act_{i}" for i in range(6)]
        + [f"leg_cmd_applied_{i}" for i in range(6)]
        + [f"F_S_S_true_{a}" for a in "xyz"] + [f"M_S_S_true_{a}" for a in "xyz"]
        + [f"p_GP_G_act_{a}" for a in "xyz"] + ["phi_act_alpha", "phi_act_beta", "phi_act_gamma"]
        + ["servo_flags", "sensor_flags", "e2e_delay_ns"]
        + health_columns(LINKS)
    )  # fmt: skip


def e2e_limit_ns(system) -> int:
    """The end-to-end delay (sensor sample -> leg command applied) above which the rig alarms:
    ``hil.max_e2e_delay_ms``, default two steps (the loop's order has one: a sample sent in rig
    tick k drives the legs from rig tick k+1; docs/distributed.md)."""
    h = system.scenario.hil
    ms = h.max_e2e_delay_ms if h.max_e2e_delay_ms is not None else 2e3 * system.dt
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
        from sdhs.realtime.timing import latency_stats

        v = self.values[self.values >= 0]
        return {"limit_ns": self.limit_ns, "measured": int(v.size), "over_limit": int(self.over),
                "alarms_logged": int(self.entries), "stats_ns": latency_stats(v)}


def warm_rig(s, hs) -> None:
    """Call the rig's kernels once on scratch arrays (numba compiles or loads them)."""
    from sdhs.dynamics.outputs import Workspace
    from sdhs.loops.hil import new_rig_state
    from sdhs.mechanism.kernel import NTEL
    from sdhs.net import wire
    from sdhs.platform.leg_commands import location_to_leg_commands
    from sdhs.units.safety import ArrayDecoder, CommandMessage
    from sdhs.platform.limits import NREP
    from sdhs.units import kernels as U

    plat = hs.platform
    st = new_rig_state(s, hs)
    rig, rR, rws, aux, md = st.rig, st.rig_R, st.rws, st.aux, st.md
    wsp = Workspace()
    legs = np.array(plat.home_legs, dtype=float)
    U.rig_tick(hs.hp, s.bp, plat.geo, plat.sp, plat.fko, st.servo_state, rig, st.rig_p, rR, legs.copy(), np.zeros(6),
               s.mech.mtype, s.mech.mp, md, aux, wsp.mws, rws, hs.sensor.sp, st.sss, st.rng, s.dt, st.w_meas)
    b = np.zeros(P.STATUS.size, dtype=np.uint8)
    wire.pack_status(b, 0, 0, 0, 0, 0, 0, rig[U.RIG_LEGS : U.RIG_LEGS + 6], rig[U.RIG_LEGDOT : U.RIG_LEGDOT + 6])
    ArrayDecoder(wire.decode_command, CommandMessage)  # loads the decoder
    U.check_legs(legs, legs, 0.0, 1.0, -1.0)
    U.rig_row(np.zeros(len(rig_record_columns(s.mech))), 0, 0.0, 0, 0, 0, 0, True, s.mech.mtype, s.mech.mp, md, aux, rig,
              st.rig_p, rR, rws, wsp.mws, legs, np.zeros(NTEL))
    q = np.zeros(6)
    q[:3] = plat.home_p_GP_G
    location_to_leg_commands(plat.geo, plat.lim, q, plat.new_limiter_state(), np.zeros(160), legs, np.zeros(NREP))


def run_rig(scenario_path, host: str, port: int, dcu_addr, scu_addr, pacing: str, record_path, final_path,
            faults: list[dict], wait_for_go: bool, publish_port: int | None = None, rt_priority: int = 0) -> int:
    from sdhs.dynamics import layout as L  # noqa: F401
    from sdhs.math.rotations import R_to_cardan_yzx
    from sdhs.mechanism.kernel import NTEL
    from sdhs.platform.limits import LS_CMD, LS_V, LS_Y, NREP
    from sdhs.platform.leg_commands import location_to_leg_commands
    from sdhs.sensor.ft_sensor import SAT_ANY, SP_SAT
    from sdhs.telemetry.recorder import StreamRecorder
    from sdhs.telemetry.stream import Publisher
    from sdhs.units import kernels as U
    from sdhs.units.health import UnitHealth
    from sdhs.units.platform_adapter import PlatformAdapter
    from sdhs.units.safety import FaultLog, PlatformStateMachine
    from sdhs.units.supervisor import UNIT_SETUP_NS, EXTRA_TICKS, bind_udp, sleep_until_ns, run_unit, unit_executive, unit_system, wait_go, write_json

    s, hs = unit_system(scenario_path)
    plat = hs.platform
    dt = s.dt
    re = s.scenario.run.record_every
    lockstep = pacing == "lockstep"
    from sdhs.loops.hil import new_rig_state

    rs = new_rig_state(s, hs)
    aux, md, rig, rig_p, rig_R, rws = rs.aux, rs.md, rs.rig, rs.rig_p, rs.rig_R, rs.rws
    servo_state, sss, rng, w_meas = rs.servo_state, rs.sss, rs.rng, rs.w_meas
    from sdhs.dynamics.outputs import Workspace

    wsp = Workspace()
    tel = np.zeros(NTEL)
    legs_cmd = np.array(plat.home_legs, dtype=float)
    rates_cmd = np.zeros(6)
    park_state = plat.new_limiter_state()
    park_ws = np.zeros(160)
    park_rep = np.zeros(NREP)
    home_q = np.zeros(6)
    home_q[:3] = plat.home_p_GP_G
    R_to_cardan_yzx(np.array(plat.home_R_GP, dtype=float), home_q[3:6])

    cols = rig_record_columns(s.mech)
    pub = Publisher(cols, source=SOURCE_RIG, host=host, port=publish_port or 0)
    log = FaultLog("rig", pub)
    sm = PlatformStateMachine(plat.limits.length_min, plat.limits.length_max, plat.limits.speed_max, dt, plat.home_legs, log)
    sock = bind_udp(host, port)
    adapter = PlatformAdapter(sock, scu_addr, sm, lockstep=lockstep)
    out = bind_udp(host, 0)
    packer = P.FramePacker(SAMPLE_SCHEMA, SOURCE_RIG, NSAMPLE)
    sample = np.zeros(NSAMPLE)
    n_ticks = s.n_steps + EXTRA_TICKS
    rec = StreamRecorder(record_path, cols, meta={"unit": "rig"}, rows=n_ticks)  # one row per tick
    row = np.zeros(len(cols))
    health = UnitHealth(LINKS, [adapter.rx])
    i_health = len(cols) - len(health.columns)
    assert i_health == U.rig_row(row, 0, 0.0, 0, 0, 0, 0, True, s.mech.mtype, s.mech.mp, md, aux, rig, rig_p, rig_R, rws,
                                 wsp.mws, legs_cmd, tel), "rig_row and rig_record_columns disagree"
    nan_t = min([f["t"] for f in faults if f["kind"] == "nan-sample"], default=math.inf)
    sat_t = min([f["t"] for f in faults if f["kind"] == "saturate"], default=math.inf)
    sat = np.array([v if math.isfinite(v) else 1e6 for v in hs.sensor.sp[SP_SAT : SP_SAT + 6]])
    e2e = E2eMonitor(e2e_limit_ns(s), n_ticks, log)
    last_drive = [-1]  # seq of the last applied command
    st = {"code": 0, "end": "ticks exhausted", "ticks": 0, "parking_from_fault": False, "t_last_tick": 0.0,
          "caught_up": 0}
    warm_rig(s, hs)  # compile (or load) the kernels before 'ready'
    from sdhs._kernel_cache import freeze_kernels

    freeze_kernels()
    t0 = wait_go(wait_for_go)
    sleep_until_ns(t0 - UNIT_SETUP_NS)

    def step(k):
        t = k * dt
        drive, done = adapter.receive(k, t, rig[U.RIG_LEGS : U.RIG_LEGS + 6], rig[U.RIG_LEGDOT : U.RIG_LEGDOT + 6])
        if drive is not None and drive.seq != last_drive[0]:  # newly applied (a held one keeps its seq)
            last_drive[0] = drive.seq
            if drive.t_origin_ns and not lockstep:  # applied now, held over this tick
                e2e.applied(k, t, time.monotonic_ns() - drive.t_origin_ns)
        if done:
            st["end"] = adapter.end_reason
            ex.request_stop()
            return
        if sm.state == P.PlatformState.FAULT:
            if not st["parking_from_fault"]:
                # the platform's own parking: from the last applied command at the actual leg speeds
                st["parking_from_fault"] = True
                park_state[LS_Y : LS_Y + 6] = legs_cmd
                park_state[LS_V : LS_V + 6] = rig[U.RIG_LEGDOT : U.RIG_LEGDOT + 6]
                park_state[LS_CMD : LS_CMD + 6] = legs_cmd
            location_to_leg_commands(plat.geo, plat.lim, home_q, park_state, park_ws, legs_cmd, park_rep)
            rates_cmd[:] = park_state[LS_V : LS_V + 6]
        elif drive is not None:
            legs_cmd[:] = drive.legs
            rates_cmd[:] = drive.rates
        # the virtual world never loses time: ticks the executive skipped (overruns) run here first,
        # with the command held
        code = 0
        for kc in range(st["ticks"], k):
            code = U.rig_tick(hs.hp, s.bp, plat.geo, plat.sp, plat.fko, servo_state, rig, rig_p, rig_R, legs_cmd, rates_cmd,
                              s.mech.mtype, s.mech.mp, md, aux, wsp.mws, rws, hs.sensor.sp, sss, rng, kc * dt + dt, w_meas)
            st["caught_up"] += 1
            if code != 0:
                break
        if code == 0:
            code = U.rig_tick(hs.hp, s.bp, plat.geo, plat.sp, plat.fko, servo_state, rig, rig_p, rig_R, legs_cmd, rates_cmd,
                              s.mech.mtype, s.mech.mp, md, aux, wsp.mws, rws, hs.sensor.sp, sss, rng, t + dt, w_meas)
        sm.check_actual(rig[U.RIG_LEGS : U.RIG_LEGS + 6], t + dt)
        sm.after_tick(rig[U.RIG_LEGS : U.RIG_LEGS + 6], rig[U.RIG_LEGDOT : U.RIG_LEGDOT + 6], t + dt)
        sample[0] = k
        sample[1] = code
        sample[2] = rig[U.RIG_SENSOR]
        sample[3] = sm.state
        sample[4] = sm.fault_bits
        sample[SM_W : SM_W + 6] = w_meas
        if t + dt >= nan_t:
            sample[SM_W : SM_W + 6] = math.nan
        elif t + dt >= sat_t:
            sample[SM_W : SM_W + 6] = sat
            sample[2] = SAT_ANY
        sample[SM_P : SM_P + 3] = rig_p
        sample[SM_R : SM_R + 9] = rig_R.ravel()
        sample[SM_REL : SM_REL + 12] = rws[U.RWS_REL : U.RWS_REL + 12]
        now = time.monotonic_ns()
        try:
            out.sendto(packer.pack(k, now, now, sample), dcu_addr)
        except OSError:
            pass
        adapter.send_status(k, now, rig[U.RIG_LEGS : U.RIG_LEGS + 6], rig[U.RIG_LEGDOT : U.RIG_LEGDOT + 6])
        # own row (mechanism telemetry only on the rows the in-process loop records)
        kk = k + 1
        U.rig_row(row, k, t + dt, code, sm.state, sm.fault_bits, e2e.last_ns, kk % re == 0 or code != 0, s.mech.mtype,
                  s.mech.mp, md, aux, rig, rig_p, rig_R, rws, wsp.mws, legs_cmd, tel)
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
        "unit": "rig", "md": md.tolist(), "aux": aux.tolist(), "end": st, "executive": _timing(summary),
        "links": {"command": adapter.rx.stats(), "status_sent": adapter.status_sent},
        "faults": log.faults, "alarms": log.alarms, "e2e_delay": e2e.summary(), "states": sm.history, "fault_bits": sm.fault_bits,
        "fault_names": P.FaultBits.describe(sm.fault_bits), "final_state": P.PlatformState.NAMES[sm.state],
    })
    return 0


def _timing(summary: dict) -> dict:
    keep = ("pacing", "period_ns", "n_ticks", "ticks_run", "ticks_skipped", "overruns", "overruns_by_compute", "halt_reason",
            "elapsed_ns", "release_latency_ns", "compute_ns", "cpu_ns", "os_tuning")
    return {k: summary.get(k) for k in keep}
