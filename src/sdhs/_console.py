"""The `sdhs` command's entry point: Ctrl-C while the command line is still being imported
exits 130 with one line, as it does later (sdhs.cli.main)."""

from __future__ import annotations

import sys


def main() -> None:
    """Import the command line and run it."""
    try:
        from sdhs.cli import _entry
    except KeyboardInterrupt:
        print("interrupted: no results written (the command had not started)", file=sys.stderr)
        sys.exit(130)
    _entry()
