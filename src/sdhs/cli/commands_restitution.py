"""`sdhs restitution`: the 1-D impact through the HIL loop vs the ideal loop."""

from __future__ import annotations

import json

import typer

from sdhs.cli.app import BadInput, app


@app.command("restitution")
def restitution(
    stiffness: float = typer.Option(..., "--stiffness", metavar="N_PER_M", help="contact stiffness (N/m)"),
    delay_ms: float = typer.Option(..., "--delay-ms", metavar="MS", help="loop delay of the (otherwise ideal) platform (ms)"),
    compensation: str = typer.Option("none", "--compensation", metavar="none|prediction|force_correction", help="delay compensation"),
    damping_ratio: float = typer.Option(0.1, "--damping-ratio", metavar="Z", help="contact damping ratio"),
    passivity: str = typer.Option("observer", "--passivity", metavar="observer|controller|off", help="hil.passivity"),
    as_json: bool = typer.Option(False, "--json", help="print a JSON object"),
) -> None:
    """Head-on impact at 0.1 m/s (reduced mass of 13 t / 1.3 t): restitution through the HIL loop and ideally."""
    if not stiffness > 0:
        raise BadInput(f"--stiffness: must be > 0 (got {stiffness})")
    if not 0 <= delay_ms <= 60:
        raise BadInput(f"--delay-ms: must be in [0, 60] (got {delay_ms})")
    if compensation not in ("none", "prediction", "force_correction"):
        raise BadInput(f"--compensation: must be none, prediction or force_correction (got {compensation!r})")
    if passivity not in ("observer", "controller", "off"):
        raise BadInput(f"--passivity: must be observer, controller or off (got {passivity!r})")
    if not 0 <= damping_ratio < 1:
        raise BadInput(f"--damping-ratio: must be in [0, 1) (got {damping_ratio})")
    from sdhs.analysis.restitution import restitution_benchmark

    r = restitution_benchmark(stiffness, delay_ms, compensation, damping_ratio, passivity=passivity)
    if as_json:
        print(json.dumps(r))
    else:
        print(
            f"k = {stiffness:g} N/m, delay {delay_ms:g} ms, compensation {compensation}, passivity {passivity}: "
            f"e_ideal = {r['restitution_ideal']:.4f}, e_hil = {r['restitution_hil']:.4f}, "
            f"error {100 * r['relative_error']:+.1f} %, energy created {r['energy_created_J']:.3g} J "
            f"of the impact's {r['impact_energy_J']:.3g} J, removed by the controller {r['removed_J']:.3g} J"
        )
