"""A point-to-point spring-damper ("link") between an attach point on A and one on B.

With ``d`` the vector from the attach point a (on A, in G) to b (on B), ``L = |d|`` and ``u =
d / L``, the tension ``T = k (L - L0) + c L'`` pulls b towards a: the force on B at b is
``-T u``. Stored energy ``1/2 k (L - L0)^2``; the damper dissipates ``c L'^2``. The dynamics-core
example (the ``free-flight-example`` preset).

Parameters: :data:`PARAMS`. Telemetry: :data:`COLUMNS`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from sdhs.config.mechanisms import LinkMechanism
from sdhs.layout import Layout, scalar, vec3
from sdhs.mechanism.geometry import frame_maps
from sdhs.mechanism.interface import Built, Column, MechanismType
from sdhs.mechanism.slots import NAUX, ND, NTEL, NXM, WS_DIAG

CODE = 1

PARAMS = Layout("link.params", [
    vec3("attach_active", "m", "G", "attach point a on A"),
    vec3("attach_passive", "m", "B", "attach point b on B"),
    scalar("stiffness", "N/m"),
    scalar("damping", "N s/m"),
    scalar("rest_length", "m"),
])
P_A_G = PARAMS.at("attach_active")
P_B_B = PARAMS.at("attach_passive")
P_K = PARAMS.at("stiffness")
P_C = PARAMS.at("damping")
P_L0 = PARAMS.at("rest_length")
NP = PARAMS.size

DISS_NAMES = ("link_damper",)
COLUMNS = (
    Column("link_length", "m", "length L of the link"),
    Column("link_rate", "m/s", "its rate L'"),
    Column("link_tension", "N", "tension k (L - L0) + c L'"),
)
TEL_NAMES = tuple(c.name for c in COLUMNS)


class LinkParams(NamedTuple):
    """The link's compiled constants: ``p`` (NP,), read-only, layout :data:`PARAMS`."""

    p: np.ndarray


@njit(cache=True, fastmath=False)
def wrench(mp, md, aux, pose, ws, daux, diag):
    """The link's wrench on B (sdhs.mechanism.interface); with ``diag`` its length, rate and
    tension into ws (the telemetry's values)."""
    p_GB_G, R_GB, v_GB_G, w_GB_G = pose
    for i in range(NAUX):
        daux[i] = 0.0
    # r = B centroid -> b, in G; d = a -> b; q = velocity of b relative to A, in G
    r0 = R_GB[0] * mp[P_B_B] + R_GB[1] * mp[P_B_B + 1] + R_GB[2] * mp[P_B_B + 2]
    r1 = R_GB[3] * mp[P_B_B] + R_GB[4] * mp[P_B_B + 1] + R_GB[5] * mp[P_B_B + 2]
    r2 = R_GB[6] * mp[P_B_B] + R_GB[7] * mp[P_B_B + 1] + R_GB[8] * mp[P_B_B + 2]
    d0 = p_GB_G[0] + r0 - mp[P_A_G]
    d1 = p_GB_G[1] + r1 - mp[P_A_G + 1]
    d2 = p_GB_G[2] + r2 - mp[P_A_G + 2]
    q0 = v_GB_G[0] + w_GB_G[1] * r2 - w_GB_G[2] * r1
    q1 = v_GB_G[1] + w_GB_G[2] * r0 - w_GB_G[0] * r2
    q2 = v_GB_G[2] + w_GB_G[0] * r1 - w_GB_G[1] * r0
    L = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    k, c, L0 = mp[P_K], mp[P_C], mp[P_L0]
    if L > 0.0:
        ux, uy, uz = d0 / L, d1 / L, d2 / L
    else:
        ux, uy, uz = 0.0, 0.0, 0.0
    Ldot = ux * q0 + uy * q1 + uz * q2
    T = k * (L - L0) + c * Ldot  # tension
    Fx, Fy, Fz = -T * ux, -T * uy, -T * uz  # on B, at b
    daux[NXM + 0] = c * Ldot * Ldot
    if diag:
        rate = 0.0
        if L > 0.0:
            rate = (d0 * q0 + d1 * q1 + d2 * q2) / L
        ws[WS_DIAG] = L
        ws[WS_DIAG + 1] = rate
        ws[WS_DIAG + 2] = k * (L - L0) + c * rate
    return 0.5 * k * (L - L0) * (L - L0), (Fx, Fy, Fz), (r1 * Fz - r2 * Fy, r2 * Fx - r0 * Fz, r0 * Fy - r1 * Fx)


@njit(cache=True, fastmath=False)
def update(mp, md, aux, ws, t):
    """No discrete events."""
    return 0


@njit(cache=True, fastmath=False)
def telemetry(mp, md, aux, ws, out_tel):
    """Length, rate and tension (:data:`COLUMNS`) from the diagnostics of :func:`wrench`."""
    for i in range(NTEL):
        out_tel[i] = 0.0
    for i in range(3):
        out_tel[i] = ws[WS_DIAG + i]


def build(spec: LinkMechanism, p_AG_A, R_AG) -> Built:
    """The compiled constants of a link spec; ``p_AG_A``, ``R_AG`` locate G on A."""
    to_G, _ = frame_maps(p_AG_A, R_AG)
    mp = np.zeros(NP)
    mp[PARAMS.span("attach_active")] = to_G(spec.attach_active)
    mp[PARAMS.span("attach_passive")] = spec.attach_passive
    mp[P_K], mp[P_C], mp[P_L0] = spec.stiffness, spec.damping, spec.rest_length
    mp.setflags(write=False)
    return Built(LinkParams(mp), np.zeros(ND), np.zeros(NAUX))


TYPE = MechanismType(
    code=CODE,
    name="link",
    spec=LinkMechanism,
    params=LinkParams,
    build=build,
    wrench=wrench,
    update=update,
    telemetry=telemetry,
    dissipation=DISS_NAMES,
    columns=COLUMNS,
    doc="point-to-point spring-damper between two attach points",
)
