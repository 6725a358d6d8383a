"""The docking dynamics' state vector ``x``: its layouts, and the model and integrator codes.

``x`` (float64, :data:`NX`) holds :data:`NBODY` body entries in the layout of the dynamics
model, then the mechanism's ``aux`` (:data:`sdhs.mechanism.slots.AUX`: its continuous states
and energy accumulators) from :data:`AUX` on.
"""

from __future__ import annotations

from typing import NamedTuple

from sdhs.layout import Block, Layout, quat, vec3
from sdhs.mechanism.slots import NAUX



EXACT_CODE = 0
PAPER_CODE = 1


class ExactModel(NamedTuple):
    """The exact model: both bodies inertial (Newton-Euler of each)."""

    code: int = EXACT_CODE


class PaperModel(NamedTuple):
    """The published reduced model (eq. 9-13 of the seed)."""

    code: int = PAPER_CODE


#: The dynamics models as ``Model.dynamics`` holds them. numba's type of each names its class,
#: so the right-hand side compiled for a Model holds that model's equations alone
#: (:func:`is_exact_type` chooses them at compile time); elsewhere compiled code branches on
#: ``dyn.code``.
EXACT = ExactModel()
PAPER = PaperModel()
MODELS = {"exact": EXACT, "paper": PAPER}


def is_exact_type(dyn) -> bool:
    """At compile time: True if ``dyn`` (a numba type) is the exact model's, False if the
    paper model's; TypeError for anything else."""
    cls = getattr(dyn, "instance_class", None)
    if cls is ExactModel:
        return True
    if cls is PaperModel:
        return False
    raise TypeError(f"a dynamics model must be sdhs.dynamics.state.EXACT or PAPER (got {dyn})")

RK4 = 0
RK6 = 1
INTEGRATORS = {"rk4": RK4, "rk6": RK6}

#: model = EXACT: both bodies' inertial states
EXACT_STATE = Layout("dynamics.x.exact", [
    vec3("p_NA_N", "m", "N", "A's centroid"), vec3("v_NA_N", "m/s", "N", "its velocity"),
    quat("q_NA", "A's attitude"), vec3("w_NA_A", "rad/s", "A", "A's body rate"),
    vec3("p_NB_N", "m", "N", "B's centroid"), vec3("v_NB_N", "m/s", "N", "its velocity"),
    quat("q_NB", "B's attitude"), vec3("w_NB_B", "rad/s", "B", "B's body rate"),
])
#: model = PAPER: the relative state of eq. 9-13, and A's inertial motion (for output only)
PAPER_STATE = Layout("dynamics.x.paper", [
    vec3("p_AB_G", "m", "G", "R21: B's centroid from A's"), vec3("v_AB_G", "m/s", "G", "its rate in G"),
    Block("phi", 3, "rad", "", "Phi = (alpha, beta, gamma), the Cardan y-z-x angles of R_GB", ("alpha", "beta", "gamma")),
    vec3("w_NA_A", "rad/s", "A", "w1"), vec3("w_NB_B", "rad/s", "B", "w2"),
    vec3("p_NA_N", "m", "N", "A's centroid"), vec3("v_NA_N", "m/s", "N", "its velocity"),
    quat("q_NA", "A's attitude"),
], size=EXACT_STATE.size)

XA_P = EXACT_STATE.at("p_NA_N")
XA_V = EXACT_STATE.at("v_NA_N")
XA_Q = EXACT_STATE.at("q_NA")
XA_W = EXACT_STATE.at("w_NA_A")
XB_P = EXACT_STATE.at("p_NB_N")
XB_V = EXACT_STATE.at("v_NB_N")
XB_Q = EXACT_STATE.at("q_NB")
XB_W = EXACT_STATE.at("w_NB_B")
XP_R = PAPER_STATE.at("p_AB_G")
XP_V = PAPER_STATE.at("v_AB_G")
XP_PHI = PAPER_STATE.at("phi")
XP_W1 = PAPER_STATE.at("w_NA_A")
XP_W2 = PAPER_STATE.at("w_NB_B")
XP_PA = PAPER_STATE.at("p_NA_N")
XP_VA = PAPER_STATE.at("v_NA_N")
XP_QA = PAPER_STATE.at("q_NA")
XP_UNUSED = PAPER_STATE.used  #: the paper layout's one free slot (kept 0)

NBODY = EXACT_STATE.size
AUX = NBODY  #: first aux slot in x
NX = NBODY + NAUX
