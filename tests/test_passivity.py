"""The time-domain passivity controller (hil.passivity, docs/hil.md "Passivity control"): it bounds
the energy a delayed, stiff loop creates, never adds energy, does nothing on a passive loop,
works with each delay compensation, and its compiled step equals a plain NumPy reference."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from sdhs import build_model, validate_scenario
from sdhs.analysis.restitution import M_RED, V0, _restitution, impact_scenario
from sdhs.config.loader import ScenarioError
from sdhs.dynamics import bodies
from sdhs.dynamics.state import XB_Q, XB_V, XB_W
from sdhs.dynamics.two_body import W_RGB, W_VGB, W_WGB, relative_kinematics
from sdhs.loops.hil import hil_summary, run_hil
from sdhs.loops.ideal import run_ideal
from sdhs.model import make_data
from sdhs.model.model import (
    DST_ALPHA_PC,
    DST_ALPHA_PC_MAX,
    DST_E_PC,
    DST_F_PC,
    DST_P_PC,
    DST_PC_LIMITED,
    DST_PC_TICKS,
    HP_LIMITS,
)
from sdhs.units.dcu import passivity_control

E_IMPACT = 0.5 * M_RED * V0**2  #: the impact's kinetic energy, 5.909 J


def _scenario(k, delay_ms=0.0, comp="none", mode="controller"):
    s = impact_scenario(k, 0.1, delay_ms, comp)
    s["hil"]["passivity"] = mode
    return s


def _hil(k, delay_ms, comp="none", mode="controller"):
    return run_hil(build_model(validate_scenario(_scenario(k, delay_ms, comp, mode)), hil=True))


def _ideal_restitution(k):
    return _restitution(run_ideal(build_model(validate_scenario(impact_scenario(k, 0.1, loop="ideal")))))


def _check_dissipative(r):
    """Per row: the controller's energy never decreases, its power is never positive, its damping
    never negative, and its force never exceeds the measured force (ideal sensor: the sample the
    DCU used in the tick of row i is the true force of row i - 1)."""
    e_pc, p_pc, alpha = r.col("E_pc"), r.col("P_pc"), r.col("alpha_pc")
    assert (np.diff(e_pc) >= 0.0).all() and e_pc[0] == 0.0
    assert (p_pc <= 0.0).all() and (alpha >= 0.0).all()
    f_pc = np.stack([r.col(f"F_pc_S_{a}") for a in "xyz"], axis=1)
    f_true = np.stack([r.col(f"F_S_S_true_{a}") for a in "xyz"], axis=1)
    f_meas = np.linalg.norm(f_true[:-1], axis=1)
    assert (np.linalg.norm(f_pc[1:], axis=1) <= f_meas * (1 + 1e-12) + 1e-9).all()
    assert (alpha > 0).sum() > 5
    # each tick's removed energy is its power times the step: E_pc grows by -P_pc dt
    np.testing.assert_allclose(np.diff(e_pc), -p_pc[1:] * r.model.dt, rtol=1e-9, atol=1e-12)


def test_controller_bounds_the_stiff_delayed_impact():
    """k = 1e7 N/m, 10 ms, no compensation: without the controller the loop creates 16 times the
    impact's energy (restitution 3.7 for 0.74); with it the observed net energy stays at zero and
    the created energy (the model's truth) drops 25-fold, to 0.6 of the impact's (the rest is
    the observer's sampling error at this stiffness: docs/hil.md)."""
    obs = _hil(1e7, 10.0, mode="observer")
    pc = _hil(1e7, 10.0)
    s_obs, s_pc = hil_summary(obs), hil_summary(pc)
    assert s_obs["energy_created_J"] > 10.0 * E_IMPACT
    assert s_pc["energy_created_J"] < 0.7 * E_IMPACT
    assert abs(s_pc["E_loop_J"]) < 1e-3 * E_IMPACT  # the observer's net energy: removed
    assert s_pc["passivity"]["removed_J"] > 3.0 * E_IMPACT and s_obs["passivity"]["removed_J"] == 0.0
    e_ideal = _ideal_restitution(1e7)
    assert _restitution(obs) > 4.0 * e_ideal
    assert abs(_restitution(pc) / e_ideal - 1.0) < 0.3
    _check_dissipative(pc)


def test_controller_restores_the_restitution_at_moderate_stiffness():
    """k = 1e6 N/m, 10 ms: the loop creates 1.2 impact energies (restitution +66 %); with the
    controller less than 10 % of one, and the restitution is within 5 % of the ideal loop's."""
    obs, pc = _hil(1e6, 10.0, mode="observer"), _hil(1e6, 10.0)
    assert hil_summary(obs)["energy_created_J"] > E_IMPACT
    assert hil_summary(pc)["energy_created_J"] < 0.1 * E_IMPACT
    e_ideal = _ideal_restitution(1e6)
    assert _restitution(obs) / e_ideal - 1.0 > 0.5
    assert abs(_restitution(pc) / e_ideal - 1.0) < 0.05
    _check_dissipative(pc)


@pytest.mark.parametrize("comp", ["none", "prediction", "force_correction"])
def test_controller_works_with_each_compensation(comp):
    """k = 1e6 N/m, 5 ms: with each compensation the controller removes what the observer sees
    (net E_loop ~ 0), never adds energy, and the loop creates no more than without it."""
    obs, pc = _hil(1e6, 5.0, comp, "observer"), _hil(1e6, 5.0, comp)
    s_obs, s_pc = hil_summary(obs), hil_summary(pc)
    assert pc.end_code == 0 and s_pc["passivity"]["mode"] == "controller"
    assert s_pc["passivity"]["removed_J"] > 0.5 * s_obs["E_loop_J"] > 0.0
    assert abs(s_pc["E_loop_J"]) < 1e-3 * E_IMPACT
    assert s_pc["energy_created_J"] <= s_obs["energy_created_J"]
    assert s_pc["passivity"]["removed_J"] == pytest.approx(pc.col("E_pc")[-1], rel=1e-15)
    _restitution(pc)  # the bodies separate
    _check_dissipative(pc)


def test_observer_mode_changes_nothing_and_off_observes_nothing():
    """observer (the default) = the loop as it was: no controller columns; off: no E_loop, no
    energy limit; the dynamics of all three are the same when the controller never acts."""
    obs, off = _hil(1e5, 5.0, mode="observer"), _hil(1e5, 5.0, mode="off")
    for c in ("E_pc", "alpha_pc", "P_pc", "F_pc_S_x"):
        assert (obs.col(c) == 0.0).all() and (off.col(c) == 0.0).all()
    assert (off.col("E_loop") == 0.0).all() and hil_summary(off)["E_loop_J"] is None
    assert obs.col("E_loop")[-1] > 0.1  # the 5 ms loop creates energy, observed
    i = obs.columns.index("E_loop")
    np.testing.assert_array_equal(np.delete(obs.data, i, axis=1), np.delete(off.data, i, axis=1))
    with_limits = {"off": _scenario(1e5, mode="off"), "observer": _scenario(1e5, mode="observer")}
    for s in with_limits.values():
        s["hil"]["limits"] = {"enabled": True}
    m_off = build_model(validate_scenario(with_limits["off"]), hil=True)
    m_obs = build_model(validate_scenario(with_limits["observer"]), hil=True)
    assert np.isinf(m_off.hil[HP_LIMITS + 5]) and np.isfinite(m_obs.hil[HP_LIMITS + 5])


def test_controller_on_a_passive_loop_does_nothing():
    """No delay, ideal platform and sensor, a soft contact: the loop is passive up to its sampling
    (the observer sees at most 3.2e-7 J, 5e-8 of the impact's energy, created by holding each
    sample over the tick), so the controller removes no more than that and changes the run by
    less than 1e-5 of its values (its largest force: 1.3 mN of 238 N)."""
    obs, pc = _hil(1e5, 0.0, mode="observer"), _hil(1e5, 0.0)
    e_max = obs.col("E_loop").max()
    assert 0.0 <= e_max < 1e-7 * E_IMPACT
    assert hil_summary(pc)["passivity"]["removed_J"] <= e_max * (1 + 1e-9)
    for c in ("p_AB_G_x", "v_AB_G_x", "F_S_S_x", "p_GP_G_act_x"):
        np.testing.assert_allclose(pc.col(c), obs.col(c), rtol=1e-5, atol=1e-6 * np.abs(obs.col(c)).max())
    assert _restitution(pc) == pytest.approx(_restitution(obs), rel=1e-6)


def test_invalid_passivity_mode_is_bad_input_naming_the_field():
    with pytest.raises(ScenarioError, match=r"hil\.passivity"):
        validate_scenario(_scenario(1e5, mode="damper"))
    with pytest.raises(ScenarioError, match=r"hil\.passivity"):
        validate_scenario(_scenario(1e5, mode=True))
    # a bare `off` in YAML (or --set hil.passivity=off) reads as false: it means off
    assert validate_scenario(_scenario(1e5, mode=yaml.safe_load("off"))).hil.passivity == "off"


# ---- the compiled step against a plain NumPy reference -----------------------------------------


def passivity_reference(bp, dt, R_GB, v_GB_G, w_GB_G, e, w_used, f_meas):
    """The controller's step in NumPy: (alpha, F_pc_S, removed, limited, w_used after, e after)."""
    p_BS_B = bp[bodies.BODY.span("p_BS_B")]
    R_BS = bp[bodies.BODY.span("R_BS")].reshape(3, 3)
    if not (e > 0.0 and f_meas > 0.0):
        return 0.0, np.zeros(3), 0.0, False, w_used.copy(), e
    v_S = v_GB_G + np.cross(w_GB_G, R_GB @ p_BS_B)
    v2 = float(v_S @ v_S)
    if v2 == 0.0:
        return 0.0, np.zeros(3), 0.0, False, w_used.copy(), e
    alpha, removed, limited = e / (dt * v2), e, False
    if alpha * np.sqrt(v2) > f_meas:
        alpha, limited = f_meas / np.sqrt(v2), True
        removed = alpha * v2 * dt
    F_S = R_BS.T @ (R_GB.T @ (-alpha * v_S))
    w = w_used.copy()
    w[:3] += F_S
    return alpha, F_S, removed, limited, w, e - removed


def test_compiled_controller_step_equals_the_numpy_reference():
    m = build_model(validate_scenario(_scenario(1e6)), hil=True)
    rng = np.random.default_rng(19)
    cases = 0
    for trial in range(40):
        d = make_data(m)
        q = rng.normal(size=4)
        d.x[XB_Q : XB_Q + 4] = q / np.linalg.norm(q)
        d.x[XB_V : XB_V + 3] = rng.normal(scale=0.1, size=3)
        d.x[XB_W : XB_W + 3] = rng.normal(scale=0.05, size=3)
        w_meas = rng.normal(scale=300.0, size=6)
        d.w_used[:] = w_meas + rng.normal(scale=10.0, size=6)  # e.g. after a force correction
        e = [0.5, 1e-4, -0.2, 0.0, 3.0][trial % 5]
        f_meas = float(np.linalg.norm(w_meas[:3])) if trial % 7 else 0.0
        d.e_loop[0] = e
        d.dst[DST_E_PC] = 0.25
        relative_kinematics(m.dynamics, m.body, d.x, d.ws, d.wm)
        ws = d.ws.copy()
        R_GB = ws[W_RGB : W_RGB + 9].reshape(3, 3)
        ref = passivity_reference(np.asarray(m.body), m.dt, R_GB, ws[W_VGB : W_VGB + 3], ws[W_WGB : W_WGB + 3], e,
                                  d.w_used.copy(), f_meas)
        passivity_control(m, d, f_meas)
        alpha, F_S, removed, limited, w_after, e_after = ref
        np.testing.assert_allclose(d.dst[DST_ALPHA_PC], alpha, rtol=1e-12)
        np.testing.assert_allclose(d.dst[DST_F_PC : DST_F_PC + 3], F_S, rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(d.w_used, w_after, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(d.e_loop[0], e_after, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(d.dst[DST_E_PC], 0.25 + removed, rtol=1e-12)
        assert d.dst[DST_PC_LIMITED] == (1.0 if limited else 0.0)
        assert d.dst[DST_PC_TICKS] == (1.0 if alpha > 0 else 0.0) and d.dst[DST_ALPHA_PC_MAX] == d.dst[DST_ALPHA_PC]
        np.testing.assert_allclose(d.dst[DST_P_PC], -alpha * float(np.sum((F_S / alpha) ** 2)) if alpha else 0.0,
                                   rtol=1e-10)
        cases += alpha > 0
    assert cases >= 15  # acting, limited and not, and the quiet cases all seen
