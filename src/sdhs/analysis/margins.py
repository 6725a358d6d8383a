"""Delay margins of the HIL loop with each delay compensation, with and without passivity control.

The loop of :mod:`sdhs.analysis.stability` (one degree of freedom along the docking axis: the DCU
integrates ``m x_c'' = F``, the platform follows with ``G_p(s) e^{-s T}``, the contact
``F = -(k x_a + c x_a')``) with the compensations of the DCU and the SCU (docs/hil.md):

* ``none``: ``L(s) = (k + c s) G_p e^{-sT} / (m s^2)``;
* ``prediction``: the SCU commands ``x_c + h x_c' + h^2 x_c'' / 2`` (the second-order
  extrapolation over the horizon h, the loop's nominal known delay):
  ``L(s) = (k + c s) (1 + h s + h^2 s^2 / 2) G_p e^{-sT} / (m s^2)``;
* ``force_correction``: the DCU adds ``-K (x_c - x_a)`` (K the estimated stiffness):
  ``m s^2 x_c = -(k + c s) x_a - K (x_c - x_a)``, so ``L(s) = (k - K + c s) G_p e^{-sT} / (m s^2 + K)``.

The *delay margin* is the largest extra delay dT the loop tolerates beyond its nominal delay T
(the compensation keeps its nominal horizon / estimate): the closed loop's characteristic roots
cross the imaginary axis at a gain crossover ``|L(j w)| = 1``, at ``dT = ((pi + arg L(j w)) mod
2 pi) / w``; the margin is the smallest over the crossovers, provided the nominal loop is stable
(checked on the roots of the Pade characteristic polynomial, each refined by Newton's method).
Sampling is modelled by an equivalent continuous delay: the DCU's one step of computation latency
and the hold's half step, ``1.5 Ts``, part of the nominal delay.

The passivity controller is nonlinear: its margin is measured, by a bounded bisection of the
platform's delay with the in-process HIL loop on a bilateral spring-damper contact
(:func:`nonlinear_delay_margin`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

COMPENSATIONS = ("none", "prediction", "force_correction")


@dataclass(frozen=True)
class CompensatedLoop:
    """The linear loop with a compensation. reduced_mass (kg), stiffness (N/m), damping_ratio,
    platform_damping, bandwidth_ratio (w_b / w_n), delay_s (nominal delay T, s, including the
    sampling's equivalent delay), compensation, horizon_s (prediction horizon; default: T plus
    the platform's lag 2 zeta_b / w_b, as the SCU's default), k_estimate (force correction;
    default: the true stiffness)."""

    reduced_mass: float
    stiffness: float
    damping_ratio: float
    platform_damping: float
    bandwidth_ratio: float
    delay_s: float = 0.0
    compensation: str = "none"
    horizon_s: float | None = None
    k_estimate: float | None = None

    def __post_init__(self):
        if self.compensation not in COMPENSATIONS:
            raise ValueError(f"compensation: must be one of {', '.join(COMPENSATIONS)} (got {self.compensation!r})")

    @property
    def wn(self) -> float:
        return math.sqrt(self.stiffness / self.reduced_mass)

    @property
    def wb(self) -> float:
        return self.bandwidth_ratio * self.wn

    @property
    def horizon(self) -> float:
        if self.horizon_s is not None:
            return self.horizon_s
        return self.delay_s + 2.0 * self.platform_damping / self.wb

    @property
    def K(self) -> float:
        return self.stiffness if self.k_estimate is None else self.k_estimate

    def _polys(self):
        """(num, den) of L without the delay, numpy polynomials (highest power first)."""
        m, k = self.reduced_mass, self.stiffness
        c = 2.0 * self.damping_ratio * math.sqrt(k * m)
        wb, zb = self.wb, self.platform_damping
        gp_den = np.array([1.0, 2.0 * zb * wb, wb * wb])
        if self.compensation == "force_correction":
            K = self.K
            num = np.array([c, k - K]) * wb * wb
            den = np.polymul([m, 0.0, K], gp_den)
        else:
            num = np.array([c, k]) * wb * wb
            if self.compensation == "prediction":
                h = self.horizon
                num = np.polymul(num, [0.5 * h * h, h, 1.0])
            den = np.polymul([m, 0.0, 0.0], gp_den)
        return num, den

    def open_loop(self, w, extra_delay_s: float = 0.0) -> np.ndarray:
        """L(j w) with the delay T + extra_delay_s."""
        num, den = self._polys()
        s = 1j * np.asarray(w, float)
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * (self.delay_s + extra_delay_s))

    def roots(self, extra_delay_s: float = 0.0, pade_order: int = 10) -> np.ndarray:
        """Rightmost closed-loop roots (rad/s): Pade characteristic polynomial, Newton-refined on
        the exact quasi-polynomial."""
        import control

        num, den = self._polys()
        T = self.delay_s + extra_delay_s
        if T > 0.0:
            pn, pd = control.pade(T, pade_order)
            poly = np.polyadd(np.polymul(den, pd), np.polymul(num, pn))
        else:
            poly = np.polyadd(den, num)
        dnum, dden = np.polyder(num), np.polyder(den)
        out = []
        for p in np.roots(poly):
            x = complex(p)
            for _ in range(60):
                e = np.exp(-x * T)
                f = np.polyval(den, x) + np.polyval(num, x) * e
                df = np.polyval(dden, x) + (np.polyval(dnum, x) - T * np.polyval(num, x)) * e
                dx = f / df
                x -= dx
                if abs(dx) <= 1e-12 * (1.0 + abs(x)):
                    break
            if abs(x - p) <= 0.2 * (1.0 + abs(p)):
                out.append(x)
        r = np.array(out)
        return r[np.argsort(-r.real)]

    def is_stable(self, extra_delay_s: float = 0.0) -> bool:
        return bool(self.roots(extra_delay_s)[0].real < 0.0)

    def delay_margin(self) -> float:
        """The largest extra delay (s) the loop tolerates: 0 if the nominal loop is unstable, inf
        if |L| never crosses 1."""
        if not self.is_stable():
            return 0.0
        w = np.geomspace(1e-3 * self.wn, 1e3 * max(self.wn, self.wb), 20000)
        g = np.log(np.abs(self.open_loop(w)))
        dms = []
        for i in np.nonzero(np.signbit(g[1:]) != np.signbit(g[:-1]))[0]:
            wc = brentq(lambda x: math.log(abs(self.open_loop(x))), w[i], w[i + 1], xtol=1e-14, rtol=1e-13)
            ph = float(np.angle(self.open_loop(wc)))
            dms.append(((math.pi + ph) % (2.0 * math.pi)) / wc)
        return min(dms) if dms else math.inf


def delay_margins(reduced_mass: float, stiffness: float, damping_ratio: float, platform_damping: float,
                  bandwidth_ratio: float, delay_s: float = 0.0, sample_s: float | None = None) -> dict:
    """{compensation: the largest extra delay the linear loop tolerates (s)}: ``delay_s`` the
    loop's delay, ``sample_s`` its step (adds 1.5 steps of equivalent delay; None: continuous)."""
    T = delay_s + (1.5 * sample_s if sample_s else 0.0)
    return {c: CompensatedLoop(reduced_mass, stiffness, damping_ratio, platform_damping, bandwidth_ratio, T, c).delay_margin()
            for c in COMPENSATIONS}


# ---- measured with the in-process HIL loop (nonlinear, with or without passivity control) --------

PAPER_REDUCED_MASS = 13000.0 * 1300.0 / 14300.0  #: kg


def spring_scenario(bandwidth_ratio: float, delay_ms: float, compensation: str = "none", passivity: str = "observer",
                    stiffness: float = 1e5, damping_ratio: float = 0.2, platform_damping: float = 0.7,
                    horizon_ms: float | None = None, duration: float = 4.0, reduced_mass: float = PAPER_REDUCED_MASS,
                    step: float = 1e-3) -> dict:
    """A bilateral spring-damper (buffer6) along x through both centroids, 1 cm from rest at the
    start, through the servo platform of bandwidth ratio ``bandwidth_ratio`` with transport delay
    ``delay_ms``; the runaway detection off (the growth of marginal loops is what is measured).
    The bodies have the paper's mass ratio 10:1 and the given reduced mass (kg)."""
    from sdhs.platform.servo import bandwidth_factor

    m = reduced_mass
    m_passive = 1.1 * m
    m_active = 10.0 * m_passive
    k = stiffness
    wn = math.sqrt(k / m)
    c = 2 * damping_ratio * math.sqrt(k * m)
    fb = bandwidth_ratio * wn * bandwidth_factor(platform_damping) / (2 * math.pi)
    comp = {"method": compensation}
    if horizon_ms is not None:
        comp["horizon_ms"] = horizon_ms
    if compensation == "force_correction":
        comp["stiffness"] = [k, k, k, 0.0, 0.0, 0.0]
    return {
        "name": "delay-margin", "run": {"duration": duration, "step": step, "loop": "hil"},
        "active": {"mass": m_active, "inertia": [[2e4, 0, 0], [0, 6e4, 0], [0, 0, 6e4]]},
        "passive": {"mass": m_passive, "inertia": [[400, 0, 0], [0, 600, 0], [0, 0, 600]], "initial": {"p_N": [1.8, 0, 0]}},
        "mechanism": {"type": "buffer6", "frame_active": [1.81, 0, 0], "frame_passive": [0, 0, 0], "stiffness": [k, k, k],
                      "damping": [c, c, c], "rot_stiffness": [0, 0, 0], "rot_damping": [0, 0, 0]},
        "platform": {"servo": {"bandwidth_hz": fb, "damping_ratio": platform_damping, "delay_ms": delay_ms}},
        "hil": {"approach_time": 0.5, "cruise_time": 0.1, "limits": {"enabled": False}, "compensation": comp,
                "passivity": passivity},
    }


def oscillation_growth(result) -> float:
    """max |x - x_rest| over t > 3 s divided by its max over 0.5 .. 1.5 s (< 1: decaying); inf if
    the run ended early (diverged)."""
    if result.end_code != 0:
        return math.inf
    t, x = result.col("t"), np.abs(result.col("p_AB_G_x") - 1.81)
    return float(x[t > 3.0].max() / x[(t > 0.5) & (t < 1.5)].max())


def nonlinear_delay_margin(bandwidth_ratio: float, compensation: str = "none", passivity: str = "observer",
                           stiffness: float = 1e5, damping_ratio: float = 0.2, platform_damping: float = 0.7,
                           base_delay_ms: float = 0.0, max_extra_ms: float = 40.0, runs: int = 8,
                           reduced_mass: float = PAPER_REDUCED_MASS, step: float = 1e-3) -> dict:
    """The largest extra platform delay (ms, on top of ``base_delay_ms``) for which the in-process
    HIL loop's oscillation decays (:func:`oscillation_growth` < 1), by bisection in ``runs`` runs
    after the two ends: {"lower_ms", "upper_ms"} (the margin lies between; upper null if the loop
    still decays at ``max_extra_ms``; both 0 if it grows at the nominal delay). The prediction
    horizon stays at the nominal loop's (the SCU does not know the extra delay)."""
    from sdhs.config.loader import validate_scenario
    from sdhs.loops.hil import run_hil
    from sdhs.model import build_model
    from sdhs.model.model import HP_HORIZON

    args = dict(stiffness=stiffness, damping_ratio=damping_ratio, platform_damping=platform_damping,
                reduced_mass=reduced_mass, step=step)
    nominal = build_model(validate_scenario(spring_scenario(bandwidth_ratio, base_delay_ms, compensation, passivity, **args)),
                          hil=True)
    horizon_ms = 1e3 * float(nominal.hil[HP_HORIZON])

    def decays(extra_ms: float) -> bool:
        s = spring_scenario(bandwidth_ratio, base_delay_ms + extra_ms, compensation, passivity, horizon_ms=horizon_ms, **args)
        return oscillation_growth(run_hil(build_model(validate_scenario(s), hil=True))) < 1.0

    if not decays(0.0):
        return {"lower_ms": 0.0, "upper_ms": 0.0, "runs": 1}
    if decays(max_extra_ms):
        return {"lower_ms": max_extra_ms, "upper_ms": None, "runs": 2}
    lo, hi = 0.0, max_extra_ms
    for _ in range(runs):
        mid = 0.5 * (lo + hi)
        if decays(mid):
            lo = mid
        else:
            hi = mid
    return {"lower_ms": lo, "upper_ms": hi, "runs": runs + 2}
