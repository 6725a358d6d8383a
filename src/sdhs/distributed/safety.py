"""The platform state machine of the distributed HIL (docs/protocols/platform.md).

:class:`PlatformStateMachine`: idle -> engaging -> neutral_hold -> ramp -> engaged -> parking ->
settled; any fault latches ``fault`` (the platform parks within limits) until an explicit reset
flag arrives with the legs at rest; it never resumes by itself.
"""

from __future__ import annotations

import math

import numpy as np

from sdhs.distributed.faults import FaultLog
from sdhs.net import packets
from sdhs.units.rig import check_legs

S = packets.PlatformState
F = packets.FaultBits


class PlatformStateMachine:
    """The platform's states and latched faults (docs/protocols/platform.md).

    The virtual platform has no hydraulics: ``engaging``, ``neutral_hold`` and ``ramp`` last
    one tick each once the SCU requests ``engaged`` (the commands are applied throughout:
    they start at the home pose, inside limits). ``validate`` checks every command against
    the stroke and the per-tick leg step (speed limit); a failure latches a fault.
    """

    def __init__(self, length_min: float, length_max: float, speed_max: float, dt: float, home_legs, log: FaultLog,
                 rest_tol_m: float = 1e-4, rest_speed: float = 1e-3):
        self.length_min = float(length_min)
        self.length_max = float(length_max)
        self.step_max = float(speed_max) * float(dt)
        self.home = [float(v) for v in home_legs]
        self.log = log
        self.rest_tol = rest_tol_m
        self.rest_speed = rest_speed
        self.state = S.IDLE
        self.fault_bits = 0
        self.history: list[tuple[float, str]] = [(0.0, "idle")]
        self._prev = np.array(self.home, dtype=np.float64)  #: the last applied command's legs
        self._prev_seq = None
        self._lo, self._hi = self.length_min - 1e-9, self.length_max + 1e-9  # a command's stroke
        self._lo_act, self._hi_act = self.length_min - 1e-6, self.length_max + 1e-6  # the actual legs' stroke

    def _go(self, state: int, t: float) -> None:
        if state != self.state:
            self.state = state
            self.history.append((float(t), S.NAMES[state]))

    def latch(self, bit: int, t: float, reason: str) -> None:
        """Latch the fault ``bit`` (FaultBits) at time t (s) and go to ``fault``; ``reason`` is
        logged when the bit was not already set."""
        if not self.fault_bits & bit:
            self.log.add(t, reason)
        self.fault_bits |= bit
        self._go(S.FAULT, t)

    def validate(self, legs, t: float, ticks: int = 1) -> bool:
        """True if a command may be applied (``ticks``: SCU ticks since the last applied one);
        else a fault is latched."""
        legs = np.asarray(legs, dtype=np.float64)
        step_lim = self.step_max * max(1, ticks) * (1 + 1e-6) + 1e-12
        r = check_legs(legs, self._prev, self._lo, self._hi, step_lim)
        if r < 0:
            return True
        i = r // 2
        if r % 2 == 0:
            self.latch(F.STROKE, t, f"command leg {i} = {legs[i]:.6f} m outside the stroke")
        else:
            self.latch(F.INVALID_COMMAND, t, f"command leg {i} jumps {legs[i] - self._prev[i]:.3e} m in one tick")
        return False

    def command(self, mode: int, flags: int, legs, legs_act, rates_act, t: float, seq: int | None = None) -> bool:
        """Apply the state machine to one valid command; True if the command drives the legs."""
        if self.state == S.FAULT:
            if flags & 1 and self.at_rest(legs_act, rates_act):
                self.fault_bits = 0
                self._go(S.IDLE, t)
            return False
        # ticks of the SCU since the last applied command; before the first one, since the SCU's
        # tick 0 (its seq), where its limiter starts from the home pose: the SCU may have started
        # ticking before the platform did
        prev = -1 if self._prev_seq is None else self._prev_seq
        ticks = 1 if seq is None else (seq - prev) % (1 << 32)
        if not self.validate(legs, t, ticks):
            return False
        self._prev[:] = legs
        self._prev_seq = seq
        if mode == S.PARKING:
            if self.state in (S.ENGAGED, S.RAMP, S.NEUTRAL_HOLD, S.ENGAGING):
                self._go(S.PARKING, t)
            return self.state in (S.PARKING, S.SETTLED)
        if mode == S.ENGAGED:
            if self.state == S.IDLE:
                self._go(S.ENGAGING, t)
            elif self.state == S.ENGAGING:
                self._go(S.NEUTRAL_HOLD, t)
            elif self.state == S.NEUTRAL_HOLD:
                self._go(S.RAMP, t)
            elif self.state == S.RAMP:
                self._go(S.ENGAGED, t)
            return self.state in (S.ENGAGING, S.NEUTRAL_HOLD, S.RAMP, S.ENGAGED)
        return False

    def at_rest(self, legs_act, rates_act) -> bool:
        return all(abs(v) <= self.rest_speed for v in rates_act)

    def after_tick(self, legs_act, rates_act, t: float) -> None:
        if self.state == S.PARKING and self.at_rest(legs_act, rates_act) and all(
            abs(legs_act[i] - self.home[i]) <= self.rest_tol for i in range(6)
        ):
            self._go(S.SETTLED, t)

    def check_actual(self, legs_act, t: float) -> None:
        """Latch a STROKE fault at time t (s) if an actual leg length of ``legs_act`` (6,) (m) is
        outside the stroke (with 1e-6 m tolerance)."""
        legs_act = np.asarray(legs_act, dtype=np.float64)
        r = check_legs(legs_act, legs_act, self._lo_act, self._hi_act, -1.0)
        if r >= 0:
            i = r // 2
            self.latch(F.STROKE, t, f"actual leg {i} = {legs_act[i]:.6f} m outside the stroke")


class SafeStop:
    """The SCU's safe stop, by the mechanism's state (docs/distributed.md, "Safe stop").

    States (``state``): ``armed`` (no fault yet), then

    * ``parking``: no contact was ever measured: home through the limiter, as before contact;
    * ``holding``: in contact (or after it): the last valid pose, for ``hold_time``;
    * ``unloading``: the plate follows the measured wrench (damper admittance) until it is
      within ``unloaded_force`` / ``unloaded_torque`` for ``unloaded_dwell``;
    * ``retracting``: towards home at ``retract_speed``, still compliant; a pull above
      ``retract_force`` means the mechanism holds the plate (latched) -> ``held``;
      ``retract_distance`` without one (the mechanism is clear) -> ``parking``;
    * ``held``: follow the mechanism compliantly and stay there (latched, or not unloaded in
      ``unload_timeout``); ``held_fixed``: no valid wrench (sensor fault or link lost): hold the
      pose, since nothing can be unloaded without a measurement.

    The caller (the SCU) feeds each tick's measurement with :meth:`update` and commands what
    :attr:`state` says; :meth:`summary` says what was done. Times in s, forces in N, torques in N m.
    """

    def __init__(self, spec, trigger_force: float):
        self.spec = spec
        self.trigger_force = float(trigger_force)
        self.state = "armed"
        self.history: list[tuple[float, str]] = []
        self.contact_seen = False
        self.t_stop = None
        self.t_state = 0.0
        self.t_unloaded = None  # since when the wrench has been within the unloaded limits
        self.reason = ""
        self.sensor_ok = True
        self.wrench_last = (math.nan, math.nan)  # |F|, |M| of the last valid measurement
        self.wrench_start = (math.nan, math.nan)
        self.retract_stop_force = None
        self.unloaded = False
        self.why_held = ""

    def _go(self, state: str, t: float) -> None:
        if state != self.state:
            self.state = state
            self.t_state = t
            self.t_unloaded = None
            self.history.append((float(t), state))

    def observe(self, valid: bool, f: float, m: float) -> None:
        """A measurement before any fault (|F| = f, |M| = m, ``valid``): remembers a contact."""
        if valid:
            self.wrench_last = (f, m)
            if f >= self.trigger_force:
                self.contact_seen = True

    def begin(self, t: float, reason: str) -> None:
        """A fault at time t: park if no contact was ever measured, else hold."""
        if self.state != "armed":
            return
        self.t_stop = t
        self.reason = reason
        self.wrench_start = self.wrench_last
        self._go("holding" if self.contact_seen else "parking", t)

    def invalidate(self, t: float, why: str) -> None:
        """The wrench can no longer be measured (``why``): hold the pose where it is."""
        self.sensor_ok = False
        if self.state in ("holding", "unloading", "retracting", "held"):
            self.why_held = why
            self._go("held_fixed", t)

    def _within(self, f: float, m: float) -> bool:
        return f <= self.spec.unloaded_force and m <= self.spec.unloaded_torque

    def update(self, t: float, f: float, m: float, near_home: bool) -> None:
        """One tick of the stop at time t with a valid measurement |F| = f, |M| = m;
        ``near_home``: the retraction has gone far enough without a pull (the SCU then parks)."""
        sp = self.spec
        self.wrench_last = (f, m)
        within = self._within(f, m)
        if within:
            if self.t_unloaded is None:
                self.t_unloaded = t
        else:
            self.t_unloaded = None
        dwelt = self.t_unloaded is not None and t - self.t_unloaded >= sp.unloaded_dwell - 1e-9
        if self.state == "holding" and t - self.t_state >= sp.hold_time - 1e-9:
            self._go("unloading", t)
        elif self.state == "unloading":
            if dwelt:
                self.unloaded = True
                self._go("retracting", t)
            elif t - self.t_state >= sp.unload_timeout:
                self.why_held = f"not unloaded within {sp.unload_timeout:g} s"
                self._go("held", t)
        elif self.state == "retracting":
            if f > sp.retract_force:
                self.retract_stop_force = f
                self.why_held = f"retraction stopped at |F| = {f:.1f} N > {sp.retract_force:g} N: the mechanism holds the plate (latched)"
                self._go("held", t)
            elif near_home:
                self._go("parking", t)

    @property
    def stopping(self) -> bool:
        return self.state != "armed"

    @property
    def compliant(self) -> bool:
        """True while the plate follows the measured wrench."""
        return self.state in ("unloading", "retracting", "held")

    @property
    def action(self) -> str:
        """What the stop ended in: ``parked``, ``held`` or ``none`` (no fault)."""
        if self.state == "armed":
            return "none"
        return "parked" if self.state == "parking" else "held"

    def describe(self, settled: bool) -> str:
        """One line: what the stop did, for the verdict."""
        f, m = self.wrench_last
        if self.state == "armed":
            return "no safe stop"
        if not self.contact_seen:
            return "no contact: parked" + ("" if settled else " (not settled)")
        parts = [f"in contact (|F| = {self.wrench_start[0]:.0f} N at the fault): held the pose"]
        if self.unloaded:
            parts.append("unloaded")
        if self.state == "parking":
            parts.append("retracted and parked" + ("" if settled else " (not settled)"))
        elif self.state == "held":
            parts.append(f"{self.why_held}; holding compliantly at |F| = {f:.0f} N, |M| = {m:.0f} N m"
                         + ("" if settled else " (not settled)"))
        elif self.state == "held_fixed":
            parts.append(f"{self.why_held}: cannot unload; holding the pose (last valid |F| = {f:.0f} N)"
                         + ("" if settled else " (not settled)"))
        else:
            parts.append(f"still {self.state} at the end")
        return ", ".join(parts)

    def summary(self, settled: bool) -> dict:
        f, m = self.wrench_last
        return {"action": self.action, "contact_seen": self.contact_seen, "states": self.history,
                "unloaded": self.unloaded, "sensor_ok": self.sensor_ok,
                "wrench_at_fault": {"F_N": _num(self.wrench_start[0]), "M_N_m": _num(self.wrench_start[1])},
                "wrench_last": {"F_N": _num(f), "M_N_m": _num(m)},
                "retract_stop_force_N": self.retract_stop_force, "held_because": self.why_held or None,
                "description": self.describe(settled)}


def _num(v: float):
    return float(v) if math.isfinite(v) else None
