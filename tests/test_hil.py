"""The in-process HIL loop: convergence to the ideal loop, the stability boundary, delay compensation."""

import math

import numpy as np
import pytest

from sdhs import build_model, validate_scenario
from sdhs.analysis.restitution import impact_scenario, restitution_benchmark
from sdhs.analysis.stability import StabilityProblem
from sdhs.loops.hil import run_hil
from sdhs.mechanism import probe_cone as PC
from sdhs.model import ModelError
from sdhs.platform.servo import bandwidth_factor


def test_ideal_platform_converges_to_the_ideal_loop_at_first_order():
    """No delay, legs follow the commands exactly, ideal sensor: the only difference left is the
    DCU holding each sensor sample over one tick, so the error halves with the step."""
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        r = restitution_benchmark(1e5, 0.0, "none", step=dt)
        errs.append(abs(r["relative_error"]))
    assert errs[0] < 0.02
    for a, b in zip(errs, errs[1:]):
        assert 1.6 < a / b < 2.5, errs


def test_hil_telemetry_shapes_and_bumpless_trigger():
    s = validate_scenario(impact_scenario(1e5, loop="hil", delay_ms=0.0))
    r = run_hil(build_model(s, hil=True))
    c = r.columns.index
    active = r.data[:, c("dcu_active")] > 0
    assert active.any() and not active[0]
    i = int(np.argmax(active))
    # at the trigger the DCU's location continues the planner's without a jump
    q_cmd = r.data[:, c("p_GP_G_cmd_x")]
    dq = np.abs(np.diff(q_cmd[i - 5 : i + 5]))
    assert dq.max() < 2 * 0.1 * s.run.step + 1e-9
    for name in ("leg_cmd_0", "leg_act_5", "F_S_S_true_x", "E_loop", "p_GP_G_act_x"):
        assert name in r.columns
    # without delay the energy observer stays far below the impact's kinetic energy
    from sdhs.analysis.restitution import M_RED, V0

    assert abs(r.extra["e_loop"]) < 0.01 * 0.5 * M_RED * V0**2


def _buffer_scenario(ratio, delay_ms, k=1e5, zeta=0.2, zb=0.7):
    mA, mB = 13000.0, 1300.0
    m = mA * mB / (mA + mB)
    wn = math.sqrt(k / m)
    c = 2 * zeta * math.sqrt(k * m)
    fb = ratio * wn * bandwidth_factor(zb) / (2 * math.pi)
    return {
        "name": "stability", "run": {"duration": 4.0, "step": 0.001, "loop": "hil"},
        "active": {"mass": mA, "inertia": [[2e4, 0, 0], [0, 6e4, 0], [0, 0, 6e4]]},
        "passive": {"mass": mB, "inertia": [[400, 0, 0], [0, 600, 0], [0, 0, 600]], "initial": {"p_N": [1.8, 0, 0]}},
        # a bilateral spring-damper along x through both centroids, 1 cm from rest at the start
        "mechanism": {"type": "buffer6", "frame_active": [1.81, 0, 0], "frame_passive": [0, 0, 0], "stiffness": [k, k, k],
                      "damping": [c, c, c], "rot_stiffness": [0, 0, 0], "rot_damping": [0, 0, 0]},
        "platform": {"servo": {"bandwidth_hz": fb, "damping_ratio": zb, "delay_ms": delay_ms}},
        "hil": {"approach_time": 0.5, "cruise_time": 0.1},
    }


@pytest.mark.parametrize("delay_ms", [0.0, 10.0])
def test_linear_stability_boundary_matches_nonlinear_hil_runs(delay_ms):
    """Below the predicted minimum bandwidth ratio the oscillation grows, above it decays."""
    mA, mB, k, zeta, zb = 13000.0, 1300.0, 1e5, 0.2, 0.7
    m = mA * mB / (mA + mB)
    r_min = StabilityProblem(m, k, zeta, zb, delay_s=delay_ms * 1e-3, sample_s=1e-3).min_bandwidth_ratio()
    growth = {}
    for f in (0.8, 1.25):
        r = run_hil(build_model(validate_scenario(_buffer_scenario(f * r_min, delay_ms)), hil=True))
        assert r.end_code == 0
        t, x = r.col("t"), np.abs(r.col("p_AB_G_x") - 1.81)
        growth[f] = x[t > 3.0].max() / x[(t > 0.5) & (t < 1.5)].max()
    assert growth[0.8] > 1.5, growth
    assert growth[1.25] < 0.6, growth


def test_compensation_lowers_the_restitution_error():
    base = restitution_benchmark(1e7, 5.0, "none")
    assert base["relative_error"] > 1.0  # the delay injects energy: e more than doubles
    for method in ("prediction", "force_correction"):
        r = restitution_benchmark(1e7, 5.0, method)
        assert abs(r["relative_error"]) < abs(base["relative_error"]), (method, r)
    assert abs(restitution_benchmark(1e7, 5.0, "force_correction")["relative_error"]) < 0.05


def test_paper_hil_captures_with_prediction_and_diverges_without():
    from sdhs import load_scenario
    from sdhs.loops.hil import hil_summary

    comp = run_hil(build_model(load_scenario("paper", ["run.duration=6", "run.loop=hil"]), hil=True))
    assert comp.end_code == 0
    assert comp.extra["md"][PC.MD_LATCHED] == 1.0
    assert abs(hil_summary(comp)["energy_created_J"]) < 3.0
    unc = run_hil(build_model(load_scenario("paper", ["run.duration=6", "run.loop=hil", "hil.compensation.method=none"]),
                              hil=True))
    created = hil_summary(unc).get("energy_created_J", 0.0)
    assert unc.end_code != 0 or created > 100.0


def test_unreachable_initial_conditions_are_reported():
    s = validate_scenario(dict(impact_scenario(1e5), platform={"home_height": 1.6}))
    with pytest.raises(ModelError, match="hil.approach"):
        build_model(s, hil=True)
