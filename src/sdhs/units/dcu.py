"""The docking control unit (DCU) as a process: sensor sample -> :func:`sdhs.units.kernels.dcu_tick`
(the planner's pose before first touch, the virtual bodies from it) -> location q to the SCU.

Per tick k the DCU uses the rig's sample of tick k-1 (lockstep: it waits for exactly that one;
realtime: the newest that has arrived). A NaN or saturated sample latches a sensor fault: the
DCU freezes the virtual bodies (stops integrating) and sends ``dcu_state = 1`` (frozen), on
which the SCU parks. It also records the rows of the in-process loop's DCU columns (the
dynamics' columns, the energy observer ``E_loop``, ``dcu_active``).
"""

from __future__ import annotations

import time

import numpy as np

from sdhs.net import packets as P

SOURCE_DCU = 1
STATE_TRACKING = 0
STATE_FROZEN = 1
STATE_DONE = 2
FLAG_DONE = 2
STALE_NS = 50_000_000
PHASE_NS = 300_000  #: realtime: the DCU's ticks are released this long after the rig's


DCU_HEAD = ["k", "E_loop", "dcu_active", "dcu_state"]  #: dcu_state: STATE_TRACKING or STATE_FROZEN
LINKS = ("sample",)  #: the links the DCU receives (health columns, sdhs.units.health)


def dcu_record_columns() -> list[str]:
    """The DCU's row: tick, energy observer, state, the base telemetry columns of its virtual
    bodies (docs/telemetry.md: ``F_S_S_*`` is the wrench it used), then its health columns."""
    from sdhs.dynamics.outputs import BASE_COLUMNS
    from sdhs.units.health import health_columns

    return DCU_HEAD + list(BASE_COLUMNS) + health_columns(LINKS)


def warm_dcu(s, hs) -> None:
    """Call the DCU's kernels once on scratch arrays (numba compiles or loads them)."""
    from sdhs.dynamics import layout as L
    from sdhs.dynamics import outputs as O
    from sdhs.dynamics.two_body import EXTERNAL, all_finite
    from sdhs.net import wire
    from sdhs.units import kernels as U
    from sdhs.units.rig import NSAMPLE, SAMPLE_SCHEMA, SOURCE_RIG
    from sdhs.units.safety import ArrayDecoder, sample_message

    wc = O.Workspace()
    xc = np.zeros(L.NX)
    xc[L.AUX :] = s.mech.aux0
    wcorr = np.zeros(6)
    U.dcu_tick(s.model, s.integ, s.bp, hs.hp, np.zeros(U.NDST), xc, np.zeros(6), wcorr, hs.q_plan[0], hs.tw_plan[0],
               np.array(hs.platform.home_p_GP_G, dtype=float), np.array(hs.platform.home_R_GP, dtype=float), 0.0,
               wc.kbuf, wc.xt, wc.ws, wc.wm, wc.mws, np.zeros(6), np.zeros(6))
    U.loop_power(s.bp, wc.ws, wcorr, np.zeros(12))
    b = np.zeros(P.frame_size(NSAMPLE), dtype=np.uint8)
    wire.pack_frame(b, 0, 0, 0, SAMPLE_SCHEMA, SOURCE_RIG, np.zeros(NSAMPLE))
    ArrayDecoder(wire.decode_frame, sample_message(NSAMPLE), (SAMPLE_SCHEMA, SOURCE_RIG))  # loads the decoder
    wire.pack_location(b, 0, 0, 0, 0, 0, np.zeros(6), np.zeros(6))
    O.fill_row(s.model, s.bp, EXTERNAL, s.mech.mp, s.mech.md0.copy(), xc, wcorr, 0.0, wc.kbuf, wc.xt, wc.ws, wc.wm, wc.mws,
               wc.xi, wc.out, np.zeros(O.NCOL))
    all_finite(xc)


def run_dcu(scenario_path, host: str, port: int, scu_addr, pacing: str, record_path, final_path,
            faults: list[dict], wait_for_go: bool, publish_port: int | None = None, watchdog_periods: int = 20,
            rt_priority: int = 0) -> int:
    from sdhs.dynamics import layout as L
    from sdhs.dynamics import outputs as O
    from sdhs.dynamics.two_body import EXTERNAL, all_finite
    from sdhs.loops.hil import END_NO_CONTACT
    from sdhs.sensor.ft_sensor import SAT_ANY
    from sdhs.telemetry.recorder import StreamRecorder
    from sdhs.telemetry.stream import Publisher
    from sdhs.units import kernels as U
    from sdhs.units.health import UnitHealth
    from sdhs.net import wire
    from sdhs.units.rig import NSAMPLE, SAMPLE_SCHEMA, SM_P, SM_R, SM_REL, SM_W, SOURCE_RIG, _timing
    from sdhs.units.safety import ArrayDecoder, FaultLog, LinkReceiver, SendFaults, sample_message
    from sdhs.units.supervisor import UNIT_SETUP_NS, bind_udp, sleep_until_ns, run_unit, unit_executive, unit_system, wait_go, write_json

    s, hs = unit_system(scenario_path)
    plat = hs.platform
    dt = s.dt
    re = s.scenario.run.record_every
    lockstep = pacing == "lockstep"
    x = np.zeros(L.NX)
    x[L.AUX :] = s.mech.aux0
    md_dummy = s.mech.md0.copy()
    dst = np.zeros(U.NDST)
    w = O.Workspace()
    U.dcu_start(s.bp, hs.hp, x, hs.q_plan[0], hs.tw_plan[0], s.bp[L.M_A], s.bp[L.M_B], w.wm, w.ws)
    # the newest accepted sample, decoded in place: the wrench, the plate pose and the relative
    # state the kernels read are views of it (before the first sample: no wrench, plate at home)
    sample_in = ArrayDecoder(wire.decode_frame, sample_message(NSAMPLE), (SAMPLE_SCHEMA, SOURCE_RIG))
    v = sample_in.message.values
    w_meas = v[SM_W : SM_W + 6]
    rig_p = v[SM_P : SM_P + 3]
    rig_R = v[SM_R : SM_R + 9].reshape(3, 3)
    rel = v[SM_REL : SM_REL + 12]
    rig_p[:] = plat.home_p_GP_G
    rig_R[:] = plat.home_R_GP
    w_corr = np.zeros(6)
    q = np.array(hs.q_plan[0], dtype=float)
    tw = np.zeros(6)
    n_plan = hs.q_plan.shape[0]
    cols = dcu_record_columns()
    rec = StreamRecorder(record_path, cols, meta={"unit": "dcu"}, rows=s.n_steps + 2)  # one row per tick
    row = np.zeros(len(cols))
    full = np.zeros(O.NCOL)  # fill_row's whole row; the DCU records its base columns
    i_base = len(DCU_HEAD)
    i_health = i_base + O.NBASE
    pub = Publisher(cols, source=SOURCE_DCU, host=host, port=publish_port or 0)
    log = FaultLog("dcu", pub)
    sock = bind_udp(host, port)
    rx = LinkReceiver("sample", sock, sample_in, stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
    health = UnitHealth(LINKS, [rx])
    buf = bytearray(P.LOCATION.size)
    buf_u8 = np.frombuffer(buf, dtype=np.uint8)
    inject = SendFaults([f for f in faults if f["kind"] in ("packet-loss", "outage", "duplicate", "reorder", "corrupt")])
    st = {"code": 0, "end": "completed", "steps": 0, "e_loop": 0.0, "active": False, "frozen": False,
          "t_freeze": None, "sent": 0, "t_last_tick": 0.0, "caught_up": 0}
    t_origin = [0]
    warm_dcu(s, hs)  # compile (or load) the kernels before 'ready': the first tick must not wait for numba
    from sdhs._kernel_cache import freeze_kernels

    freeze_kernels()
    t0 = wait_go(wait_for_go)
    t0 += PHASE_NS
    sleep_until_ns(t0 - UNIT_SETUP_NS)

    def send(k, t, state, flags):
        now = time.monotonic_ns()
        n = wire.pack_location(buf_u8, k, now, t_origin[0], state, flags, q, tw)
        copies = 3 if flags & FLAG_DONE else inject.copies(t, buf, n)
        for _ in range(copies):
            try:
                sock.sendto(buf, scu_addr)
                st["sent"] += 1
            except OSError:
                pass
        late = inject.released() if copies else None
        if late is not None:  # reorder: the held-back older datagram goes out after this one
            try:
                sock.sendto(late, scu_addr)
                st["sent"] += 1
            except OSError:
                pass

    def finish(k, t, code, reason):
        st["code"] = int(code)
        st["end"] = reason
        send(k, t, STATE_DONE, FLAG_DONE)
        ex.request_stop()

    def record(k, code):
        """The row of tick k-1 (the in-process loop's order), after its integration."""
        if k % re == 0 or code != 0:
            O.fill_row(s.model, s.bp, EXTERNAL, s.mech.mp, md_dummy, x, w_corr, (k - 1) * dt + dt, w.kbuf, w.xt, w.ws, w.wm, w.mws,
                       w.xi, w.out, full)
            row[i_base:i_health] = full[: O.NBASE]
            row[0], row[1], row[2] = k - 1, st["e_loop"], 1.0 if st["active"] else 0.0
            row[3] = STATE_FROZEN if st["frozen"] else STATE_TRACKING
            rec.append(row)
            pub.publish(row, t_origin[0])

    def integrate(k, t):
        kp = k if k < n_plan else n_plan - 1
        active = U.dcu_tick(s.model, s.integ, s.bp, hs.hp, dst, x, w_meas, w_corr, hs.q_plan[kp], hs.tw_plan[kp],
                            rig_p, rig_R, t, w.kbuf, w.xt, w.ws, w.wm, w.mws, q, tw)
        st["active"] = bool(active)
        return active

    def step(k):
        t = k * dt
        code = 0
        got = False
        health.fill(row, i_health, k)
        # ticks the executive skipped (overruns, stalls): the virtual bodies never lose time either;
        # each runs here with the held sample (recorded, not sent)
        for kc in range(st["steps"], k):
            if kc > 0:
                record(kc, 0)
            if kc < s.n_steps and not st["frozen"]:
                integrate(kc, kc * dt)
            st["caught_up"] += 1
        if k > 0:
            if lockstep:
                m = rx.wait_seq(k - 1)
                if m is None:
                    log.add(t, f"lockstep: no sensor sample for tick {k - 1}")
                    finish(k, t, -2, "lockstep timeout (sensor sample)")
                    return
            else:
                m = rx.poll()
                if rx.tripped and not st["frozen"]:
                    st["frozen"] = True
                    st["t_freeze"] = t
                    log.add(t, f"sensor link: no valid sample for {rx.watchdog_periods} periods; bodies frozen")
            if m is not None:  # its values are in w_meas, rig_p, rig_R, rel already
                got = True
                code = int(v[1])
                t_origin[0] = m.t_origin_ns
                bad = not all_finite(w_meas)
                sat = (int(v[2]) & SAT_ANY) != 0
                if (bad or sat) and not st["frozen"]:
                    st["frozen"] = True
                    st["t_freeze"] = t
                    log.add(t, "sensor: NaN sample; bodies frozen" if bad else "sensor: saturated sample; bodies frozen")
            # the energy observer and the row of tick k-1 (the in-process loop's order)
            if got and st["active"] and not st["frozen"]:
                st["e_loop"] += U.loop_power(s.bp, w.ws, w_corr, rel) * dt
            record(k, code)
            if code != 0:
                finish(k, t, code, f"rig end code {code}")
                return
        if k == s.n_steps:
            finish(k, t, 0, "completed")
            return
        if st["frozen"]:
            for i in range(6):
                tw[i] = 0.0
            send(k, t, STATE_FROZEN, 0)
        else:
            active = integrate(k, t)
            if not active and k >= n_plan - 1:
                finish(k, t, END_NO_CONTACT, "no first touch: the approach ran out without contact")
                return
            if not all_finite(x):
                finish(k, t, -1, "state became non-finite (NaN/inf)")
                return
            send(k, t, STATE_TRACKING, 0)
        st["steps"] = k + 1
        st["t_last_tick"] = t

    ex = unit_executive(dt, s.n_steps + 1, lockstep, t0, rt_priority, health)
    summary = run_unit(ex, step, rec, pub)
    write_json(final_path, {"unit": "dcu", "end": st, "executive": _timing(summary), "dst": dst.tolist(),
                            "links": {"sample": rx.stats(), "location_injected": inject.stats()}, "faults": log.faults})
    return 0
