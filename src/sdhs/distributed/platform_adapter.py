"""The platform side of the SCU <-> platform link (docs/protocols/platform.md): the one point
where a real motion base's protocol replaces sdhs's Command/Status datagrams.

:class:`PlatformAdapter` receives the SCU's commands (validated, counted, watchdog), runs
them through the platform state machine (:class:`sdhs.distributed.safety.PlatformStateMachine`)
and sends the status back. A vendor adapter keeps this interface: ``receive(k, t, legs,
rates) -> (command to apply or None, done)``, ``send_status(...)``.
"""

from __future__ import annotations

import numpy as np

from sdhs.net import packets
from sdhs.net.wire import decode_command, pack_status
from sdhs.distributed.links import WATCHDOG_PERIODS, ArrayDecoder, CommandMessage, LinkReceiver

STALE_NS = 50_000_000  #: a command older than this is dropped (realtime)
FLAG_RESET = 1  #: command flag: reset latched faults (legs at rest)
FLAG_END = 2  #: command / location flag: the run is over, the unit ends
FLAG_STOPPING = 4  #: command flag: the SCU is stopping safely and follows the DCU's locations no more


class PlatformAdapter:
    """The platform's end of the SCU link: receives the commands on ``sock`` (watchdog of
    ``watchdog_periods``; datagrams older than STALE_NS dropped unless ``lockstep``), passes them
    through ``state_machine`` (:class:`sdhs.distributed.safety.PlatformStateMachine`) and sends
    the status to ``scu_addr`` (host, port)."""

    def __init__(self, sock, scu_addr, state_machine, lockstep: bool, watchdog_periods: int = WATCHDOG_PERIODS):
        self.rx = LinkReceiver("command", sock, ArrayDecoder(decode_command, CommandMessage),
                               stale_ns=None if lockstep else STALE_NS, watchdog_periods=watchdog_periods)
        self.sock = sock
        self.scu_addr = scu_addr
        self.sm = state_machine
        self.lockstep = lockstep
        self.last = None  #: the last command that drives the legs (None before the first)
        self._applied = CommandMessage()  # its copy: the link's message object holds the newest datagram
        self.end_reason = ""
        self.scu_stopping = False  #: a valid command has said that the SCU is stopping safely
        self.status_sent = 0
        self._buf = bytearray(packets.STATUS.size)
        self._buf_u8 = np.frombuffer(self._buf, dtype=np.uint8)
        self._seq = 0

    def receive(self, k: int, t: float, legs_act, rates_act):
        """(command to apply this tick or None, done). The command is one object updated in place
        (:class:`sdhs.distributed.links.CommandMessage`): a newly applied one has a new ``seq``."""
        if self.lockstep:
            m = self.rx.wait_seq(k)
            if m is None:
                self.end_reason = f"lockstep: no command for tick {k}"
                self.sm.log.add(t, self.end_reason)
                return None, True
        else:
            m = self.rx.poll()
            if self.rx.tripped and not self.sm.fault_bits & packets.FaultBits.COMMAND_TIMEOUT:
                self.sm.latch(packets.FaultBits.COMMAND_TIMEOUT, t, f"command link: no valid command for {self.rx.watchdog_periods} periods")
        if m is not None:
            if m.flags & FLAG_STOPPING:
                self.scu_stopping = True
            if m.flags & FLAG_END:
                self.end_reason = "end of run (SCU)"
                return None, True
            if self.sm.command(m.mode, m.flags, m.legs, legs_act, rates_act, t, m.seq):
                self.last = self._applied.copy_from(m)
                return self.last, False
            return None, False
        if self.sm.state in (packets.PlatformState.FAULT, packets.PlatformState.IDLE):
            return None, False
        return self.last, False  # hold the last command for a missing period

    def send_status(self, k: int, now_ns: int, legs, rates) -> None:
        """Send one status to the SCU: the state machine's state and fault bits, the seq of the
        last applied command, the actual leg lengths ``legs`` (6,) (m) and rates ``rates`` (6,)
        (m/s), stamped ``now_ns`` (monotonic ns). A failed send is dropped silently."""
        echo = self.last.seq if self.last is not None else 0
        self._seq += 1
        pack_status(self._buf_u8, self._seq, now_ns, now_ns, echo, self.sm.state, self.sm.fault_bits,
                    np.asarray(legs, dtype=np.float64), np.asarray(rates, dtype=np.float64))
        try:
            self.sock.sendto(self._buf, self.scu_addr)
            self.status_sent += 1
        except OSError:
            pass
