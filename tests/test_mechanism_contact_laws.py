"""Contact force laws: restitution against closed forms and scipy, energy accounting, friction.

The 1-D impacts integrate a point mass (the reduced mass of the two bodies) on the compiled
plane_contact mechanism through the public interface (dispatch.wrench / dispatch.update), with a small
RK4 of this file: sphere on B, plane on A, B moving along -n with no rotation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from sdhs.config.mechanisms import ContactLaw, PlaneContactMechanism
from sdhs.mechanism import contact_laws as CL
from sdhs.mechanism import dispatch
from sdhs.mechanism import plane_contact as PL
from sdhs.mechanism import slots
from sdhs.mechanism import types as mech_types

MASS = 1181.8  # kg, 13 t and 1.3 t reduced
R_SPHERE = 0.05


def _plane(law: ContactLaw):
    spec = PlaneContactMechanism(sphere_radius=R_SPHERE, sphere_center=[0, 0, 0], plane_point=[0, 0, 0],
                                 plane_normal=[-1, 0, 0], contact=law)
    return mech_types.build(spec, np.zeros(3), np.eye(3))[1]


def impact(m, v0, dt, t_max=5.0):
    """Head-on impact of a point mass MASS at speed v0 against the plane; returns (e, energy error).

    The sphere centre starts 1 mm before touch; B moves along +x (into the plane at x = 0).
    e = separation speed / approach speed, measured once the force is zero and the sphere has
    left the plane again.
    """
    md = m.md0.copy()
    ws = np.zeros(slots.NWS)
    R = tuple(np.eye(3).ravel())
    om = (0.0, 0.0, 0.0)
    y = np.zeros(2 + slots.NAUX)  # x, v, aux
    y[0] = -R_SPHERE - 1e-3
    y[1] = v0
    da = np.zeros(slots.NAUX)

    def pose(y):
        return (y[0], 0.0, 0.0), R, (y[1], 0.0, 0.0), om

    def f(y, diag=False):
        aux = np.ascontiguousarray(y[2:])
        u, F, _ = dispatch.wrench(m.params, md, aux, pose(y), ws, da, diag)
        out = np.empty_like(y)
        out[0] = y[1]
        out[1] = F[0] / MASS
        out[2:] = da
        return out, u

    t = 0.0
    touched = False
    while t < t_max:
        k1, _ = f(y)
        k2, _ = f(y + 0.5 * dt * k1)
        k3, _ = f(y + 0.5 * dt * k2)
        k4, _ = f(y + dt * k3)
        y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
        f(y, True)
        dispatch.update(m.params, md, np.ascontiguousarray(y[2:]), ws, t)
        if y[0] > -R_SPHERE:
            touched = True
        if touched and y[0] < -R_SPHERE - 1e-4:
            break
    _, u = f(y)
    e0 = 0.5 * MASS * v0 * v0
    e1 = 0.5 * MASS * y[1] ** 2 + u + y[2 + slots.NXM:].sum()
    return -y[1] / v0, e1 - e0, md


# ---- references --------------------------------------------------------------------------


def hc_reference(k, n, a, v0, m):
    """Restitution of m x'' = -k x^n (1 + (a/v0) x') from solve_ivp at rtol 1e-12."""
    D = a / v0

    def rhs(t, y):
        x, v = y
        f = k * max(x, 0.0) ** n * (1.0 + D * v)
        return [v, -max(f, 0.0) / m]

    def leave(t, y):
        return y[0]

    leave.terminal = True
    leave.direction = -1
    T = 50.0 * (m * m / (k * k * v0 ** (n - 1))) ** (1.0 / (n + 1)) + 1.0
    sol = solve_ivp(rhs, (0.0, T), [1e-15, v0], method="DOP853", rtol=1e-12, atol=1e-15, events=leave)
    assert sol.status == 1
    return -sol.y_events[0][0][1] / v0


def kv_reference(k, c, v0, m):
    """Restitution of the non-adhesive Kelvin-Voigt impact: the contact ends when k x + c x' = 0."""

    def rhs(t, y):
        return [y[1], -(k * y[0] + c * y[1]) / m]

    def zero_force(t, y):
        return k * y[0] + c * y[1]

    zero_force.terminal = True
    zero_force.direction = -1
    sol = solve_ivp(rhs, (0.0, 10.0), [0.0, v0], method="DOP853", rtol=1e-12, atol=1e-15, events=zero_force)
    return -sol.y_events[0][0][1] / v0


# ---- Kelvin-Voigt ------------------------------------------------------------------------


@pytest.mark.parametrize("zeta", [0.05, 0.2, 0.5])
def test_kelvin_voigt_restitution_is_the_force_zero_closed_form(zeta):
    k = 2.0e6
    c = 2.0 * zeta * math.sqrt(k * MASS)
    m = _plane(ContactLaw(law="kelvin_voigt", stiffness=k, damping=c, friction=0.0))
    T = math.pi / math.sqrt(k / MASS)
    e, de, _ = impact(m, 0.1, T / 4000.0)
    closed = CL.kv_restitution(zeta, "force")
    classic = math.exp(-zeta * math.pi / math.sqrt(1 - zeta * zeta))
    assert closed == pytest.approx(kv_reference(k, c, 0.1, MASS), abs=1e-9)
    assert e == pytest.approx(closed, abs=1e-3)
    # the classic (adhesive, zero-penetration) value is a different number the test can tell apart
    assert abs(classic - closed) > 3e-3
    assert CL.kv_restitution(zeta, "penetration") == pytest.approx(classic, rel=1e-12)
    # the clipped damper's work and the spring return it withholds are all in the normal slot
    assert abs(de) < 1e-6 * 0.5 * MASS * 0.01


# ---- Hunt-Crossley -----------------------------------------------------------------------


@pytest.mark.parametrize("a", [0.05, 0.6, 2.0, 8.0])
def test_hc_restitution_relation_matches_scipy(a):
    assert CL.hc_restitution(a) == pytest.approx(hc_reference(3.0e7, 1.5, a, 0.2, 500.0), abs=1e-8)


@pytest.mark.parametrize("law", ["flores", "lankarani_nikravesh", "gonthier", "hunt_crossley", "exact"])
@pytest.mark.parametrize("e_target", [0.3, 0.8])
def test_hunt_crossley_impact_matches_reference(law, e_target):
    k, n, v0 = 1.0e7, 1.5, 0.1
    m = _plane(ContactLaw(stiffness=k, exponent=n, restitution=e_target, damping_law=law, friction=0.0))
    a = m.info["law_block"][CL.CL_A]
    ref = hc_reference(k, n, a, v0, MASS)
    # contact duration scale (Hertz): (m^2 / (k^2 v0))^(1/5) ~ tens of ms; many steps per contact
    e, de, md = impact(m, v0, 2.0e-5)
    assert e == pytest.approx(ref, abs=1e-3)
    assert ref == pytest.approx(CL.hc_restitution(a), abs=1e-8)
    if law == "exact":
        assert e == pytest.approx(e_target, abs=1e-3)
    assert abs(de) < 1e-5 * 0.5 * MASS * v0 * v0
    assert md[PL.MD_E] == pytest.approx(e, abs=2e-3)  # the restitution the mechanism itself recorded


# the restitution each damping law really gives (docs/mechanism.md, table "damping laws")
DOC_TABLE = {
    0.3: {"exact": 0.3000, "flores": 0.2562, "gonthier": 0.3042, "lankarani_nikravesh": 0.6842, "hunt_crossley": 0.5813},
    0.8: {"exact": 0.8000, "flores": 0.7885, "gonthier": 0.7680, "lankarani_nikravesh": 0.8471, "hunt_crossley": 0.8329},
    0.95: {"exact": 0.9500, "flores": 0.9468, "gonthier": 0.9359, "lankarani_nikravesh": 0.9535, "hunt_crossley": 0.9524},
}


@pytest.mark.parametrize("e", sorted(DOC_TABLE))
def test_damping_laws_give_the_documented_restitution(e):
    for law, want in DOC_TABLE[e].items():
        assert CL.hc_restitution(CL.hc_damping_factor(e, law)) == pytest.approx(want, abs=6e-5), law
    # Lankarani-Nikravesh is only good near e = 1
    assert DOC_TABLE[0.3]["lankarani_nikravesh"] - 0.3 > 0.3


# ---- the force itself ---------------------------------------------------------------------


def _np_normal(cl, delta, ddot, v0):
    """Plain reference of contact_laws.normal_force."""
    if delta <= 0:
        return 0.0, 0.0, 0.0
    k, n = cl[CL.CL_K], cl[CL.CL_N]
    if cl[CL.CL_LAW] == CL.LAW_KELVIN_VOIGT:
        fel, u, f = k * delta, 0.5 * k * delta**2, k * delta + cl[CL.CL_C] * ddot
    else:
        vref = max(v0 if v0 > 0 else ddot, cl[CL.CL_VFLOOR])
        fel = k * delta**n
        u = fel * delta / (n + 1)
        f = fel * (1 + cl[CL.CL_A] / vref * ddot)
    fn = max(f, 0.0)
    return fn, u, (fn - fel) * ddot


@settings(max_examples=200, deadline=None)
@given(
    law=st.sampled_from(["kelvin_voigt", "hunt_crossley"]),
    delta=st.floats(-1e-2, 2e-2),
    ddot=st.floats(-2.0, 2.0),
    v0=st.floats(0.0, 1.0),
    n=st.sampled_from([1.5, 1.0, 1.3, 2.2]),  # 1.5 takes delta sqrt(delta), the others pow
)
def test_normal_force_never_pulls_and_dissipates(law, delta, ddot, v0, n):
    cl = CL.law_block(law, 1e6, n, 3e3, 0.4, "flores", 0.01, 0.3, 0.01)
    fn, u, p = CL.normal_force(cl, 0, delta, ddot, v0)
    assert fn >= 0.0 and u >= 0.0 and p >= -1e-9 * (1 + abs(fn * ddot))
    ref = _np_normal(cl, delta, ddot, v0)
    assert (fn, u, p) == pytest.approx(ref, rel=1e-12, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(vt=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), fn=st.floats(0.0, 5e3))
def test_friction_opposes_slip_and_is_bounded(vt, fn):
    mu, eps = 0.3, 0.01
    cl = CL.law_block("hunt_crossley", 1e6, 1.5, 0.0, 0.5, "exact", 0.01, mu, eps)
    fx, fy, fz, p = CL.friction_force(cl, 0, fn, *vt)
    v = np.array(vt)
    F = np.array([fx, fy, fz])
    ref = -mu * fn * v / math.sqrt(v @ v + eps * eps)
    assert F == pytest.approx(ref, rel=1e-12, abs=1e-12)
    assert np.linalg.norm(F) <= mu * fn * (1 + 1e-12)
    assert p == pytest.approx(-(F @ v), rel=1e-12, abs=1e-12)


def test_point_contact_wrench_is_r_cross_f_and_friction_slows_slip():
    cl = CL.law_block("kelvin_voigt", 1e6, 1.0, 1e3, 0.5, "exact", 0.01, 0.2, 0.01)
    res = np.zeros(12)
    n = np.array([0.0, 0.6, 0.8])
    c = np.array([0.3, -0.2, 0.5])
    p = np.array([1.0, 2.0, -1.0])
    v = np.array([0.1, -0.05, 0.02])
    w = np.array([0.01, 0.2, -0.1])
    CL.point_contact(cl, 0, 2e-3, *n, *c, *p, *v, *w, 0.0, res)
    F = res[0:3]
    assert res[3:6] == pytest.approx(np.cross(c - p, F), rel=1e-12)
    u = v + np.cross(w, c - p)  # velocity of Q's point at c
    assert res[11] == pytest.approx(-(u @ n), rel=1e-12)
    ut = u - (u @ n) * n
    Ft = F - (F @ n) * n
    assert Ft @ ut < 0.0
    assert res[10] == pytest.approx(-(Ft @ ut), rel=1e-10)


def test_kv_closed_form_against_direct_root():
    # tan(phi) = -2 zeta sqrt(1 - zeta^2) / (1 - 2 zeta^2) has its first root in (pi/2, pi) for small zeta
    zeta = 0.3
    s = zeta / math.sqrt(1 - zeta**2)

    def g(phi):  # (omega_n/omega_d) sin + 2 zeta (cos - s sin), the force up to a positive factor
        return math.sin(phi) / math.sqrt(1 - zeta**2) + 2 * zeta * (math.cos(phi) - s * math.sin(phi))

    phi = brentq(g, 0.5 * math.pi, math.pi)
    e = math.exp(-s * phi) * abs(math.cos(phi) - s * math.sin(phi))
    assert CL.kv_restitution(zeta) == pytest.approx(e, rel=1e-12)
