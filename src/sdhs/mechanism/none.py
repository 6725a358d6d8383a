"""Free flight: no mechanism, no force between the bodies."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from sdhs.config.mechanisms import NoMechanism
from sdhs.mechanism.interface import Built, MechanismType
from sdhs.mechanism.slots import NAUX, ND, NTEL

CODE = 0


class NoParams(NamedTuple):
    """No constants (``p`` is an empty read-only array)."""

    p: np.ndarray


@njit(cache=True, fastmath=False)
def wrench(mp, md, aux, pose, ws, daux, diag):
    """No wrench, no stored energy."""
    for i in range(NAUX):
        daux[i] = 0.0
    return 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


@njit(cache=True, fastmath=False)
def update(mp, md, aux, ws, t):
    """No discrete events."""
    return 0


@njit(cache=True, fastmath=False)
def telemetry(mp, md, aux, ws, out_tel):
    """No telemetry values: ``out_tel`` (NTEL,) all 0."""
    for i in range(NTEL):
        out_tel[i] = 0.0


def build(spec: NoMechanism, p_AG_A, R_AG) -> Built:
    """The compiled constants of free flight: an empty parameter array, zero initial states."""
    p = np.zeros(0)
    p.setflags(write=False)
    return Built(NoParams(p), np.zeros(ND), np.zeros(NAUX))


TYPE = MechanismType(code=CODE, name="none", spec=NoMechanism, params=NoParams, build=build, wrench=wrench,
                     update=update, telemetry=telemetry, doc="free flight")
