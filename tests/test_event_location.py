"""Event location in the ideal loop (run.locate_events): contact onsets and releases inside the step.

Outside truths: the closed-form restitution of the non-adhesive Kelvin-Voigt impact
(contact_laws.kv_restitution, itself checked against solve_ivp in test_mechanism_contact_laws)
and of the Hunt-Crossley impact with the "exact" damping law (e by construction,
contact_laws.hc_restitution); conservation of energy for a lossless contact and of momentum;
the analytic onset time gap / v0 of a head-on impact. Each impact is swept over the onset's
phase inside the 1 ms step (the initial gap moved by a tenth of a step's travel at a time);
with location off the same sweep misses the goals, so the tests can tell the two apart.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdhs import build_model, load_scenario
from sdhs.analysis.restitution import M_RED, V0, impact_scenario
from sdhs.config.loader import validate_scenario
from sdhs.loops.ideal import run_ideal
from sdhs.loops.summary import docking_summary, summarize
from sdhs.mechanism import contact_laws as CL
from sdhs.mechanism import plane_contact as PL
from sdhs.mechanism import probe_cone as PC
from sdhs.mechanism import types as mech_types
from sdhs.model.model import EV_COUNT

DT = 1e-3
GAP = 0.005
PHASES = [i / 10 for i in range(10)]  #: where the onset falls inside its step (fraction of a step)
K_KV, C_KV = 1.0e6, 1.0e4  # N/m, N s/m: zeta 0.145 at the reduced mass 1181.8 kg
E_HC = 0.8
LAWS = {
    "kelvin_voigt": {"law": "kelvin_voigt", "stiffness": K_KV, "damping": C_KV, "friction": 0.0},
    "hunt_crossley": {"law": "hunt_crossley", "stiffness": 1.0e8, "exponent": 1.5, "restitution": E_HC,
                      "damping_law": "exact", "friction": 0.0},
    "lossless": {"law": "kelvin_voigt", "stiffness": K_KV, "damping": 0.0, "friction": 0.0},
}


def closed_form(law: str) -> float:
    if law == "kelvin_voigt":
        return CL.kv_restitution(C_KV / (2.0 * math.sqrt(K_KV * M_RED)), "force")
    if law == "hunt_crossley":
        return CL.hc_restitution(CL.hc_damping_factor(E_HC, "exact"))
    return 1.0


def impact(law: str, phase: float, locate: bool = True, duration: float = 0.3):
    """The head-on plane_contact impact at 0.1 m/s whose onset falls ``phase`` of a step after a grid time."""
    s = impact_scenario(K_KV, loop="ideal", step=DT)
    s["mechanism"]["contact"] = dict(LAWS[law])
    s["initial"]["relative"]["gap"] = GAP + phase * V0 * DT
    s["run"]["duration"] = duration
    s["run"]["locate_events"] = locate
    return run_ideal(build_model(validate_scenario(s)))


def restitutions(r) -> tuple[float, float]:
    """(the mechanism's recorded restitution_last, -v_after / v_before of the relative velocity)."""
    v = r.col("v_AB_G_x")
    return float(r.col("restitution_last")[-1]), float(-v[-1] / v[0])


@pytest.mark.parametrize("law", ["kelvin_voigt", "hunt_crossley"])
def test_restitution_at_1ms_within_1e4_of_the_closed_form_for_every_onset_phase(law):
    e = closed_form(law)
    worst_located, worst_grid = 0.0, 0.0
    for phase in PHASES:
        r = impact(law, phase)
        e_md, e_v = restitutions(r)
        worst_located = max(worst_located, abs(e_md - e), abs(e_v - e))
        worst_grid = max(worst_grid, *(abs(x - e) for x in restitutions(impact(law, phase, locate=False))))
    assert worst_located < 1e-4
    # measured: Kelvin-Voigt 6e-9, Hunt-Crossley 9e-7; on the grid 5e-3 and 2e-4
    assert worst_grid > 1e-4  # the same sweep without location misses the goal


@pytest.mark.parametrize("phase", [0.0, 0.35, 0.9])
def test_restitution_last_takes_the_approach_speed_at_the_located_onset(phase):
    r = impact("kelvin_voigt", phase)
    md = r.extra["md"]
    assert md[PL.MD_VON] == pytest.approx(V0, abs=1e-9)  # free flight up to the onset: the initial speed
    assert md[PL.MD_T0] == pytest.approx((GAP + phase * V0 * DT) / V0, abs=1e-9)  # gap / v0
    assert r.col("restitution_last")[-1] == pytest.approx(closed_form("kelvin_voigt"), abs=1e-6)
    grid = impact("kelvin_voigt", phase, locate=False).extra["md"]
    assert abs(grid[PL.MD_VON] - V0) > 1e-5  # on the grid: the speed one step after the onset


@pytest.mark.parametrize("phase", PHASES)
def test_lossless_contact_energy_drift_below_1e8_of_the_impact_energy(phase):
    r = impact("lossless", phase)
    e_total = r.col("E_total")
    e_impact = 0.5 * M_RED * V0 * V0
    assert r.col("F_normal").max() > 0.0 and r.col("impacts")[-1] == 1.0
    assert np.abs(e_total - e_total[0]).max() <= 1e-8 * e_impact
    assert restitutions(r)[1] == pytest.approx(1.0, abs=1e-8)


def test_lossless_contact_on_the_grid_drifts_more():
    drift = max(np.abs(r.col("E_total") - r.col("E_total")[0]).max()
                for r in (impact("lossless", p, locate=False) for p in (0.3, 0.6)))
    assert drift > 1e-6 * 0.5 * M_RED * V0 * V0  # measured 2e-5 of it: the kink integrated across


@pytest.mark.parametrize("law", ["kelvin_voigt", "hunt_crossley"])
def test_momentum_conserved_with_location(law):
    r = impact(law, 0.45)
    P, L = r.col("P_N_x"), r.col("L_N_z")
    scale = M_RED * V0 * (1.0 + 13000.0 / 1300.0)  # the bodies' momenta: |P_A| + |P_B| > m_red v0
    assert np.abs(P - P[0]).max() < 1e-12 * scale
    for c in ("P_N_y", "P_N_z", "L_N_x", "L_N_y"):
        assert np.abs(r.col(c) - r.col(c)[0]).max() < 1e-12 * scale
    assert np.abs(L - L[0]).max() < 1e-12 * max(abs(L[0]), scale)


def test_located_events_in_telemetry_and_summary():
    phase = 0.37
    r = impact("kelvin_voigt", phase)
    t_on = (GAP + phase * V0 * DT) / V0
    t, n, t_ev = r.col("t"), r.col("events"), r.col("t_event")
    assert list(t[1:] - t[:-1]) == pytest.approx([DT] * (len(t) - 1), abs=1e-12)  # the output grid is kept
    # onset, force release (the clip max(0, F) takes over), end of the overlap
    assert n.sum() == 3 and n[0] == 0.0 and t_ev[0] == -1.0
    k = int(np.flatnonzero(n)[0])
    assert t[k - 1] < t_on <= t[k] and t_ev[k] == pytest.approx(t_on, abs=1e-9)
    s = summarize(r)
    ev = s["events"]
    assert ev["located"] and ev["count"] == 3 and ev["restarts"] >= 3 and ev["log_complete"]
    assert [name for _, name in ev["log"]] == ["contact", "contact_release", "contact"]
    assert ev["log"][0][0] == pytest.approx(t_on, abs=1e-9)
    assert ev["by_name"]["contact"]["count"] == 2
    # the release: where k delta + c delta' = 0, from the closed-form motion x = v0/wd e^(-s phi) sin(phi)
    zeta = C_KV / (2.0 * math.sqrt(K_KV * M_RED))
    wd = math.sqrt(K_KV / M_RED) * math.sqrt(1.0 - zeta * zeta)
    phi = math.atan2(2.0 * zeta * math.sqrt(1.0 - zeta * zeta), 2.0 * zeta * zeta - 1.0)
    assert ev["log"][1][0] == pytest.approx(t_on + phi / wd, abs=1e-7)
    off = summarize(impact("kelvin_voigt", phase, locate=False))["events"]
    assert not off["located"] and off["count"] == 0


def test_location_off_is_the_grid_loop():
    """With location off no event function is evaluated: the rows are those of the grid-sampled loop,
    and its onset is seen at the first grid time after it."""
    r = impact("kelvin_voigt", 0.5, locate=False)
    assert r.extra["ev"][EV_COUNT] == 0.0 and (r.col("events") == 0.0).all() and (r.col("t_event") == -1.0).all()
    assert r.extra["md"][PL.MD_T0] == pytest.approx(0.051, abs=1e-12)


# ---- the probe/cone: the paper run and the capture boundary --------------------------------


def _paper(offset_y: float, gap: float, locate: bool, duration: float = 12.0) -> dict:
    sc = load_scenario("paper")
    sc.run.locate_events = locate
    sc.run.duration = duration
    sc.initial.relative.lateral_offset = [offset_y, 0.0]
    sc.initial.relative.gap = gap
    m = build_model(sc)
    r = run_ideal(m)
    return docking_summary(mech_types.by_code(m.mech_code), r.extra["md"], r.columns, r.data, r.end_code)


def test_paper_run_locates_its_events_and_still_captures():
    m = build_model(load_scenario("paper"))
    r = run_ideal(m)
    s = summarize(r)
    ev = s["events"]
    assert s["mechanism"]["captured"] and s["mechanism"]["final_phase"] == "aligned"
    names = {name for _, name in ev["log"]}
    assert {"latch", "latch_closed", "retraction_start", "retraction_end", "pawl_entry", "pawl_exit"} <= names
    pt = s["mechanism"]["phase_times"]
    by = ev["by_name"]
    assert pt["captured"] == by["latch"]["first_s"] == by["pawl_exit"]["first_s"]  # one instant, one restart
    assert ev["restarts"] < ev["count"]  # measured 14 restarts for 18 events
    assert pt["cushioning_aligning"] == by["latch_closed"]["first_s"]
    spec = load_scenario("paper").mechanism
    # the latch closes over its closing time after the located capture, the retraction starts its delay later
    assert pt["cushioning_aligning"] - pt["captured"] == pytest.approx(spec.latch.closing_time, abs=1e-9)
    assert pt["retraction_start"] - pt["cushioning_aligning"] == pytest.approx(spec.retraction.delay, abs=1e-9)
    assert pt["retraction_end"] - pt["retraction_start"] == pytest.approx(spec.retraction.travel / spec.retraction.speed, abs=1e-9)
    assert abs(s["energy"]["residual_rel"]) < 1e-6  # measured 2.5e-7 (2.5e-8 at 0.5 ms, 3e-9 at 0.25 ms)


def test_lateral_offset_sweep_across_the_capture_boundary_is_monotone_whatever_the_onset_phase():
    """The paper case's capture boundary lies between lateral offsets 0.231 and 0.232 m (captured
    within 12 s below it, still in contact above): the outcome changes once along the sweep, at
    the same offset for onsets at three phases of the step."""
    offsets = [0.226, 0.229, 0.231, 0.232, 0.234, 0.237]
    boundaries = set()
    for phase in (0.0, 1.0 / 3.0, 2.0 / 3.0):
        gap = 0.005 + phase * 0.1 * DT  # the approach at 0.1 m/s
        captured = [_paper(y, gap, True)["captured"] for y in offsets]
        assert captured[0] and not captured[-1]
        changes = [i for i in range(1, len(offsets)) if captured[i] != captured[i - 1]]
        assert len(changes) == 1, (phase, captured)
        boundaries.add(changes[0])
    assert len(boundaries) == 1


def _fig7_errors(locate: bool) -> dict:
    """Largest |1 ms RK4 - 0.25 ms RK6| over the 1 ms grid of the paper run, events located on
    both or sampled on both grids (bench/bench_paper.py's accuracy table)."""
    flag = f"run.locate_events={'true' if locate else 'false'}"
    r = run_ideal(build_model(load_scenario("paper", [flag])))
    fine = run_ideal(build_model(load_scenario("paper", [flag, "run.integrator=rk6", "run.step=0.00025", "run.record_every=4"])))
    assert len(r.col("t")) == len(fine.col("t")) and np.allclose(r.col("t"), fine.col("t"), atol=1e-9)
    return {c: float(np.abs(r.col(c) - fine.col(c)).max()) for c in ("F_S_S_x", "p_AB_G_x")}


def test_paper_run_at_1ms_at_least_20x_closer_to_the_fine_reference_than_on_the_grid():
    located, grid = _fig7_errors(True), _fig7_errors(False)
    # the events sampled on the grid: the retraction's start and end seen up to a step late (issue: 260 N, 1.5e-4 m)
    assert grid["F_S_S_x"] > 100.0 and grid["p_AB_G_x"] > 5e-5
    for c in ("F_S_S_x", "p_AB_G_x"):
        assert grid[c] >= 20.0 * located[c], (c, located[c], grid[c])
