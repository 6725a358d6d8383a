"""Six-axis force/torque sensor model: true wrench at S -> measured wrench at S.

The wrench is the 6-vector ``(F_S_S, M_S_S)``: force (N) and moment about the sensor origin
(N m), both in the sensor frame S. Each step, per axis, in this order::

    true -> low-pass -> transport delay -> + bias + white noise -> saturation -> quantisation

Why this order (see docs/hil.md, "Sensor model"):

* The low-pass and the delay are linear and time-invariant, so their order between
  themselves does not change the output; both act on the physical signal (the ATI Net F/T
  filters the calibrated wrench in its DSP, and the delay is the DSP + network transport).
* Bias and noise are added after the filter, so ``noise_std`` is the standard deviation *seen
  at the output* (what a static recording with the configured filter shows, and the number a
  data sheet's resolution figure gives), and the noise stream index equals the step index.
* Saturation and quantisation are nonlinear and come last: the reported value is clamped to
  the calibrated range (and flagged), and the Net F/T transmits integers, ``counts =
  round(value * counts_per_unit)``, so the output is ``counts / counts_per_unit``.

Filter discretisation (chosen per sensor, stated in :class:`SensorParams`): one biquad per
axis in direct form II transposed, ``y = b0 u + s1; s1 = b1 u - a1 y + s2; s2 = b2 u - a2 y``,
with coefficients from

* ``"tustin_prewarped"`` (default): bilinear transform with the cut-off prewarped, so the
  discrete gain and phase at the cut-off equal the analogue ones exactly and, for every
  frequency, ``H_d(e^{j W T}) = H_c(j w_c tan(W T / 2) / tan(w_c T / 2))``. It has
  feedthrough (b0 > 0) and DC gain 1; this is how a DSP implements an IIR low-pass.
* ``"zoh"``: step-invariant (zero-order-hold) discretisation, ``y[k] = s(k T)`` exactly for a
  step applied at k = 0 (``s`` the analogue step response). It has no feedthrough (b0 = 0),
  i.e. one step of latency in addition to ``delay_steps``.

Arrays (float64, built once by :func:`build_sensor`, state by :func:`sensor_init`):

* ``sensor_p`` parameters, layout :data:`SENSOR_PARAMS`; ``ss`` state, layout :data:`SENSOR_STATE`
  (filter states, ring-buffer head) followed by the ring buffer of ``6 * delay_steps`` values.
* The noise comes from a generator state passed into the compiled step: a uint64[4] array of
  :mod:`sdhs.math.prng` (xoshiro256**, standard normals by Box-Muller), drawn six times per
  step in axis order 0..5, only when some noise std is non-zero; seed it with
  :meth:`SensorParams.make_rng`. (A plain array, not a ``numpy.random.Generator``: passing a
  Generator into a compiled function has a cost on every call of the rig's tick.)

:func:`sensor_step` returns status flags: bit i (``1 << i``) is set when axis i saturated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sdhs.layout import Block, Layout, scalar
from sdhs.math.prng import rng_normal, rng_state

NAXES = 6

#: Column suffixes of a per-axis wrench block (axes 0-2 force, 3-5 moment).
_WRENCH_COMPONENTS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")

SENSOR_PARAMS = Layout(
    "sensor.params",
    [
        Block("bias", NAXES, "N, N m", "S", "bias per axis", _WRENCH_COMPONENTS),
        Block("noise_std", NAXES, "N, N m", "S", "white-noise standard deviation per axis", _WRENCH_COMPONENTS),
        Block("sat", NAXES, "N, N m", "S", "saturation limit per axis (|value| <= limit; inf = none)", _WRENCH_COMPONENTS),
        Block("counts", NAXES, "1/N, 1/(N m)", "S", "counts per unit per axis (0 = no quantisation)", _WRENCH_COMPONENTS),
        Block("b", 3, "-", "", "filter numerator b0, b1, b2", ("0", "1", "2")),
        Block("a", 2, "-", "", "filter denominator a1, a2 (a0 = 1)", ("1", "2")),
        scalar("delay", "-", "transport delay in steps (integer value)"),
        scalar("noise_on", "-", "1.0 if any noise std > 0"),
    ],
    doc="sensor parameters, built by build_sensor",
)
SP_BIAS = SENSOR_PARAMS.at("bias")
SP_NOISE_STD = SENSOR_PARAMS.at("noise_std")
SP_SAT = SENSOR_PARAMS.at("sat")
SP_COUNTS = SENSOR_PARAMS.at("counts")
SP_B0 = SENSOR_PARAMS.at("b")
SP_A1 = SENSOR_PARAMS.at("a")
SP_DELAY = SENSOR_PARAMS.at("delay")
SP_NOISE_ON = SENSOR_PARAMS.at("noise_on")
NSP = SENSOR_PARAMS.size

#: The fixed head of the sensor state, 16 slots; the ring buffer follows it, slot j at
#: SS_RING + 6 j, so the state's length depends on the delay (SensorParams.state_size).
SENSOR_STATE = Layout(
    "sensor.state",
    [
        Block("filt", 2 * NAXES, "N, N m", "S", "DF2T state: s1 per axis, then s2 per axis"),
        scalar("head", "-", "ring-buffer index of the oldest sample"),
    ],
    size=16,
    doc="sensor state before the delay ring buffer, set by sensor_init",
)
SS_FILT = SENSOR_STATE.at("filt")
SS_HEAD = SENSOR_STATE.at("head")
SS_RING = SENSOR_STATE.size

#: status bit per saturated axis; ``flags & SAT_ANY`` tests for any saturation
SAT_BITS = tuple(1 << i for i in range(NAXES))
SAT_ANY = (1 << NAXES) - 1

FILTER_KINDS = ("none", "first_order", "second_order")
DISCRETISATIONS = ("tustin_prewarped", "zoh")


@dataclass(frozen=True)
class SensorParams:
    """Constants of one sensor, ready for the kernels.

    ``sensor_p`` (read-only, length :data:`NSP`) is what the kernels read; the other fields describe
    it. ``filter_b = (b0, b1, b2)`` and ``filter_a = (1, a1, a2)`` are the discrete filter in
    z^-1 (for :func:`scipy.signal.lfilter`); ``state_size`` is the length of ``ss``.
    """

    sensor_p: np.ndarray
    step_s: float
    delay_steps: int
    state_size: int
    seed: int
    filter_kind: str
    discretisation: str
    cutoff_hz: float | None
    filter_b: tuple[float, float, float]
    filter_a: tuple[float, float, float]

    def make_rng(self) -> np.ndarray:
        """A fresh generator state (:func:`sdhs.math.prng.rng_state`) for this sensor's noise:
        the same seed gives the same stream."""
        return rng_state(self.seed)


def filter_coefficients(
    kind: str, cutoff_hz: float | None, damping: float, step_s: float, discretisation: str
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete low-pass ``(b, a)``, each of length 3, a[0] = 1, unit DC gain.

    kind: "none" (b = (1, 0, 0), a = (1, 0, 0): the identity), "first_order"
    ``H(s) = w_c / (s + w_c)`` or "second_order" ``H(s) = w_c^2 / (s^2 + 2 damping w_c s + w_c^2)``
    with ``w_c = 2 pi cutoff_hz``; discretised at ``step_s`` (s) by ``discretisation``.
    """
    b = np.zeros(3)
    a = np.zeros(3)
    if kind == "none":
        b[0] = 1.0
        a[0] = 1.0
        return b, a
    if kind not in FILTER_KINDS:
        raise ValueError(f"sensor.filter: unknown kind {kind!r}")
    if discretisation not in DISCRETISATIONS:
        raise ValueError(f"sensor.discretisation: unknown method {discretisation!r}")
    from scipy import signal  # here, not at the top: importing scipy.signal costs ~0.6 s of a command

    wc = 2.0 * math.pi * float(cutoff_hz)
    if discretisation == "tustin_prewarped":
        wc = 2.0 / step_s * math.tan(0.5 * wc * step_s)  # analogue cut-off that maps onto w_c
    if kind == "first_order":
        num_c, den_c = [wc], [1.0, wc]
    else:
        num_c, den_c = [wc * wc], [1.0, 2.0 * damping * wc, wc * wc]
    if discretisation == "tustin_prewarped":
        bd, ad = signal.bilinear(num_c, den_c, fs=1.0 / step_s)
    else:
        numd, ad, _ = signal.cont2discrete((num_c, den_c), step_s, method="zoh")
        bd = np.atleast_2d(numd)[0]
    bd = np.asarray(bd, float).ravel()
    ad = np.asarray(ad, float).ravel()
    n = len(ad)  # both are polynomials in z^-1 of the filter's order + 1 terms
    bd = np.concatenate([np.zeros(n - len(bd)), bd]) / ad[0]
    ad = ad / ad[0]
    b[:n] = bd
    a[:n] = ad
    return b, a


def build_sensor(spec, step_s: float) -> SensorParams:
    """SensorParams from a :class:`sdhs.config.sensor.SensorSpec` for a loop step of ``step_s`` s."""
    if not (step_s > 0.0 and math.isfinite(step_s)):
        raise ValueError(f"sensor: step_s must be > 0 (got {step_s})")
    if spec.filter != "none":
        nyquist_hz = 0.5 / step_s
        if not spec.cutoff_hz < nyquist_hz:
            raise ValueError(
                f"sensor.cutoff_hz: must be below the Nyquist frequency {nyquist_hz:g} Hz of the "
                f"{step_s:g} s step (got {spec.cutoff_hz:g})"
            )
    b, a = filter_coefficients(spec.filter, spec.cutoff_hz, spec.filter_damping, step_s, spec.discretisation)
    sensor_p = np.zeros(NSP)
    sensor_p[SP_BIAS : SP_BIAS + 3] = spec.bias_force
    sensor_p[SP_BIAS + 3 : SP_BIAS + 6] = spec.bias_torque
    sensor_p[SP_NOISE_STD : SP_NOISE_STD + 3] = spec.noise_std_force
    sensor_p[SP_NOISE_STD + 3 : SP_NOISE_STD + 6] = spec.noise_std_torque
    sensor_p[SP_SAT : SP_SAT + 3] = np.inf if spec.saturation_force is None else spec.saturation_force
    sensor_p[SP_SAT + 3 : SP_SAT + 6] = np.inf if spec.saturation_torque is None else spec.saturation_torque
    sensor_p[SP_COUNTS : SP_COUNTS + 3] = 0.0 if spec.counts_per_force is None else spec.counts_per_force
    sensor_p[SP_COUNTS + 3 : SP_COUNTS + 6] = 0.0 if spec.counts_per_torque is None else spec.counts_per_torque
    sensor_p[SP_B0 : SP_B0 + 3] = b
    sensor_p[SP_A1 : SP_A1 + 2] = a[1:]
    sensor_p[SP_DELAY] = spec.delay_steps
    sensor_p[SP_NOISE_ON] = 1.0 if np.any(sensor_p[SP_NOISE_STD : SP_NOISE_STD + 6] > 0.0) else 0.0
    sensor_p.flags.writeable = False
    return SensorParams(
        sensor_p=sensor_p,
        step_s=float(step_s),
        delay_steps=int(spec.delay_steps),
        state_size=SS_RING + NAXES * int(spec.delay_steps),
        seed=int(spec.seed),
        filter_kind=spec.filter,
        discretisation=spec.discretisation,
        cutoff_hz=None if spec.filter == "none" else float(spec.cutoff_hz),
        filter_b=tuple(float(x) for x in b),
        filter_a=tuple(float(x) for x in a),
    )


def sensor_init(params: SensorParams, wrench0=None) -> np.ndarray:
    """State array for :func:`sensor_step`.

    Without ``wrench0`` the sensor starts at rest: filter at zero and a delay line of zeros
    (the first ``delay_steps`` readings are bias + noise only). With ``wrench0`` (6,), the
    filter and the delay line start in steady state at that true wrench.
    """
    ss = np.zeros(params.state_size)
    if wrench0 is not None:
        w0 = np.asarray(wrench0, float).reshape(NAXES)
        b0 = params.filter_b[0]
        b2, a2 = params.filter_b[2], params.filter_a[2]
        ss[SS_FILT : SS_FILT + 6] = (1.0 - b0) * w0  # steady state of DF2T at unit DC gain
        ss[SS_FILT + 6 : SS_FILT + 12] = (b2 - a2) * w0
        for j in range(params.delay_steps):
            ss[SS_RING + NAXES * j : SS_RING + NAXES * (j + 1)] = w0
    return ss


@njit(cache=True, fastmath=False)
def sensor_step(sensor_p, ss, rng, wrench_true, out_wrench_meas):
    """One sample: ``out_wrench_meas`` (6,) from ``wrench_true`` (6,), both (F_S_S, M_S_S).

    Updates ``ss`` in place, draws from ``rng`` (a :mod:`sdhs.math.prng` state) when noise is on, allocates
    nothing. Returns the status flags (bit i: axis i saturated).
    """
    b0 = sensor_p[SP_B0]
    b1 = sensor_p[SP_B0 + 1]
    b2 = sensor_p[SP_B0 + 2]
    a1 = sensor_p[SP_A1]
    a2 = sensor_p[SP_A1 + 1]
    n_delay = int(sensor_p[SP_DELAY])
    noise_on = sensor_p[SP_NOISE_ON] != 0.0
    head = int(ss[SS_HEAD])
    flags = 0
    for i in range(NAXES):
        u = wrench_true[i]
        # low-pass, DF2T
        y = b0 * u + ss[SS_FILT + i]
        ss[SS_FILT + i] = b1 * u - a1 * y + ss[SS_FILT + NAXES + i]
        ss[SS_FILT + NAXES + i] = b2 * u - a2 * y
        # transport delay: read the oldest sample, store the newest in its slot
        if n_delay > 0:
            j = SS_RING + NAXES * head + i
            v = ss[j]
            ss[j] = y
        else:
            v = y
        # bias + white noise
        v += sensor_p[SP_BIAS + i]
        if noise_on:
            v += sensor_p[SP_NOISE_STD + i] * rng_normal(rng)
        # saturation
        lim = sensor_p[SP_SAT + i]
        if v > lim:
            v = lim
            flags |= 1 << i
        elif v < -lim:
            v = -lim
            flags |= 1 << i
        # quantisation: integer counts, round half to even
        cnt = sensor_p[SP_COUNTS + i]
        if cnt > 0.0:
            v = np.rint(v * cnt) / cnt
        out_wrench_meas[i] = v
    if n_delay > 0:
        head += 1
        if head >= n_delay:
            head = 0
        ss[SS_HEAD] = head
    return flags


@njit(cache=True, fastmath=False)
def sensor_run(sensor_p, ss, rng, wrench_true_seq, out_wrench_meas_seq, out_flags):
    """Apply :func:`sensor_step` to a sequence: (n, 6) true -> (n, 6) measured, flags (n,) int64.

    For offline use (e.g. a recorded ideal-loop wrench through the sensor model); returns the
    OR of all flags.
    """
    all_flags = 0
    for k in range(wrench_true_seq.shape[0]):
        f = sensor_step(sensor_p, ss, rng, wrench_true_seq[k], out_wrench_meas_seq[k])
        out_flags[k] = f
        all_flags |= f
    return all_flags


def sensor_apply(params: SensorParams, wrench_true_seq, rng=None, ss=None):
    """Measured wrench sequence (n, 6) and flags (n,) for a true sequence (n, 6).

    Convenience over :func:`sensor_run`; ``rng`` defaults to ``params.make_rng()`` and ``ss``
    to :func:`sensor_init` (both are advanced in place when given).
    """
    w = np.ascontiguousarray(wrench_true_seq, dtype=float)
    if w.ndim != 2 or w.shape[1] != NAXES:
        raise ValueError(f"wrench_true_seq: must have shape (n, 6) (got {w.shape})")
    if rng is None:
        rng = params.make_rng()
    if ss is None:
        ss = sensor_init(params)
    out = np.empty_like(w)
    flags = np.zeros(w.shape[0], dtype=np.int64)
    sensor_run(params.sensor_p, ss, rng, w, out, flags)
    return out, flags
