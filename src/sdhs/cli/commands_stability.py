"""`sdhs stability`: stability boundary of the linearised HIL loop (docs/hil.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import typer

from sdhs.cli.app import BadInput, app

_OPTION_OF_FIELD = {
    "reduced_mass": "--reduced-mass",
    "stiffness": "--stiffness",
    "damping_ratio": "--damping-ratio",
    "platform_damping": "--platform-damping",
    "integrator": "--integrator",
    "bandwidth_ratio": "--bandwidth-ratio",
    "ratio_range": "--ratio-min/--ratio-max",
}


def _bad(e: ValueError) -> BadInput:
    msg = str(e)
    field, sep, rest = msg.partition(":")
    if sep and field in _OPTION_OF_FIELD:
        msg = f"{_OPTION_OF_FIELD[field]}:{rest}"
    return BadInput(msg)


def _ms_list(text: str, option: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise BadInput(f"{option}: must be a comma-separated list of numbers (got {text!r})") from None
    if not vals or any(not (math.isfinite(v) and v >= 0.0) for v in vals):
        raise BadInput(f"{option}: must list delays >= 0 in ms (got {text!r})")
    return vals


@app.command("stability")
def stability(
    reduced_mass: float = typer.Option(..., "--reduced-mass", metavar="KG", help="reduced mass m1 m2 / (m1 + m2), kg"),
    stiffness: float = typer.Option(..., "--stiffness", metavar="N_PER_M", help="contact stiffness k, N/m"),
    damping_ratio: float = typer.Option(..., "--damping-ratio", metavar="Z", help="docking damping ratio zeta, c = 2 zeta sqrt(k m)"),
    platform_damping: float = typer.Option(..., "--platform-damping", metavar="Z", help="damping ratio of the platform's closed-loop response"),
    delay_ms: float = typer.Option(0.0, "--delay-ms", metavar="MS", help="loop delay T, ms"),
    sample_ms: Optional[float] = typer.Option(None, "--sample-ms", metavar="MS", help="sample period Ts, ms (default: continuous time)"),
    integrator: str = typer.Option("zoh", "--integrator", help="DCU integrator in the discrete model: zoh (= rk4), forward_euler, semi_implicit_euler"),
    bandwidth_ratio: Optional[float] = typer.Option(None, "--bandwidth-ratio", metavar="R", help="also report stability and margins at w_b / w_n = R"),
    ratio_min: float = typer.Option(0.1, "--ratio-min", help="lowest bandwidth ratio searched"),
    ratio_max: float = typer.Option(1000.0, "--ratio-max", help="highest bandwidth ratio searched"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON object"),
    plot: Optional[Path] = typer.Option(None, "--plot", metavar="FILE", help="draw the boundary map (ratio vs docking damping, one curve per delay)"),
    plot_delays_ms: str = typer.Option("0,1,2,5", "--plot-delays-ms", metavar="LIST", help="delays of the map's curves, ms"),
    nonlinear: bool = typer.Option(False, "--nonlinear", help="with --bandwidth-ratio: also measure the delay margins with the "
                                   "in-process HIL loop (bisection), without and with passivity control"),
    nonlinear_max_ms: float = typer.Option(60.0, "--nonlinear-max-ms", metavar="MS", help="largest extra delay the bisection tries, ms"),
) -> None:
    """Smallest platform bandwidth ratio w_b / w_n with a stable HIL loop, margins, boundary map."""
    if not (math.isfinite(delay_ms) and delay_ms >= 0.0):
        raise BadInput(f"--delay-ms: must be >= 0 (got {delay_ms:g})")
    if sample_ms is not None and not (math.isfinite(sample_ms) and sample_ms > 0.0):
        raise BadInput(f"--sample-ms: must be > 0 (got {sample_ms:g})")
    delays_map = _ms_list(plot_delays_ms, "--plot-delays-ms") if plot is not None else []
    if nonlinear and bandwidth_ratio is None:
        raise BadInput("--nonlinear: needs --bandwidth-ratio (the margins are at one ratio)")
    if not (math.isfinite(nonlinear_max_ms) and 0.0 < nonlinear_max_ms < 60.0 + 1e-9):
        raise BadInput(f"--nonlinear-max-ms: must be in (0, 60] (got {nonlinear_max_ms:g})")

    from sdhs.analysis.stability import (
        StabilityProblem,
        boundary_map,
        delay_free_min_bandwidth_ratio,
        plot_boundary_map,
    )

    try:
        prob = StabilityProblem(
            reduced_mass=reduced_mass,
            stiffness=stiffness,
            damping_ratio=damping_ratio,
            platform_damping=platform_damping,
            delay_s=delay_ms * 1e-3,
            sample_s=None if sample_ms is None else sample_ms * 1e-3,
            integrator=integrator,
        )
        bnd = prob.boundary((ratio_min, ratio_max))
        at = None
        if bandwidth_ratio is not None:
            m = prob.margins(bandwidth_ratio)
            at = m.to_dict()
            at["bandwidth_hz"] = bandwidth_ratio * prob.natural_frequency_hz
            at["delay_margin_ms"] = None if at["delay_margin_s"] is None else 1e3 * at["delay_margin_s"]
            at["spectral_abscissa_per_s"] = prob.spectral_abscissa(bandwidth_ratio)
            from sdhs.analysis.margins import delay_margins

            dm = delay_margins(reduced_mass, stiffness, damping_ratio, platform_damping, bandwidth_ratio, delay_ms * 1e-3,
                               prob.sample_s)
            # the largest extra delay with each compensation, linear model (docs/hil.md, "Delay margins")
            at["delay_margins_ms"] = {c: _finite(1e3 * v) for c, v in dm.items()}
            if nonlinear:
                at["delay_margins_measured_ms"] = _measured_margins(
                    reduced_mass, stiffness, damping_ratio, platform_damping, bandwidth_ratio, delay_ms,
                    sample_ms, nonlinear_max_ms)
    except ValueError as e:
        raise _bad(e) from None

    fn = prob.natural_frequency_hz
    res = {
        "reduced_mass": reduced_mass,
        "stiffness": stiffness,
        "damping_ratio": damping_ratio,
        "platform_damping": platform_damping,
        "delay_ms": delay_ms,
        "sample_ms": sample_ms,
        "integrator": integrator if sample_ms is not None else None,
        "natural_frequency_hz": fn,
        "natural_frequency_rad_s": prob.natural_frequency,
        "damping_coefficient": prob.damping,
        "tau": prob.tau,
        **bnd.to_dict(),
        "min_bandwidth_hz": (bnd.min_bandwidth_ratio * fn) if math.isfinite(bnd.min_bandwidth_ratio) else None,
        "delay_free_min_bandwidth_ratio": _finite(delay_free_min_bandwidth_ratio(damping_ratio, platform_damping)),
        "at_ratio": at,
    }

    if plot is not None:
        zmax = max(1.0, 1.2 * damping_ratio)
        zetas = [0.03 + (zmax - 0.03) * i / 39 for i in range(40)]
        delays = sorted(set(delays_map) | {delay_ms})
        bmap = boundary_map(reduced_mass, stiffness, platform_damping, zetas, [d * 1e-3 for d in delays],
                            sample_s=prob.sample_s, integrator=integrator, ratio_range=(ratio_min, ratio_max))
        try:
            plot_boundary_map(bmap, plot)
        except OSError as e:
            raise BadInput(f"--plot: cannot write {plot} ({e.strerror or e})") from None
        res["plot"] = str(plot)

    if json_out:
        print(json.dumps(res, indent=2))
        return
    _print_table(res)


def _measured_margins(reduced_mass, stiffness, damping_ratio, platform_damping, ratio, delay_ms, sample_ms, max_ms):
    """{passivity mode: {compensation: [lower, upper] ms}} from the in-process HIL loop (bisection)."""
    from sdhs.analysis.margins import COMPENSATIONS, nonlinear_delay_margin

    out = {}
    for mode in ("observer", "controller"):
        out[mode] = {}
        for comp in COMPENSATIONS:
            r = nonlinear_delay_margin(ratio, comp, mode, stiffness, damping_ratio, platform_damping, delay_ms, max_ms,
                                       runs=6, reduced_mass=reduced_mass, step=(sample_ms or 1.0) * 1e-3)
            out[mode][comp] = [r["lower_ms"], r["upper_ms"]]
    return out


def _finite(v):
    return v if math.isfinite(v) else None


def _fmt(v, spec=".6g"):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def _print_table(res: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="HIL loop stability (linearised, docking axis)", show_header=False)
    t.add_column("quantity")
    t.add_column("value", justify="right")
    mode = "continuous, exact delay" if res["sample_ms"] is None else f"discrete, Ts = {res['sample_ms']:g} ms ({res['integrator']})"
    rows = [
        ("model", mode),
        ("natural frequency f_n (Hz)", _fmt(res["natural_frequency_hz"])),
        ("damping coefficient c (N s/m)", _fmt(res["damping_coefficient"])),
        ("delay T (ms), w_n T (rad)", f"{res['delay_ms']:g}, {res['tau']:.4g}"),
        ("min bandwidth ratio w_b/w_n", _fmt(res["min_bandwidth_ratio"])),
        ("min bandwidth (Hz)", _fmt(res["min_bandwidth_hz"])),
        ("stable intervals of w_b/w_n", ", ".join(f"[{_fmt(a, '.5g')}, {_fmt(b, '.5g')}]" for a, b in res["stable_intervals"]) or "none"),
        ("delay-free closed form z/zb + zb/z", _fmt(res["delay_free_min_bandwidth_ratio"])),
        ("method", res["method"]),
    ]
    at = res["at_ratio"]
    if at is not None:
        rows += [
            (f"at w_b/w_n = {at['bandwidth_ratio']:g} ({_fmt(at['bandwidth_hz'], '.4g')} Hz): stable", _fmt(at["stable"])),
            ("  gain margin", _fmt(at["gain_margin"], ".4g")),
            ("  phase margin (deg)", _fmt(at["phase_margin_deg"], ".4g")),
            ("  delay margin (ms)", _fmt(at["delay_margin_ms"], ".4g")),
            ("  slowest mode decay rate (1/s)", _fmt(at["spectral_abscissa_per_s"], ".4g")),
        ]
        for comp, v in at["delay_margins_ms"].items():
            rows.append((f"  extra delay tolerated, {comp} (ms, linear)", _fmt(v, ".4g")))
        for mode, per in (at.get("delay_margins_measured_ms") or {}).items():
            word = "passivity controller" if mode == "controller" else "no passivity control"
            for comp, (lo, hi) in per.items():
                shown = f"> {lo:.3g}" if hi is None else f"{lo:.3g} .. {hi:.3g}"
                rows.append((f"  extra delay tolerated, {comp}, {word} (ms, HIL runs)", shown))
    if "plot" in res:
        rows.append(("boundary map", res["plot"]))
    for k, v in rows:
        t.add_row(k, v)
    Console().print(t)
