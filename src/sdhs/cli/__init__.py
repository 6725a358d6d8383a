"""Command-line interface: thin wrappers that parse, call the library and print.

Each ``commands_*.py`` module in this package registers its commands on
:data:`sdhs.cli.app.app`; heavy imports happen inside the command bodies so that
``sdhs --help`` stays fast.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import typer

try:  # typer >= 0.20 vendors click
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover - older typer with click as a dependency
    from click import exceptions as _cx

from sdhs.cli.app import BadInput, Interrupted, RunFailed, app

for _mod in sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name.startswith("commands_")):
    importlib.import_module(f"{__name__}.{_mod}")


def main(argv: list[str] | None = None) -> int:
    """Entry point: exit 0 success, 1 run failed, 2 bad input, 130 interrupted (one line, no
    traceback)."""
    try:
        rv = app(args=argv, standalone_mode=False)
    except _cx.NoArgsIsHelpError as e:  # bare `sdhs` or a bare command group: its help
        print(e.ctx.get_help() if e.ctx is not None else e.format_message())
        return 0
    except typer.Exit as e:
        return e.exit_code
    except typer.Abort:
        print("error: aborted", file=sys.stderr)
        return 130
    except _cx.UsageError as e:
        msg = e.format_message().replace("\n", " ")
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except BadInput as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"interrupted: {e}", file=sys.stderr)
        return 130
    except RunFailed as e:
        print(f"failed: {e}", file=sys.stderr)
        return 1
    if rv == 130:  # typer's answer to a Ctrl-C outside a command's own handling
        print("interrupted: no results written", file=sys.stderr)
    return int(rv) if isinstance(rv, int) else 0


def _entry() -> None:  # console script
    sys.exit(main())
