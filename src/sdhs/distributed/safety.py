"""The platform state machine of the distributed HIL (docs/protocols/platform.md).

:class:`PlatformStateMachine`: idle -> engaging -> neutral_hold -> ramp -> engaged -> parking ->
settled; any fault latches ``fault`` (the platform parks within limits) until an explicit reset
flag arrives with the legs at rest; it never resumes by itself.
"""

from __future__ import annotations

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
