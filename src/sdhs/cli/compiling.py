"""What a command says while numba compiles sdhs's kernels.

numba compiles each kernel the first time a command needs it on a machine (and again after the
kernels' sources change) and caches the result (sdhs._kernel_cache says where); later commands
load it. On a 2-core machine a first `sdhs run paper` compiles for about 35 s, a first
`--loop hil` run about 75 s and a first `sdhs hil` about 85 s (docs/performance.md).
:func:`compile_notice` prints one line to stderr when the first kernel starts compiling, one
line per finished top-level kernel, and the total at the end; a command that compiles nothing
prints nothing.

A Ctrl-C while a kernel compiles stops the command when that kernel's compile ends (a line on
stderr says so): numba's compile runs long stretches of C code and calls back into Python from
them, and a KeyboardInterrupt raised inside such a callback is dropped, so the compile (and the
command) would go on. The kernels compiled before that one stay cached.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager


@contextmanager
def compile_notice(what: str = "this command", about: str = "30-90 s"):
    """Report numba's compiles (event ``numba:compile``) during the ``with`` block on stderr."""
    # imported by name: a module that imports numba in its text counts as a kernel source for
    # the compile cache's digest (sdhs._kernel_cache), and this one must not
    event = importlib.import_module("numba.core.event")

    class _Listener(event.Listener):
        def __init__(self):
            self.depth = 0
            self.t0 = None
            self.n = 0
            self.compiling = ""  #: the top-level kernel being compiled
            self.interrupted = False

        def on_start(self, ev):
            if self.t0 is None:
                self.t0 = time.perf_counter()
                where = os.environ.get("NUMBA_CACHE_DIR", "numba's cache")
                print(
                    f"compiling sdhs kernels for this machine, once (about {about} for {what} on 2 cores; "
                    f"later runs load them from {where})",
                    file=sys.stderr,
                    flush=True,
                )
            if self.depth == 0:
                self.compiling = _name(ev)
            self.depth += 1

        def on_end(self, ev):
            self.depth -= 1
            if self.depth == 0:
                self.n += 1
                print(f"  compiled {_name(ev)} ({time.perf_counter() - self.t0:.0f} s so far)", file=sys.stderr, flush=True)
                if self.interrupted:
                    raise KeyboardInterrupt

    listener = _Listener()
    previous = signal.getsignal(signal.SIGINT) if threading.current_thread() is threading.main_thread() else None
    if previous is signal.SIG_IGN:  # an ignored SIGINT (a background job) stays ignored
        previous = None
    if previous is not None:  # only the main thread sets handlers

        def on_sigint(signum, frame):
            if listener.depth > 0:  # inside a compile: stop when it ends (see the module's text)
                if not listener.interrupted:
                    listener.interrupted = True
                    print(f"interrupt: stopping once {listener.compiling} has compiled (a compile cannot be interrupted)",
                          file=sys.stderr, flush=True)
                return
            if callable(previous):
                previous(signum, frame)
            else:
                raise KeyboardInterrupt

        signal.signal(signal.SIGINT, on_sigint)
    event.register("numba:compile", listener)
    try:
        yield
    finally:
        event.unregister("numba:compile", listener)
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        if listener.t0 is not None:
            n = listener.n
            print(f"compiled {n} kernel{'' if n == 1 else 's'} in {time.perf_counter() - listener.t0:.0f} s", file=sys.stderr, flush=True)


def _name(ev) -> str:
    """The name of the kernel a numba:compile event is about."""
    dispatcher = ev.data["dispatcher"]
    return getattr(dispatcher, "__qualname__", None) or dispatcher.py_func.__qualname__
