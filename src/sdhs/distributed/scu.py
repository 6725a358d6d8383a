"""The servo control unit (SCU) as a process: location q -> (compensation) -> IK -> limiter ->
leg commands, one :func:`sdhs.units.scu.scu_tick` per tick.

Safety (docs/distributed.md): every command comes out of the limiter, so it is inside the
stroke, speed and acceleration limits. A missing location holds the last valid pose; after
the watchdog's periods (default 20) without one, or when the DCU reports frozen bodies, or
the platform reports a fault, the SCU stops safely (:class:`sdhs.distributed.safety.SafeStop`),
by the mechanism's state that it measures itself (the sensor's samples come to it too): before
any contact it parks (the home pose through the same limiter, mode ``parking``); after contact
it holds the pose, unloads the mechanism by following the measured wrench compliantly, then
retracts and parks, or stays holding when the mechanism holds the plate or the wrench cannot be
measured. It never resumes by itself.
"""

from __future__ import annotations

import math
import time

import numpy as np

from sdhs._kernel_cache import freeze_kernels
from sdhs.distributed.faults import FaultLog, Stalls
from sdhs.distributed.health import UnitHealth
from sdhs.distributed.links import ArrayDecoder, LinkReceiver, LocationMessage, StatusMessage, sample_message
from sdhs.distributed.platform_adapter import FLAG_STOPPING
from sdhs.distributed.safety import SafeStop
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
from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.model import Model, make_data, scenario_of
from sdhs.net import packets
from sdhs.net import wire
from sdhs.net.sample import NSAMPLE, SAMPLE_SCHEMA, SM_SENSOR, SM_W, SOURCE_RIG, SOURCE_SCU
from sdhs.platform.limits import LS_V
from sdhs.sensor.ft_sensor import SAT_ANY
from sdhs.net.sequence import health_columns
from sdhs.telemetry.recorder import StreamRecorder
from sdhs.telemetry.stream import Publisher
from sdhs.units.entry import entry_point
from sdhs.units.scu import ADM_DRIFT, ADM_R, ADM_T, ADM_VMAX, ADM_WMAX, NADM, comply_location, scu_tick

LINKS = ("location", "status", "sample")  #: the links the SCU receives (health columns, sdhs.distributed.health)
SCU_HEAD = ["k", "t", "mode", "limiter_flags", "stop_state"] + [f"q_cmd_{i}" for i in range(6)] + [f"leg_cmd_{i}" for i in range(6)] + [
    f"rate_cmd_{i}" for i in range(6)
]


def scu_record_columns() -> list[str]:
    """The SCU's row: tick, time, mode, limiter flags, the safe stop's state (an index of
    :data:`STOP_STATES`), the commanded location q (6), leg lengths (6) and leg rates (6), then
    its health columns."""
    return SCU_HEAD + health_columns(LINKS)


STOP_STATES = ("armed", "parking", "holding", "unloading", "retracting", "held", "held_fixed")
STOP_INDEX = {name: i for i, name in enumerate(STOP_STATES)}
DCU_FROZEN = 1
FLAG_DONE = 2
STALE_NS = 50_000_000
PHASE_NS = 600_000  #: realtime: the SCU's ticks are released this long after the rig's (after the DCU's)


def warm_scu(m: Model) -> None:
    """Call the SCU's kernel once on a scratch Data (numba compiles or loads it)."""
    b = np.zeros(packets.COMMAND.size, dtype=np.uint8)
    wire.pack_command(b, 0, 0, 0, 0, 0, np.zeros(6), np.zeros(6))
    ArrayDecoder(wire.decode_location, LocationMessage)  # loads the decoders
    ArrayDecoder(wire.decode_status, StatusMessage)
    d = make_data(m)
    z = np.zeros(6)
    scu_tick(m, d, np.array(m.plan_q[0], dtype=float), z, z, True)
    comply_location(m, d, z, np.zeros(NADM), np.array(m.plan_q[0], dtype=float), np.zeros(6), np.zeros(6))
    ArrayDecoder(wire.decode_frame, sample_message(NSAMPLE), (SAMPLE_SCHEMA, SOURCE_RIG))


def stop_admittance(spec) -> np.ndarray:
    """The compliant following's parameters (sdhs.units.scu ADM_*) from ``hil.safe_stop``."""
    adm = np.zeros(NADM)
    adm[ADM_T] = 1.0 / spec.unload_damping[0]
    adm[ADM_R] = 1.0 / spec.unload_damping[1]
    adm[ADM_VMAX], adm[ADM_WMAX] = spec.unload_speed_max
    return adm


def run_scu(scenario_path, host: str, port: int, status_port: int, rig_addr, pacing: str, record_path, final_path,
            faults: list[dict], wait_for_go: bool, publish_port: int | None = None, watchdog_periods: int = 20,
            rt_priority: int = 0, sample_port: int | None = None) -> int:
    """Run the SCU process on the resolved scenario YAML ``scenario_path``; returns 0.

    Receives the DCU's locations on ``host:port``, the platform status on ``host:status_port``
    and the sensor's samples on ``host:sample_port`` (None or 0: any free port, i.e. none), sends the leg commands to ``rig_addr`` (host, port) and publishes its
    rows on ``publish_port`` (None or 0: any free port). ``pacing``: "lockstep" or "realtime"
    (``rt_priority`` > 0: the OS tuning of :func:`sdhs.distributed.unit.unit_executive`).
    ``faults``: the SCU's stalls are injected here (other kinds are ignored); ``wait_for_go``: wait for 'go T0'
    on stdin; ``watchdog_periods``: missing periods that trip the location and status watchdogs.
    Stops safely (:class:`sdhs.distributed.safety.SafeStop`) on a tripped location watchdog, a
    frozen DCU or a platform fault (the last: parks, as the platform itself does). Records
    its rows to ``record_path`` and writes its final report (end, executive timing, link
    statistics, faults) to ``final_path``. TimeoutError if ``wait_for_go`` and no 'go' comes.
    """
    m = unit_model(scenario_path)
    d = make_data(m)
    dt = m.dt
    lockstep = pacing == "lockstep"
    q = np.array(m.plan_q[0], dtype=float)
    tw = np.zeros(6)
    tw_prev = np.zeros(6)
    zero6 = np.zeros(6)
    legs_cmd, rates_cmd = d.legs_cmd, d.rates_cmd
    home_legs = m.home_legs
    home_q = np.zeros(6)
    home_q[:3] = m.home_p
    R_to_cardan_yzx(np.array(m.home_R, dtype=float), home_q[3:6])

    cols = scu_record_columns()
    pub = Publisher(cols, source=SOURCE_SCU, host=host, port=publish_port or 0)
    log = FaultLog("scu", pub)
    sock = bind_udp(host, port)
    rx = LinkReceiver("location", sock, ArrayDecoder(wire.decode_location, LocationMessage), stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
    ssock = bind_udp(host, status_port)
    srx = LinkReceiver("status", ssock, ArrayDecoder(wire.decode_status, StatusMessage), stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
    buf = bytearray(packets.COMMAND.size)
    buf_u8 = np.frombuffer(buf, dtype=np.uint8)
    wsock = bind_udp(host, sample_port or 0)
    wrx = LinkReceiver("sample", wsock, ArrayDecoder(wire.decode_frame, sample_message(NSAMPLE), (SAMPLE_SCHEMA, SOURCE_RIG)),
                       stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
    wv = wrx.decode.message.values
    w_S = np.zeros(6)
    spec = scenario_of(m).hil
    stop = SafeStop(spec.safe_stop, spec.trigger_force)
    adm = stop_admittance(spec.safe_stop)
    q_stop = np.zeros(6)  # the pose the safe stop commands (held, then moved compliantly)
    tw_stop = np.zeros(6)
    q_next = np.zeros(6)
    home_p = np.array(m.home_p, dtype=float)
    wf = [0.0, 0.0]
    health = UnitHealth(LINKS, [rx, srx, wrx])
    i_health = len(SCU_HEAD)
    n_ticks = m.n_steps + EXTRA_TICKS
    rec = StreamRecorder(record_path, cols, meta={"unit": "scu"}, rows=n_ticks)  # one row per tick
    row = np.zeros(len(cols))
    st = {"end": "ticks exhausted", "ticks": 0, "parking": False, "t_park": None, "t_detect": None, "holds": 0,
          "t_last_tick": 0.0, "settled": False, "stop": "armed"}
    t_origin = [0]
    have_q = [False]
    stalls = Stalls(faults, "scu", dt, log)
    warm_scu(m)  # compile (or load) the kernel before 'ready'
    tick = entry_point(scu_tick, m, d, q, tw, tw_prev, True)  # typed once (sdhs.units.entry)
    freeze_kernels()
    t0 = wait_go(wait_for_go)
    t0 += PHASE_NS
    sleep_until_ns(t0 - UNIT_SETUP_NS)

    def park(t, reason, force_park=False):
        """The safe stop begins (at most once): park before contact (or ``force_park``), hold after."""
        if stop.stopping:
            return
        log.add(t, reason)
        st["t_detect"] = t
        if force_park:
            stop.contact_seen = False
        stop.begin(t, reason)
        q_stop[:] = q
        st["stop"] = stop.state

    have_w = [False]

    def measure():
        """The newest sensor sample: (valid, |F|, |M|); a fault of the sensor (non-finite,
        saturated, its link's watchdog) is remembered: the stop then trusts it no more."""
        if wrx.poll() is not None:
            have_w[0] = True
            for i in range(6):
                w_S[i] = wv[SM_W + i]
            f = math.sqrt(w_S[0] * w_S[0] + w_S[1] * w_S[1] + w_S[2] * w_S[2])
            mm = math.sqrt(w_S[3] * w_S[3] + w_S[4] * w_S[4] + w_S[5] * w_S[5])
            if not (math.isfinite(f) and math.isfinite(mm)) or int(wv[SM_SENSOR]) & SAT_ANY:
                stop.sensor_ok = False
            wf[0], wf[1] = f, mm
        if have_w[0] and wrx.tripped:
            stop.sensor_ok = False
        if not stop.sensor_ok or not have_w[0]:
            return False, 0.0, 0.0
        return True, wf[0], wf[1]

    sp = spec.safe_stop
    rates_act = np.zeros(6)
    rest_since = [None]
    q_retract = np.zeros(3)  # where the retraction began

    def stop_tick(t, valid, f, mm):
        """One tick of the safe stop: its state advanced, the pose it commands through the
        limiter; returns (mode, limiter flags)."""
        if not valid and stop.state in ("holding", "unloading", "retracting", "held"):
            stop.invalidate(t, "no valid wrench (the sensor or its link failed)")
        if valid:
            if stop.state != "retracting":
                q_retract[:] = q_stop[:3]
            gone = math.sqrt(sum((q_retract[i] - q_stop[i]) ** 2 for i in range(3)))
            dh = math.sqrt(sum((home_p[i] - q_stop[i]) ** 2 for i in range(3)))
            stop.update(t, f, mm, stop.state == "retracting" and (gone >= sp.retract_distance or dh <= 1e-3))
        state = stop.state
        st["stop"] = state
        if state == "parking":
            if not st["parking"]:
                st["parking"] = True
                st["t_park"] = t
            lflags = tick(m, d, home_q, zero6, zero6, False)
            if not st["settled"] and max(abs(legs_cmd[i] - home_legs[i]) for i in range(6)) < 1e-9 and max(abs(v) for v in rates_cmd) < 1e-9:
                st["settled"] = True
                st["t_settled"] = t
            return packets.PlatformState.PARKING, lflags
        unloaded = f <= sp.unloaded_force and mm <= sp.unloaded_torque
        if stop.compliant and not (state == "held" and unloaded):  # held and unloaded: stay put
            if state == "retracting":  # towards home at the retraction speed, still compliant
                dh = math.sqrt(sum((home_p[i] - q_stop[i]) ** 2 for i in range(3)))
                for i in range(3):
                    adm[ADM_DRIFT + i] = sp.retract_speed * (home_p[i] - q_stop[i]) / max(dh, 1e-12)
            else:
                adm[ADM_DRIFT : ADM_DRIFT + 3] = 0.0
            comply_location(m, d, w_S, adm, q_stop, tw_stop, q_next)
            lflags = tick(m, d, q_stop, tw_stop, tw_stop, False)
        else:  # holding, held_fixed: the pose held
            lflags = tick(m, d, q_stop, zero6, zero6, False)
        if state in ("held", "held_fixed"):
            at_rest = max(abs(d.lim_state[LS_V + i]) for i in range(6)) < 1e-5 and max(abs(v) for v in rates_act) <= 1e-3
            if state == "held":
                at_rest = at_rest and unloaded
            if not at_rest:
                rest_since[0] = None
            elif rest_since[0] is None:
                rest_since[0] = t
            elif not st["settled"] and t - rest_since[0] >= 0.05:
                st["settled"] = True
                st["t_settled"] = t
        return packets.PlatformState.ENGAGED, lflags

    def step(k):
        stalls.check(k)  # an injected stall: the process blocks here, as on a host stall
        t = k * dt
        if lockstep:
            msg = rx.wait_seq(k)
            if msg is None:
                st["end"] = f"lockstep: no location for tick {k}"
                log.add(t, st["end"])
                ex.request_stop()
                return
        else:
            msg = rx.poll()
            if rx.tripped and not stop.stopping:
                park(t, f"location link: no valid location for {rx.watchdog_periods} periods")
        stat = srx.poll() if not lockstep else None
        if stat is not None:
            rates_act[:] = stat.rates
            if stat.fault_bits and not stop.stopping:
                # the platform parks itself on its own faults (from its last command); the SCU follows
                park(t, "platform fault: " + ", ".join(packets.FaultBits.describe(stat.fault_bits)), force_park=True)
        valid, f, mm = measure()
        if not stop.stopping:
            stop.observe(valid, f, mm)
        mode = packets.PlatformState.ENGAGED
        flags = 0
        if msg is not None:
            t_origin[0] = msg.t_origin_ns
            if msg.flags & FLAG_DONE:
                flags = FLAG_DONE
                st["end"] = "end of run (DCU)"
            elif msg.dcu_state == DCU_FROZEN and not stop.stopping:
                park(t, "DCU froze the virtual bodies (a sensor fault or a runaway)")
        if stop.stopping:
            mode, lflags = stop_tick(t, valid, f, mm)
            flags |= FLAG_STOPPING  # the rig's samples tell the DCU, which freezes its bodies
        else:
            if msg is not None:
                if have_q[0]:
                    tw_prev[:] = tw
                q[:] = msg.q
                tw[:] = msg.qdot
                have_q[0] = True
            else:
                st["holds"] += 1  # hold the last valid location (same q, twist: the same command)
            lflags = tick(m, d, q, tw, tw_prev, True)
        now = time.monotonic_ns()
        wire.pack_command(buf_u8, k, now, t_origin[0], mode, flags, legs_cmd, rates_cmd)
        try:
            sock.sendto(buf, rig_addr)
        except OSError:
            pass
        row[0], row[1], row[2], row[3], row[4] = k, t, mode, lflags, STOP_INDEX[stop.state]
        row[5:11] = d.q_cmd
        row[11:17] = legs_cmd
        row[17:23] = rates_cmd
        health.fill(row, i_health, k)
        rec.append(row)
        pub.publish(row, t_origin[0])
        st["ticks"] = k + 1
        st["t_last_tick"] = t
        if flags & FLAG_DONE:
            ex.request_stop()
        elif (stop.stopping and st["settled"] and not lockstep and k * dt - st["t_settled"] > 0.05
              and max(abs(v) for v in rates_act) <= 1e-3):
            # parked (or holding), the commands and the actual legs at rest: tell the platform the run is over
            wire.pack_command(buf_u8, k + 1, now, t_origin[0], mode, FLAG_DONE, legs_cmd, rates_cmd)
            for _ in range(3):
                try:
                    sock.sendto(buf, rig_addr)
                except OSError:
                    pass
            st["end"] = "parked after a fault" if stop.action == "parked" else "holding after a fault"
            ex.request_stop()

    ex = unit_executive(dt, n_ticks, lockstep, t0, rt_priority, health)
    summary = run_unit(ex, step, rec, pub)
    st["stop"] = stop.state
    write_json(final_path, {"unit": "scu", "end": st, "executive": executive_summary(summary),
                            "safe_stop": stop.summary(st["settled"]),
                            "links": {"location": rx.stats(), "status": srx.stats(), "sample": wrx.stats()}, "faults": log.faults,
                            "alarms": log.alarms, "stalls": stalls.applied})
    return 0
