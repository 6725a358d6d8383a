"""The dynamics calculation unit (DCU) as a process: sensor sample -> :func:`sdhs.units.dcu.dcu_tick`
(the planner's pose before first touch, the virtual bodies from it) -> location q to the SCU.

Per tick k the DCU uses the rig's sample of tick k-1 (lockstep: it waits for exactly that one;
realtime: the newest that has arrived). A NaN or saturated sample latches a sensor fault: the
DCU freezes the virtual bodies (stops integrating) and sends ``dcu_state = 1`` (frozen), on
which the SCU stops safely. So does a runaway (:func:`sdhs.units.dcu.runaway_check`: a load of
the measured wrench or the loop's energy ``E_loop`` beyond ``hil.limits``), checked each tick on
the values the in-process loop checks in the same tick. When the SCU stops safely for a fault of
its own (the rig's samples relay its commands' ``FLAG_STOPPING``) or the platform parks, the DCU
freezes the bodies too: the platform follows them no more. It also records the rows of the in-process loop's DCU columns (the
dynamics' columns, the energy observer ``E_loop``, ``dcu_active``) and the passivity
controller's ``E_pc``, ``alpha_pc``, ``P_pc`` (``hil.passivity``: the same kernels, in the same
tick, as the in-process loop).
"""

from __future__ import annotations

import time

import numpy as np

from sdhs._kernel_cache import freeze_kernels
from sdhs.distributed.faults import DelayLine, FaultLog, SendFaults, Stalls
from sdhs.distributed.health import UnitHealth
from sdhs.distributed.links import ArrayDecoder, LinkReceiver, sample_message
from sdhs.distributed.unit import (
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
from sdhs.dynamics.two_body import Measured, all_finite, evaluate_kernel
from sdhs.loops.result import END_NO_CONTACT
from sdhs.model import Model, make_data
from sdhs.model.model import DST_ALPHA_PC, DST_E_PC, DST_F_PC, DST_P_PC
from sdhs.net import packets
from sdhs.net import wire
from sdhs.net.sample import (NSAMPLE, SAMPLE_SCHEMA, SM_CODE, SM_P, SM_R, SM_REL, SM_SCU_STOPPING, SM_SENSOR, SM_STATE, SM_W,
                             SOURCE_DCU, SOURCE_RIG)
from sdhs.net.sequence import health_columns
from sdhs.sensor.ft_sensor import SAT_ANY
from sdhs.telemetry.recorder import StreamRecorder
from sdhs.telemetry.stream import Publisher
from sdhs.units.dcu import dcu_start, dcu_tick, describe_runaway, loop_power, observe, runaway_check
from sdhs.units.entry import entry_point

STATE_TRACKING = 0
STATE_FROZEN = 1
STATE_DONE = 2
FLAG_DONE = 2
STALE_NS = 50_000_000
PHASE_NS = 300_000  #: realtime: the DCU's ticks are released this long after the rig's
#: platform states in which the platform follows the DCU's locations no more (it parks or has parked)
NOT_FOLLOWING = (packets.PlatformState.PARKING, packets.PlatformState.SETTLED, packets.PlatformState.FAULT)

DCU_HEAD = ["k", "E_loop", "dcu_active", "dcu_state"]  #: dcu_state: STATE_TRACKING or STATE_FROZEN
PC_COLUMNS = ["E_pc", "alpha_pc", "P_pc", "F_pc_S_x", "F_pc_S_y", "F_pc_S_z"]  #: the passivity controller's (sdhs.loops.hil.HIL_ROW)
LINKS = ("sample",)  #: the links the DCU receives (health columns, sdhs.distributed.health)


def dcu_record_columns() -> list[str]:
    """The DCU's row: tick, energy observer, state, the base telemetry columns of its virtual
    bodies (docs/telemetry.md: ``F_S_S_*`` is the wrench it used), then its health columns."""
    return DCU_HEAD + list(outputs.BASE_COLUMNS) + PC_COLUMNS + health_columns(LINKS)


def dcu_row(m: Model, d, t: float, full: np.ndarray) -> None:
    """The base telemetry row of the DCU's virtual bodies at time t (the wrench it used)."""
    src = Measured(d.w_used)
    stored = evaluate_kernel(m.dynamics, m.body, src, d.x, d.md, d.kbuf[-1], d.ws, d.wm, d.mws)
    outputs.record_row(m.dynamics, m.body, src, d.x, d.md, t, stored, d.ws, d.wm, d.mws, d.xi, d.out, full)


def warm_dcu(m: Model) -> None:
    """Call the DCU's kernels once on a scratch Data (numba compiles or loads them)."""
    d = make_data(m)
    dcu_tick(m, d, 0, 0.0)
    loop_power(m, d, np.zeros(12))
    observe(m, d, np.zeros(12))
    runaway_check(m, d.w_meas, 0.0)
    b = np.zeros(packets.frame_size(NSAMPLE), dtype=np.uint8)
    wire.pack_frame(b, 0, 0, 0, SAMPLE_SCHEMA, SOURCE_RIG, np.zeros(NSAMPLE))
    ArrayDecoder(wire.decode_frame, sample_message(NSAMPLE), (SAMPLE_SCHEMA, SOURCE_RIG))  # loads the decoder
    wire.pack_location(b, 0, 0, 0, 0, 0, np.zeros(6), np.zeros(6))
    dcu_row(m, d, 0.0, np.zeros(outputs.NCOL))
    all_finite(d.x)


def run_dcu(scenario_path, host: str, port: int, scu_addr, pacing: str, record_path, final_path,
            faults: list[dict], wait_for_go: bool, publish_port: int | None = None, watchdog_periods: int = 20,
            rt_priority: int = 0) -> int:
    """Run the DCU process on the resolved scenario YAML ``scenario_path``; returns 0.

    Receives the rig's samples on ``host:port``, sends the locations to ``scu_addr`` (host, port)
    and publishes its rows on ``publish_port`` (None or 0: any free port). ``pacing``: "lockstep"
    (wait for each tick's sample) or "realtime" (the newest sample; ``rt_priority`` > 0: the OS
    tuning of :func:`sdhs.distributed.unit.unit_executive`). ``faults``: the faults injected here
    (the location link's packet-loss, outage, duplicate, reorder, corrupt, delay and jitter, the
    DCU's stalls; other kinds are ignored);
    ``wait_for_go``: wait for 'go T0' on stdin; ``watchdog_periods``: missing periods that trip
    the sample link's watchdog. Records its rows to ``record_path`` and writes its final report
    (end, executive timing, link statistics, faults) to ``final_path``; how the run ended
    (completed, rig end code, non-finite state, no first touch, lockstep timeout) is the end code
    and reason there. TimeoutError if ``wait_for_go`` and no 'go' comes.
    """
    m = unit_model(scenario_path)
    d = make_data(m)
    dt = m.dt
    re = m.record_every
    lockstep = pacing == "lockstep"
    dcu_start(m, d, m.plan_q[0], m.plan_twist[0])
    # the newest accepted sample, decoded in place: the wrench and the plate pose are copied into
    # the Data the kernels read, the relative state is a view of it (before the first sample: no
    # wrench, plate at home)
    sample_in = ArrayDecoder(wire.decode_frame, sample_message(NSAMPLE), (SAMPLE_SCHEMA, SOURCE_RIG))
    v = sample_in.message.values
    rel = v[SM_REL : SM_REL + 12]
    v[SM_P : SM_P + 3] = m.home_p
    v[SM_R : SM_R + 9] = m.home_R.ravel()
    n_plan = m.plan_q.shape[0]
    cols = dcu_record_columns()
    rec = StreamRecorder(record_path, cols, meta={"unit": "dcu"}, rows=m.n_steps + 2)  # one row per tick
    row = np.zeros(len(cols))
    full = np.zeros(outputs.NCOL)  # the whole row; the DCU records its base columns
    i_base = len(DCU_HEAD)
    i_pc = i_base + outputs.NBASE
    i_health = i_pc + len(PC_COLUMNS)
    pub = Publisher(cols, source=SOURCE_DCU, host=host, port=publish_port or 0)
    log = FaultLog("dcu", pub)
    sock = bind_udp(host, port)
    rx = LinkReceiver("sample", sock, sample_in, stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
    health = UnitHealth(LINKS, [rx])
    buf = bytearray(packets.LOCATION.size)
    buf_u8 = np.frombuffer(buf, dtype=np.uint8)
    inject = SendFaults([f for f in faults if f["kind"] in ("packet-loss", "outage", "duplicate", "reorder", "corrupt")])
    line = DelayLine("location", faults, packets.LOCATION.size, int(round(dt * 1e9)), sock, seed=23456, log=log)
    stalls = Stalls(faults, "dcu", dt, log)
    st = {"code": 0, "end": "completed", "steps": 0, "e_loop": 0.0, "active": False, "frozen": False,
          "t_freeze": None, "froze_for_scu": False, "sent": 0, "t_last_tick": 0.0, "caught_up": 0, "runaway": None}
    t_origin = [0]
    warm_dcu(m)  # compile (or load) the kernels before 'ready': the first tick must not wait for numba
    tick = entry_point(dcu_tick, m, d, 0, 0.0)  # typed once (sdhs.units.entry)
    power = entry_point(observe, m, d, rel)
    runaway = entry_point(runaway_check, m, d.w_meas, 0.0)
    freeze_kernels()
    t0 = wait_go(wait_for_go)
    t0 += PHASE_NS
    sleep_until_ns(t0 - UNIT_SETUP_NS)

    def take_sample():
        """The sample's wrench and plate pose into the Data (the kernels read them there)."""
        d.w_meas[:] = v[SM_W : SM_W + 6]
        d.rig_p[:] = v[SM_P : SM_P + 3]
        d.rig_R[:] = v[SM_R : SM_R + 9].reshape(3, 3)

    take_sample()

    def send(k, t, state, flags):
        now = time.monotonic_ns()
        line.release(now)  # the held-back locations now due (delay, jitter)
        n = wire.pack_location(buf_u8, k, now, t_origin[0], state, flags, d.q, d.twist)
        if flags & FLAG_DONE:  # the end of the run: what is held goes out at once, then the end flag, undelayed
            line.flush(now)
            for _ in range(3):
                try:
                    sock.sendto(buf, scu_addr)
                    st["sent"] += 1
                except OSError:
                    pass
            return
        copies = inject.copies(t, buf, n)
        for _ in range(copies):
            line.send(buf, scu_addr, t, now)
            st["sent"] += 1
        late = inject.released() if copies else None
        if late is not None:  # reorder: the held-back older datagram goes out after this one
            line.send(late, scu_addr, t, now)
            st["sent"] += 1

    def finish(k, t, code, reason):
        st["code"] = int(code)
        st["end"] = reason
        send(k, t, STATE_DONE, FLAG_DONE)
        ex.request_stop()

    def freeze(t, say, why):
        """Stop integrating the bodies from time t; ``say`` (the fault log's add or alarm) logs why."""
        st["frozen"] = True
        st["t_freeze"] = t
        say(t, why + "; bodies frozen")

    def record(k, code):
        """The row of tick k-1 (the in-process loop's order), after its integration."""
        if k % re == 0 or code != 0:
            dcu_row(m, d, (k - 1) * dt + dt, full)
            row[i_base:i_pc] = full[: outputs.NBASE]
            row[i_pc], row[i_pc + 1], row[i_pc + 2] = d.dst[DST_E_PC], d.dst[DST_ALPHA_PC], d.dst[DST_P_PC]
            row[i_pc + 3 : i_pc + 6] = d.dst[DST_F_PC : DST_F_PC + 3]
            row[0], row[1], row[2] = k - 1, st["e_loop"], 1.0 if st["active"] else 0.0
            row[3] = STATE_FROZEN if st["frozen"] else STATE_TRACKING
            rec.append(row)
            pub.publish(row, t_origin[0])

    def integrate(k, t):
        active = tick(m, d, int(k), float(t))
        st["active"] = bool(active)
        st["e_loop"] = float(d.e_loop[0])  # the passivity controller takes what it removes from it
        return active

    def step(k):
        stalls.check(k)  # an injected stall: the process blocks here, as on a host stall
        t = k * dt
        code = 0
        got = False
        health.fill(row, i_health, k)
        # ticks the executive skipped (overruns, stalls): the virtual bodies never lose time either;
        # each runs here with the held sample (recorded, not sent)
        for kc in range(st["steps"], k):
            if kc > 0:
                record(kc, 0)
            if kc < m.n_steps and not st["frozen"]:
                integrate(kc, kc * dt)
            st["caught_up"] += 1
        if k > 0:
            if lockstep:
                msg = rx.wait_seq(k - 1)
                if msg is None:
                    log.add(t, f"lockstep: no sensor sample for tick {k - 1}")
                    finish(k, t, -2, "lockstep timeout (sensor sample)")
                    return
            else:
                msg = rx.poll()
                if rx.tripped and not st["frozen"]:
                    freeze(t, log.add, f"sensor link: no valid sample for {rx.watchdog_periods} periods")
            if msg is not None:  # its values are in v already
                got = True
                take_sample()
                code = int(v[SM_CODE])
                t_origin[0] = msg.t_origin_ns
                bad = not all_finite(d.w_meas)
                sat = (int(v[SM_SENSOR]) & SAT_ANY) != 0
                if (bad or sat) and not st["frozen"]:
                    freeze(t, log.add, "sensor: NaN sample" if bad else "sensor: saturated sample")
                elif not st["frozen"] and (v[SM_SCU_STOPPING] != 0.0 or int(v[SM_STATE]) in NOT_FOLLOWING):
                    # the SCU stops safely (or the platform parks on its own fault): integrating on
                    # against a platform that follows no more would only book energy into E_loop
                    st["froze_for_scu"] = True
                    freeze(t, log.alarm, "the SCU is stopping safely, the platform follows no more")
            # the energy observer and the row of tick k-1 (the in-process loop's order)
            if got and st["active"] and not st["frozen"]:
                power(m, d, rel)
                st["e_loop"] = float(d.e_loop[0])
            if st["active"] and not st["frozen"]:
                rc = runaway(m, d.w_meas, st["e_loop"])
                if rc != 0:  # a load or the loop's energy beyond its limit: freeze; the SCU stops safely
                    st["runaway"] = dict(describe_runaway(m, rc, d.w_meas, st["e_loop"]), t=t)
                    freeze(t, log.add, st["runaway"]["reason"])
            record(k, code)
            if code != 0:
                finish(k, t, code, f"rig end code {code}")
                return
        if k == m.n_steps:
            finish(k, t, 0, "completed")
            return
        if st["frozen"]:
            d.twist[:] = 0.0
            send(k, t, STATE_FROZEN, 0)
        else:
            active = integrate(k, t)
            if not active and k >= n_plan - 1:
                finish(k, t, END_NO_CONTACT, "no first touch: the approach ran out without contact")
                return
            if not all_finite(d.x):
                finish(k, t, -1, "state became non-finite (NaN/inf)")
                return
            send(k, t, STATE_TRACKING, 0)
        st["steps"] = k + 1
        st["t_last_tick"] = t

    ex = unit_executive(dt, m.n_steps + 1, lockstep, t0, rt_priority, health)
    summary = run_unit(ex, step, rec, pub)
    write_json(final_path, {"unit": "dcu", "end": st, "executive": executive_summary(summary), "dst": d.dst.tolist(),
                            "links": {"sample": rx.stats(), "location_injected": {**inject.stats(), **line.stats()}},
                            "faults": log.faults, "alarms": log.alarms, "stalls": stalls.applied})
    return 0
