"""The servo control unit (SCU) as a process: location q -> (compensation) -> IK -> limiter ->
leg commands, one :func:`sdhs.units.kernels.scu_tick` per tick.

Safety (docs/distributed.md): every command comes out of the limiter, so it is inside the
stroke, speed and acceleration limits. A missing location holds the last valid pose; after
the watchdog's periods (default 20) without one, or when the DCU reports frozen bodies, or
the platform reports a fault, the SCU parks: it commands the home pose through the same
limiter (deceleration within limits) with mode ``parking``; it never resumes by itself.
"""

from __future__ import annotations

import time

import numpy as np

from sdhs.net import packets as P

SOURCE_SCU = 2
LINKS = ("location", "status")  #: the links the SCU receives (health columns, sdhs.units.health)
SCU_HEAD = ["k", "t", "mode", "limiter_flags"] + [f"q_cmd_{i}" for i in range(6)] + [f"leg_cmd_{i}" for i in range(6)] + [
    f"rate_cmd_{i}" for i in range(6)
]


def scu_record_columns() -> list[str]:
    from sdhs.units.health import health_columns

    return SCU_HEAD + health_columns(LINKS)


DCU_FROZEN = 1
FLAG_DONE = 2
STALE_NS = 50_000_000
PHASE_NS = 600_000  #: realtime: the SCU's ticks are released this long after the rig's (after the DCU's)


def warm_scu(s, hs) -> None:
    """Call the SCU's kernel once on scratch arrays (numba compiles or loads it)."""
    from sdhs.platform.limits import NREP
    from sdhs.units import kernels as U

    from sdhs.net import wire
    from sdhs.units.safety import ArrayDecoder, LocationMessage, StatusMessage

    plat = hs.platform
    b = np.zeros(P.COMMAND.size, dtype=np.uint8)
    wire.pack_command(b, 0, 0, 0, 0, 0, np.zeros(6), np.zeros(6))
    ArrayDecoder(wire.decode_location, LocationMessage)  # loads the decoders
    ArrayDecoder(wire.decode_status, StatusMessage)
    U.scu_tick(hs.hp, plat.geo, plat.lim, np.array(hs.q_plan[0], dtype=float), np.zeros(6), np.zeros(6),
               plat.new_limiter_state(), np.zeros(160), np.zeros((2, 3, 3)), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(NREP))


def run_scu(scenario_path, host: str, port: int, status_port: int, rig_addr, pacing: str, record_path, final_path,
            faults: list[dict], wait_for_go: bool, publish_port: int | None = None, watchdog_periods: int = 20,
            rt_priority: int = 0) -> int:
    from sdhs.math.rotations import R_to_cardan_yzx
    from sdhs.platform.limits import NREP
    from sdhs.telemetry.recorder import StreamRecorder
    from sdhs.telemetry.stream import Publisher
    from sdhs.units import kernels as U
    from sdhs.units.health import UnitHealth
    from sdhs.units.rig import _timing
    from sdhs.net import wire
    from sdhs.units.safety import ArrayDecoder, FaultLog, LinkReceiver, LocationMessage, StatusMessage
    from sdhs.units.supervisor import UNIT_SETUP_NS, EXTRA_TICKS, bind_udp, sleep_until_ns, run_unit, unit_executive, unit_system, wait_go, write_json

    s, hs = unit_system(scenario_path)
    plat = hs.platform
    dt = s.dt
    lockstep = pacing == "lockstep"
    hp = hs.hp
    hp_park = hp.copy()
    hp_park[U.HP_COMP] = U.COMP_NONE
    lim_state = plat.new_limiter_state()
    pws = np.zeros(160)
    pm = np.zeros((2, 3, 3))
    rep = np.zeros(NREP)
    q = np.array(hs.q_plan[0], dtype=float)
    tw = np.zeros(6)
    tw_prev = np.zeros(6)
    zero6 = np.zeros(6)
    q_cmd = np.zeros(6)
    legs_cmd = np.array(plat.home_legs, dtype=float)
    rates_cmd = np.zeros(6)
    home_q = np.zeros(6)
    home_q[:3] = plat.home_p_GP_G
    R_to_cardan_yzx(np.array(plat.home_R_GP, dtype=float), home_q[3:6])

    cols = scu_record_columns()
    pub = Publisher(cols, source=SOURCE_SCU, host=host, port=publish_port or 0)
    log = FaultLog("scu", pub)
    sock = bind_udp(host, port)
    rx = LinkReceiver("location", sock, ArrayDecoder(wire.decode_location, LocationMessage), stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
    ssock = bind_udp(host, status_port)
    srx = LinkReceiver("status", ssock, ArrayDecoder(wire.decode_status, StatusMessage), stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
    buf = bytearray(P.COMMAND.size)
    buf_u8 = np.frombuffer(buf, dtype=np.uint8)
    health = UnitHealth(LINKS, [rx, srx])
    i_health = len(SCU_HEAD)
    n_ticks = s.n_steps + EXTRA_TICKS
    rec = StreamRecorder(record_path, cols, meta={"unit": "scu"}, rows=n_ticks)  # one row per tick
    row = np.zeros(len(cols))
    st = {"end": "ticks exhausted", "ticks": 0, "parking": False, "t_park": None, "t_detect": None, "holds": 0,
          "t_last_tick": 0.0, "settled": False}
    t_origin = [0]
    have_q = [False]
    warm_scu(s, hs)  # compile (or load) the kernel before 'ready'
    from sdhs._kernel_cache import freeze_kernels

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
            m = rx.wait_seq(k)
            if m is None:
                st["end"] = f"lockstep: no location for tick {k}"
                log.add(t, st["end"])
                ex.request_stop()
                return
        else:
            m = rx.poll()
            if rx.tripped and not st["parking"]:
                park(t, f"location link: no valid location for {rx.watchdog_periods} periods")
        stat = srx.poll() if not lockstep else None
        if stat is not None and stat.fault_bits and not st["parking"]:
            park(t, "platform fault: " + ", ".join(P.FaultBits.describe(stat.fault_bits)))
        mode = P.PlatformState.ENGAGED
        flags = 0
        if m is not None:
            t_origin[0] = m.t_origin_ns
            if m.flags & FLAG_DONE:
                flags = FLAG_DONE
                st["end"] = "end of run (DCU)"
            elif m.dcu_state == DCU_FROZEN and not st["parking"]:
                park(t, "DCU froze the virtual bodies (sensor fault)")
        if st["parking"]:
            mode = P.PlatformState.PARKING
            lflags = U.scu_tick(hp_park, plat.geo, plat.lim, home_q, zero6, zero6, lim_state, pws, pm, q_cmd, legs_cmd, rates_cmd, rep)
            if not st["settled"] and max(abs(legs_cmd[i] - plat.home_legs[i]) for i in range(6)) < 1e-9 and max(abs(v) for v in rates_cmd) < 1e-9:
                st["settled"] = True
                st["t_settled"] = t
        else:
            if m is not None:
                if have_q[0]:
                    tw_prev[:] = tw
                q[:] = m.q
                tw[:] = m.qdot
                have_q[0] = True
            else:
                st["holds"] += 1  # hold the last valid location (same q, twist: the same command)
            lflags = U.scu_tick(hp, plat.geo, plat.lim, q, tw, tw_prev, lim_state, pws, pm, q_cmd, legs_cmd, rates_cmd, rep)
        now = time.monotonic_ns()
        wire.pack_command(buf_u8, k, now, t_origin[0], mode, flags, legs_cmd, rates_cmd)
        try:
            sock.sendto(buf, rig_addr)
        except OSError:
            pass
        row[0], row[1], row[2], row[3] = k, t, mode, lflags
        row[4:10] = q_cmd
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
    write_json(final_path, {"unit": "scu", "end": st, "executive": _timing(summary),
                            "links": {"location": rx.stats(), "status": srx.stats()}, "faults": log.faults})
    return 0
