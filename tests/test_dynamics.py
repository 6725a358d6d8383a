"""The compiled docking dynamics against a plain SciPy reference, conservation laws and closed forms."""

import numpy as np
import pytest
from scipy.special import ellipj, ellipk
from scipy.spatial.transform import Rotation

from reference_dynamics import LinkRef, integrate
from sdhs import build_model, make_data, run_ideal, validate_scenario
from sdhs.dynamics import state


def run(data):
    return run_ideal(build_model(validate_scenario(data)))


def state_cols(res):
    names = []
    for X, F in (("A", "A"), ("B", "B")):
        names += [f"p_N{X}_N_{a}" for a in "xyz"] + [f"v_N{X}_N_{a}" for a in "xyz"]
        names += [f"q_N{X}_{a}" for a in "wxyz"] + [f"w_N{X}_{F}_{a}" for a in "xyz"]
    return np.column_stack([res.col(n) for n in names])


def initial_y(data):
    y = []
    for b in ("active", "passive"):
        i = data[b]["initial"]
        y += list(i["p_N"]) + list(i["v_N"]) + list(i["q_N"]) + list(i["w_B"])
    return np.array(y, float)


def ref_link(data):
    m = data["mechanism"]
    return LinkRef(m["attach_active"], m["attach_passive"], m["stiffness"], m["damping"], m["rest_length"])


@pytest.mark.parametrize("integrator", ["rk4", "rk6"])
def test_compiled_matches_solve_ivp_reference(free_flight, integrator):
    free_flight["run"]["integrator"] = integrator
    res = run(free_flight)
    t = res.col("t")
    sol = integrate(
        initial_y(free_flight), 10.0, 13000.0, free_flight["active"]["inertia"], 1300.0,
        free_flight["passive"]["inertia"], ref_link(free_flight), t_eval=t[::500],
    )
    ours = state_cols(res)[::500]
    ref = sol.y[:26].T
    # quaternion sign is continuous in both: compare directly
    err = np.abs(ours - ref).max()
    assert err <= 1e-9, err
    # dissipated energy too
    np.testing.assert_allclose(res.col("E_diss_link_damper")[::500], sol.y[26], atol=1e-7, rtol=1e-10)


def test_rk6_is_sixth_order(free_flight):
    """Halving the step divides RK6's error by ~64 (and RK4's by ~16)."""
    free_flight["run"]["duration"] = 2.0
    free_flight["mechanism"]["stiffness"] = 2.0e5  # fast enough that the error is above round-off
    ref_data = dict(free_flight, run=dict(free_flight["run"], integrator="rk6", step=0.00025))
    x_ref = run(ref_data).data[-1]
    for integ, order in (("rk4", 4), ("rk6", 6)):
        errs = []
        for dt in (0.004, 0.002):
            d = dict(free_flight, run=dict(free_flight["run"], integrator=integ, step=dt))
            errs.append(np.abs(run(d).data[-1][1:27] - x_ref[1:27]).max())
        rate = np.log2(errs[0] / errs[1])
        assert order - 0.5 < rate < order + 0.7, (integ, errs, rate)


def test_link_conserves_momentum_100s_and_energy_without_damping(free_flight):
    free_flight["run"]["duration"] = 100.0
    free_flight["run"]["record_every"] = 1000
    res = run(free_flight)
    P = np.column_stack([res.col(f"P_N_{a}") for a in "xyz"])
    Lm = np.column_stack([res.col(f"L_N_{a}") for a in "xyz"])
    p_scale = 1300 * np.linalg.norm(free_flight["passive"]["initial"]["v_N"])
    assert np.abs(P - P[0]).max() / p_scale <= 1e-12
    assert np.abs(Lm - Lm[0]).max() / np.linalg.norm(Lm[0]) <= 1e-12
    # energy budget with damping closes
    E = res.col("E_total")
    assert np.abs(E - E[0]).max() / E[0] <= 1e-9
    assert res.col("E_diss_link_damper")[-1] > 100.0  # the damper really worked
    free_flight["mechanism"]["damping"] = 0.0
    res0 = run(free_flight)
    E0 = res0.col("E_kin") + res0.col("E_stored")
    assert np.abs(E0 - E0[0]).max() / E0[0] <= 1e-9
    assert np.ptp(res0.col("E_stored")) > 100.0  # energy really moved between spring and bodies


def test_torque_free_asymmetric_body_matches_jacobi_elliptic_solution(free_flight):
    """Euler's torque-free motion of a triaxial body: closed form with Jacobi elliptic functions."""
    I1, I2, I3 = 800.0, 1100.0, 1300.0
    w0 = np.array([0.10, 0.0, 0.30])  # starts on the w2 = 0 crossing, so the phase is known
    d = free_flight
    d["mechanism"] = {"type": "none"}
    d["passive"]["inertia"] = [[I1, 0, 0], [0, I2, 0], [0, 0, I3]]
    d["passive"]["initial"]["w_B"] = list(w0)
    d["passive"]["initial"]["q_N"] = list(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_quat(scalar_first=True))
    d["run"]["duration"] = 30.0
    res = run(d)
    t = res.col("t")
    w = np.column_stack([res.col(f"w_NB_B_{a}") for a in "xyz"])
    H2 = I1**2 * w0[0] ** 2 + I3**2 * w0[2] ** 2
    T2 = I1 * w0[0] ** 2 + I3 * w0[2] ** 2
    # here H2 > 2T I2: the body spins about the major axis (I3) - standard case with roles of 1, 3
    assert H2 > T2 * I2
    lam = np.sqrt((I3 - I2) * (H2 - T2 * I1) / (I1 * I2 * I3))
    k2 = (I2 - I1) * (T2 * I3 - H2) / ((I3 - I2) * (H2 - T2 * I1))
    w1m = np.sqrt((T2 * I3 - H2) / (I1 * (I3 - I1)))
    w2m = np.sqrt((T2 * I3 - H2) / (I2 * (I3 - I2)))
    w3m = np.sqrt((H2 - T2 * I1) / (I3 * (I3 - I1)))
    sn, cn, dn, _ = ellipj(lam * t, k2)
    # sign of w2' at t = 0: I2 w2' = (I3 - I1) w3 w1 > 0 here
    w_ref = np.column_stack([w1m * cn, w2m * sn, w3m * dn])
    assert ellipk(k2) > 0
    np.testing.assert_allclose(w, w_ref, atol=1e-11)
    # |L_N| and kinetic energy constant
    R = Rotation.from_quat(np.column_stack([res.col(f"q_NB_{a}") for a in "wxyz"]), scalar_first=True)
    L_N = R.apply(w * [I1, I2, I3])
    assert np.abs(L_N - L_N[0]).max() / np.linalg.norm(L_N[0]) < 1e-11
    ke = 0.5 * (w**2 * [I1, I2, I3]).sum(axis=1)
    assert np.ptp(ke) / ke[0] < 1e-12


def test_paper_model_equals_exact_when_active_cannot_rotate(free_flight):
    d = free_flight
    d["active"]["inertia"] = [[1e16, 0, 0], [0, 1e16, 0], [0, 0, 1e16]]
    d["active"]["initial"]["w_B"] = [0, 0, 0]
    d["run"]["duration"] = 10.0
    exact = run(d)
    d["run"]["model"] = "paper"
    paper = run(d)
    for name in ["p_AB_G_x", "p_AB_G_y", "p_AB_G_z", "phi_alpha", "phi_beta", "phi_gamma", "w_AB_B_x", "p_GP_G_y"]:
        np.testing.assert_allclose(paper.col(name), exact.col(name), atol=1e-10, err_msg=name)


def test_paper_model_differs_when_active_rotates(free_flight):
    """With the active body rotating (0.037 rad/s here), eq. 9's inertial-G assumption shows."""
    exact = run(free_flight)
    free_flight["run"]["model"] = "paper"
    paper = run(free_flight)
    dp = np.abs(paper.col("p_AB_G_x") - exact.col("p_AB_G_x")).max()
    assert 1e-3 < dp < 1.0  # quantified in docs/dynamics.md


def test_relative_outputs_consistent_with_inertial_states(free_flight):
    """p_AB_G, Phi, w_AB_B and eq. 14 recomputed with scipy from the telemetry's inertial states."""
    free_flight["active"]["static_frame"] = {"p_A": [2.0, 0.1, -0.3], "q_AG": list(Rotation.from_rotvec([0.1, 0.2, -0.3]).as_quat(scalar_first=True))}
    free_flight["passive"]["plate"] = [0.4, -0.1, 0.2]
    res = run(free_flight)
    i = len(res.col("t")) // 2
    g = lambda n: np.array([res.col(f"{n}_{a}")[i] for a in "xyz"])
    qA = [res.col(f"q_NA_{a}")[i] for a in "wxyz"]
    qB = [res.col(f"q_NB_{a}")[i] for a in "wxyz"]
    R_NA = Rotation.from_quat(qA, scalar_first=True).as_matrix()
    R_NB = Rotation.from_quat(qB, scalar_first=True).as_matrix()
    R_AG = Rotation.from_quat(free_flight["active"]["static_frame"]["q_AG"], scalar_first=True).as_matrix()
    R_NG = R_NA @ R_AG
    R_GB = R_NG.T @ R_NB
    p_AB_G = R_NG.T @ (g("p_NB_N") - g("p_NA_N"))
    np.testing.assert_allclose(g("p_AB_G"), p_AB_G, atol=1e-12)
    b, gm, a = Rotation.from_matrix(R_GB).as_euler("YZX")
    np.testing.assert_allclose([res.col("phi_alpha")[i], res.col("phi_beta")[i], res.col("phi_gamma")[i]], [a, b, gm], atol=1e-12)
    w_AB_B = g("w_NB_B") - R_NB.T @ R_NA @ g("w_NA_A")
    np.testing.assert_allclose(g("w_AB_B"), w_AB_B, atol=1e-14)
    p_AG_G = R_AG.T @ np.array([2.0, 0.1, -0.3])
    p_GP_G = R_GB @ np.array([0.4, -0.1, 0.2]) - p_AG_G + p_AB_G
    np.testing.assert_allclose(g("p_GP_G"), p_GP_G, atol=1e-12)
    # v_AB_G is the rate of p_AB_G seen in G: check by finite difference
    h = free_flight["run"]["step"]
    dp = (np.array([res.col(f"p_AB_G_{a}")[i + 1] for a in "xyz"]) - np.array([res.col(f"p_AB_G_{a}")[i - 1] for a in "xyz"])) / (2 * h)
    np.testing.assert_allclose(g("v_AB_G"), dp, atol=1e-7)


def test_dcu_step_constant_wrench_closed_form(free_flight):
    """A constant force along the line of centroids (no torque on either body, no rotation):
    p_AB = p0 + v0 t + F t^2/(2 m_red) exactly (RK4 is exact on quadratics)."""
    from sdhs.units.dcu import dcu_step

    mA, mB = 13000.0, 1300.0
    d = free_flight
    d["mechanism"] = {"type": "none"}
    d["run"].update(step=1e-3, integrator="rk4", duration=1.0)
    d["active"].update(mass=mA, inertia=[[1e5, 0, 0], [0, 1.2e5, 0], [0, 0, 0.9e5]],
                       static_frame={"p_A": [0.5, 0, 0], "q_AG": [1.0, 0, 0, 0]})
    d["passive"].update(mass=mB, inertia=[[800.0, 0, 0], [0, 1100, 0], [0, 0, 1300]], plate=[0.2, 0.0, 0.0],
                        sensor={"p_B": [0, 0, 0], "q_BS": [1.0, 0, 0, 0]})
    p0 = np.array([-1.0, 0.02, 0.03])
    u = p0 / np.linalg.norm(p0)
    v0 = -0.1 * u
    for model in ("exact", "paper"):
        d["run"]["model"] = model
        m = build_model(validate_scenario(d))
        assert m.dynamics == state.MODELS[model] and m.integrator == state.RK4 and m.dt == 1e-3
        data = make_data(m)
        x = data.x
        x[:] = 0.0
        if m.dynamics == state.EXACT:
            x[state.XA_Q] = x[state.XB_Q] = 1.0
            x[state.XB_P : state.XB_P + 3] = p0
            x[state.XB_V : state.XB_V + 3] = v0
        else:
            x[state.XP_QA] = 1.0
            x[state.XP_R : state.XP_R + 3] = p0
            x[state.XP_V : state.XP_V + 3] = v0
        F = np.concatenate([-500.0 * u, np.zeros(3)])
        q = np.zeros(6)
        n = 1000
        for _ in range(n):
            assert dcu_step(m, data, F, q)
        t = n * 1e-3
        m_red = mA * mB / (mA + mB)
        p_ref = p0 + v0 * t + F[:3] * t**2 / (2 * m_red)
        # eq. 14: p_GP_G = R_GB p_BP_B - p_AG_G + p_AB_G, with R_GB = I
        np.testing.assert_allclose(q[:3], [0.2, 0, 0] - np.array([0.5, 0, 0]) + p_ref, atol=1e-12)
        np.testing.assert_allclose(q[3:], 0.0, atol=1e-15)
