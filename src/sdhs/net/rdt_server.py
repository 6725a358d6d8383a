"""A virtual ATI Net F/T box: RDT over UDP plus the ``/netftapi2.xml`` configuration page.

Spec: docs/protocols/rdt.md. One thread serves UDP (requests and the paced stream), one
serves HTTP (``http.server``); both stop on :meth:`RdtServer.close` with bounded joins.

    src = HoldWrench((10.0, 0.0, -5.0, 0.1, 0.0, 0.0))
    with RdtServer(src, rdt_port=0, http_port=0) as box:   # 0: ephemeral ports
        print(box.rdt_port, box.http_port)
        ...
        src.set((0, 0, 0, 0, 0, 0))                        # change the wrench on the fly

The sample source is any ``source() -> (wrench, status)``: wrench = (Fx, Fy, Fz, Tx, Ty, Tz)
in N and N m, in the sensor frame S at its origin; status a uint32 (0 = healthy).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from sdhs.net.rdt import (
    CONFIG_PATH,
    HTTP_PORT,
    INT32_MAX,
    INT32_MIN,
    RDT_PORT,
    RECORD_SIZE,
    REQUEST_SIZE,
    UINT32_MOD,
    Calibration,
    Command,
    RdtDecodeError,
    decode_request,
    max_wrench,
    pack_record_into,
    render_config_xml,
    wrench_to_counts,
)

RATE_HZ_MIN = 1.0
RATE_HZ_MAX = 10_000.0
BUFFER_SIZE_MAX = 40  #: 40 records x 36 bytes fit one Ethernet frame
MAX_DATAGRAMS_PER_WAKE = 64  #: requests handled per wake-up before the stream gets its turn
JOIN_TIMEOUT_S = 2.0
_IDLE_POLL_S = 0.05

MODES = ("stream", "per_request")

_COMMAND_NAMES = {int(c): c.name.lower() for c in Command}


class HoldWrench:
    """A sample source that holds one wrench (N, N m) and status until :meth:`set` changes it."""

    def __init__(self, wrench=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), status: int = 0):
        self._value = (self._check(wrench), int(status))

    @staticmethod
    def _check(wrench) -> tuple:
        w = tuple(float(v) for v in wrench)
        if len(w) != 6:
            raise ValueError(f"rdt_server.hold_wrench: must have 6 values (got {len(w)})")
        return w

    def set(self, wrench, status: int = 0) -> None:
        """Replace the held wrench (one atomic assignment; safe while the server runs)."""
        self._value = (self._check(wrench), int(status))

    @property
    def wrench(self) -> tuple:
        return self._value[0]

    def __call__(self):
        return self._value

    def peek(self):
        """The held (wrench, status) without taking a sample: any thread may read it (the
        configuration page shows it as the box's current reading)."""
        return self._value


class _HttpServer(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False


class RdtServer:
    """Net F/T RDT server on ``host`` (127.0.0.1 default).

    * ``rdt_port``  UDP port (49152 like a box; 0 = ephemeral), ``http_port`` TCP port of the
      configuration page (80 like a box; 0 = ephemeral; None = no HTTP server)
    * ``calibration`` counts per unit and units that the records and the page use
    * ``rate_hz``   stream rate, 1 .. 10 000 Hz (1 kHz default)
    * ``mode``      "stream" (paced) or "per_request" (each start request is answered at once
      with its sample count of records, 0 counting as 1, at most ``max_burst``)
    * ``buffer_size`` records per datagram for buffered streaming (command 0x0003), 1 .. 40

    Sockets are bound in the constructor (so the ports are known); :meth:`start` starts the
    threads. Malformed datagrams are dropped and counted (``stats()["malformed"]``).
    """

    def __init__(
        self,
        source,
        *,
        host: str = "127.0.0.1",
        rdt_port: int = RDT_PORT,
        http_port: int | None = HTTP_PORT,
        calibration: Calibration | None = None,
        rate_hz: float = 1000.0,
        mode: str = "stream",
        buffer_size: int = 1,
        max_burst: int = 1000,
        product_name: str = "sdhs virtual Net F/T",
    ):
        if not callable(source):
            raise ValueError("rdt_server.source: must be callable, source() -> (wrench, status)")
        if not (RATE_HZ_MIN <= float(rate_hz) <= RATE_HZ_MAX):
            raise ValueError(f"rdt_server.rate_hz: must be in {RATE_HZ_MIN:g}..{RATE_HZ_MAX:g} (got {rate_hz})")
        if mode not in MODES:
            raise ValueError(f"rdt_server.mode: must be one of {list(MODES)} (got {mode!r})")
        if not (1 <= int(buffer_size) <= BUFFER_SIZE_MAX):
            raise ValueError(f"rdt_server.buffer_size: must be in 1..{BUFFER_SIZE_MAX} (got {buffer_size})")
        if int(max_burst) < 1:
            raise ValueError(f"rdt_server.max_burst: must be >= 1 (got {max_burst})")
        self._source = source
        self.host = host
        self.calibration = calibration or Calibration()
        self.rate_hz = float(rate_hz)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.mode = mode
        self.buffer_size = int(buffer_size)
        self.max_burst = int(max_burst)
        self.product_name = product_name

        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, int(rdt_port)))
        except OSError as e:
            self._sock.close()
            raise OSError(e.errno, f"rdt_server.rdt_port: cannot bind UDP {host}:{rdt_port} ({e.strerror})") from None
        self._sock.setblocking(False)
        self.rdt_port = self._sock.getsockname()[1]

        self._http: _HttpServer | None = None
        self.http_port: int | None = None
        if http_port is not None:
            try:
                self._http = _HttpServer((host, int(http_port)), self._make_handler())
            except OSError as e:
                self._sock.close()
                raise OSError(e.errno, f"rdt_server.http_port: cannot bind TCP {host}:{http_port} ({e.strerror})") from None
            self.http_port = self._http.server_address[1]

        # stream state (owned by the UDP thread)
        self._dest = None
        self._streaming = False
        self._buffered = False
        self._remaining = 0  # records still to send; -1 = infinite
        self._rdt_seq = 0
        self._ft_seq = 0
        self._bias = (0, 0, 0, 0, 0, 0)
        self._last_counts = (0, 0, 0, 0, 0, 0)
        self._last_status = 0
        self._packet = bytearray(RECORD_SIZE * BUFFER_SIZE_MAX)
        self._in_packet = 0
        self._rx = bytearray(2048)

        self._counters = {
            "requests": {name: 0 for name in _COMMAND_NAMES.values()},
            "malformed": {"length": 0, "header": 0, "command": 0},
            "records_sent": 0,
            "datagrams_sent": 0,
            "streams_started": 0,
            "late_resyncs": 0,
            "saturated_records": 0,
            "source_errors": 0,
            "send_errors": 0,
            "http_requests": 0,
        }
        self._http_lock = threading.Lock()
        self.last_error: str = ""

        self._stop = threading.Event()
        self._udp_thread = threading.Thread(target=self._serve_udp, name=f"rdt-udp-{self.rdt_port}", daemon=True)
        self._http_thread = (
            threading.Thread(target=self._http.serve_forever, kwargs={"poll_interval": _IDLE_POLL_S}, name=f"rdt-http-{self.http_port}", daemon=True)
            if self._http is not None
            else None
        )
        self._started = False
        self._closed = False

    # ---- lifecycle ---------------------------------------------------------------------------

    def start(self) -> "RdtServer":
        """Start the UDP and HTTP threads (once; later calls do nothing) and return the server.
        Raises RuntimeError after :meth:`close`."""
        if self._closed:
            raise RuntimeError("rdt_server: closed")
        if not self._started:
            self._started = True
            self._udp_thread.start()
            if self._http_thread is not None:
                self._http_thread.start()
        return self

    def close(self, timeout_s: float = JOIN_TIMEOUT_S) -> None:
        """Stop both threads (bounded joins) and close the sockets. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._http is not None:
            if self._started:
                self._http.shutdown()
            self._http.server_close()
        if self._started:
            self._udp_thread.join(timeout_s)
            if self._http_thread is not None:
                self._http_thread.join(timeout_s)
        self._sock.close()
        alive = [t.name for t in (self._udp_thread, self._http_thread) if t is not None and t.is_alive()]
        if alive:
            raise RuntimeError(f"rdt_server: threads did not stop within {timeout_s} s: {alive}")

    def __enter__(self) -> "RdtServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- state --------------------------------------------------------------------------------

    def stats(self) -> dict:
        """Snapshot of the counters (plain dict)."""
        c = self._counters
        out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in c.items()}
        out["streaming"] = self._streaming
        out["rdt_sequence"] = self._rdt_seq
        out["ft_sequence"] = self._ft_seq
        out["bias_counts"] = list(self._bias)
        return out

    def clear_bias(self) -> None:
        """Forget the software bias (the box does this on power-up)."""
        self._bias = (0, 0, 0, 0, 0, 0)

    def config_xml(self) -> bytes:
        """The configuration page (/netftapi2.xml). Its ``runft`` is the current reading in
        counts, bias applied, as a box shows it whether or not a client streams: read from the
        source's ``peek()`` where it has one (HoldWrench), else the last record sent."""
        counts, status = self._last_counts, self._last_status
        peek = getattr(self._source, "peek", None)
        if peek is not None:
            try:
                wrench, status = peek()
                raw, _ = wrench_to_counts(wrench, self.calibration)
                counts = tuple(min(INT32_MAX, max(INT32_MIN, c - b)) for c, b in zip(raw, self._bias))
            except Exception as e:  # a faulty source must not break the page
                self.last_error = f"source: {e!r}"
                counts, status = self._last_counts, self._last_status
        return render_config_xml(
            self.calibration,
            product_name=self.product_name,
            rdt_rate_hz=int(round(self.rate_hz)),
            buffer_size=self.buffer_size,
            status=int(status) & 0xFFFFFFFF,
            counts=counts,
            bias=self._bias,
        )

    # ---- HTTP --------------------------------------------------------------------------------

    def _make_handler(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            timeout = 2.0

            def do_GET(self):  # the name http.server calls
                with server._http_lock:
                    server._counters["http_requests"] += 1
                path = self.path.split("?", 1)[0]
                if path == CONFIG_PATH:
                    body, status, ctype = server.config_xml(), 200, "text/xml"
                else:
                    body, status, ctype = b"not found\n", 404, "text/plain"
                self.send_response(status)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Connection", "close")
                self.end_headers()
                self.wfile.write(body)
                self.close_connection = True

            def log_message(self, format, *args):  # quiet
                pass

        return Handler

    # ---- UDP ----------------------------------------------------------------------------------

    def _serve_udp(self) -> None:
        sock = self._sock
        stop = self._stop
        period = self.period_ns
        next_ns = 0
        while not stop.is_set():
            if self._streaming:
                timeout = max(0, next_ns - time.monotonic_ns()) * 1e-9
            else:
                timeout = _IDLE_POLL_S
            try:
                readable, _, _ = select.select([sock], [], [], timeout)
            except (OSError, ValueError):  # socket closed under us
                break
            if readable:
                started = self._drain(sock)
                if started:
                    next_ns = time.monotonic_ns()
            if self._streaming:
                now = time.monotonic_ns()
                if now >= next_ns:
                    self._produce_record()
                    next_ns += period
                    if now - next_ns >= period:
                        next_ns = now + period
                        self._counters["late_resyncs"] += 1

    def _drain(self, sock) -> bool:
        """Handle pending datagrams (bounded); True if a stream was (re)started."""
        started = False
        rx = self._rx
        for _ in range(MAX_DATAGRAMS_PER_WAKE):
            try:
                n, addr = sock.recvfrom_into(rx)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:
                self.last_error = f"recv: {e}"
                break
            if n != REQUEST_SIZE:  # also catches truncated oversize datagrams
                self._counters["malformed"]["length"] += 1
                continue
            try:
                req = decode_request(bytes(rx[:n]))
            except RdtDecodeError as e:
                self._counters["malformed"][e.reason] += 1
                continue
            started |= self._handle(req, addr)
        return started

    def _handle(self, req, addr) -> bool:
        cmd = req.command
        self._counters["requests"][_COMMAND_NAMES[cmd]] += 1
        if cmd == Command.STOP:
            self._flush()
            self._streaming = False
            self._dest = None
            return False
        if cmd in (Command.START_REALTIME, Command.START_BUFFERED):
            self._flush()
            self._dest = addr
            self._buffered = cmd == Command.START_BUFFERED
            self._rdt_seq = 0
            self._in_packet = 0
            self._counters["streams_started"] += 1
            if self.mode == "per_request":
                n = min(max(int(req.sample_count), 1), self.max_burst)
                self._remaining = n
                self._streaming = True
                for _ in range(n):
                    self._produce_record()
                self._streaming = False
                return False
            self._remaining = int(req.sample_count) if req.sample_count else -1
            self._streaming = True
            return True
        if cmd == Command.SET_SOFTWARE_BIAS:
            raw = self._sample_counts(apply_bias=False)
            if raw is not None:
                self._bias = raw
            return False
        # RESET_THRESHOLD_LATCH: no thresholds in the virtual box; counted above
        return False

    def _sample_counts(self, apply_bias: bool):
        try:
            wrench, status = self._source()
            counts, saturated = wrench_to_counts(wrench, self.calibration)
        except Exception as e:  # a faulty source must not kill the server thread
            self._counters["source_errors"] += 1
            self.last_error = f"source: {e!r}"
            return None
        if saturated:
            self._counters["saturated_records"] += 1
        self._last_status = int(status) & 0xFFFFFFFF
        if apply_bias:
            b = self._bias
            counts = tuple(min(INT32_MAX, max(INT32_MIN, c - bb)) for c, bb in zip(counts, b))
        return counts

    def _produce_record(self) -> None:
        counts = self._sample_counts(apply_bias=True)
        if counts is None:
            return
        self._ft_seq = (self._ft_seq + 1) % UINT32_MOD
        self._rdt_seq = (self._rdt_seq + 1) % UINT32_MOD
        self._last_counts = counts
        pack_record_into(self._packet, self._in_packet * RECORD_SIZE, self._rdt_seq, self._ft_seq, self._last_status, counts)
        self._in_packet += 1
        self._counters["records_sent"] += 1
        if self._remaining > 0:
            self._remaining -= 1
        per_packet = self.buffer_size if self._buffered else 1
        if self._in_packet >= per_packet or self._remaining == 0:
            self._flush()
        if self._remaining == 0:
            self._streaming = False

    def _flush(self) -> None:
        if self._in_packet == 0 or self._dest is None:
            self._in_packet = 0
            return
        try:
            self._sock.sendto(memoryview(self._packet)[: self._in_packet * RECORD_SIZE], self._dest)
            self._counters["datagrams_sent"] += 1
        except OSError as e:
            self._counters["send_errors"] += 1
            self.last_error = f"send: {e}"
        self._in_packet = 0


def parse_wrench_arg(text: str) -> tuple[float, float, float, float, float, float]:
    """'FX,FY,FZ,TX,TY,TZ' (N, N m) -> 6 floats; ValueError starting 'rig.hold_wrench:'."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 6:
        raise ValueError(f"rig.hold_wrench: expected 6 comma-separated numbers FX,FY,FZ,TX,TY,TZ (got {len(parts)})")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"rig.hold_wrench: not a number in {text!r}") from None
    if not all(v == v and abs(v) != float("inf") for v in values):
        raise ValueError(f"rig.hold_wrench: values must be finite (got {text!r})")
    return values


def serve_hold_wrench(
    wrench,
    host: str = "127.0.0.1",
    rdt_port: int = RDT_PORT,
    http_port: int | None = HTTP_PORT,
    counts_per_force: float = 1_000_000.0,
    counts_per_torque: float = 1_000_000.0,
    duration_s: float | None = None,
    *,
    rate_hz: float = 1000.0,
    mode: str = "stream",
    on_ready=None,
    stop_event: threading.Event | None = None,
) -> dict:
    """Serve a constant wrench as a Net F/T box until ``duration_s`` passes (None: until
    ``stop_event`` is set or Ctrl-C). Returns the server's final ``stats()``.

    ``wrench`` = (Fx, Fy, Fz, Tx, Ty, Tz) in N and N m (or the CLI's "FX,FY,...,TZ" string).
    Units on the wire are N and N m with the given counts per unit. ``on_ready(server)`` is
    called once the sockets are bound (e.g. to print the actual ports when 0 was asked).
    Raises ValueError for bad arguments (a wrench that would saturate the int32 counts
    included) and OSError when a port cannot be bound.
    """
    if isinstance(wrench, str):
        wrench = parse_wrench_arg(wrench)
    cal = Calibration(counts_per_force, counts_per_torque, "N", "N-m")
    f_max, t_max = max_wrench(cal)
    w = tuple(float(v) for v in wrench)
    if len(w) != 6:
        raise ValueError(f"rig.hold_wrench: must have 6 values (got {len(w)})")
    if max(abs(v) for v in w[:3]) > f_max or max(abs(v) for v in w[3:]) > t_max:
        raise ValueError(
            f"rig.hold_wrench: exceeds the int32 count range ({f_max:g} N, {t_max:g} N m at "
            f"{counts_per_force:g} / {counts_per_torque:g} counts per unit); lower counts_per_force/torque"
        )
    if duration_s is not None and not duration_s > 0:
        raise ValueError(f"rig.duration_s: must be > 0 or None (got {duration_s})")
    source = HoldWrench(w)
    stop = stop_event or threading.Event()
    server = RdtServer(source, host=host, rdt_port=rdt_port, http_port=http_port, calibration=cal, rate_hz=rate_hz, mode=mode)
    try:
        server.start()
        if on_ready is not None:
            on_ready(server)
        try:
            if duration_s is None:
                while not stop.wait(0.2):
                    pass
            else:
                stop.wait(duration_s)
        except KeyboardInterrupt:
            pass
        return server.stats()
    finally:
        server.close()
