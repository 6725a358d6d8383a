"""Compliant contact force laws: normal force (never adhesive) and regularised Coulomb friction.

Normal force on penetration ``delta`` (m, > 0 in contact) and its rate ``delta_dot`` (m/s,
> 0 while approaching):

* Kelvin-Voigt (linear spring-damper): ``F = k delta + c delta_dot``
* Hunt-Crossley: ``F = k delta^n (1 + D delta_dot)`` with ``D = a / v0``, where ``v0`` is the
  normal approach speed at the onset of this contact and ``a`` a number fixed by the target
  coefficient of restitution ``e`` and the chosen damping law (:func:`hc_damping_factor`).

Both are clipped, ``F_n = max(0, F)``: a contact only pushes. The stored energy is the spring's
``U = k delta^(n+1) / (n+1)``; everything else the normal force does is dissipation, with power
``P = (F_n - k delta^n) delta_dot`` (>= 0 also while clipped: then ``P = -k delta^n delta_dot``
with ``delta_dot < 0``, the spring energy that the clipped force does not give back).

Friction (regularised Coulomb) on the tangential slip velocity ``v_t``:
``F_t = -mu F_n v_t / sqrt(|v_t|^2 + eps^2)``, dissipating ``mu F_n |v_t|^2 / sqrt(|v_t|^2 + eps^2)``.
It equals Coulomb's ``mu F_n`` when ``|v_t| >> eps`` and is viscous (``mu F_n / eps``) near 0.

The law's constants are a block of :data:`NCL` floats inside a mechanism's ``mp`` (layout
below, built by :func:`law_block`). Sources and the exact restitution each damping law gives
are in docs/mechanism.md.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.optimize import brentq

from sdhs.layout import Layout, scalar

LAW = Layout("contact_law", [
    scalar("law", "-", "0 Kelvin-Voigt, 1 Hunt-Crossley"),
    scalar("stiffness", "N/m^n", "k: N/m (Kelvin-Voigt) or N/m^n (Hunt-Crossley)"),
    scalar("exponent", "-", "n (1 for Kelvin-Voigt)"),
    scalar("damping", "N s/m", "Kelvin-Voigt damping c"),
    scalar("hc_factor", "-", "Hunt-Crossley damping factor a = D v0"),
    scalar("min_impact_speed", "m/s", "lower bound of v0 in D = a / v0"),
    scalar("friction", "-", "friction coefficient mu"),
    scalar("friction_speed", "m/s", "friction regularisation speed eps"),
])
CL_LAW = LAW.at("law")
CL_K = LAW.at("stiffness")
CL_N = LAW.at("exponent")
CL_C = LAW.at("damping")
CL_A = LAW.at("hc_factor")
CL_VFLOOR = LAW.at("min_impact_speed")
CL_MU = LAW.at("friction")
CL_EPS = LAW.at("friction_speed")
NCL = LAW.size

LAW_KELVIN_VOIGT = 0
LAW_HUNT_CROSSLEY = 1

DAMPING_LAWS = ("exact", "flores", "gonthier", "lankarani_nikravesh", "hunt_crossley")


# ---- damping laws (set-up code) -----------------------------------------------------------


def hc_restitution(a: float) -> float:
    """Exact restitution of a 1-D Hunt-Crossley impact with D v0 = a (any k, n, mass).

    From m v dv = -k x^n (1 + D v) dx: the quantity ``D v - ln(1 + D v)`` takes the same value at
    the start (v = v0) and at the end (x = 0, v = -e v0), so e solves
    ``-e a - ln(1 - e a) = a - ln(1 + a)`` with ``0 < e a < 1`` (the force never becomes
    negative, so the non-adhesive clip is never active in this impact).
    """
    if a < 0.0:
        raise ValueError(f"a: must be >= 0 (got {a})")
    if a == 0.0:
        return 1.0
    g0 = a - math.log1p(a)

    def f(b):  # b = e a in (0, 1)
        return -b - math.log1p(-b) - g0

    hi = 1.0 - 1e-16
    b = brentq(f, 1e-300, hi, xtol=1e-15, rtol=1e-15, maxiter=200) if f(hi) > 0.0 else hi
    return b / a


def hc_damping_factor(e: float, law: str) -> float:
    """The number a = D v0 of a Hunt-Crossley damping law for target restitution e in (0, 1].

    * ``exact``: a solves :func:`hc_restitution` (a) = e, so the 1-D impact restitutes exactly e.
    * ``flores``: a = 8 (1 - e) / (5 e)  (Flores, Machado, Silva, Martins 2011)
    * ``gonthier``: a = (1 - e^2) / e    (Gonthier, McPhee, Lange, Piedboeuf 2004)
    * ``lankarani_nikravesh``: a = 3 (1 - e^2) / 4   (Lankarani, Nikravesh 1990; e near 1 only)
    * ``hunt_crossley``: a = 3 (1 - e) / 2  (Hunt, Crossley 1975)
    """
    if not (0.0 < e <= 1.0):
        raise ValueError(f"restitution: must be in (0, 1] (got {e})")
    if law == "flores":
        return 8.0 * (1.0 - e) / (5.0 * e)
    if law == "gonthier":
        return (1.0 - e * e) / e
    if law == "lankarani_nikravesh":
        return 0.75 * (1.0 - e * e)
    if law == "hunt_crossley":
        return 1.5 * (1.0 - e)
    if law == "exact":
        if e == 1.0:
            return 0.0
        # hc_restitution decreases from 1 (a = 0) towards 0 (a -> inf)
        hi = 1.0
        while hc_restitution(hi) > e:
            hi *= 2.0
        return brentq(lambda a: hc_restitution(a) - e, 0.0, hi, xtol=1e-14, rtol=1e-14, maxiter=200)
    raise ValueError(f"damping_law: unknown law {law!r} (one of {', '.join(DAMPING_LAWS)})")


def kv_restitution(zeta: float, separation: str = "force") -> float:
    """Restitution of a 1-D Kelvin-Voigt impact with damping ratio zeta = c / (2 sqrt(k m)) < 1.

    ``separation="force"``: the contact ends when the force k x + c x' returns to 0 (what the
    non-adhesive clip does; the body then flies free). ``separation="penetration"``: the classic
    ``exp(-zeta pi / sqrt(1 - zeta^2))``, ending at x = 0 after half a damped period, which needs
    the (adhesive) pull of the damper at the end.
    """
    if not (0.0 <= zeta < 1.0):
        raise ValueError(f"zeta: must be in [0, 1) (got {zeta})")
    s = zeta / math.sqrt(1.0 - zeta * zeta)
    if separation == "penetration":
        return math.exp(-s * math.pi)
    if separation != "force":
        raise ValueError(f"separation: 'force' or 'penetration' (got {separation!r})")
    # first root phi = omega_d t in (0, pi) of k x + c x' = 0 on x = v0/omega_d e^(-s phi) sin(phi)
    phi = math.atan2(2.0 * zeta * math.sqrt(1.0 - zeta * zeta), 2.0 * zeta * zeta - 1.0)
    return math.exp(-s * phi) * abs(math.cos(phi) - s * math.sin(phi))


def law_block(law: str, stiffness: float, exponent: float, damping: float, restitution: float,
              damping_law: str, min_impact_speed: float, friction: float, friction_speed: float) -> np.ndarray:
    """The NCL-float block of one contact law (see the module docstring for its meaning)."""
    cl = np.zeros(NCL)
    if law == "kelvin_voigt":
        cl[CL_LAW] = LAW_KELVIN_VOIGT
        cl[CL_N] = 1.0
        cl[CL_C] = damping
    elif law == "hunt_crossley":
        cl[CL_LAW] = LAW_HUNT_CROSSLEY
        cl[CL_N] = exponent
        cl[CL_A] = hc_damping_factor(restitution, damping_law)
    else:
        raise ValueError(f"law: unknown contact law {law!r}")
    cl[CL_K] = stiffness
    cl[CL_VFLOOR] = min_impact_speed
    cl[CL_MU] = friction
    cl[CL_EPS] = friction_speed
    return cl


def law_block_of(contact) -> np.ndarray:
    """The block of a scenario's ``contact`` section (sdhs.config.mechanisms.ContactLaw)."""
    c = contact
    return law_block(c.law, c.stiffness, c.exponent, c.damping, c.restitution, c.damping_law, c.min_impact_speed,
                     c.friction, c.friction_speed)


# ---- compiled kernels ---------------------------------------------------------------------


# normal_force, friction_force and point_contact_terms are inlined into their callers: the
# probe/cone's kernel takes the twelve results of a contact as scalars (no result array).


@njit(cache=True, inline="always")
def normal_force(mp, o, delta, delta_dot, v0):
    """(F_n, U, P_diss) of the law block mp[o:o+NCL] at penetration delta and rate delta_dot.

    v0 is the normal approach speed recorded at the onset of this contact (<= 0 if none was
    recorded yet: the current delta_dot is used). F_n >= 0 (N), U the stored energy (J),
    P_diss >= 0 the dissipated power (W). All zero when delta <= 0.
    """
    if delta <= 0.0:
        return 0.0, 0.0, 0.0
    f_el, u, f = law_terms(mp, o, delta, delta_dot, v0)
    fn = f if f > 0.0 else 0.0
    return fn, u, (fn - f_el) * delta_dot


@njit(cache=True, inline="always")
def law_terms(mp, o, delta, delta_dot, v0):
    """(elastic force, stored energy U, unclipped force F) of the law at delta > 0: the normal
    force is max(0, F), so F's sign change is a kink of the force law (a contact event)."""
    k = mp[o + CL_K]
    if mp[o + CL_LAW] == LAW_KELVIN_VOIGT:
        f_el = k * delta
        u = 0.5 * k * delta * delta
        f = f_el + mp[o + CL_C] * delta_dot
    else:
        n = mp[o + CL_N]
        # the usual exponent (Hertz, the default) without pow's call: sqrt is one instruction
        dn = delta * math.sqrt(delta) if n == 1.5 else delta**n
        f_el = k * dn
        u = f_el * delta / (n + 1.0)
        vref = v0 if v0 > 0.0 else delta_dot
        if vref < mp[o + CL_VFLOOR]:
            vref = mp[o + CL_VFLOOR]
        f = f_el * (1.0 + mp[o + CL_A] / vref * delta_dot)
    return f_el, u, f


@njit(cache=True, inline="always")
def release_function(mp, o, delta, delta_dot, v0):
    """The contact's release event function: its unclipped force F (N) while delta > 0; apart,
    -1.0 while the contact is still recorded (v0 > 0: the overlap has just ended, the type's
    update has not yet seen it) and 1.0 otherwise. Its sign change is where the normal force
    lets go: F passing through 0 while the bodies still overlap (where the clip max(0, F) takes
    over, the non-adhesive release; or F rising through 0 again), or the overlap ending with
    F > 0. The onset (F > 0 at once, from 1.0) and the end of an overlap whose force has already
    let go (F <= 0, to -1.0) are not sign changes of it: they are those of delta itself; nor is
    a near miss (apart, 1.0 throughout)."""
    if delta <= 0.0:
        return -1.0 if v0 > 0.0 else 1.0
    return law_terms(mp, o, delta, delta_dot, v0)[2]


@njit(cache=True, inline="always")
def friction_force(mp, o, fn, vtx, vty, vtz):
    """(Ftx, Fty, Ftz, P_diss): regularised Coulomb friction opposing the slip velocity v_t."""
    mu = mp[o + CL_MU]
    if mu <= 0.0 or fn <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    eps = mp[o + CL_EPS]
    v2 = vtx * vtx + vty * vty + vtz * vtz
    g = mu * fn / math.sqrt(v2 + eps * eps)
    return -g * vtx, -g * vty, -g * vtz, g * v2


@njit(cache=True, inline="always")
def point_contact_terms(mp, o, delta, nx, ny, nz, cx, cy, cz, px, py, pz, vx, vy, vz, wx, wy, wz, v0):
    """:func:`point_contact`'s twelve results as a tuple (same order as its ``res``), nothing written.

    Unused results cost nothing where this is inlined (the compiler drops them).
    """
    rx, ry, rz = cx - px, cy - py, cz - pz
    # velocity of Q's material point at c, relative to the other body
    ux = vx + wy * rz - wz * ry
    uy = vy + wz * rx - wx * rz
    uz = vz + wx * ry - wy * rx
    vn = ux * nx + uy * ny + uz * nz
    ddot = -vn
    fn, u, pn = normal_force(mp, o, delta, ddot, v0)
    ftx, fty, ftz, pt = friction_force(mp, o, fn, ux - vn * nx, uy - vn * ny, uz - vn * nz)
    fx = fn * nx + ftx
    fy = fn * ny + fty
    fz = fn * nz + ftz
    return (
        fx, fy, fz, ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx,
        fn, math.sqrt(ftx * ftx + fty * fty + ftz * ftz), u, pn, pt, ddot,
    )


@njit(cache=True, fastmath=False)
def point_contact(mp, o, delta, nx, ny, nz, cx, cy, cz, px, py, pz, vx, vy, vz, wx, wy, wz, v0, res):
    """Force of one contact on the body Q (the one the normal points into) and its bookkeeping.

    delta: penetration (m); n: unit normal (pushes Q along +n); c: contact point; p: Q's origin;
    (v, w): Q's twist relative to the other body (velocity of Q's origin, angular velocity);
    all in one frame. v0 as in :func:`normal_force`. Writes into res (>= 12 floats):
    [0:3] force on Q, [3:6] its moment about Q's origin, [6] F_n, [7] |F_t|, [8] U,
    [9] normal dissipated power, [10] friction dissipated power, [11] delta_dot.
    """
    r0, r1, r2, r3, r4, r5, r6, r7, r8, r9, r10, r11 = point_contact_terms(
        mp, o, delta, nx, ny, nz, cx, cy, cz, px, py, pz, vx, vy, vz, wx, wy, wz, v0
    )
    res[0] = r0
    res[1] = r1
    res[2] = r2
    res[3] = r3
    res[4] = r4
    res[5] = r5
    res[6] = r6
    res[7] = r7
    res[8] = r8
    res[9] = r9
    res[10] = r10
    res[11] = r11
