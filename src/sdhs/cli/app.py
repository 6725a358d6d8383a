"""The typer application every command module registers itself on."""

from __future__ import annotations

import os
from pathlib import Path

import typer

app = typer.Typer(
    name="sdhs",
    help="Space docking hybrid simulation: docking dynamics, probe/cone mechanism, Stewart platform, HIL loop.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        from sdhs import __version__

        typer.echo(f"sdhs {__version__}")
        raise typer.Exit(0)


@app.callback()
def _options(
    version: bool = typer.Option(False, "--version", help="print the version and exit", callback=_version, is_eager=True),
) -> None:
    """Space docking hybrid simulation: docking dynamics, probe/cone mechanism, Stewart platform, HIL loop."""


class BadInput(Exception):
    """Bad configuration or argument: printed as one line, exit code 2."""


class RunFailed(Exception):
    """The run finished but failed its requirements: printed as one line, exit code 1."""


class Interrupted(Exception):
    """Ctrl-C: printed as one line, exit code 130."""


def check_out_dir(out: Path, option: str = "--out", force: bool | None = None) -> None:
    """BadInput before any work if ``out`` cannot become the command's output: it is a file, a
    path under a file, or its nearest existing folder is not writable; for a results folder
    (``force`` given: the command's --force), also a non-empty folder that is not one."""
    if out.exists() and not out.is_dir():
        raise BadInput(f"{option}: {out} is a file, not a folder")
    parent = out
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise BadInput(f"{option}: {out} lies under the file {parent}")
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise BadInput(f"{option}: cannot write in {parent} (permission denied)")
    if force is not None:
        from sdhs.telemetry.results import out_dir_problem

        problem = out_dir_problem(out, force)
        if problem:
            raise BadInput(f"{option}: {problem}")
