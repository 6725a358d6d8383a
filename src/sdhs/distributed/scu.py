"""The servo control unit (SCU) as a process: location q -> (compensation) -> IK -> limiter ->
leg commands, one :func:`sdhs.units.scu.scu_tick` per tick.

Safety (docs/distributed.md): every command comes out of the limiter, so it is inside the
stroke, speed and acceleration limits. A missing location holds the last valid pose; after
the watchdog's periods (default 20) without one, or when the DCU reports frozen bodies, or
the platform reports a fault, the SCU parks: it commands the home pose through the same
limiter (deceleration within limits) with mode ``parking``; it never resumes by itself.
"""

from __future__ import annotations

import time

import numpy as np

from sdhs._kernel_cache import freeze_kernels
from sdhs.distributed.faults import FaultLog
from sdhs.distributed.health import UnitHealth
from sdhs.distributed.links import ArrayDecoder, LinkReceiver, LocationMessage, StatusMessage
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
from sdhs.model import Model, make_data
from sdhs.net import packets
from sdhs.net import wire
from sdhs.net.sample import SOURCE_SCU
from sdhs.net.sequence import health_columns
from sdhs.telemetry.recorder import StreamRecorder
from sdhs.telemetry.stream import Publisher
from sdhs.units.entry import entry_point
from sdhs.units.scu import scu_tick

LINKS = ("location", "status")  #: the links the SCU receives (health columns, sdhs.distributed.health)
SCU_HEAD = ["k", "t", "mode", "limiter_flags"] + [f"q_cmd_{i}" for i in range(6)] + [f"leg_cmd_{i}" for i in range(6)] + [
    f"rate_cmd_{i}" for i in range(6)
]


def scu_record_columns() -> list[str]:
    """The SCU's row: tick, time, mode, limiter flags, the commanded location q (6), leg lengths
    (6) and leg rates (6), then its health columns."""
    return SCU_HEAD + health_columns(LINKS)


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


def run_scu(scenario_path, host: str, port: int, status_port: int, rig_addr, pacing: str, record_path, final_path,
            faults: list[dict], wait_for_go: bool, publish_port: int | None = None, watchdog_periods: int = 20,
            rt_priority: int = 0) -> int:
    """Run the SCU process on the resolved scenario YAML ``scenario_path``; returns 0.

    Receives the DCU's locations on ``host:port`` and the platform status on
    ``host:status_port``, sends the leg commands to ``rig_addr`` (host, port) and publishes its
    rows on ``publish_port`` (None or 0: any free port). ``pacing``: "lockstep" or "realtime"
    (``rt_priority`` > 0: the OS tuning of :func:`sdhs.distributed.unit.unit_executive`).
    ``faults`` is accepted and unused (the SCU injects none); ``wait_for_go``: wait for 'go T0'
    on stdin; ``watchdog_periods``: missing periods that trip the location and status watchdogs.
    Parks the platform on a tripped location watchdog, a frozen DCU or a platform fault. Records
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
    health = UnitHealth(LINKS, [rx, srx])
    i_health = len(SCU_HEAD)
    n_ticks = m.n_steps + EXTRA_TICKS
    rec = StreamRecorder(record_path, cols, meta={"unit": "scu"}, rows=n_ticks)  # one row per tick
    row = np.zeros(len(cols))
    st = {"end": "ticks exhausted", "ticks": 0, "parking": False, "t_park": None, "t_detect": None, "holds": 0,
          "t_last_tick": 0.0, "settled": False}
    t_origin = [0]
    have_q = [False]
    warm_scu(m)  # compile (or load) the kernel before 'ready'
    tick = entry_point(scu_tick, m, d, q, tw, tw_prev, True)  # typed once (sdhs.units.entry)
    freeze_kernels()
    t0 = wait_go(wait_for_go)
    t0 += PHASE_NS
    sleep_until_ns(t0 - UNIT_SETUP_NS)

    def park(t, reason):
        if not st["parking"]:
            st["parking"] = True
            st["t_park"] = t
            log.add(t, reason)

    def step(k):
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
            if rx.tripped and not st["parking"]:
                park(t, f"location link: no valid location for {rx.watchdog_periods} periods")
        stat = srx.poll() if not lockstep else None
        if stat is not None and stat.fault_bits and not st["parking"]:
            park(t, "platform fault: " + ", ".join(packets.FaultBits.describe(stat.fault_bits)))
        mode = packets.PlatformState.ENGAGED
        flags = 0
        if msg is not None:
            t_origin[0] = msg.t_origin_ns
            if msg.flags & FLAG_DONE:
                flags = FLAG_DONE
                st["end"] = "end of run (DCU)"
            elif msg.dcu_state == DCU_FROZEN and not st["parking"]:
                park(t, "DCU froze the virtual bodies (sensor fault)")
        if st["parking"]:
            mode = packets.PlatformState.PARKING
            lflags = tick(m, d, home_q, zero6, zero6, False)
            if not st["settled"] and max(abs(legs_cmd[i] - home_legs[i]) for i in range(6)) < 1e-9 and max(abs(v) for v in rates_cmd) < 1e-9:
                st["settled"] = True
                st["t_settled"] = t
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
        row[0], row[1], row[2], row[3] = k, t, mode, lflags
        row[4:10] = d.q_cmd
        row[10:16] = legs_cmd
        row[16:22] = rates_cmd
        health.fill(row, i_health, k)
        rec.append(row)
        pub.publish(row, t_origin[0])
        st["ticks"] = k + 1
        st["t_last_tick"] = t
        if flags & FLAG_DONE:
            ex.request_stop()
        elif st["parking"] and st["settled"] and not lockstep and k * dt - st["t_settled"] > 0.05:
            # parked and at rest: tell the platform the run is over
            wire.pack_command(buf_u8, k + 1, now, t_origin[0], mode, FLAG_DONE, legs_cmd, rates_cmd)
            for _ in range(3):
                try:
                    sock.sendto(buf, rig_addr)
                except OSError:
                    pass
            st["end"] = "parked after a fault"
            ex.request_stop()

    ex = unit_executive(dt, n_ticks, lockstep, t0, rt_priority, health)
    summary = run_unit(ex, step, rec, pub)
    write_json(final_path, {"unit": "scu", "end": st, "executive": executive_summary(summary),
                            "links": {"location": rx.stats(), "status": srx.stats()}, "faults": log.faults})
    return 0
