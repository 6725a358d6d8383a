"""Stability of the linearised HIL loop: closed forms, independent root finders, time-domain
simulations of the loop, python-control's margins and Nyquist count on Pade models, the CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import control
import numpy as np
import pytest

from sdhs.analysis.stability import (
    StabilityProblem,
    boundary_map,
    delay_free_min_bandwidth_ratio,
    plot_boundary_map,
    predicted_min_bandwidth_ratio,
    reduced_mass,
)
from sdhs.cli import main

M_PAPER = reduced_mass(13000.0, 1300.0)


def dimensionless(z, zb, tau=0.0, sample_s=None, integrator="zoh"):
    """m = k = 1: w_n = 1 rad/s, so delay_s = tau and sample_s is w_n Ts."""
    return StabilityProblem(1.0, 1.0, z, zb, tau, sample_s, integrator)


# ---- delay-free: Routh-Hurwitz ---------------------------------------------------------------


def hurwitz_boundary(z, zb):
    """Independent: the ratio where the third Hurwitz determinant of the quartic changes sign."""
    from scipy.optimize import brentq

    def det3(r):
        a4, a3, a2, a1, a0 = 1.0, 2 * zb * r, r * r, 2 * z * r * r, r * r
        H = np.array([[a3, a1, 0.0], [a4, a2, a0], [0.0, a3, a1]])
        return np.linalg.det(H) / r**5

    grid = np.geomspace(0.05, 1e4, 2000)
    vals = np.array([det3(r) for r in grid])
    i = np.nonzero(np.diff(np.sign(vals)))[0]
    assert len(i) == 1
    return brentq(det3, grid[i[0]], grid[i[0] + 1], xtol=1e-14, rtol=1e-14)


@pytest.mark.parametrize("z,zb", [(0.05, 0.7), (0.1, 0.7), (0.2674, 0.7), (0.3, 0.5), (0.7, 0.7), (1.5, 0.3)])
def test_delay_free_min_ratio_is_the_routh_hurwitz_boundary(z, zb):
    prob = StabilityProblem(M_PAPER, 3e5, z, zb)
    r = prob.min_bandwidth_ratio()
    assert r == pytest.approx(hurwitz_boundary(z, zb), rel=1e-6)
    assert r == pytest.approx(z / zb + zb / z, rel=1e-12)
    assert prob.boundary(method="scan").min_bandwidth_ratio == pytest.approx(r, rel=1e-9)


def test_is_stable_delay_free_matches_quartic_roots():
    rng = np.random.default_rng(3)
    for _ in range(60):
        z, zb, r = rng.uniform(0.02, 1.0), rng.uniform(0.1, 1.0), math.exp(rng.uniform(-1, 4))
        roots = np.roots([1, 2 * zb * r, r * r, 2 * z * r * r, r * r])
        if abs(np.max(roots.real)) < 1e-6:
            continue
        assert dimensionless(z, zb).is_stable(r) == (np.max(roots.real) < 0), (z, zb, r)
        assert dimensionless(z, zb).rhp_root_count(r) == int(np.sum(roots.real > 0))


def test_paper_3x_finding():
    """3x holds at zeta = zeta_b (3 - sqrt 5) / 2 = 0.267 for zeta_b = 0.7, no delay."""
    zb = 0.7
    z3 = zb * (3 - math.sqrt(5)) / 2
    assert predicted_min_bandwidth_ratio(M_PAPER, 1e5, z3, zb) == pytest.approx(3.0, rel=1e-9)
    got = [predicted_min_bandwidth_ratio(M_PAPER, 1e5, z, zb) for z in (0.05, 0.1, 0.2, 0.25, 0.3)]
    np.testing.assert_allclose(got, [14.0714286, 7.1428571, 3.7857143, 3.1571429, 2.7619048], rtol=1e-7)
    # the ratio does not depend on mass or stiffness (only on w_n), without delay
    assert predicted_min_bandwidth_ratio(100.0, 1e7, 0.25, zb) == pytest.approx(got[3], rel=1e-12)


# ---- with delay: root counts, roots, boundary --------------------------------------------------


@pytest.mark.parametrize("z,zb,tau", [(0.2, 0.7, 0.3), (0.4, 0.02, 0.4), (0.1, 0.5, 0.15), (0.7, 0.02, 0.4)])
def test_rhp_count_matches_newton_refined_pade_roots(z, zb, tau):
    prob = dimensionless(z, zb, tau)
    for r in np.geomspace(0.5, 60, 25):
        roots = prob.characteristic_roots(r, pade_order=14)
        # they are roots of the exact quasi-polynomial
        p = roots
        res = p * p * (p * p + 2 * zb * r * p + r * r) + r * r * (1 + 2 * z * p) * np.exp(-tau * p)
        assert np.all(np.abs(res) < 1e-8 * (1 + np.abs(p) ** 4))
        if np.min(np.abs(roots.real)) < 1e-6:
            continue
        assert prob.rhp_root_count(r) == int(np.sum(roots.real > 0)), r


def test_several_stable_intervals_with_a_lightly_damped_platform_and_delay():
    prob = dimensionless(0.7, 0.02, 0.4)
    b = prob.boundary((0.1, 1000.0))
    assert len(b.stable_intervals) == 3
    scan = prob.boundary((0.1, 1000.0), points=400, method="scan")
    assert len(scan.stable_intervals) == 3
    np.testing.assert_allclose(np.ravel(scan.stable_intervals), np.ravel(b.stable_intervals), rtol=1e-8)
    assert b.min_bandwidth_ratio == b.stable_intervals[0][0] and b.robust_ratio == b.stable_intervals[2][0]
    for (a, c), (a2, _) in zip(b.stable_intervals[:-1], b.stable_intervals[1:]):
        gap = math.sqrt(c * a2)
        assert not prob.is_stable(gap) and prob.spectral_abscissa(gap) > 0
        assert prob.is_stable(math.sqrt(a * c))


def simulate_delay_loop(r, z, zb, tau, t_end, dt, v0=1e-3):
    """Dimensionless loop (m = k = 1) with a delay line on the command, RK4 with step dt.

    DCU x_c'' = F; platform x_a'' = r^2 (x_c(t - tau) - x_a) - 2 zeta_b r x_a'; F = -(x_a + 2 zeta x_a').
    The delayed command between grid points is the cubic Hermite interpolant of (x_c, x_c').
    Starts at rest with the approach velocity v0 of the DCU's virtual body.
    """
    nd = int(round(tau / dt))
    assert abs(nd * dt - tau) < 1e-12
    n = int(round(t_end / dt))
    hx = [0.0] * (n + 1)
    hv = [0.0] * (n + 1)
    xc, vc, xa, va = 0.0, v0, 0.0, 0.0
    hv[0] = vc
    out = np.empty(n + 1)
    out[0] = xc
    r2, c2, cz = r * r, 2 * zb * r, 2 * z

    def f(vc, xa, va, u):
        return vc, -(xa + cz * va), va, r2 * (u - xa) - c2 * va

    for k in range(n):
        j = k - nd
        if j >= 0:
            u0, u1 = hx[j], hx[j + 1]
            um = 0.5 * (u0 + u1) + dt * (hv[j] - hv[j + 1]) / 8.0
        else:
            u0 = um = u1 = 0.0
        k1 = f(vc, xa, va, u0)
        k2 = f(vc + 0.5 * dt * k1[1], xa + 0.5 * dt * k1[2], va + 0.5 * dt * k1[3], um)
        k3 = f(vc + 0.5 * dt * k2[1], xa + 0.5 * dt * k2[2], va + 0.5 * dt * k2[3], um)
        k4 = f(vc + dt * k3[1], xa + dt * k3[2], va + dt * k3[3], u1)
        xc += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        vc += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        xa += dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        va += dt / 6 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        hx[k + 1], hv[k + 1] = xc, vc
        out[k + 1] = xc
    return out


def envelope_growth_rate(y, dt, period):
    """Slope of log(max |y| per period) over the second half of the record."""
    w = int(round(period / dt))
    nwin = len(y) // w
    env = np.array([np.max(np.abs(y[i * w : (i + 1) * w])) for i in range(nwin)])
    t = (np.arange(nwin) + 0.5) * w * dt
    h = nwin // 2
    return np.polyfit(t[h:], np.log(env[h:]), 1)[0]


@pytest.mark.parametrize("side", [0.85, 1.2])
def test_time_domain_simulation_grows_below_and_decays_above_the_boundary(side):
    z, zb, tau = 0.2, 0.7, 0.3
    prob = dimensionless(z, zb, tau)
    r_star = prob.min_bandwidth_ratio()
    assert 10 < r_star < 30  # the delay moves it far above the delay-free 3.79
    r = side * r_star
    root = prob.characteristic_roots(r)[0]
    y = simulate_delay_loop(r, z, zb, tau, t_end=150.0, dt=0.005)
    sigma = envelope_growth_rate(y, 0.005, 2 * math.pi / abs(root.imag))
    assert np.sign(sigma) == (1 if side < 1 else -1)
    assert sigma == pytest.approx(root.real, rel=0.02)


def test_time_domain_simulation_in_the_gap_between_stable_intervals():
    """Lightly damped platform, delay: r = 15 lies between two stable intervals; the servo mode grows."""
    z, zb, tau = 0.4, 0.02, 0.4
    prob = dimensionless(z, zb, tau)
    (a0, b0), (a1, _) = prob.boundary().stable_intervals[:2]
    assert b0 < 15.0 < a1
    root = prob.characteristic_roots(15.0)[0]
    assert root.real > 0 and abs(root.imag) > 10  # the platform resonance, not the contact mode
    y = simulate_delay_loop(15.0, z, zb, tau, t_end=80.0, dt=0.002)
    sigma = envelope_growth_rate(y, 0.002, 2 * math.pi / abs(root.imag))
    assert sigma == pytest.approx(root.real, rel=0.03)


def test_delay_moves_the_boundary_up():
    k = 1e6  # contact frequency 4.6 Hz with the paper's masses
    r = [StabilityProblem(M_PAPER, k, 0.2, 0.7, T).min_bandwidth_ratio() for T in (0.0, 1e-3, 2e-3, 5e-3, 1e-2)]
    assert r[0] == pytest.approx(delay_free_min_bandwidth_ratio(0.2, 0.7), rel=1e-12)
    assert all(b > a for a, b in zip(r, r[1:]))
    # large delay: no platform, however fast, stabilises the loop (w_n T / 2 > zeta roughly)
    assert StabilityProblem(M_PAPER, k, 0.2, 0.7, 0.02).min_bandwidth_ratio() == math.inf


# ---- margins ------------------------------------------------------------------------------------


@pytest.mark.parametrize("r", [4.0, 5.0, 10.0, 40.0])
def test_gain_margin_closed_form_delay_free(r):
    """Delay-free: GM = zeta_b (r - zeta_b / zeta) / zeta (the loop gain at the phase crossover)."""
    z, zb = 0.2, 0.7
    m = StabilityProblem(M_PAPER, 1e5, z, zb).margins(r)
    assert m.stable and m.gain_margin == pytest.approx(zb * (r - zb / z) / z, rel=1e-6)


@pytest.mark.parametrize("T,r", [(0.0, 5.0), (2e-3, 6.0), (5e-3, 9.0)])
def test_margins_match_python_control_on_the_pade_model(T, r):
    prob = StabilityProblem(M_PAPER, 1e6, 0.2, 0.7, T)
    m = prob.margins(r)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(prob.open_loop_pade(r, 10))
    assert m.gain_margin == pytest.approx(gm, rel=1e-5)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-5)
    assert 2 * math.pi * m.gain_crossover_hz == pytest.approx(wgc, rel=1e-6)
    assert 2 * math.pi * m.phase_crossover_hz == pytest.approx(wpc, rel=1e-5)


def test_delay_margin_takes_the_loop_to_the_boundary():
    prob = StabilityProblem(M_PAPER, 1e6, 0.2, 0.7, 1e-3)
    r = 6.0
    dm = prob.margins(r).delay_margin_s
    assert 0 < dm < 0.01
    at_limit = prob.with_delay(prob.delay_s + dm)
    assert at_limit.min_bandwidth_ratio() == pytest.approx(r, rel=1e-6)
    assert abs(at_limit.spectral_abscissa(r)) < 1e-6 * prob.natural_frequency
    assert math.isnan(prob.margins(3.0).delay_margin_s) and not prob.margins(3.0).stable


def test_nyquist_count_on_the_pade_model_matches_the_root_count():
    prob = StabilityProblem(M_PAPER, 1e6, 0.2, 0.7, 2e-3)
    for r in (3.0, 4.0, 5.0, 8.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            resp = control.nyquist_response(prob.open_loop_pade(r, 8))
        # indentation to the right of the double pole at 0: P = 0, so Z = N
        assert resp.count == prob.rhp_root_count(r), r


# ---- discrete time --------------------------------------------------------------------------------


def test_dcu_integrators_against_one_explicit_step():
    """zoh = RK4 with the force held over the step; the Euler variants by their definitions."""
    h, F, x, v = 0.01, 3.0, 0.2, -1.0

    def rk4_step():
        f = lambda s: np.array([s[1], F])  # noqa: E731
        s = np.array([x, v])
        k1 = f(s)
        k2 = f(s + h / 2 * k1)
        k3 = f(s + h / 2 * k2)
        k4 = f(s + h * k3)
        return s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    expect = {
        "zoh": rk4_step(),
        "rk4": rk4_step(),
        "forward_euler": np.array([x + h * v, v + h * F]),
        "semi_implicit_euler": np.array([x + h * (v + h * F), v + h * F]),
    }
    for name, e in expect.items():
        Ad, Bd = dimensionless(0.2, 0.7, 0.0, h, name)._dcu_matrices()
        np.testing.assert_allclose(Ad @ [x, v] + Bd * F, e, rtol=1e-14)


def test_platform_discretisation_matches_control_c2d():
    r, h = 5.0, 0.02
    prob0 = dimensionless(0.2, 0.7, 0.0, h)
    A, B, C = prob0._plant_matrices(r)
    sysd = control.c2d(control.ss(A, B.reshape(2, 1), C.reshape(1, 2), 0), h, "zoh")
    E, G0, G1, frac = prob0._plant_discrete(r)
    assert not frac
    np.testing.assert_allclose(np.eye(2) + E, sysd.A, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(G0, sysd.B[:, 0], rtol=1e-12)
    # a fraction just under one sample: the whole input moves to u[k-1]
    almost = dimensionless(0.2, 0.7, h * (1 - 1e-7), h)
    _, G0a, G1a, frac = almost._plant_discrete(r)
    assert frac and np.max(np.abs(G0a)) < 1e-6
    np.testing.assert_allclose(G1a, sysd.B[:, 0], rtol=1e-5)


@pytest.mark.parametrize("T,h", [(0.0, 0.02), (0.05, 0.02), (0.3, 0.1), (0.07, 0.02)])
def test_discrete_model_equals_a_sampled_data_simulation(T, h):
    """Platform integrated with fine RK4 under the held (and delayed) command, DCU as its update."""
    z, zb, r = 0.3, 0.7, 6.0
    prob = dimensionless(z, zb, T, h)
    n_delay, d = prob._delay_split()
    Ad, Bd = prob._dcu_matrices()
    n_sub = 400

    def plant(s, u):
        return np.array([s[1], r * r * (u - s[0]) - 2 * zb * r * s[1]])

    def rk4(s, u, dt):
        k1 = plant(s, u)
        k2 = plant(s + dt / 2 * k1, u)
        k3 = plant(s + dt / 2 * k2, u)
        k4 = plant(s + dt * k3, u)
        return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    xd = np.array([0.0, 1.0])  # DCU: x_c = 0, approach velocity 1
    xp = np.zeros(2)
    cmds = []  # x_c sent at each sample
    forces = []
    n_steps = 120
    for k in range(n_steps):
        F = -(xp[0] + 2 * z * xp[1])
        forces.append(F)
        cmds.append(xd[0])
        u_new = cmds[k - n_delay] if k - n_delay >= 0 else 0.0
        u_old = cmds[k - n_delay - 1] if k - n_delay - 1 >= 0 else 0.0
        # over [k h, k h + d) the previous command still acts, then the new one
        for u, span in ((u_old, d), (u_new, h - d)):
            m = max(1, int(round(n_sub * span / h))) if span > 0 else 0
            for _ in range(m):
                xp = rk4(xp, u, span / m)
        xd = Ad @ xd + Bd * F
    # the same from the closed-loop matrix of the discrete model
    A, B, C = prob._discrete_open_loop(r)
    Acl = A - B @ C
    X = np.zeros(A.shape[0])
    X[1] = 1.0
    model = []
    for _ in range(n_steps):
        model.append(-(C @ X)[0])
        X = Acl @ X
    np.testing.assert_allclose(model, forces, rtol=0, atol=1e-9 * np.max(np.abs(forces)))


def test_unit_circle_count_matches_closed_loop_eigenvalues():
    for T, Ts in ((2e-3, 1e-3), (2.5e-3, 1e-3), (2e-3, 1e-4), (0.0, 1e-5), (2e-3, 2e-5)):
        prob = StabilityProblem(M_PAPER, 1e6, 0.2, 0.7, T, Ts)
        for r in (1.0, 4.0, 4.5, 5.2, 10.0, 100.0, 300.0):
            poles = prob.closed_loop_poles(r)
            if np.min(np.abs(np.abs(poles) - 1)) < 1e-9:
                continue
            assert prob.unstable_pole_count(r) == int(np.sum(np.abs(poles) > 1)), (T, Ts, r)


def test_discrete_boundary_approaches_the_continuous_one_as_ts_goes_to_zero():
    cont = StabilityProblem(M_PAPER, 1e6, 0.2, 0.7, 2e-3)
    r_c = cont.min_bandwidth_ratio()
    errs = []
    for Ts in (1e-3, 1e-4, 1e-5):
        r_d = replace_sample(cont, Ts).min_bandwidth_ratio()
        errs.append(r_d - r_c)
    assert all(e > 0 for e in errs)  # sampling adds lag: the discrete loop needs more bandwidth
    assert errs[2] < 2e-3 * r_c
    # first order in Ts: each decade divides the gap by about ten
    assert 7 < errs[1] / errs[2] < 13


def replace_sample(prob, Ts, integrator="zoh"):
    return StabilityProblem(prob.reduced_mass, prob.stiffness, prob.damping_ratio, prob.platform_damping,
                            prob.delay_s, Ts, integrator)


def test_integrator_order_and_the_sampled_damper_limit():
    base = StabilityProblem(M_PAPER, 1e6, 0.2, 0.7, 2e-3)
    b = {name: replace_sample(base, 1e-3, name).boundary() for name in ("zoh", "forward_euler", "semi_implicit_euler")}
    lo = {k: v.min_bandwidth_ratio for k, v in b.items()}
    # forward Euler injects energy, semi-implicit Euler a little less lag than the exact hold
    assert lo["semi_implicit_euler"] < lo["zoh"] < lo["forward_euler"]
    # at Ts = 1 ms a platform much faster than the sample rate finishes each command step
    # within the sample: the sensor samples almost no damper velocity and the loop loses its damping
    top = b["zoh"].stable_intervals[0][1]
    assert 50 < top < 300 and b["zoh"].robust_ratio == math.inf
    prob = replace_sample(base, 1e-3)
    assert prob.is_stable(0.9 * top) and not prob.is_stable(1.1 * top)


def test_discrete_margins_match_python_control_on_the_state_space_model():
    prob = StabilityProblem(M_PAPER, 1e6, 0.2, 0.7, 2.5e-3, 1e-3)
    r = 6.0
    m = prob.margins(r)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, _, wpc, wgc, _ = control.stability_margins(prob.open_loop_discrete(r), method="frd")
    assert m.gain_margin == pytest.approx(gm, rel=1e-4)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-4)
    assert 2 * math.pi * m.gain_crossover_hz == pytest.approx(wgc, rel=1e-5)


# ---- API, map, plot ---------------------------------------------------------------------------------


def test_validation_messages_start_with_the_field():
    with pytest.raises(ValueError, match=r"^reduced_mass: must be > 0 \(got -3\)$"):
        StabilityProblem(-3.0, 1e5, 0.2, 0.7)
    with pytest.raises(ValueError, match=r"^damping_ratio: must be a damping ratio"):
        StabilityProblem(1.0, 1e5, 2500.0, 0.7)
    with pytest.raises(ValueError, match=r"^platform_damping: "):
        StabilityProblem(1.0, 1e5, 0.2, 0.0)
    with pytest.raises(ValueError, match=r"^delay_s: must be >= 0"):
        StabilityProblem(1.0, 1e5, 0.2, 0.7, -1e-3)
    with pytest.raises(ValueError, match=r"^sample_s: must be > 0"):
        StabilityProblem(1.0, 1e5, 0.2, 0.7, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"^integrator: must be one of"):
        StabilityProblem(1.0, 1e5, 0.2, 0.7, 0.0, 1e-3, "leapfrog")
    with pytest.raises(ValueError, match=r"^bandwidth_ratio: must be > 0"):
        StabilityProblem(1.0, 1e5, 0.2, 0.7).is_stable(-1.0)
    with pytest.raises(ValueError, match=r"^sample_s: required"):
        StabilityProblem(1.0, 1e5, 0.2, 0.7).closed_loop_poles(3.0)
    with pytest.raises(Exception):
        StabilityProblem(1.0, 1e5, 0.2, 0.7).stiffness = 2.0


def test_zero_docking_damping_is_never_stable():
    prob = StabilityProblem(M_PAPER, 1e5, 0.0, 0.7)
    assert prob.min_bandwidth_ratio() == math.inf and delay_free_min_bandwidth_ratio(0.0, 0.7) == math.inf


def test_boundary_map_and_plot(tmp_path):
    zetas = [0.1, 0.2, 0.3]
    bmap = boundary_map(M_PAPER, 1e6, 0.7, zetas, [0.0, 2e-3])
    np.testing.assert_allclose(bmap.min_bandwidth_ratio[0], [z / 0.7 + 0.7 / z for z in zetas], rtol=1e-10)
    assert np.all(bmap.min_bandwidth_ratio[1] > bmap.min_bandwidth_ratio[0])
    out = plot_boundary_map(bmap, tmp_path / "map.png")
    assert Path(out).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.dumps(bmap.to_dict())


# ---- CLI ----------------------------------------------------------------------------------------------

ARGS = ["stability", "--reduced-mass", "1181.818", "--stiffness", "1e6", "--damping-ratio", "0.2",
        "--platform-damping", "0.7"]


def test_cli_json(capsys):
    assert main(ARGS + ["--delay-ms", "2", "--bandwidth-ratio", "5", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    prob = StabilityProblem(1181.818, 1e6, 0.2, 0.7, 2e-3)
    assert res["natural_frequency_hz"] == pytest.approx(math.sqrt(1e6 / 1181.818) / (2 * math.pi), rel=1e-12)
    assert res["min_bandwidth_ratio"] == pytest.approx(prob.min_bandwidth_ratio(), rel=1e-12)
    assert res["delay_free_min_bandwidth_ratio"] == pytest.approx(0.2 / 0.7 + 0.7 / 0.2)
    assert res["at_ratio"]["stable"] is True and res["at_ratio"]["delay_margin_ms"] > 0
    # the extra delay tolerated with each compensation: without one it is the delay margin of the
    # same continuous loop (computed apart, from the crossovers of the compensated loop's L)
    dm = res["at_ratio"]["delay_margins_ms"]
    assert dm["none"] == pytest.approx(res["at_ratio"]["delay_margin_ms"], rel=1e-3)
    assert dm["prediction"] > dm["none"] and dm["force_correction"] > dm["none"]


def test_cli_table_and_discrete(capsys):
    assert main(ARGS + ["--delay-ms", "2", "--sample-ms", "1"]) == 0
    out = capsys.readouterr().out
    assert "min bandwidth ratio" in out and "discrete, Ts = 1 ms" in out


@pytest.mark.parametrize(
    "extra,msg",
    [
        (["--reduced-mass", "-3"], "error: --reduced-mass: must be > 0 (got -3)"),
        (["--damping-ratio", "-0.1"], "error: --damping-ratio: must be a damping ratio"),
        (["--platform-damping", "0"], "error: --platform-damping: must be a damping ratio"),
        (["--delay-ms", "-1"], "error: --delay-ms: must be >= 0 (got -1)"),
        (["--sample-ms", "0"], "error: --sample-ms: must be > 0 (got 0)"),
        (["--bandwidth-ratio", "-2"], "error: --bandwidth-ratio: must be > 0 (got -2)"),
        (["--nonlinear", ""], "error: --nonlinear: needs --bandwidth-ratio"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(capsys, extra, msg):
    args = list(ARGS)
    for i in range(0, len(extra), 2):
        if extra[i + 1] == "":  # a flag
            args.append(extra[i])
        elif extra[i] in args:
            args[args.index(extra[i]) + 1] = extra[i + 1]
        else:
            args += extra[i : i + 2]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith(msg) and err.count("\n") == 1


def test_cli_plot(tmp_path, capsys):
    png = tmp_path / "boundary.png"
    assert main(ARGS + ["--plot", str(png), "--plot-delays-ms", "0,5", "--json"]) == 0
    assert png.stat().st_size > 1000 and json.loads(capsys.readouterr().out)["plot"] == str(png)


def test_cli_subprocess():
    exe = Path(sys.executable).with_name("sdhs")
    p = subprocess.run([str(exe), *ARGS, "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["min_bandwidth_ratio"] == pytest.approx(0.2 / 0.7 + 0.7 / 0.2, rel=1e-9)
    p = subprocess.run([str(exe), *ARGS[:2], "-3", *ARGS[3:]], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.strip() == "error: --reduced-mass: must be > 0 (got -3)"
