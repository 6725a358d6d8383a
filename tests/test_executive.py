"""Fixed-step executive: pacing, overruns, skipped ticks, policies, GC and OS-tuning hygiene.

Two kinds of test:
* a simulated clock (exact arithmetic: every count and latency is known in closed form);
* the real clock with injected compute delays of 0.5, 1.5 and 3.1 periods at a 20 ms period,
  each ending at an absolute time, so that scheduling noise below 9 ms cannot change a count.
"""

from __future__ import annotations

import gc
import os
import queue
import socket
import threading
import time

import numpy as np
import pytest

from sdhs.realtime import (
    NOT_RUN,
    Executive,
    ExecutiveConfig,
    OsTuning,
    current_thread_state,
    latency_histogram,
    latency_stats,
    make_hybrid_wait,
    run_fixed_step,
)

pytestmark = pytest.mark.realtime


class SimClock:
    """A clock that only moves when told: waits jump to the deadline, steps add their cost."""

    def __init__(self, t0: int = 1_000_000):
        self.t = t0
        self.overshoot: dict[int, int] = {}  # deadline index -> extra ns on wake
        self.period = None

    def __call__(self) -> int:
        return self.t

    def wait_until(self, deadline: int) -> None:
        if self.t < deadline:
            self.t = deadline
        if self.period is not None:
            self.t += self.overshoot.pop((deadline - self.base) // self.period, 0)


def sim_executive(n, period, costs, overshoot=None, **cfg):
    clock = SimClock()
    clock.period = period
    clock.overshoot = dict(overshoot or {})
    config = ExecutiveConfig(period_ns=period, spin_margin_ns=0, start_delay_ns=0, freeze_gc=False, **cfg)
    ex = Executive(config, n, clock_ns=clock, wait_until_ns=clock.wait_until)
    clock.base = clock.t  # t0 = clock at run start (start delay 0)
    seen: list[int] = []

    def step(k):
        seen.append(k)
        clock.t += costs.get(k, 0)

    summary = ex.run(step)
    return summary, ex.record, seen


# ---- simulated clock: exact -----------------------------------------------------------------

P = 1_000_000  # 1 ms simulated
DELAYS = {10: P // 2, 20: 3 * P // 2, 30: 31 * P // 10}  # 0.5, 1.5, 3.1 periods


def test_sim_delays_give_exact_overruns_skips_and_latencies():
    summary, rec, seen = sim_executive(60, P, DELAYS)
    # 0.5 P fits in its slot; 1.5 P overruns without a skip; 3.1 P overruns and skips 2 ticks.
    assert summary["overruns"] == 2
    assert list(np.flatnonzero(rec.overrun)) == [20, 30]
    assert summary["ticks_skipped"] == 2
    assert list(np.flatnonzero(rec.skipped)) == [31, 32]
    assert seen == [k for k in range(60) if k not in (31, 32)]
    assert summary["ticks_run"] == 58 and summary["halt_reason"] == "completed"
    # the late ticks start at once, late by the remainder of the overrun
    assert rec.wake_latency_ns[21] == P // 2
    assert rec.wake_latency_ns[33] == P // 10
    assert rec.wake_latency_ns[11] == 0 and rec.wake_latency_ns[22] == 0 and rec.wake_latency_ns[34] == 0
    # absolute deadlines: every on-time tick starts exactly at k * P after t0 (no drift)
    on_time = [k for k in seen if k not in (21, 33)]
    assert np.array_equal(rec.start_ns[on_time], np.array(on_time) * P)
    assert rec.start_ns[31] == NOT_RUN and rec.compute_ns[32] == NOT_RUN
    assert rec.compute_ns[30] == DELAYS[30]
    # release latency counts the skipped releases with their real lateness (as cyclictest would)
    rel = rec.release_latency_ns(P)
    assert rel.size == 60
    assert rel[31] == 20 * P // 10 + P // 10 and rel[32] == P + P // 10 and rel[33] == P // 10
    assert rel[21] == P // 2 and rel[5] == 0
    assert summary["release_latency_ns"]["max"] == float(rel[31])


def test_sim_late_wake_skips_without_overrun():
    # the wake for tick 40 comes 2.5 periods late (thread not scheduled): ticks 40, 41 skipped
    summary, rec, seen = sim_executive(50, P, {}, overshoot={40: 5 * P // 2})
    assert summary["overruns"] == 0
    assert list(np.flatnonzero(rec.skipped)) == [40, 41]
    assert 40 not in seen and 41 not in seen and 42 in seen
    assert rec.wake_latency_ns[42] == P // 2
    assert summary["skip_events"] == 1


def test_sim_overrun_skipping_past_the_end_is_counted():
    summary, rec, seen = sim_executive(10, P, {7: 5 * P})
    assert seen == list(range(8))
    assert list(np.flatnonzero(rec.skipped)) == [8, 9]
    assert summary["ticks_run"] == 8 and summary["halt_reason"] == "completed"


@pytest.mark.parametrize(
    "policy, max_overruns, last_tick, reason",
    [
        ("halt", None, 20, "overrun_limit"),  # halt at the first overrun
        ("halt", 1, 20, "overrun_limit"),
        ("halt", 2, 30, "overrun_limit"),  # halt at the second
        ("continue", 0, 20, "overrun_limit"),  # tolerate none: same as halt at the first
        ("continue", 1, 30, "overrun_limit"),  # tolerate one, halt at the second
        ("continue", 2, 59, "completed"),
        ("continue", None, 59, "completed"),
    ],
)
def test_sim_overrun_policy(policy, max_overruns, last_tick, reason):
    summary, rec, seen = sim_executive(60, P, DELAYS, overrun_policy=policy, max_overruns=max_overruns)
    assert summary["halt_reason"] == reason
    assert summary["last_tick"] == last_tick
    assert seen[-1] == last_tick
    assert summary["halted"] == (reason != "completed")


# ---- real clock, injected delays ------------------------------------------------------------

# 20 ms period. Each injected step spins until release + f * period (an absolute time), so
# neither the wake latency nor a preemption during the spin changes where the step ends;
# only a stall of > 9 ms straddling that end could change a count (_steady_real_run repeats a run
# that shows such a stall's extra overrun or skip, at most twice). The real-clock runs ask
# for SCHED_FIFO (applied for the run only, then restored): where the OS grants it, CPU hogs
# on the machine cannot preempt the loop; where it refuses, the margins above remain.
RP = 20_000_000
RT = OsTuning(fifo_priority=10)
REAL_FACTORS = {10: 0.5, 20: 1.5, 30: 3.1}
N_REAL = 40


def _real_run(**cfg):
    ex = Executive(ExecutiveConfig(period_ns=RP, os_tuning=RT, **cfg), N_REAL)
    seen: list[int] = []

    def step(k):
        seen.append(k)
        f = REAL_FACTORS.get(k)
        if f:
            end = ex.t0_ns + k * RP + int(f * RP)
            while time.monotonic_ns() < end:
                pass

    summary = ex.run(step)
    return summary, ex.record, seen


def _steady_real_run(overruns: set[int], skipped: set[int], attempts: int = 3, **cfg):
    """:func:`_real_run`, repeated (up to ``attempts`` times) while its record shows an overrun or
    a skipped tick that the injected delays do not cause (``overruns``, ``skipped``: the ticks they
    do cause): a host stall of more than half a period (a shared VM's vCPU taken away, a
    same-priority realtime thread elsewhere) is weather, and rarely strikes twice in a row; a
    loop that miscounts does so every time, and the caller's assertions then fail on the last
    run."""
    for _ in range(attempts):
        summary, rec, seen = _real_run(**cfg)
        n = seen[-1] + 1 if seen else 0
        extra = ((set(np.flatnonzero(rec.overrun[:n]).tolist()) - overruns)
                 | (set(np.flatnonzero(rec.skipped[:n]).tolist()) - skipped))
        if not extra:
            break
    return summary, rec, seen


def test_real_clock_injected_delays_counters():
    summary, rec, seen = _steady_real_run({20, 30}, {31, 32})
    assert summary["overruns"] == 2, summary
    assert list(np.flatnonzero(rec.overrun)) == [20, 30]
    assert summary["ticks_skipped"] == 2
    assert list(np.flatnonzero(rec.skipped)) == [31, 32]
    assert seen == [k for k in range(N_REAL) if k not in (31, 32)]
    # the tick after each overrun starts late by the overrun's remainder (0.5 and 0.1 periods)
    assert 0.5 * RP <= rec.wake_latency_ns[21] < 0.9 * RP
    assert 0.1 * RP <= rec.wake_latency_ns[33] < 0.6 * RP
    assert rec.start_ns[30] + rec.compute_ns[30] >= 31 * RP // 10 + 30 * RP
    # the delays are busy waits: the steps' own CPU time, so both overruns count as caused by compute
    assert rec.cpu_ns[20] >= 1.2 * RP and rec.cpu_ns[30] >= 2.8 * RP
    assert rec.cpu_ns[10] <= rec.compute_ns[10] + 1_000_000
    assert summary["overruns_by_compute"] == 2 and summary["cpu_ns"]["count"] == summary["ticks_run"]
    # never early: every tick starts at or after its release time
    ran = rec.ran
    assert np.all(rec.start_ns[ran] >= np.flatnonzero(ran) * RP)


def test_real_clock_halt_policy_stops_at_first_overrun():
    summary, rec, seen = _steady_real_run({20}, set(), overrun_policy="halt")
    assert summary["halt_reason"] == "overrun_limit"
    assert seen[-1] == 20 and summary["overruns"] == 1 and summary["ticks_skipped"] == 0
    assert not rec.ran[21:].any()


def test_real_clock_continue_up_to_one_overrun():
    summary, _, seen = _steady_real_run({20, 30}, {31, 32}, overrun_policy="continue", max_overruns=1)
    assert summary["halt_reason"] == "overrun_limit"
    assert seen[-1] == 30 and summary["overruns"] == 2


def test_realtime_period_is_kept_without_drift():
    period = 2_000_000
    n = 100
    summary, rec = run_fixed_step(lambda k: None, n, ExecutiveConfig(period_ns=period, start_delay_ns=0, os_tuning=RT))
    ran = np.flatnonzero(rec.ran)
    assert np.all(rec.start_ns[ran] >= ran * period)
    # the last tick starts at (n-1) periods after the loop's t0 (set-up before t0 does not count):
    # a relative-sleep loop would drift past this
    assert ran[-1] == n - 1
    assert (n - 1) * period <= rec.start_ns[n - 1] < (n - 1) * period + 50_000_000
    assert summary["wake_latency_ns"]["count"] == summary["ticks_run"]


def test_afap_runs_back_to_back():
    summary, rec = run_fixed_step(lambda k: None, 5000, ExecutiveConfig(pacing="afap", period_ns=1_000_000))
    assert summary["ticks_run"] == 5000 and summary["overruns"] == 0
    assert not rec.wait_ns[:5000].any() and not rec.wake_latency_ns[:5000].any()  # no tick waited for a deadline
    assert np.all(np.diff(rec.start_ns) > 0)


# ---- lockstep ------------------------------------------------------------------------------


def test_lockstep_queue_runs_one_tick_per_go_then_times_out():
    q: queue.Queue = queue.Queue()
    for _ in range(5):
        q.put(None)
    seen: list[int] = []
    cfg = ExecutiveConfig(pacing="lockstep", lockstep_timeout_ns=50_000_000)
    summary, rec = run_fixed_step(seen.append, 10, cfg, go=q)
    assert seen == [0, 1, 2, 3, 4]
    assert summary["halt_reason"] == "lockstep_timeout"
    assert summary["ticks_run"] == 5


def test_lockstep_socket_and_event_sources():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        for _ in range(3):
            tx.sendto(b"go", rx.getsockname())
        seen: list[int] = []
        cfg = ExecutiveConfig(pacing="lockstep", lockstep_timeout_ns=500_000_000)
        summary, _ = run_fixed_step(seen.append, 3, cfg, go=rx)
        assert seen == [0, 1, 2] and summary["halt_reason"] == "completed"
    finally:
        rx.close()
        tx.close()

    ev = threading.Event()
    seen2: list[int] = []

    def step(k):
        seen2.append(k)
        if k < 3:
            ev.set()  # release the next tick

    ev.set()
    cfg = ExecutiveConfig(pacing="lockstep", lockstep_timeout_ns=50_000_000)
    summary, _ = run_fixed_step(step, 10, cfg, go=ev)
    assert seen2 == [0, 1, 2, 3] and summary["halt_reason"] == "lockstep_timeout"


def test_lockstep_requires_go():
    with pytest.raises(ValueError, match=r"^executive\.go:"):
        Executive(ExecutiveConfig(pacing="lockstep"), 10)


# ---- GC and allocation hygiene ------------------------------------------------------------


def test_gc_disabled_in_loop_and_restored():
    assert gc.isenabled()
    states: list[bool] = []
    summary, _ = run_fixed_step(lambda k: states.append(gc.isenabled()), 20, ExecutiveConfig(pacing="afap"))
    assert states == [False] * 20
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0
    assert summary["gc"]["frozen_objects"] > 0


def test_loop_creates_no_tracked_objects_and_the_measure_sees_leaks():
    n = 5000
    summary, _ = run_fixed_step(lambda k: None, n, ExecutiveConfig(pacing="afap"))
    assert abs(summary["gc"]["tracked_object_delta"]) <= 5
    kept = []
    summary_leak, _ = run_fixed_step(lambda k: kept.append({}), n, ExecutiveConfig(pacing="afap"))
    assert summary_leak["gc"]["tracked_object_delta"] >= n


def test_exception_in_step_propagates_and_restores_state():
    def step(k):
        if k == 3:
            raise RuntimeError("boom")

    ex = Executive(ExecutiveConfig(pacing="afap"), 10)
    with pytest.raises(RuntimeError, match="boom"):
        ex.run(step)
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert ex.summary["halt_reason"] == "exception" and ex.summary["ticks_run"] == 3


def test_request_stop_from_the_step_and_from_another_thread():
    ex = Executive(ExecutiveConfig(pacing="afap"), 1000)
    seen: list[int] = []

    def step(k):
        seen.append(k)
        if k == 5:
            ex.request_stop()

    summary = ex.run(step)
    assert summary["halt_reason"] == "stop_requested" and seen == list(range(6))

    ex = Executive(ExecutiveConfig(period_ns=1_000_000), 100_000)
    timer = threading.Timer(0.05, ex.request_stop)
    timer.start()
    try:
        summary = ex.run(lambda k: None)
    finally:
        timer.cancel()
    assert summary["halt_reason"] == "stop_requested"
    assert summary["ticks_run"] < 50_000  # stopped long before the end (100 s)


# ---- OS tuning: applied only when asked, always undone ------------------------------------


def test_os_tuning_not_requested_by_default():
    before = current_thread_state()
    summary, _ = run_fixed_step(lambda k: None, 5, ExecutiveConfig(pacing="afap"))
    assert summary["os_tuning"] == {"requested": False}
    assert current_thread_state() == before


def test_os_tuning_applied_or_reported_and_restored():
    before = current_thread_state()
    cpu = before["cpus"][0]
    inside: list[tuple] = []
    tuning = OsTuning(cpus=(cpu,), fifo_priority=1, mlockall=True, timer_slack_ns=1, cpu_dma_latency_us=0)
    cfg = ExecutiveConfig(period_ns=2_000_000, os_tuning=tuning)
    summary, _ = run_fixed_step(lambda k: inside.append((os.sched_getscheduler(0), sorted(os.sched_getaffinity(0)))), 5, cfg)
    rep = summary["os_tuning"]
    for key in ("affinity", "sched_fifo", "mlockall", "timer_slack", "cpu_dma_latency"):
        item = rep[key]
        assert item["applied"] or isinstance(item["error"], str), (key, item)
        if item["applied"]:
            assert item.get("restored"), (key, item)
    if rep["sched_fifo"]["applied"]:
        assert all(p == os.SCHED_FIFO for p, _ in inside)
    if rep["affinity"]["applied"]:
        assert all(c == [cpu] for _, c in inside)
    assert summary["os_restore_errors"] == {}
    assert current_thread_state() == before  # never left under SCHED_FIFO or pinned
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert "runtime_us" in rep["rt_throttling"]


def test_os_tuning_validation():
    with pytest.raises(ValueError, match=r"^os_tuning\.fifo_priority:"):
        OsTuning(fifo_priority=100)
    with pytest.raises(ValueError, match=r"^os_tuning\.cpus:"):
        OsTuning(cpus=())
    with pytest.raises(ValueError, match=r"^os_tuning\.cpu_dma_latency_us:"):
        OsTuning(cpu_dma_latency_us=-1)


# ---- config validation, statistics helpers --------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"period_ns": 0}, "period_ns"),
        ({"period_ns": 1.5e6}, "period_ns"),
        ({"pacing": "fast"}, "pacing"),
        ({"overrun_policy": "ignore"}, "overrun_policy"),
        ({"spin_margin_ns": 600_000}, "spin_margin_ns"),  # more than half the 1 ms period
        ({"overrun_policy": "halt", "max_overruns": 0}, "max_overruns"),
        ({"max_overruns": -1}, "max_overruns"),
        ({"lockstep_timeout_ns": 0}, "lockstep_timeout_ns"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(ValueError, match=rf"^executive\.{field}:"):
        ExecutiveConfig(**kwargs)


def test_default_spin_margin_scales_with_the_period():
    assert ExecutiveConfig(period_ns=1_000_000).spin_margin_ns == 200_000
    assert ExecutiveConfig(period_ns=200_000).spin_margin_ns == 50_000  # 5 kHz
    assert ExecutiveConfig(period_ns=10_000_000).spin_margin_ns == 200_000


def test_latency_stats_and_histogram_against_numpy():
    rng = np.random.default_rng(7)
    v = rng.integers(0, 3_000_000, size=10_001)
    s = latency_stats(v)
    assert s["p50"] == float(np.median(v))
    assert s["p99_9"] == float(np.percentile(v, 99.9))
    assert s["max"] == float(v.max())
    h = latency_histogram(v)
    edges = h["edges_ns"]
    assert sum(h["counts"]) == v.size and h["underflow"] == 0
    assert h["counts"][edges.index(1_000_000)] == int(np.count_nonzero((v >= 1_000_000) & (v < 2_000_000)))
    assert latency_stats(np.array([], dtype=np.int64))["p50"] is None


def test_hybrid_wait_never_returns_early():
    wait = make_hybrid_wait(200_000)
    worst_early = 0
    for _ in range(20):
        d = time.monotonic_ns() + 1_000_000
        wait(d)
        worst_early = min(worst_early, time.monotonic_ns() - d)
    assert worst_early >= 0


def test_overrun_by_a_sleeping_step_is_not_counted_as_compute():
    """A step that is descheduled (here: sleeps) past its slot overruns, but its CPU time is small:
    not an overrun of our own compute."""
    ex = Executive(ExecutiveConfig(period_ns=RP, os_tuning=RT), 10)

    def step(k):
        if k == 4:
            time.sleep(1.5 * RP * 1e-9)

    summary = ex.run(step)
    assert summary["overruns"] == 1 and summary["overruns_by_compute"] == 0
    assert ex.record.cpu_ns[4] < 0.5 * RP <= ex.record.compute_ns[4]


def test_start_at_an_absolute_time():
    t_start = time.monotonic_ns() + 30_000_000
    ex = Executive(ExecutiveConfig(period_ns=RP, os_tuning=RT, start_at_ns=t_start), 3)
    ex.run(lambda k: None)
    assert ex.t0_ns == t_start
