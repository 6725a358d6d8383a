"""A compiled kernel's entry point for fixed argument types: a tick called from Python without
numba's per-call type dispatch.

Calling a numba dispatcher first types every argument; for a Model or a Data (NamedTuples of
arrays) that typing walks every field in Python, several times the kernel's own work for a
1 ms tick. A unit process calls its tick kernels on the same Model and Data every tick, so it
types them once: :func:`entry_point` returns the compiled function for those types, which
unboxes the arguments (in C) and runs.
"""

from __future__ import annotations

from typing import Callable

from numba import typeof


def entry_point(kernel, *example_args) -> Callable:
    """``kernel`` (a numba dispatcher) compiled, or loaded from the cache, for the numba types of
    ``example_args``; its entry point, to be called only with arguments of those same types
    (the same Model and Data, arrays of the same dtype, layout and dimensions, int where the
    example has an int). The arguments are not evaluated: nothing runs here."""
    sig = tuple(typeof(a) for a in example_args)
    kernel.compile(sig)
    return kernel.get_overload(sig)
