"""The one mechanism interface: compiled dispatch over the mechanism types.

Types (``mtype``): ``MECH_NONE``, ``MECH_LINK`` (spring-damper between two points, below),
``MECH_PLANE`` (sphere on plane, :mod:`sdhs.mechanism.plane_contact`), ``MECH_BUFFER6``
(6-DOF spring-damper between two frames, :mod:`sdhs.mechanism.buffer6`) and
``MECH_PROBE_CONE`` (probe/cone with capture latch, buffer and retraction,
:mod:`sdhs.mechanism.probe_cone`). docs/mechanism.md describes them.

A mechanism is an internal element between the active body A and the passive body B. Its
massless parts exert an equal and opposite wrench on the two bodies. It sees only the
relative motion, expressed in the static frame G (fixed to A):

* ``p_GB_G``  position of B's centroid relative to G's origin, in G
* ``R_GB``    orientation of B relative to G (3x3)
* ``v_GB_G``  d/dt of p_GB_G as seen in G (so: relative to A's material points)
* ``w_GB_G``  angular velocity of B relative to G (= relative to A), in G
* ``ws``      scratch space of length :data:`NWS` (no meaning between calls)

A-side geometry is stored in G (it is fixed there), B-side geometry in B.

Arrays (all float64):

* ``mp``  constant parameters, layout per type (built by :mod:`sdhs.mechanism.build`)
* ``md``  discrete state of length :data:`ND` (latch flags, phase, event times), changed only by
  :func:`mech_update` between steps
* ``aux`` continuous state of length :data:`NAUX`, integrated with the bodies: slots
  ``0 .. NXM-1`` are the mechanism's own states (if any), slots ``NXM .. NAUX-1`` the energy
  each element has taken out of the bodies and springs (J): >= 0 for dampers and friction,
  negative for drives that put energy in (the probe's latch closing, its retraction). Then
  kinetic + stored + sum(aux[NXM:]) is constant to the integrator's accuracy.

Functions:

* :func:`mech_eval` -> the wrench on B (force ``out_w[0:3]`` and moment about B's centroid
  ``out_w[3:6]``, both in G) and ``out_daux`` (d aux / dt); returns the stored (potential)
  energy of the mechanism in J.
* :func:`mech_update` after each accepted step: discrete events (capture latch, phase changes,
  the onset speeds of contacts); it changes ``md`` only, never ``aux``; returns 0, or an event
  code > 0 that ends the run (``END_*``, named in ``END_NAMES``; ``END_FAILURES`` are failures,
  ``END_ALIGNED`` a successful stop).
* :func:`mech_telemetry` -> ``out_tel`` (:data:`NTEL` values, named per type in
  :mod:`sdhs.mechanism.build`).
* :func:`mech_diagnostics`, :func:`mech_update_diag`, :func:`mech_telemetry_diag`: for a loop
  that evaluates each accepted state once: the diagnostics that update and telemetry need are
  left in ``ws`` (by that evaluation, or by mech_diagnostics), and update and telemetry read them
  there instead of re-running the eval.
"""

from __future__ import annotations

import math

from numba import njit

from sdhs.math.fp import FAST

from sdhs.mechanism.buffer6 import buffer6_eval
from sdhs.mechanism.plane_contact import plane_core, plane_telemetry, plane_update
from sdhs.mechanism.probe_cone import probe_cone_telemetry, probe_cone_terms, probe_cone_update
from sdhs.mechanism.relative_pose import (
    pose_of_q_in_c,
    pose_of_q_in_c_terms,
    pose_of_q_in_c_tuples,
    wrench_on_b,
    wrench_on_b_terms,
    wrench_on_b_tuple,
)
from sdhs.mechanism.slots import (  # noqa: F401  (re-exported: the run loop reads them here)
    END_ALIGNED,
    END_BOUNCED_OFF,
    END_ESCAPED,
    END_FAILURES,
    END_NAMES,
    END_NO_CAPTURE,
    END_NONE,
    END_OUT_OF_STROKE,
    NAUX,
    ND,
    NDISS,
    NTEL,
    NWS,
    NXM,
    WS_DAUX,
    WS_DIAG,
)

MECH_NONE = 0
MECH_LINK = 1
MECH_PLANE = 2  #: sphere against plane (plane_contact.py)
MECH_BUFFER6 = 3  #: 6-DOF spring-damper between two frames (buffer6.py)
MECH_PROBE_CONE = 4  #: probe/cone with latch, buffer and retraction (probe_cone.py)

# ---- link: point-to-point spring-damper -------------------------------------------------
# mp: [0:3] attach point on A, in G (p_Ga_G); [3:6] attach point on B, in B (p_Bb_B);
#     [6] stiffness N/m; [7] damping N s/m; [8] rest length m
# aux dissipation slot NXM+0: damper. tel: [0] length, [1] length rate, [2] tension (N)


@njit(cache=True)
def _link_geometry(mp, p_GB_G, R_GB, v_GB_G, w_GB_G, tmp):
    # tmp[0:3] = r_b_G (B centroid -> b, in G), tmp[3:6] = d (a -> b), tmp[6:9] = relative velocity of b
    for i in range(3):
        tmp[i] = R_GB[i, 0] * mp[3] + R_GB[i, 1] * mp[4] + R_GB[i, 2] * mp[5]
    for i in range(3):
        tmp[3 + i] = p_GB_G[i] + tmp[i] - mp[i]
    tmp[6] = v_GB_G[0] + w_GB_G[1] * tmp[2] - w_GB_G[2] * tmp[1]
    tmp[7] = v_GB_G[1] + w_GB_G[2] * tmp[0] - w_GB_G[0] * tmp[2]
    tmp[8] = v_GB_G[2] + w_GB_G[0] * tmp[1] - w_GB_G[1] * tmp[0]
    L = math.sqrt(tmp[3] * tmp[3] + tmp[4] * tmp[4] + tmp[5] * tmp[5])
    return L


@njit(cache=True)
def _link_eval(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux):
    tmp = ws
    L = _link_geometry(mp, p_GB_G, R_GB, v_GB_G, w_GB_G, tmp)
    k, c, L0 = mp[6], mp[7], mp[8]
    if L > 0.0:
        ux, uy, uz = tmp[3] / L, tmp[4] / L, tmp[5] / L
    else:
        ux, uy, uz = 0.0, 0.0, 0.0
    Ldot = ux * tmp[6] + uy * tmp[7] + uz * tmp[8]
    T = k * (L - L0) + c * Ldot  # tension
    Fx, Fy, Fz = -T * ux, -T * uy, -T * uz  # on B, at b
    out_w[0] = Fx
    out_w[1] = Fy
    out_w[2] = Fz
    out_w[3] = tmp[1] * Fz - tmp[2] * Fy
    out_w[4] = tmp[2] * Fx - tmp[0] * Fz
    out_w[5] = tmp[0] * Fy - tmp[1] * Fx
    out_daux[NXM + 0] = c * Ldot * Ldot
    return 0.5 * k * (L - L0) * (L - L0)


@njit(cache=True)
def _link_telemetry(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_tel):
    tmp = ws
    L = _link_geometry(mp, p_GB_G, R_GB, v_GB_G, w_GB_G, tmp)
    Ldot = 0.0
    if L > 0.0:
        Ldot = (tmp[3] * tmp[6] + tmp[4] * tmp[7] + tmp[5] * tmp[8]) / L
    out_tel[0] = L
    out_tel[1] = Ldot
    out_tel[2] = mp[6] * (L - mp[8]) + mp[7] * Ldot


# ---- how the dispatch is shaped ----------------------------------------------------------
# At this size the reference counting of array arguments costs more than a probe/cone
# evaluation: compiled code increments and decrements each array argument's count (an atomic
# operation through a call each), ~12 ns per array and call, 10 arrays per mech_eval. The entry
# points and the probe/cone's kernels neither allocate arrays nor keep references to them
# beyond the call (the caller owns them), so they are compiled without reference counting
# (numba's ``_nrt=False``). The other types' kernels are called through functions compiled with
# it as before (``_nrt=True``: numba passes these flags on to the kernels it compiles for a call).
# bench/bench_mechanism.py has the numbers.


@njit(cache=True, inline="always")
def _probe_cone_refresh(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws):
    """Re-run the probe/cone's eval on this state so that ws holds its diagnostics (no wrench)."""
    for i in range(NAUX):
        ws[WS_DAUX + i] = 0.0
    (px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz) = pose_of_q_in_c_terms(
        mp[0] > 0.0, p_GB_G, R_GB, v_GB_G, w_GB_G
    )
    probe_cone_terms(
        mp, md, aux, px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz, ws, ws, WS_DAUX, True
    )


@njit(cache=True, inline="always")
def _probe_cone_eval(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux):
    """mech_eval of the probe/cone: no diagnostics (update and telemetry compute their own)."""
    for i in range(NAUX):
        out_daux[i] = 0.0
    q_on_B = mp[0] > 0.0
    (px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz) = pose_of_q_in_c_terms(
        q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G
    )
    u, f0, f1, f2, m0, m1, m2 = probe_cone_terms(
        mp, md, aux, px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz, ws, out_daux, 0, False
    )
    wrench_on_b_terms(q_on_B, R_GB, px, py, pz, f0, f1, f2, m0, m1, m2, out_w)
    return u


@njit(cache=True, inline="always")
def probe_cone_wrench_terms(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_daux):
    """The probe/cone's mech_eval on tuples, with its diagnostics: B's pose and twist relative to
    G as (p_GB_G (3), R_GB (9, row-major), v_GB_G (3), w_GB_G (3)) in; (U, F_B_G (3), M_B_G (3))
    out, d aux/dt into out_daux and the diagnostics into ws, the same numbers as
    :func:`mech_eval` and :func:`mech_diagnostics`, to the bit (the same kernel). For the
    dynamics' scalar path (two_body.deriv_diag, two_body.deriv_events; its RK stages, without
    diagnostics, take :func:`probe_cone_stage_terms`).

    The kernel is called exactly as mech_diagnostics calls it (d aux/dt into ws[WS_DAUX:], then
    copied), so that numba, which compiles one version of it per set of constant arguments,
    compiles no third one.
    """
    q_on_B = mp[0] > 0.0
    (px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz) = pose_of_q_in_c_tuples(
        q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G
    )
    for i in range(NAUX):
        ws[WS_DAUX + i] = 0.0
    u, f0, f1, f2, m0, m1, m2 = probe_cone_terms(
        mp, md, aux, px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz, ws, ws, WS_DAUX, True
    )
    for i in range(NAUX):
        out_daux[i] = ws[WS_DAUX + i]
    o0, o1, o2, o3, o4, o5 = wrench_on_b_tuple(q_on_B, R_GB, px, py, pz, f0, f1, f2, m0, m1, m2)
    return u, (o0, o1, o2), (o3, o4, o5)


# The RK stages' copy of the probe/cone kernel, compiled into the stage (two_body's scalar path):
# the call's 21 scalar arguments and 7 results would go through the stack, on the stage's
# critical path (about 4 ns a stage). One copy only: numba inlines before it prunes branches, so
# it is called from nowhere else (an inlined call in a pruned branch costs its compile time too).
_probe_cone_terms_inl = njit(cache=True, inline="always", _nrt=False, fastmath=FAST)(probe_cone_terms.py_func)


@njit(cache=True, inline="always")
def probe_cone_stage_terms(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_daux):
    """:func:`probe_cone_wrench_terms` without diagnostics (d aux/dt straight into out_daux), with
    the kernel compiled in (for the RK stages)."""
    q_on_B = mp[0] > 0.0
    (px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz) = pose_of_q_in_c_tuples(
        q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G
    )
    for i in range(NAUX):
        out_daux[i] = 0.0
    u, f0, f1, f2, m0, m1, m2 = _probe_cone_terms_inl(
        mp, md, aux, px, py, pz, r0, r1, r2, r3, r4, r5, r6, r7, r8, vx, vy, vz, wx, wy, wz, ws, out_daux, 0, False
    )
    o0, o1, o2, o3, o4, o5 = wrench_on_b_tuple(q_on_B, R_GB, px, py, pz, f0, f1, f2, m0, m1, m2)
    return u, (o0, o1, o2), (o3, o4, o5)


@njit(cache=True, _nrt=True)
def _other_eval(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux):
    """mech_eval of the types other than the probe/cone."""
    for i in range(6):
        out_w[i] = 0.0
    for i in range(NAUX):
        out_daux[i] = 0.0
    if mtype == MECH_LINK:
        return _link_eval(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux)
    if mtype == MECH_PLANE:
        q_on_B = mp[0] > 0.0
        pose_of_q_in_c(q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G, ws)
        u = plane_core(mp, md, ws, out_daux)
        wrench_on_b(q_on_B, R_GB, ws, out_w)
        return u
    if mtype == MECH_BUFFER6:
        return buffer6_eval(mp, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux)
    return 0.0


@njit(cache=True, _nrt=True)
def _plane_refresh(mp, md, p_GB_G, R_GB, v_GB_G, w_GB_G, ws):
    """Re-run the plane contact's eval on this state so that ws holds its diagnostics."""
    sink = ws[WS_DAUX:WS_DAUX + NAUX]
    for i in range(NAUX):
        sink[i] = 0.0
    q_on_B = mp[0] > 0.0
    pose_of_q_in_c(q_on_B, p_GB_G, R_GB, v_GB_G, w_GB_G, ws)
    plane_core(mp, md, ws, sink)


@njit(cache=True, _nrt=True)
def _other_update(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, t):
    if mtype == MECH_PLANE:
        _plane_refresh(mp, md, p_GB_G, R_GB, v_GB_G, w_GB_G, ws)
        return plane_update(mp, md, ws, t)
    return END_NONE


@njit(cache=True, _nrt=True)
def _other_telemetry(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_tel):
    for i in range(NTEL):
        out_tel[i] = 0.0
    if mtype == MECH_LINK:
        _link_telemetry(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_tel)
    elif mtype == MECH_PLANE:
        _plane_refresh(mp, md, p_GB_G, R_GB, v_GB_G, w_GB_G, ws)
        plane_telemetry(mp, md, ws, out_tel)
    elif mtype == MECH_BUFFER6:
        sink = ws[WS_DAUX:WS_DAUX + NAUX]
        w6 = ws[WS_DAUX - 6:WS_DAUX]
        buffer6_eval(mp, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, w6, sink)
        for i in range(8):
            out_tel[i] = ws[WS_DIAG + i]


# ---- dispatch -----------------------------------------------------------------------------


@njit(cache=True, _nrt=False)
def mech_eval(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux):
    """Wrench on B (in G, moment about B's centroid) and d aux/dt; returns stored energy (J)."""
    if mtype == MECH_PROBE_CONE:
        return _probe_cone_eval(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux)
    return _other_eval(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_w, out_daux)


@njit(cache=True, _nrt=False)
def mech_diagnostics(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws):
    """Leave in ws the diagnostics of this state that :func:`mech_update_diag` and
    :func:`mech_telemetry_diag` read (the probe/cone re-runs its eval for them; the other types'
    update and telemetry compute their own)."""
    if mtype == MECH_PROBE_CONE:
        _probe_cone_refresh(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws)


@njit(cache=True, _nrt=False)
def mech_update_diag(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, t):
    """:func:`mech_update` with ws holding this state's diagnostics (:func:`mech_diagnostics`, or
    an evaluation that left them: two_body.deriv_diag)."""
    if mtype == MECH_PROBE_CONE:
        return probe_cone_update(mp, md, aux, ws, t)
    return _other_update(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, t)


@njit(cache=True, _nrt=False)
def mech_telemetry_diag(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_tel):
    """:func:`mech_telemetry` with ws holding this state's diagnostics (as :func:`mech_update_diag`)."""
    if mtype == MECH_PROBE_CONE:
        for i in range(NTEL):
            out_tel[i] = 0.0
        probe_cone_telemetry(mp, md, aux, ws, out_tel)
    else:
        _other_telemetry(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_tel)


@njit(cache=True, _nrt=False)
def mech_update(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, t):
    """Discrete events after an accepted step at time t; returns 0 or an END_* code."""
    if mtype == MECH_PROBE_CONE:
        _probe_cone_refresh(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws)
    return mech_update_diag(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, t)


@njit(cache=True, _nrt=False)
def mech_telemetry(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_tel):
    """Mechanism-specific telemetry values (NTEL of them, unused ones 0)."""
    if mtype == MECH_PROBE_CONE:
        _probe_cone_refresh(mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws)
    mech_telemetry_diag(mtype, mp, md, aux, p_GB_G, R_GB, v_GB_G, w_GB_G, ws, out_tel)
