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
from sdhs.model.model import HP_LIMITS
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
        # the growth of marginal loops is measured: no runaway detection (as the restitution benchmark)
        "hil": {"approach_time": 0.5, "cruise_time": 0.1, "limits": {"enabled": False}},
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


@pytest.mark.parametrize("comp", ["none", "prediction", "force_correction"])
def test_delay_margins_match_nonlinear_hil_runs(comp):
    """The largest extra delay the linear loop tolerates with each compensation (sdhs stability's
    delay_margins_ms; 13.2 / 41.2 / 112 ms at 1.5 x the minimum ratio, k = 1e5 N/m): the in-process
    HIL loop's oscillation decays at 0.9 x that delay and grows at 1.2 x it (measured boundary:
    14.1-15.0 and 42.2-43.1 ms, 6 % and 3 % above the linear figure); with the passivity
    controller it still decays at 1.2 x (the measured margin is beyond 60 ms for all three)."""
    from sdhs.analysis.margins import delay_margins, oscillation_growth, spring_scenario
    from sdhs.model.model import HP_HORIZON

    mA, mB, k, zeta, zb = 13000.0, 1300.0, 1e5, 0.2, 0.7
    m = mA * mB / (mA + mB)
    r = 1.5 * StabilityProblem(m, k, zeta, zb, sample_s=1e-3).min_bandwidth_ratio()
    margin_ms = 1e3 * delay_margins(m, k, zeta, zb, r, 0.0, 1e-3)[comp]
    assert {"none": 13.24, "prediction": 41.23, "force_correction": 111.9}[comp] == pytest.approx(margin_ms, rel=2e-3)
    # the SCU's horizon stays the nominal loop's: it does not know the extra delay
    horizon_ms = 1e3 * build_model(validate_scenario(spring_scenario(r, 0.0, comp)), hil=True).hil[HP_HORIZON]

    def growth(f, passivity="observer"):
        s = spring_scenario(r, f * margin_ms, comp, passivity, horizon_ms=horizon_ms)
        return oscillation_growth(run_hil(build_model(validate_scenario(s), hil=True)))

    assert growth(0.9) < 0.8
    assert growth(1.2) > 1.1
    assert growth(1.2, "controller") < 0.7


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
    # the runaway detection's defaults leave the paper run alone: E_loop far below its bound
    assert hil_summary(comp)["runaway"] is None
    bound = comp.model.hil[HP_LIMITS + 5]
    assert bound == pytest.approx(0.5 * 13000 * 1300 / 14300 * 0.1**2) and comp.data[:, comp.columns.index("E_loop")].max() < 0.01 * bound
    unc = run_hil(build_model(load_scenario("paper", ["run.duration=6", "run.loop=hil", "hil.compensation.method=none"]),
                              hil=True))
    created = hil_summary(unc).get("energy_created_J", 0.0)
    assert unc.end_code != 0 or created > 100.0


def test_unreachable_initial_conditions_are_reported():
    s = validate_scenario(dict(impact_scenario(1e5), platform={"home_height": 1.6}))
    with pytest.raises(ModelError, match="hil.approach"):
        build_model(s, hil=True)


# ---- runaway detection (docs/hil.md, "Runaway detection") ----------------------------------
SHORT_PAPER = ["run.loop=hil", "hil.approach_time=0.8", "hil.cruise_time=0.2"]
LOADS_OFF = [f"hil.limits.{k}=null" for k in ("compression_N", "tension_N", "shear_N", "bending_N_m", "torsion_N_m")]


def test_runaway_check_reads_the_interface_loads_with_their_signs():
    """compression = -F_x, tension = F_x, shear |F_y, F_z|, bending |M_y, M_z|, torsion |M_x| of
    the measured wrench at S in S (as the campaign's interface_loads), and E_loop; each against
    its own limit, in that order; non-finite values and null limits never trip."""
    from sdhs import load_scenario
    from sdhs.campaign.outcome import interface_loads
    from sdhs.units.dcu import describe_runaway, runaway_check

    sets = ["hil.limits.compression_N=100", "hil.limits.tension_N=200", "hil.limits.shear_N=300",
            "hil.limits.bending_N_m=40", "hil.limits.torsion_N_m=50", "hil.limits.energy_J=2.5"]
    m = build_model(load_scenario("paper", ["run.loop=hil", *sets]), hil=True)
    assert list(m.hil[HP_LIMITS : HP_LIMITS + 6]) == [100.0, 200.0, 300.0, 40.0, 50.0, 2.5]

    def check(w, e=0.0):
        return runaway_check(m, np.array(w, dtype=float), e)

    assert check([-99, 0, 0, 0, 0, 0]) == 0 and check([-101, 0, 0, 0, 0, 0]) == 1
    assert check([199, 0, 0, 0, 0, 0]) == 0 and check([201, 0, 0, 0, 0, 0]) == 2  # F_x > 0 pulls: tension
    assert check([0, 179, 239, 0, 0, 0]) == 0 and check([0, 181, 241, 0, 0, 0]) == 3  # |(180, 240)| = 300
    assert check([0, 0, 0, 49, 23.9, 31.9]) == 0 and check([0, 0, 0, 0, 24.1, 32.1]) == 4  # |(24, 32)| = 40
    assert check([0, 0, 0, -50.1, 0, 0]) == 5 and check([0, 0, 0, 0, 0, 0], 2.6) == 6 and check([0] * 6, -1e9) == 0
    assert check([np.nan, 0, 0, 0, 0, 0], np.nan) == 0
    # the same loads as the campaign's outcome
    w = np.array([[-150.0, 30.0, -40.0, 7.0, 3.0, -4.0]])
    cols = [f"F_S_S_{a}" for a in "xyz"] + [f"M_S_S_{a}" for a in "xyz"]
    loads = interface_loads(cols, w)
    assert (loads["compression_N"][0], loads["shear_N"][0], loads["bending_Nm"][0], loads["torsion_Nm"][0]) == (150.0, 50.0, 5.0, 7.0)
    info = describe_runaway(m, check(w[0]), w[0], 0.0)
    assert info["reason"] == "runaway: compression 150 N > hil.limits.compression_N 100 N" and info["limit"] == "hil.limits.compression_N"
    off = build_model(load_scenario("paper", ["run.loop=hil", "hil.limits.enabled=false"]), hil=True)
    assert np.isinf(off.hil[HP_LIMITS : HP_LIMITS + 6]).all() and runaway_check(off, -1e12 * np.ones(6), 1e12) == 0


def test_in_process_run_stops_at_the_first_sample_above_a_load_limit():
    from sdhs import load_scenario
    from sdhs.loops.hil import hil_summary
    from sdhs.loops.result import END_RUNAWAY

    r = run_hil(build_model(load_scenario("paper", [*SHORT_PAPER, "run.duration=3", "hil.limits.compression_N=300"]), hil=True))
    assert r.end_code == END_RUNAWAY + 1 and r.end_reason == "runaway: compression above hil.limits.compression_N"
    ra = hil_summary(r)["runaway"]
    assert ra["limit"] == "hil.limits.compression_N" and ra["t"] == pytest.approx(r.steps * 1e-3)
    # detected at the first sample above the limit: by one tick's rise (1 % here), the samples
    # the DCU used before it all below
    assert 300.0 < ra["value"] < 303.5
    compression = -r.data[:, r.columns.index("F_S_S_x")]
    assert compression.max() < 300.0 and compression.max() > 250.0


def test_energy_bound_trips_on_the_unstable_loop():
    """Without compensation the paper loop is unstable (test above): with the load limits off,
    the energy bound (the approach's 5.9 J) stops it when E_loop first passes it, long before
    the hundreds of MJ it reaches unchecked."""
    from sdhs import load_scenario
    from sdhs.loops.result import END_RUNAWAY

    r = run_hil(build_model(load_scenario("paper", ["run.duration=6", "run.loop=hil", "hil.compensation.method=none",
                                                    *LOADS_OFF]), hil=True))
    assert r.end_code == END_RUNAWAY + 6, r.end_reason
    ra = r.extra["runaway"]
    bound = 0.5 * 13000 * 1300 / 14300 * 0.1**2
    assert ra["limit"] == "hil.limits.energy_J" and ra["bound"] == pytest.approx(bound)
    assert bound < ra["value"] < 1.05 * bound
    el = r.data[:, r.columns.index("E_loop")]
    assert el[-1] == ra["value"] and el[:-1].max() <= bound  # the last row is the tick that tripped


def test_invalid_limits_are_bad_input_naming_the_field(tmp_path):
    import subprocess
    import sys

    for arg, field in (("hil.limits.compression_N=-5", "hil.limits.compression_N"), ("hil.limits.energy_J=fast", "hil.limits.energy_J")):
        p = subprocess.run([sys.executable, "-m", "sdhs", "run", "paper", "--loop", "hil", "--out", str(tmp_path / "x"),
                            "--set", arg], capture_output=True, timeout=120)
        err = p.stderr.decode().strip()
        assert p.returncode == 2 and len(err.splitlines()) == 1 and err.startswith(f"error: {field}: "), err
