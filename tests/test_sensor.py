"""F/T sensor model: statistics, filter against the analogue truth, delay, saturation,
quantisation, determinism, and the compiled kernel against a plain NumPy/SciPy reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from pydantic import ValidationError
from reference_prng import ref_normals
from scipy import signal

from sdhs.config.sensor import SensorSpec
from sdhs.sensor import SAT_ANY, sensor_apply, sensor_init, sensor_run, sensor_step

STEP_S = 1e-3


def reference_sensor(spec: SensorSpec, params, wrench_true_seq):
    """Plain NumPy/SciPy version of the whole chain, vectorised over time, from the spec."""
    w = np.asarray(wrench_true_seq, float)
    y = signal.lfilter(params.filter_b, params.filter_a, w, axis=0)
    n = spec.delay_steps
    d = np.zeros_like(y)
    d[n:] = y[: len(y) - n]
    v = d + np.array(spec.bias_force + spec.bias_torque)
    std = np.array(spec.noise_std_force + spec.noise_std_torque)
    if np.any(std > 0):  # the compiled step's generator, drawn in row-major order (tests/test_prng.py)
        v = v + std * ref_normals(spec.seed, w.size).reshape(w.shape)
    lim = np.full(6, np.inf)
    if spec.saturation_force is not None:
        lim[:3] = spec.saturation_force
    if spec.saturation_torque is not None:
        lim[3:] = spec.saturation_torque
    sat = (v > lim) | (v < -lim)
    flags = (sat * (1 << np.arange(6))).sum(axis=1)
    v = np.clip(v, -lim, lim)
    for axes, c in ((slice(0, 3), spec.counts_per_force), (slice(3, 6), spec.counts_per_torque)):
        if c is not None:
            v[:, axes] = np.rint(v[:, axes] * c) / c
    return v, flags


def run(spec, w, seed_rng=None):
    params = spec.build(STEP_S)
    out, flags = sensor_apply(params, w, rng=seed_rng)
    return params, out, flags


# ---- ideal sensor, bias ----------------------------------------------------------------------


def test_default_sensor_is_ideal_bit_for_bit():
    w = np.random.default_rng(1).normal(scale=1e3, size=(500, 6))
    _, out, flags = run(SensorSpec(), w)
    assert np.array_equal(out, w)
    assert not flags.any()


def test_bias_is_added_per_axis():
    spec = SensorSpec(bias_force=[1.0, -2.0, 3.0], bias_torque=[0.1, -0.2, 0.3])
    w = np.random.default_rng(2).normal(size=(50, 6))
    _, out, _ = run(spec, w)
    np.testing.assert_allclose(out - w, np.tile([1.0, -2.0, 3.0, 0.1, -0.2, 0.3], (50, 1)), rtol=0, atol=1e-14)


# ---- noise statistics -------------------------------------------------------------------------


def test_noise_mean_std_whiteness_match_parameters():
    n = 200_000
    std = np.array([0.5, 1.0, 2.0, 0.01, 0.02, 0.05])
    bias = np.array([3.0, -1.0, 0.0, 0.2, 0.0, -0.1])
    spec = SensorSpec(
        bias_force=list(bias[:3]), bias_torque=list(bias[3:]), noise_std_force=list(std[:3]), noise_std_torque=list(std[3:]),
        seed=11,
    )
    _, out, _ = run(spec, np.zeros((n, 6)))
    e = out - bias
    # sampling distribution: mean ~ N(0, s^2/n), sample std ~ N(s, s^2/(2n)); 5 standard errors
    np.testing.assert_array_less(np.abs(e.mean(axis=0)), 5 * std / math.sqrt(n))
    np.testing.assert_array_less(np.abs(e.std(axis=0, ddof=1) - std), 5 * std / math.sqrt(2 * n))
    z = e / std
    corr = np.corrcoef(z.T)
    assert np.max(np.abs(corr - np.eye(6))) < 5 / math.sqrt(n)  # independent axes
    lag1 = (z[1:] * z[:-1]).mean(axis=0)
    assert np.max(np.abs(lag1)) < 5 / math.sqrt(n)  # white in time


def test_noise_std_is_the_output_std_even_with_the_filter_on():
    n = 100_000
    spec = SensorSpec(noise_std_force=[1.0, 1.0, 1.0], filter="first_order", cutoff_hz=5.0, seed=3)
    _, out, _ = run(spec, np.zeros((n, 6)))
    s = out[:, :3].std(axis=0, ddof=1)
    np.testing.assert_array_less(np.abs(s - 1.0), 5 / math.sqrt(2 * n))


# ---- delay --------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_delay", [0, 1, 7])
def test_delay_is_exactly_n_steps(n_delay):
    w = np.zeros((40, 6))
    w[5] = [1, 2, 3, 4, 5, 6]
    w[20:] = -1.0
    _, out, _ = run(SensorSpec(delay_steps=n_delay), w)
    expect = np.zeros_like(w)
    expect[n_delay:] = w[: 40 - n_delay]
    assert np.array_equal(out, expect)


def test_init_with_wrench0_starts_in_steady_state():
    spec = SensorSpec(filter="second_order", cutoff_hz=30.0, filter_damping=0.4, delay_steps=4)
    params = spec.build(STEP_S)
    w0 = np.array([100.0, -50.0, 10.0, 1.0, -2.0, 3.0])
    out, _ = sensor_apply(params, np.tile(w0, (30, 1)), ss=sensor_init(params, w0))
    np.testing.assert_allclose(out, np.tile(w0, (30, 1)), rtol=1e-13, atol=1e-12)


# ---- filter -------------------------------------------------------------------------------------


def _analogue(kind, wc, damping):
    if kind == "first_order":
        return lambda s: wc / (s + wc)
    return lambda s: wc**2 / (s * s + 2 * damping * wc * s + wc**2)


def _measured_response(spec, f_hz, n_periods=40, settle_s=0.5):
    """Steady-state complex gain of the compiled kernel at f_hz, by a least-squares sine fit."""
    n_settle = int(round(settle_s / STEP_S))
    n_fit = int(round(n_periods / f_hz / STEP_S))
    t = np.arange(n_settle + n_fit) * STEP_S
    u = np.sin(2 * np.pi * f_hz * t)
    w = np.zeros((len(t), 6))
    w[:, 2] = u
    _, out, _ = run(spec, w)
    tt, y = t[n_settle:], out[n_settle:, 2]
    A = np.column_stack([np.sin(2 * np.pi * f_hz * tt), np.cos(2 * np.pi * f_hz * tt)])
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    return a + 1j * b  # y = Re(H e^{j w t}) / j-convention: a sin + b cos = Im(H e^{jwt})


@pytest.mark.parametrize("kind,damping", [("first_order", 1.0), ("second_order", 0.5)])
def test_tustin_prewarped_frequency_response_is_the_warped_analogue(kind, damping):
    fc = 40.0
    spec = SensorSpec(filter=kind, cutoff_hz=fc, filter_damping=damping)
    wc, T = 2 * np.pi * fc, STEP_S
    Hc = _analogue(kind, wc, damping)
    for f in (2.0, 15.0, fc, 120.0, 300.0):
        W = 2 * np.pi * f
        expect = Hc(1j * wc * np.tan(W * T / 2) / np.tan(wc * T / 2))
        got = _measured_response(spec, f)
        assert abs(got - expect) < 1e-9, (f, got, expect)
    # at the cut-off: exactly the analogue value (-3 dB, or 1/(2 zeta) at -90 deg)
    got = _measured_response(spec, fc)
    expect = 1 / (1 + 1j) if kind == "first_order" else 1 / (2j * damping)
    assert abs(got - expect) < 1e-9


@pytest.mark.parametrize("kind,damping", [("first_order", 1.0), ("second_order", 0.3)])
def test_zoh_step_response_equals_analogue_at_the_samples(kind, damping):
    fc = 25.0
    spec = SensorSpec(filter=kind, cutoff_hz=fc, filter_damping=damping, discretisation="zoh")
    n = 200
    w = np.ones((n, 6))
    _, out, _ = run(spec, w)
    t = np.arange(n) * STEP_S
    wc = 2 * np.pi * fc
    if kind == "first_order":
        s = 1 - np.exp(-wc * t)
    else:
        wd = wc * math.sqrt(1 - damping**2)
        s = 1 - np.exp(-damping * wc * t) * (np.cos(wd * t) + damping / math.sqrt(1 - damping**2) * np.sin(wd * t))
    np.testing.assert_allclose(out[:, 0], s, rtol=0, atol=1e-12)
    assert out[0, 0] == 0.0  # no feedthrough: one step of latency


def test_tustin_step_response_matches_scipy_dlsim_of_the_prewarped_bilinear_model():
    fc, T = 60.0, STEP_S
    spec = SensorSpec(filter="second_order", cutoff_hz=fc, filter_damping=0.6)
    wp = 2 / T * np.tan(np.pi * fc * T)
    sysd = signal.cont2discrete(([wp**2], [1, 2 * 0.6 * wp, wp**2]), T, method="bilinear")
    _, yd = signal.dlsim(sysd, np.ones(300))
    _, out, _ = run(spec, np.ones((300, 6)))
    np.testing.assert_allclose(out[:, 4], yd[:, 0], rtol=0, atol=1e-12)
    assert abs(out[-1, 4] - 1.0) < 1e-12  # unit DC gain


def test_cutoff_at_or_above_nyquist_is_rejected():
    with pytest.raises(ValueError, match=r"^sensor\.cutoff_hz: must be below the Nyquist"):
        SensorSpec(filter="first_order", cutoff_hz=500.0).build(STEP_S)


# ---- saturation, quantisation -----------------------------------------------------------------


def test_saturation_clamps_and_flags_per_axis_after_bias():
    spec = SensorSpec(saturation_force=[10.0, 20.0, 30.0], saturation_torque=[1.0, 2.0, 3.0], bias_force=[5.0, 0, 0])
    w = np.array([[8.0, -25.0, 5.0, 0.5, 2.5, -3.5], [4.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    _, out, flags = run(spec, w)
    np.testing.assert_array_equal(out[0], [10.0, -20.0, 5.0, 0.5, 2.0, -3.0])
    assert flags[0] == (1 << 0) | (1 << 1) | (1 << 4) | (1 << 5)
    assert flags[1] == 0 and out[1, 0] == 9.0
    assert flags[0] & SAT_ANY and not flags[1] & SAT_ANY


def test_quantisation_counts_per_force_and_torque():
    spec = SensorSpec(counts_per_force=4.0, counts_per_torque=1000.0)
    w = np.array([[0.3, 0.375, 0.625, 0.0012344, -0.0017, 0.0005]])
    _, out, _ = run(spec, w)
    # round half to even, as numpy.rint: 1.5 -> 2, 2.5 -> 2, 0.5 -> 0
    np.testing.assert_array_equal(out[0], [0.25, 0.5, 0.5, 0.001, -0.002, 0.0])
    x = np.random.default_rng(5).uniform(-50, 50, size=(1000, 6))
    _, out, _ = run(spec, x)
    c = np.array([4.0] * 3 + [1000.0] * 3)
    np.testing.assert_allclose(out * c, np.rint(out * c), rtol=0, atol=1e-7)  # integer counts
    assert np.all(np.abs(out - x) <= 0.5 / c + 1e-12)


def test_quantisation_comes_after_saturation():
    spec = SensorSpec(saturation_force=[10.03, 10.03, 10.03], counts_per_force=10.0)
    _, out, flags = run(spec, np.array([[11.0, 0, 0, 0, 0, 0]]))
    assert out[0, 0] == 10.0 and flags[0] == 1


# ---- determinism, compiled vs reference -----------------------------------------------------------


FULL = dict(
    bias_force=[1.0, -0.5, 0.25], bias_torque=[0.01, 0.02, -0.03],
    noise_std_force=[0.3, 0.2, 0.1], noise_std_torque=[0.003, 0.002, 0.001],
    filter="second_order", cutoff_hz=80.0, filter_damping=0.7, delay_steps=3,
    saturation_force=[40.0, 40.0, 40.0], saturation_torque=[2.0, 2.0, 2.0],
    counts_per_force=1e6, counts_per_torque=1e6, seed=42,
)


def test_same_seed_same_stream_other_seed_other_stream():
    w = np.random.default_rng(0).normal(scale=20, size=(1000, 6))
    _, a, _ = run(SensorSpec(**FULL), w)
    _, b, _ = run(SensorSpec(**FULL), w)
    _, c, _ = run(SensorSpec(**{**FULL, "seed": 43}), w)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    # one run split in two, state and generator carried over, equals the single run
    params = SensorSpec(**FULL).build(STEP_S)
    ss, rng = sensor_init(params), params.make_rng()
    a1, _ = sensor_apply(params, w[:400], rng=rng, ss=ss)
    a2, _ = sensor_apply(params, w[400:], rng=rng, ss=ss)
    assert np.array_equal(np.vstack([a1, a2]), a)


@pytest.mark.parametrize("discretisation", ["tustin_prewarped", "zoh"])
def test_compiled_matches_numpy_reference(discretisation):
    spec = SensorSpec(**FULL, discretisation=discretisation)
    params = spec.build(STEP_S)
    t = np.arange(3000) * STEP_S
    w = np.column_stack([50 * np.sin(2 * np.pi * f * t + f) for f in (1.0, 3.0, 7.0, 0.5, 2.0, 11.0)])
    w[:, 3:] /= 20.0
    out, flags = sensor_apply(params, w)
    ref, ref_flags = reference_sensor(spec, params, w)
    assert flags.any() and (~flags.astype(bool)).any()  # the case exercises both branches
    np.testing.assert_array_equal(flags, ref_flags)
    # same operations in the same order (DF2T as lfilter, noise drawn in row-major order): bit-identical
    assert np.array_equal(out, ref)


def test_step_function_directly_and_allocation_free():
    params = SensorSpec(**FULL).build(STEP_S)
    ss, rng = sensor_init(params), params.make_rng()
    out = np.zeros(6)
    w = np.full(6, 100.0)
    f = sensor_step(params.sensor_p, ss, rng, w, out)
    assert isinstance(f, int)
    # a fresh (uncached) compilation, so that its LLVM IR can be inspected for heap allocation
    fresh = njit(cache=False)(sensor_step.py_func)
    fresh(params.sensor_p, ss, rng, w, out)
    ir = fresh.inspect_llvm(fresh.signatures[0])
    assert "NRT_MemInfo_alloc" not in ir and "NRT_Allocate" not in ir


def test_sensor_run_returns_or_of_flags():
    params = SensorSpec(saturation_force=[1.0, 1.0, 1.0]).build(STEP_S)
    w = np.zeros((3, 6))
    w[1, 2] = 5.0
    out = np.empty_like(w)
    flags = np.zeros(3, dtype=np.int64)
    assert sensor_run(params.sensor_p, sensor_init(params), params.make_rng(), w, out, flags) == 4
    assert list(flags) == [0, 4, 0]


# ---- schema ------------------------------------------------------------------------------------


def test_schema_rejects_bad_values():
    with pytest.raises(ValidationError, match="must be finite and >= 0"):
        SensorSpec(noise_std_force=[-1.0, 0.0, 0.0])
    with pytest.raises(ValidationError, match=r"sensor\.cutoff_hz: required"):
        SensorSpec(filter="first_order")
    with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
        SensorSpec(noise=1.0)
    with pytest.raises(ValidationError):
        SensorSpec(delay_steps=-1)
    with pytest.raises(ValidationError, match="must be > 0 on every axis"):
        SensorSpec(saturation_torque=[1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"^sensor: step_s must be > 0"):
        SensorSpec().build(0.0)


def test_params_are_frozen_and_read_only():
    params = SensorSpec().build(STEP_S)
    with pytest.raises(Exception):
        params.delay_steps = 3
    with pytest.raises(ValueError):
        params.sensor_p[0] = 1.0
