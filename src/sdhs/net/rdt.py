"""ATI Net F/T RDT codec: request and record layouts, validation, counts <-> SI (no sockets).

Spec: docs/protocols/rdt.md. All multi-byte fields are big-endian.

* request  (8 bytes):  uint16 header 0x1234, uint16 command, uint32 sample_count (0 = infinite)
* record   (36 bytes): uint32 rdt_sequence, uint32 ft_sequence, uint32 status,
  int32 Fx Fy Fz Tx Ty Tz (counts)

Decoders raise :class:`RdtDecodeError` (a ValueError) with a short ``reason``
(``"length"``, ``"header"``, ``"command"``) for the caller to count; nothing else escapes
them for any input bytes. Conversions take and give SI: N for forces, N m for torques.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

RDT_PORT = 49152  #: UDP port of the RDT interface on a Net F/T box
HTTP_PORT = 80  #: TCP port of the box's web server (configuration page)
CONFIG_PATH = "/netftapi2.xml"  #: the configuration page
RDT_HEADER = 0x1234  #: request magic

REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")
REQUEST_SIZE = REQUEST.size  # 8
RECORD_SIZE = RECORD.size  # 36

UINT32_MOD = 1 << 32
INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1


class Command(IntEnum):
    """RDT command codes (request field ``command``)."""

    STOP = 0x0000
    START_REALTIME = 0x0002
    START_BUFFERED = 0x0003
    RESET_THRESHOLD_LATCH = 0x0041
    SET_SOFTWARE_BIAS = 0x0042


_KNOWN_COMMANDS = frozenset(int(c) for c in Command)


class RdtDecodeError(ValueError):
    """A datagram that is not a valid RDT request/record; ``reason`` is a short counter key."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class RdtRequest:
    """One decoded RDT request (8 bytes, docs/protocols/rdt.md): ``command`` a :class:`Command`
    code, ``sample_count`` the records asked for (0 = infinite)."""

    command: int
    sample_count: int = 0


@dataclass(frozen=True)
class RdtRecord:
    """One RDT record; ``counts`` = (Fx, Fy, Fz, Tx, Ty, Tz) in counts."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]


# ---- requests ----------------------------------------------------------------------------------


def encode_request(command: int, sample_count: int = 0) -> bytes:
    """8-byte request. ``command`` must be one of :class:`Command`; 0 <= sample_count < 2^32."""
    command = int(command)
    if command not in _KNOWN_COMMANDS:
        raise ValueError(f"rdt.command: unknown command 0x{command:04x}")
    if not (0 <= int(sample_count) < UINT32_MOD):
        raise ValueError(f"rdt.sample_count: must be in 0..2^32-1 (got {sample_count})")
    return REQUEST.pack(RDT_HEADER, command, int(sample_count))


def decode_request(data: bytes) -> RdtRequest:
    """Parse an 8-byte request; RdtDecodeError on wrong length, header or command."""
    if len(data) != REQUEST_SIZE:
        raise RdtDecodeError("length", f"rdt request: must be {REQUEST_SIZE} bytes (got {len(data)})")
    header, command, count = REQUEST.unpack(data)
    if header != RDT_HEADER:
        raise RdtDecodeError("header", f"rdt request: header must be 0x{RDT_HEADER:04x} (got 0x{header:04x})")
    if command not in _KNOWN_COMMANDS:
        raise RdtDecodeError("command", f"rdt request: unknown command 0x{command:04x}")
    return RdtRequest(command, count)


# ---- records -----------------------------------------------------------------------------------


def _check_record_fields(rdt_sequence, ft_sequence, status, counts) -> None:
    for name, v in (("rdt_sequence", rdt_sequence), ("ft_sequence", ft_sequence), ("status", status)):
        if not (0 <= int(v) < UINT32_MOD):
            raise ValueError(f"rdt.{name}: must be in 0..2^32-1 (got {v})")
    if len(counts) != 6:
        raise ValueError(f"rdt.counts: must have 6 values (got {len(counts)})")
    for c in counts:
        if not (INT32_MIN <= int(c) <= INT32_MAX):
            raise ValueError(f"rdt.counts: each must fit int32 (got {c})")


def encode_record(rdt_sequence: int, ft_sequence: int, status: int, counts) -> bytes:
    """36-byte record from its fields (range-checked)."""
    _check_record_fields(rdt_sequence, ft_sequence, status, counts)
    return RECORD.pack(int(rdt_sequence), int(ft_sequence), int(status), *(int(c) for c in counts))


def pack_record_into(buf, offset: int, rdt_sequence: int, ft_sequence: int, status: int, counts) -> None:
    """Write one record into ``buf[offset:offset+36]`` (no range checks: the server's fast path)."""
    RECORD.pack_into(buf, offset, rdt_sequence, ft_sequence, status, *counts)


def decode_record(data: bytes) -> RdtRecord:
    """Parse one 36-byte record; RdtDecodeError('length') otherwise."""
    if len(data) != RECORD_SIZE:
        raise RdtDecodeError("length", f"rdt record: must be {RECORD_SIZE} bytes (got {len(data)})")
    v = RECORD.unpack(data)
    return RdtRecord(v[0], v[1], v[2], v[3:9])


def decode_records(data: bytes) -> list[RdtRecord]:
    """Parse a datagram of n >= 1 records back to back (buffered streaming)."""
    n, rem = divmod(len(data), RECORD_SIZE)
    if n == 0 or rem:
        raise RdtDecodeError("length", f"rdt datagram: must be a non-zero multiple of {RECORD_SIZE} bytes (got {len(data)})")
    out = []
    for i in range(n):
        v = RECORD.unpack_from(data, i * RECORD_SIZE)
        out.append(RdtRecord(v[0], v[1], v[2], v[3:9]))
    return out


def sequence_delta(seq: int, last: int) -> int:
    """(seq - last) mod 2^32: 1 in order, 0 duplicate, 2..2^31-1 lost d-1, >= 2^31 older."""
    return (int(seq) - int(last)) % UINT32_MOD


# ---- units and calibration ---------------------------------------------------------------------

#: Newtons per force unit, keyed by the unit strings of the configuration page.
FORCE_UNIT_N = {
    "N": 1.0,
    "lbf": 4.4482216152605,
    "klbf": 4448.2216152605,
    "kN": 1000.0,
    "kgf": 9.80665,
}
#: Newton metres per torque unit.
TORQUE_UNIT_NM = {
    "N-m": 1.0,
    "N-mm": 1e-3,
    "lbf-in": 4.4482216152605 * 0.0254,
    "lbf-ft": 4.4482216152605 * 0.3048,
    "kgf-cm": 9.80665 * 0.01,
    "kN-m": 1000.0,
}
#: ATI spellings seen on boxes and in manuals -> canonical names above.
_FORCE_ALIASES = {"n": "N", "lb": "lbf", "lbs": "lbf", "kg": "kgf", "klb": "klbf", "kn": "kN"}
_TORQUE_ALIASES = {"Nm": "N-m", "Nmm": "N-mm", "kg-cm": "kgf-cm", "kgcm": "kgf-cm", "kNm": "kN-m", "lb-in": "lbf-in", "lb-ft": "lbf-ft"}
#: Numeric unit codes (``cfgfu`` / ``cfgtu``) of the Net F/T manual.
FORCE_UNIT_CODES = {1: "lbf", 2: "N", 3: "klbf", 4: "kN", 5: "kgf"}
TORQUE_UNIT_CODES = {1: "lbf-in", 2: "lbf-ft", 3: "N-m", 4: "N-mm", 5: "kgf-cm", 6: "kN-m"}
#: The unit strings the server writes (ATI's spelling for N m).
FORCE_UNIT_TEXT = {"N": "N", "lbf": "lbf", "klbf": "klbf", "kN": "kN", "kgf": "kgf"}
TORQUE_UNIT_TEXT = {"N-m": "Nm", "N-mm": "Nmm", "lbf-in": "lbf-in", "lbf-ft": "lbf-ft", "kgf-cm": "kgf-cm", "kN-m": "kN-m"}


def canonical_force_unit(text: str) -> str:
    """'N', 'lbf', ... from a page's unit string; ValueError if unknown."""
    t = text.strip()
    if t in FORCE_UNIT_N:
        return t
    alias = _FORCE_ALIASES.get(t) or _FORCE_ALIASES.get(t.lower())
    if alias:
        return alias
    raise ValueError(f"rdt.force_unit: unknown unit {text!r} (known: {sorted(FORCE_UNIT_N)})")


def canonical_torque_unit(text: str) -> str:
    """'N-m', 'N-mm', ... from a page's unit string; ValueError if unknown."""
    t = text.strip()
    if t in TORQUE_UNIT_NM:
        return t
    alias = _TORQUE_ALIASES.get(t)
    if alias:
        return alias
    raise ValueError(f"rdt.torque_unit: unknown unit {text!r} (known: {sorted(TORQUE_UNIT_NM)})")


@dataclass(frozen=True)
class Calibration:
    """Counts per unit and the units of a box (from its configuration page).

    ``counts_per_force``: counts per ``force_unit``; ``counts_per_torque``: counts per
    ``torque_unit``. Units are canonical names (keys of FORCE_UNIT_N / TORQUE_UNIT_NM).
    """

    counts_per_force: float = 1_000_000.0
    counts_per_torque: float = 1_000_000.0
    force_unit: str = "N"
    torque_unit: str = "N-m"

    def __post_init__(self):
        for name in ("counts_per_force", "counts_per_torque"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"rdt.{name}: must be finite and > 0 (got {getattr(self, name)!r})")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "force_unit", canonical_force_unit(self.force_unit))
        object.__setattr__(self, "torque_unit", canonical_torque_unit(self.torque_unit))

    @property
    def counts_per_newton(self) -> float:
        return self.counts_per_force / FORCE_UNIT_N[self.force_unit]

    @property
    def counts_per_newton_metre(self) -> float:
        return self.counts_per_torque / TORQUE_UNIT_NM[self.torque_unit]

    def scale_si_to_counts(self) -> tuple[float, float, float, float, float, float]:
        """Multipliers from (N, N, N, N m, N m, N m) to counts."""
        f, t = self.counts_per_newton, self.counts_per_newton_metre
        return (f, f, f, t, t, t)


def wrench_to_counts(wrench_si, cal: Calibration) -> tuple[tuple[int, ...], bool]:
    """Counts of a wrench (Fx, Fy, Fz in N; Tx, Ty, Tz in N m); returns (counts, saturated).

    counts = round(value * counts_per_unit), clamped to int32 (``saturated`` True if any
    axis was clamped). NaN gives ValueError.
    """
    if len(wrench_si) != 6:
        raise ValueError(f"rdt.wrench: must have 6 values (got {len(wrench_si)})")
    scale = cal.scale_si_to_counts()
    out = []
    saturated = False
    for v, s in zip(wrench_si, scale):
        x = float(v) * s
        if math.isnan(x):
            raise ValueError("rdt.wrench: NaN value")
        if x >= INT32_MAX + 0.5:
            c, saturated = INT32_MAX, True
        elif x <= INT32_MIN - 0.5:
            c, saturated = INT32_MIN, True
        else:
            c = int(round(x))
        out.append(c)
    return tuple(out), saturated


def counts_to_wrench(counts, cal: Calibration) -> tuple[float, float, float, float, float, float]:
    """Wrench (N, N, N, N m, N m, N m) from 6 counts."""
    f, t = cal.counts_per_newton, cal.counts_per_newton_metre
    return (counts[0] / f, counts[1] / f, counts[2] / f, counts[3] / t, counts[4] / t, counts[5] / t)


def max_wrench(cal: Calibration) -> tuple[float, float]:
    """Largest |force| (N) and |torque| (N m) that fit int32 counts without saturating."""
    return INT32_MAX / cal.counts_per_newton, INT32_MAX / cal.counts_per_newton_metre


# ---- configuration page -------------------------------------------------------------------------


def _fmt_count(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def render_config_xml(
    cal: Calibration,
    *,
    product_name: str = "sdhs virtual Net F/T",
    rdt_rate_hz: int = 1000,
    buffer_size: int = 1,
    status: int = 0,
    counts=(0, 0, 0, 0, 0, 0),
    bias=(0, 0, 0, 0, 0, 0),
) -> bytes:
    """The ``/netftapi2.xml`` document (docs/protocols/rdt.md, "Configuration page")."""
    fu_code = {v: k for k, v in FORCE_UNIT_CODES.items()}[cal.force_unit]
    tu_code = {v: k for k, v in TORQUE_UNIT_CODES.items()}[cal.torque_unit]
    esc = product_name.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    lines = [
        '<?xml version="1.0" encoding="utf-8"?>',
        "<netft>",
        f"<prodname>{esc}</prodname>",
        f"<cfgcpf>{_fmt_count(cal.counts_per_force)}</cfgcpf>",
        f"<cfgcpt>{_fmt_count(cal.counts_per_torque)}</cfgcpt>",
        f"<cfgfu>{fu_code}</cfgfu>",
        f"<cfgtu>{tu_code}</cfgtu>",
        f"<scfgfu>{FORCE_UNIT_TEXT[cal.force_unit]}</scfgfu>",
        f"<scfgtu>{TORQUE_UNIT_TEXT[cal.torque_unit]}</scfgtu>",
        f"<comrdtrate>{int(rdt_rate_hz)}</comrdtrate>",
        f"<comrdtbsiz>{int(buffer_size)}</comrdtbsiz>",
        f"<runstat>0x{int(status) & 0xFFFFFFFF:08x}</runstat>",
        f"<runft>{' '.join(str(int(c)) for c in counts)}</runft>",
        f"<setbias>{' '.join(str(int(c)) for c in bias)}</setbias>",
        "</netft>",
    ]
    return ("\n".join(lines) + "\n").encode("ascii")


def parse_config_xml(data: bytes) -> Calibration:
    """Calibration from a ``/netftapi2.xml`` body; ValueError naming the missing/bad element.

    Units: the strings ``scfgfu`` / ``scfgtu`` when present, else the codes ``cfgfu`` / ``cfgtu``.
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise ValueError(f"rdt.config: not well-formed XML ({e})") from None

    def text(tag):
        el = root.find(tag)
        return None if el is None or el.text is None or not el.text.strip() else el.text.strip()

    values = {}
    for tag in ("cfgcpf", "cfgcpt"):
        t = text(tag)
        if t is None:
            raise ValueError(f"rdt.config.{tag}: missing")
        try:
            values[tag] = float(t)
        except ValueError:
            raise ValueError(f"rdt.config.{tag}: not a number ({t!r})") from None

    def unit(string_tag, code_tag, codes):
        t = text(string_tag)
        if t is not None:
            return t
        c = text(code_tag)
        if c is None:
            raise ValueError(f"rdt.config.{string_tag}: missing (and no {code_tag})")
        try:
            return codes[int(c)]
        except (ValueError, KeyError):
            raise ValueError(f"rdt.config.{code_tag}: unknown unit code {c!r}") from None

    fu = unit("scfgfu", "cfgfu", FORCE_UNIT_CODES)
    tu = unit("scfgtu", "cfgtu", TORQUE_UNIT_CODES)
    return Calibration(values["cfgcpf"], values["cfgcpt"], fu, tu)
