"""The mechanism kernels as compiled code calls them: chosen at compile time by the parameter class.

``Model.mech`` is an instance of its type's ``params`` class (a NamedTuple, numba's type of it
names the class), so a compiled loop that calls :func:`wrench`, :func:`update` or
:func:`telemetry` on it gets that type's kernel (sdhs.mechanism.types), compiled into the loop;
no other type's code is compiled. Called from Python the same functions look the type up at run
time (slower; for set-up and tests).
"""

from __future__ import annotations

from numba.core import types as nbtypes
from numba.extending import overload

from sdhs.mechanism.types import of_params


def wrench(mech, md, aux, pose, ws, daux, diag):
    """The mechanism's wrench on B: (U (J), F_B_G (3), M_B_G (3)); d aux/dt into daux; with
    ``diag`` the diagnostics into ws (sdhs.mechanism.interface)."""
    return of_params(type(mech)).wrench(mech.p, md, aux, pose, ws, daux, diag)


def update(mech, md, aux, ws, t):
    """The mechanism's discrete events after an accepted step at time t (0 or an end code)."""
    return of_params(type(mech)).update(mech.p, md, aux, ws, t)


def telemetry(mech, md, aux, ws, out):
    """The mechanism's NTEL telemetry values into out."""
    of_params(type(mech)).telemetry(mech.p, md, aux, ws, out)


def events(mech, md, aux, ws, t, g):
    """The mechanism's event functions at time t into g (NEV,), from the diagnostics of an
    evaluation with diagnostics (all 1.0 for a type without events)."""
    kernel = of_params(type(mech)).events
    if kernel is None:
        g[:] = 1.0
    else:
        kernel(mech.p, md, aux, ws, t, g)


def kernels_of(mech):
    """The registry record (sdhs.mechanism.types) of a mechanism parameter tuple's numba type
    (for overloads that compile a type's kernels into their implementation)."""
    return _kind(mech)


def _kind(mech):
    cls = getattr(mech, "instance_class", None)
    if not isinstance(mech, nbtypes.BaseNamedTuple) or cls is None:
        raise TypeError(f"a mechanism's parameters must be a registered NamedTuple (got {mech})")
    return of_params(cls)


@overload(wrench, jit_options={"fastmath": False, "_nrt": False})
def _wrench(mech, md, aux, pose, ws, daux, diag):
    kernel = _kind(mech).wrench

    def impl(mech, md, aux, pose, ws, daux, diag):
        return kernel(mech.p, md, aux, pose, ws, daux, diag)

    return impl


@overload(update, jit_options={"fastmath": False, "_nrt": False})
def _update(mech, md, aux, ws, t):
    kernel = _kind(mech).update

    def impl(mech, md, aux, ws, t):
        return kernel(mech.p, md, aux, ws, t)

    return impl


@overload(telemetry, jit_options={"fastmath": False, "_nrt": False})
def _telemetry(mech, md, aux, ws, out):
    kernel = _kind(mech).telemetry

    def impl(mech, md, aux, ws, out):
        kernel(mech.p, md, aux, ws, out)

    return impl


@overload(events, jit_options={"fastmath": False, "_nrt": False})
def _events(mech, md, aux, ws, t, g):
    kernel = _kind(mech).events
    if kernel is None:

        def none(mech, md, aux, ws, t, g):
            for i in range(g.shape[0]):
                g[i] = 1.0

        return none

    def impl(mech, md, aux, ws, t, g):
        kernel(mech.p, md, aux, ws, t, g)

    return impl
