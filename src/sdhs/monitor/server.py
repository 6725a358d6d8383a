"""Running the monitor: in this process (:func:`serve`), or as a child process for ``sdhs hil``.

``start_monitor_process(publishers)`` starts ``python -m sdhs.monitor --attach ...`` and returns
``(process, url)`` once the server listens; ``stop_monitor_process(process)`` ends it. The child
lowers its own priority (nice, and SCHED_OTHER if it inherited a realtime policy), starts its
own session (a Ctrl-C at the terminal goes to the supervisor, which stops it), and exits by
itself when its parent dies. A monitor that dies takes nothing with it: the publishers only
lose a lease (docs/monitor.md).
"""

from __future__ import annotations

import asyncio
import ipaddress
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1"}
DEFAULT_PORT = 8050
CHILD_NICE = 10
#: kernel send buffer of each browser connection (Linux doubles it). Bounded, so that a slow
#: browser's sends start waiting after about a second of data instead of queueing tens of
#: seconds of stale telemetry in an autotuned buffer; its task then skips ahead (live.py).
SEND_BUFFER_BYTES = 128 * 1024


def is_loopback(host: str) -> bool:
    """True if ``host`` is "localhost" or a loopback IPv4/IPv6 address (brackets allowed); other names are not resolved."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_publisher(text: str) -> tuple[str, int]:
    """"HOST:PORT" -> (host, port); "[::1]:5000" for IPv6. Raises ValueError("--attach: ...")."""
    t = text.strip()
    if t.startswith("["):
        host, sep, port = t[1:].partition("]:")
    else:
        host, sep, port = t.rpartition(":")
    if not sep or not host or not port:
        raise ValueError(f"--attach: expected HOST:PORT (got {text!r})")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--attach: port must be an integer (got {text!r})") from None
    if not 0 < p < 65536:
        raise ValueError(f"--attach: port must be in 1..65535 (got {p})")
    return host, p


def _url(host: str, port: int) -> str:
    h = f"[{host}]" if ":" in host else host
    return f"http://{h}:{port}/"


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)  # inherited by accepted sockets
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        raise ValueError(f"--port: cannot listen on {host}:{port} ({e.strerror or e})") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def _lower_priority(nice: int) -> None:
    """Make this process a background one: never compete with the realtime units."""
    try:
        if hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
    if nice:
        try:
            os.nice(nice)
        except OSError:
            pass


def serve(
    publishers: list[tuple[str, int]] | None = None,
    replay_dir: str | Path | None = None,
    speed: float = 1.0,
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    allow_remote: bool = False,
    paused: bool = False,
    ready_fd: int | None = None,
    parent_pid: int | None = None,
    nice: int = 0,
    announce=print,
) -> None:
    """Serve the monitor until SIGINT/SIGTERM (or the parent ``parent_pid`` is gone).

    Exactly one of ``publishers`` (live: HOST:PORT of telemetry publishers) and ``replay_dir``
    (a results folder; the page plays it when it opens, from the start at ``speed``, unless
    ``paused``). ``port`` 0 picks a free port; the URL is announced with ``announce``
    and, if ``ready_fd`` is given, written to that file descriptor as one line (then closed).
    Raises ValueError (message starting with the option) for bad arguments.
    """
    if bool(publishers) == (replay_dir is not None):
        raise ValueError("--attach: give --attach HOST:PORT (repeatable) or --replay RUN_DIR, not both or neither")
    if not (isinstance(speed, (int, float)) and 0 < speed <= 1000):
        raise ValueError(f"--speed: must be in (0, 1000] (got {speed})")
    if not 0 <= int(port) < 65536:
        raise ValueError(f"--port: must be in 0..65535 (got {port})")
    remote = not is_loopback(host)
    if remote and not allow_remote:
        raise ValueError(f"--host: {host} is not a loopback address; serving on it needs --allow-remote")

    import uvicorn

    from sdhs.monitor.app import create_app

    _lower_priority(nice)
    reader = None
    if publishers:
        from sdhs.monitor.live import LiveState, StreamReader

        pubs = list(publishers)
        state = LiveState(publishers=pubs)
        bind_host = "127.0.0.1" if all(is_loopback(h) for h, _ in pubs) else "0.0.0.0"
        reader = StreamReader(state, pubs, bind_host=bind_host)
        app_kw = {"live_state": state}
    else:
        from sdhs.monitor.replay import load_results

        try:
            data = load_results(replay_dir)
        except ValueError as e:
            raise ValueError("--replay: " + str(e).removeprefix("run_dir: ")) from None
        app_kw = {"replay": data, "speed": float(speed), "paused": bool(paused)}
    allowed = None if remote else LOOPBACK_NAMES | {host.lower().strip("[]")}
    app = create_app(allowed_hosts=allowed, **app_kw)
    sock = _bind(host, int(port))
    actual_port = sock.getsockname()[1]
    url = _url(host, actual_port)
    config = uvicorn.Config(
        app,
        log_level="warning",
        access_log=False,
        lifespan="off",
        ws_max_size=65536,
        proxy_headers=False,
        server_header=False,
        timeout_graceful_shutdown=2,
    )
    server = uvicorn.Server(config)
    if remote:
        print(
            f"warning: the monitor serves on {host}, reachable from other machines; it has no "
            "authentication and shows all telemetry to anyone who can connect",
            file=sys.stderr,
        )
    if reader is not None:
        reader.start()
    # SIGTERM is a clean stop (exit code 0): uvicorn handles it while it serves, then re-raises it
    # to the handler it found, this one, which only notes it (as it does before uvicorn starts)
    previous_term = signal.signal(signal.SIGTERM, _exit_on_term)
    try:
        asyncio.run(_run(server, sock, url, ready_fd, parent_pid, announce))
    finally:
        signal.signal(signal.SIGTERM, previous_term)
        if reader is not None:
            reader.stop()
        sock.close()


_term_requested = False


def _exit_on_term(signum, frame):
    global _term_requested
    _term_requested = True


async def _run(server, sock, url, ready_fd, parent_pid, announce) -> None:
    task = asyncio.create_task(server.serve(sockets=[sock]))
    while not server.started and not task.done():
        await asyncio.sleep(0.02)
    if server.started:
        if announce is not None:
            announce(f"monitor: {url}")
        if ready_fd is not None:
            try:
                os.write(ready_fd, (url + "\n").encode())
            finally:
                os.close(ready_fd)
    while not task.done():
        if _term_requested or (parent_pid is not None and os.getppid() != parent_pid):
            server.should_exit = True
        await asyncio.wait({task}, timeout=0.5)
    task.result()


def start_monitor_process(
    publishers: list[tuple[str, int]] | None,
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    *,
    replay_dir: str | Path | None = None,
    speed: float = 1.0,
    paused: bool = False,
    allow_remote: bool = False,
    timeout_s: float = 30.0,
    nice: int = CHILD_NICE,
) -> tuple[subprocess.Popen, str]:
    """Start the monitor in a child process attached to ``publishers`` [(host, port), ...]
    (or replaying ``replay_dir`` at ``speed``, with ``publishers`` None).

    Returns ``(process, url)`` once it listens (``port`` 0: a free port). Raises RuntimeError if
    it exits or does not listen within ``timeout_s`` (its stderr goes to this process's).
    """
    if bool(publishers) == (replay_dir is not None):
        raise ValueError("publishers: give at least one (host, port), or replay_dir instead")
    args = [sys.executable, "-m", "sdhs.monitor"]
    for h, p in publishers or ():
        args += ["--attach", f"[{h}]:{int(p)}" if ":" in h else f"{h}:{int(p)}"]
    if replay_dir is not None:
        args += ["--replay", str(replay_dir), "--speed", repr(float(speed))] + (["--paused"] if paused else [])
    args += ["--host", host, "--port", str(int(port)), "--parent-pid", str(os.getpid()), "--nice", str(int(nice)), "--quiet"]
    if allow_remote:
        args.append("--allow-remote")
    r, w = os.pipe()
    args += ["--ready-fd", str(w)]
    try:
        proc = subprocess.Popen(args, pass_fds=(w,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, start_new_session=True)
    finally:
        os.close(w)
    try:
        url = _read_line(r, proc, timeout_s)
    except BaseException:
        stop_monitor_process(proc, timeout_s=2.0)
        raise
    finally:
        os.close(r)
    return proc, url


def _read_line(fd: int, proc: subprocess.Popen, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    buf = b""
    while b"\n" not in buf:
        left = deadline - time.monotonic()
        if left <= 0:
            raise RuntimeError(f"monitor: not listening after {timeout_s:.0f} s")
        ready, _, _ = select.select([fd], [], [], min(left, 0.2))
        if ready:
            chunk = os.read(fd, 4096)
            if not chunk:
                code = proc.wait(timeout=5.0)
                raise RuntimeError(f"monitor: exited before listening (exit code {code})")
            buf += chunk
    return buf.split(b"\n", 1)[0].decode()


def stop_monitor_process(process: subprocess.Popen, timeout_s: float = 5.0) -> int:
    """End a monitor started by :func:`start_monitor_process`: SIGTERM, then SIGKILL after
    ``timeout_s``. Returns its exit code. Safe to call twice or on an exited process."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=timeout_s)
    return process.returncode


def main(argv: list[str] | None = None) -> int:
    """``python -m sdhs.monitor``: the same options as ``sdhs monitor`` (plus process plumbing)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m sdhs.monitor", description="sdhs monitor: read-only web dashboard")
    ap.add_argument("--attach", action="append", default=[], metavar="HOST:PORT")
    ap.add_argument("--replay", metavar="RUN_DIR")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--paused", action="store_true")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT)
    ap.add_argument("--allow-remote", action="store_true")
    ap.add_argument("--ready-fd", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--nice", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--quiet", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    try:
        pubs = [parse_publisher(x) for x in a.attach]
        serve(
            publishers=pubs or None,
            replay_dir=a.replay,
            speed=a.speed,
            paused=a.paused,
            host=a.host,
            port=a.port,
            allow_remote=a.allow_remote,
            ready_fd=a.ready_fd,
            parent_pid=a.parent_pid,
            nice=a.nice,
            announce=None if a.quiet else print,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0
