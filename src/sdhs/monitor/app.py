"""The monitor's web application (Starlette, ASGI): read-only by construction.

Routes, all GET (HEAD allowed); every other method on every path is answered 405 before any
routing, and nothing a browser sends reaches the telemetry loop:

| path | what |
| --- | --- |
| ``/`` | the page (static/index.html) |
| ``/static/monitor.js``, ``/static/monitor.css`` | the page's own code |
| ``/vendor/plotly.min.js`` | plotly.js as bundled in the installed ``plotly`` Python package |
| ``/config.json`` | mode (live / replay), push rate, replay speed |
| ``/status.json`` | counters (frames per source, faults) |
| ``/replay/meta.json``, ``/replay/data.bin`` | the results folder (replay mode) |
| ``/ws`` | websocket, live mode: the server pushes; whatever the browser sends is discarded |

Headers: a Content-Security-Policy that lets the page load nothing but this server's own
files (no CDN, no other origin), no framing, no referrer. On a loopback bind the ``Host``
header must name a loopback address (guards against DNS rebinding), and a websocket whose
``Origin`` is another site is refused (cross-site websocket hijacking).
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from starlette.applications import Starlette
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from sdhs.monitor import columns as monitor_columns

STATIC_DIR = Path(__file__).with_name("static")
PUSH_HZ = 20.0  #: live updates per second and client
SEND_TIMEOUT_S = 10.0  #: a client that cannot take one message in this time is dropped
READ_METHODS = ("GET", "HEAD")

CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "font-src 'self' data:; connect-src 'self'; worker-src 'self' blob:; base-uri 'none'; form-action 'none'; "
    "frame-ancestors 'none'"
)
SECURITY_HEADERS = [
    (b"content-security-policy", CSP.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"cross-origin-resource-policy", b"same-origin"),
]


def plotly_js_path() -> Path:
    """plotly.min.js as shipped inside the installed ``plotly`` package (package_data)."""
    import plotly

    path = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    if not path.is_file():
        raise FileNotFoundError(f"plotly: {path} is missing (the plotly package ships it)")
    return path


def _host_of(header: str) -> str:
    """The host part of a Host header value ("127.0.0.1:8050" -> "127.0.0.1", "[::1]:80" -> "::1")."""
    h = header.strip().lower()
    if h.startswith("["):
        return h[1 : h.find("]")] if "]" in h else h
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class ReadOnlyGuard:
    """ASGI middleware: only GET/HEAD over HTTP, Host/Origin checks, security headers."""

    def __init__(self, app, allowed_hosts: set[str] | None):
        self.app = app
        self.allowed_hosts = allowed_hosts

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = _host_of(headers.get("host", ""))
        if self.allowed_hosts is not None and host not in self.allowed_hosts:
            return await self._refuse(scope, receive, send, 400, "host not allowed")
        if scope["type"] == "websocket":
            origin = headers.get("origin")
            if origin is not None:
                o = origin.split("://", 1)[-1]
                if _host_of(o) != host:
                    return await self._refuse(scope, receive, send, 403, "cross-origin websocket refused")
            return await self.app(scope, receive, send)
        if scope["method"] not in READ_METHODS:
            resp = PlainTextResponse("read-only: only GET", status_code=405, headers={"Allow": ", ".join(READ_METHODS)})
            return await resp(scope, receive, send)

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                message = dict(message)
                message["headers"] = list(message.get("headers", [])) + SECURITY_HEADERS
            await send(message)

        return await self.app(scope, receive, send_with_headers)

    async def _refuse(self, scope, receive, send, status, text):
        if scope["type"] == "websocket":
            await receive()  # websocket.connect
            await send({"type": "websocket.close", "code": 1008})
            return
        await PlainTextResponse(text, status_code=status)(scope, receive, send)


def create_app(live_state=None, replay=None, speed: float = 1.0, paused: bool = False, allowed_hosts: set[str] | None = None, push_hz: float = PUSH_HZ):
    """The ASGI app for a live :class:`sdhs.monitor.live.LiveState` or a :class:`sdhs.monitor.replay.ReplayData`."""
    if (live_state is None) == (replay is None):
        raise ValueError("monitor: give exactly one of live_state and replay")
    mode = "live" if live_state is not None else "replay"
    plotly_path = plotly_js_path()
    replay_meta = replay.meta_json(speed, autoplay=not paused) if replay is not None else None
    replay_bytes = replay.payload() if replay is not None else None

    async def index(request):
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html", headers={"Cache-Control": "no-cache"})

    async def plotly_js(request):
        return FileResponse(plotly_path, media_type="text/javascript", headers={"Cache-Control": "max-age=3600"})

    async def config(request):
        return JSONResponse({"mode": mode, "push_hz": push_hz, "speed": speed})

    clients: dict[int, dict] = {}  # per websocket: messages sent, whether a send is waiting on the browser

    async def status(request):
        if live_state is not None:
            st = live_state.status()
            st["clients"] = [dict(c) for c in clients.values()]
            return JSONResponse(monitor_columns.json_safe(st))
        return JSONResponse({"mode": "replay", "rows": replay.rows, "rows_total": replay.rows_total, "columns": len(replay.columns)})

    async def replay_meta_json(request):
        if replay_meta is None:
            return PlainTextResponse("not in replay mode", status_code=404)
        return Response(json.dumps(replay_meta, allow_nan=False), media_type="application/json")

    async def replay_data(request):
        if replay_bytes is None:
            return PlainTextResponse("not in replay mode", status_code=404)
        return Response(replay_bytes, media_type="application/octet-stream")

    async def ws(websocket: WebSocket):
        await websocket.accept()
        if live_state is None:
            await websocket.close(code=1008)
            return
        cursor = live_state.new_cursor()
        drain = asyncio.create_task(_discard_incoming(websocket))
        period = 1.0 / push_hz
        me = clients[id(websocket)] = {"messages": 0, "sending": False}
        try:
            while not drain.done():
                for msg in live_state.snapshot(cursor):
                    text = _dumps(msg)
                    me["sending"] = True
                    await asyncio.wait_for(websocket.send_text(text), SEND_TIMEOUT_S)
                    me["sending"] = False
                    me["messages"] += 1
                await asyncio.sleep(period)
        except (WebSocketDisconnect, asyncio.TimeoutError, RuntimeError, OSError):
            pass
        finally:
            clients.pop(id(websocket), None)
            drain.cancel()
            try:
                await websocket.close()
            except (WebSocketDisconnect, RuntimeError, OSError):
                pass

    routes = [
        Route("/", index, methods=["GET", "HEAD"]),
        Route("/index.html", index, methods=["GET", "HEAD"]),
        Route("/vendor/plotly.min.js", plotly_js, methods=["GET", "HEAD"]),
        Route("/config.json", config, methods=["GET", "HEAD"]),
        Route("/status.json", status, methods=["GET", "HEAD"]),
        Route("/replay/meta.json", replay_meta_json, methods=["GET", "HEAD"]),
        Route("/replay/data.bin", replay_data, methods=["GET", "HEAD"]),
        WebSocketRoute("/ws", ws),
        Mount("/static", app=StaticFiles(directory=STATIC_DIR), name="static"),
    ]
    app = Starlette(routes=routes)
    return ReadOnlyGuard(app, allowed_hosts)


async def _discard_incoming(websocket: WebSocket) -> None:
    """Read and drop whatever the browser sends, until it closes: nothing goes anywhere."""
    try:
        while True:
            msg = await websocket.receive()
            if msg["type"] == "websocket.disconnect":
                return
    except (WebSocketDisconnect, RuntimeError, OSError):
        return


def _dumps(msg: dict) -> str:
    try:
        return json.dumps(msg, allow_nan=False, separators=(",", ":"))
    except ValueError:
        return json.dumps(monitor_columns.json_safe(msg), allow_nan=False, separators=(",", ":"))
