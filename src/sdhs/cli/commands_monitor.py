"""`sdhs monitor`: the read-only web dashboard of a running HIL test, or replay of a finished one."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, app


@app.command("monitor")
def monitor(
    attach: list[str] = typer.Option([], "--attach", metavar="HOST:PORT", help="a telemetry publisher to subscribe to; repeat for each unit"),
    replay: Optional[Path] = typer.Option(None, "--replay", metavar="RUN_DIR", help="replay a results folder (telemetry.parquet, summary.json)"),
    speed: float = typer.Option(1.0, "--speed", metavar="X", help="replay speed (1 = realtime)"),
    paused: bool = typer.Option(False, "--paused", help="open the replay paused at its start (it plays when the page opens otherwise)"),
    host: str = typer.Option("127.0.0.1", "--host", help="address to serve on (loopback unless --allow-remote)"),
    port: int = typer.Option(8050, "--port", help="port to serve on (0: any free port)"),
    allow_remote: bool = typer.Option(False, "--allow-remote", help="allow a --host that other machines can reach (no authentication!)"),
) -> None:
    """Serve the monitor page: live telemetry of `--attach` publishers, or `--replay` of a results folder.

    A replay plays when the page opens, from the start at `--speed` (`--paused`: it waits at the
    start); Play/Pause, the time cursor and the speed are in the bar under the header.

    Read-only: the page only receives; the monitor sends nothing to the units but the stream's
    subscription leases. Stop with Ctrl-C.
    """
    from sdhs.monitor.server import parse_publisher, serve

    try:
        publishers = [parse_publisher(a) for a in attach]
        if replay is not None and publishers:
            raise ValueError("--replay: give either --attach HOST:PORT ... or --replay RUN_DIR, not both")
        if paused and replay is None:
            raise ValueError("--paused: only with --replay RUN_DIR")
        serve(
            publishers=publishers or None,
            replay_dir=replay,
            speed=speed,
            paused=paused,
            host=host,
            port=port,
            allow_remote=allow_remote,
            announce=lambda line: print(line + "  (Ctrl-C to stop)", flush=True),
        )
    except ValueError as e:
        raise BadInput(str(e)) from None
    except KeyboardInterrupt:
        pass
