"""The one builder: a validated scenario -> :class:`sdhs.model.Model` (every constant, once).

It serves every loop: the ideal loop, the in-process HIL loop, each distributed unit (which
reads the resolved scenario file and builds the same Model) and campaign workers. The HIL parts
(the approach plan) are built when the loop needs them (``hil=None``: when ``run.loop`` is
``hil``); without them the plan is empty and the HIL loops refuse the Model.
"""

from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from sdhs.config.loader import scenario_yaml, validate_scenario
from sdhs.config.scenario import Scenario
from sdhs.dynamics import bodies
from sdhs.dynamics.bodies import BodyGeometry, SpacecraftParams, body_params
from sdhs.dynamics.outputs import NCOL, location_q, plate_twist
from sdhs.dynamics.state import (
    AUX,
    EXACT,
    EXACT_STATE,
    INTEGRATORS,
    MODELS,
    NBODY,
    NX,
    PAPER_STATE,
)
from sdhs.dynamics.two_body import Measured, evaluate_kernel
from sdhs.math.rotations import cardan_from_R, R_from_cardan, R_from_quat
from sdhs.mechanism import types as mechanism_types
from sdhs.mechanism.initial_conditions import body_initial_states, relative_initial_state
from sdhs.model.model import (
    COMPENSATIONS,
    HP_APPROACH,
    HP_PASSIVITY,
    PASSIVITY_MODES,
    HP_LIMITS,
    RUNAWAY_KEYS,
    HP_COMP,
    HP_DELAY,
    HP_HORIZON,
    HP_IDEAL,
    HP_KCORR,
    HP_QAG,
    HP_TRIGGER,
    NHP,
    NRING,
    Model,
    make_data,
)


class ModelError(ValueError):
    """A scenario from which no Model can be built (the message names the field)."""



def approach_energy(spec) -> float:
    """The approach's kinetic energy 1/2 mu v^2 (J): mu the reduced mass of the two bodies, v the
    relative velocity at the start (``initial.relative.approach_velocity``, else the difference
    of the bodies' initial velocities)."""
    ma, mb = spec.active.mass, spec.passive.mass
    if spec.initial.relative is not None:
        v = np.asarray(spec.initial.relative.approach_velocity, dtype=float)
    else:
        v = np.asarray(spec.passive.initial.v_N, dtype=float) - np.asarray(spec.active.initial.v_N, dtype=float)
    return 0.5 * ma * mb / (ma + mb) * float(v @ v)


def runaway_limits(spec) -> np.ndarray:
    """``hil.limits`` as the Model's HP_LIMITS block (RUNAWAY_KEYS order; inf = off). ``energy_J:
    auto`` = the approach's kinetic energy (:func:`approach_energy`), at least 1 J; no energy limit
    with ``hil.passivity: off`` (no observer to check)."""
    lim = spec.hil.limits
    out = np.full(len(RUNAWAY_KEYS), np.inf)
    if not lim.enabled:
        return out
    for i, key in enumerate(RUNAWAY_KEYS):
        if key == "energy_J" and spec.hil.passivity == "off":
            continue
        v = getattr(lim, key)
        if v == "auto":
            v = max(approach_energy(spec), 1.0)
        if v is not None:
            out[i] = float(v)
    return out

def _frozen(a, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


def _exact_state(spec: Scenario) -> np.ndarray:
    """The exact-layout body state (NBODY,) from the scenario's inertial initial states."""
    x = np.zeros(NBODY)
    for prefix, body in (("A", spec.active), ("B", spec.passive)):
        init = body.initial
        x[EXACT_STATE.span(f"p_N{prefix}_N")] = init.p_N
        x[EXACT_STATE.span(f"v_N{prefix}_N")] = init.v_N
        x[EXACT_STATE.span(f"q_N{prefix}")] = init.q_N
        x[EXACT_STATE.span(f"w_N{prefix}_{prefix}")] = init.w_B
    return x


def _relative_exact_state(spec: Scenario, bp: np.ndarray) -> np.ndarray:
    """The exact-layout body state from the scenario's relative initial conditions (paper terms)."""
    rel = spec.initial.relative
    R_AG = bodies.R_AG_of(bp)
    p, R, v, w = relative_initial_state(spec.mechanism, rel, bodies.p_AG_A_of(bp), R_AG)
    bs = body_initial_states(p, R, v, w, spec.active.mass, spec.passive.mass, R_AG, rel.momentum)
    x = np.zeros(NBODY)
    for name, value in (("p_NA_N", bs.p_NA_N), ("v_NA_N", bs.v_NA_N), ("q_NA", bs.q_NA), ("w_NA_A", bs.w_NA_A),
                        ("p_NB_N", bs.p_NB_N), ("v_NB_N", bs.v_NB_N), ("q_NB", bs.q_NB), ("w_NB_B", bs.w_NB_B)):
        x[EXACT_STATE.span(name)] = value
    return x


def paper_state_from_exact(bp: np.ndarray, xe: np.ndarray) -> np.ndarray:
    """The paper-layout state (NBODY,) equal at t0 to the inertial states xe (exact layout)."""
    E = EXACT_STATE.span
    R_NA = R_from_quat(xe[E("q_NA")])
    R_NB = R_from_quat(xe[E("q_NB")])
    R_AG = bodies.R_AG_of(bp)
    R_NG = R_NA @ R_AG
    R_GB = R_NG.T @ R_NB
    p_AB_N = xe[E("p_NB_N")] - xe[E("p_NA_N")]
    v_AB_N = xe[E("v_NB_N")] - xe[E("v_NA_N")]
    w_NA_G = R_AG.T @ xe[E("w_NA_A")]
    p_AB_G = R_NG.T @ p_AB_N
    P = PAPER_STATE.span
    x = np.zeros(NBODY)
    x[P("p_AB_G")] = p_AB_G
    # the rate of p_AB_G seen in G (what the paper's eq. 9 integrates)
    x[P("v_AB_G")] = R_NG.T @ v_AB_N - np.cross(w_NA_G, p_AB_G)
    x[P("phi")] = cardan_from_R(R_GB)
    x[P("w_NA_A")] = xe[E("w_NA_A")]
    x[P("w_NB_B")] = xe[E("w_NB_B")]
    x[P("p_NA_N")] = xe[E("p_NA_N")]
    x[P("v_NA_N")] = xe[E("v_NA_N")]
    x[P("q_NA")] = xe[E("q_NA")]
    return x


def _known_delay_s(spec: Scenario, platform, sensor) -> float:
    """The loop's delay as the SCU can know it: one tick, the platform's transport delay and
    low-frequency lag (2 zeta / w_n of the servo, or the ideal platform's delay), the sensor's delay."""
    dt = spec.run.step
    if spec.hil.platform_model == "ideal":
        plat_delay = round(spec.hil.delay_ms * 1e-3 / dt) * dt
    else:
        sv = platform.servo
        plat_delay = sv.delay_s + 2.0 * sv.damping_ratio / sv.natural_frequency
    return dt + plat_delay + sensor.delay_steps * dt


def _approach_plan(spec: Scenario, platform, m: Model):
    """(plan_q, plan_twist) (n_steps + 1, 6): the planner's approach from home to the plate's
    pose and twist at the initial state, extended at the approach velocity."""
    from scipy.spatial.transform import Rotation

    from sdhs.platform.planner import PlanError, plan_approach

    d = make_data(m)
    evaluate_kernel(m.dynamics, m.body, Measured(np.zeros(6)), d.x, d.md, d.kbuf[0], d.ws, d.wm, d.mws)
    q0 = np.zeros(6)
    tw0 = np.zeros(6)
    location_q(m.dynamics, m.body, d.ws, d.wm, d.x, q0)
    plate_twist(m.body, d.ws, tw0)
    h = spec.hil
    try:
        plan = plan_approach(platform, q0[:3], R_from_cardan(q0[3:]), tw0, h.approach_time, cruise_time=h.cruise_time)
    except PlanError as e:
        raise ModelError(f"hil.approach: the initial conditions cannot be reached: {e}") from None
    n_total = m.n_steps + 1
    n_plan = plan.q.shape[0]
    extra = max(0, n_total - n_plan)
    q_plan = np.zeros((n_plan + extra, 6))
    tw_plan = np.zeros((n_plan + extra, 6))
    q_plan[:n_plan] = plan.q
    tw_plan[:n_plan] = plan.twist
    if extra:
        t = (np.arange(1, extra + 1) * spec.run.step)[:, None]
        v, w = plan.twist[-1, :3], plan.twist[-1, 3:]
        q_plan[n_plan:, :3] = plan.p_GP_G[-1] + v * t
        Rs = Rotation.from_rotvec(w * t) * Rotation.from_matrix(plan.R_GP[-1])
        b, g, a = Rs.as_euler("YZX").T
        q_plan[n_plan:, 3], q_plan[n_plan:, 4], q_plan[n_plan:, 5] = a, b, g
        tw_plan[n_plan:] = plan.twist[-1]
    return q_plan, tw_plan


def _memory_bytes() -> int:
    """This machine's physical memory (bytes)."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _check_telemetry_fits(run, n_steps: int) -> None:
    """ModelError naming run.duration and run.record_every if the telemetry of a run of
    ``n_steps`` steps (a row of NCOL float64 per recorded step) would not fit in this machine's
    memory."""
    rows = n_steps // run.record_every + 1
    need = rows * NCOL * 8
    have = _memory_bytes()
    if need > have:
        raise ModelError(
            f"run.duration: {run.duration:g} s at run.step {run.step:g} s records {rows:.3g} telemetry rows, "
            f"{need / 2**30:.3g} GiB, more than this machine's {have / 2**30:.3g} GiB of memory: "
            "shorten run.duration or raise run.record_every"
        )


def build_model(spec: Scenario, hil: bool | None = None) -> Model:
    """The Model of a validated scenario (:func:`sdhs.load_scenario`).

    ``hil``: build the HIL parts too (the approach plan from the platform's home to the initial
    state); default: when ``run.loop`` is ``hil``. Raises :class:`ModelError` (a ValueError) with
    the field named when the scenario cannot be built (a pose the platform cannot reach, a delay
    longer than the ideal platform's delay line, a missing compensation stiffness).
    """
    run = spec.run
    hil = (run.loop == "hil") if hil is None else bool(hil)
    n_steps = int(round(run.duration / run.step))
    _check_telemetry_fits(run, n_steps)
    active = SpacecraftParams(spec.active.mass, np.array(spec.active.inertia))
    passive = SpacecraftParams(spec.passive.mass, np.array(spec.passive.inertia))
    geom = BodyGeometry(
        p_AG_A=np.array(spec.active.static_frame.p_A),
        q_AG=np.array(spec.active.static_frame.q_AG),
        p_BP_B=np.array(spec.passive.plate),
        p_BS_B=np.array(spec.passive.sensor.p_B),
        q_BS=np.array(spec.passive.sensor.q_BS),
    )
    bp = body_params(active, passive, geom)
    kind, built = mechanism_types.build(spec.mechanism, bodies.p_AG_A_of(bp), bodies.R_AG_of(bp))
    dynamics = MODELS[run.model]
    xe = _relative_exact_state(spec, bp) if spec.initial.relative is not None else _exact_state(spec)
    x0 = np.zeros(NX)
    x0[:NBODY] = xe if dynamics == EXACT else paper_state_from_exact(bp, xe)
    x0[AUX:] = built.aux0
    dt = run.step
    dt_ns = int(round(dt * 1e9))
    try:
        platform = spec.platform.build(dt_ns=dt_ns)
    except ValueError as e:
        raise ModelError(str(e)) from None
    sensor = spec.sensor.build(dt)
    h = spec.hil
    hp = np.zeros(NHP)
    hp[HP_IDEAL] = 1.0 if h.platform_model == "ideal" else 0.0
    hp[HP_DELAY] = round(h.delay_ms * 1e-3 / dt)
    if hp[HP_DELAY] >= NRING:
        raise ModelError(f"hil.delay_ms: at most {(NRING - 1) * dt * 1e3:g} ms (got {h.delay_ms})")
    hp[HP_TRIGGER] = h.trigger_force
    hp[HP_COMP] = COMPENSATIONS[h.compensation.method]
    hp[HP_HORIZON] = (h.compensation.horizon_ms * 1e-3) if h.compensation.horizon_ms is not None else _known_delay_s(
        spec, platform, sensor
    )
    hp[HP_KCORR : HP_KCORR + 6] = h.compensation.stiffness
    if hil and h.compensation.method == "force_correction" and not any(h.compensation.stiffness):
        raise ModelError("hil.compensation.stiffness: force_correction needs the estimated contact stiffness (6 values)")
    hp[HP_QAG : HP_QAG + 4] = spec.active.static_frame.q_AG
    hp[HP_APPROACH] = h.approach_time
    hp[HP_LIMITS : HP_LIMITS + 6] = runaway_limits(spec)
    hp[HP_PASSIVITY] = PASSIVITY_MODES[h.passivity]
    empty_plan = _frozen(np.zeros((0, 6)))
    m = Model(
        dynamics=dynamics,
        integrator=INTEGRATORS[run.integrator],
        mech_code=kind.code,
        dt=float(dt),
        n_steps=n_steps,
        record_every=int(run.record_every),
        locate_events=int(run.locate_events),
        body=_frozen(bp),
        mech=built.params,
        hil=_frozen(hp),
        plan_q=empty_plan,
        plan_twist=empty_plan,
        geo=_frozen(platform.geo),
        lim=_frozen(platform.lim),
        servo=_frozen(platform.servo_p),
        fk=_frozen(platform.fko),
        home_legs=_frozen(platform.home_legs),
        home_p=_frozen(platform.home_p_GP_G),
        home_R=_frozen(platform.home_R_GP),
        sensor=_frozen(sensor.sensor_p),
        sensor_seed=int(sensor.seed),
        x0=_frozen(x0),
        md0=_frozen(built.md0),
        aux0=_frozen(built.aux0),
        source=_frozen(np.frombuffer(scenario_yaml(spec).encode(), dtype=np.uint8), dtype=np.uint8),
    )
    if hil:
        q_plan, tw_plan = _approach_plan(spec, platform, m)
        m = m._replace(plan_q=_frozen(q_plan), plan_twist=_frozen(tw_plan))
    return m


def has_hil(m: Model) -> bool:
    """True if the Model was built with its HIL parts (an approach plan)."""
    return m.plan_q.shape[0] > 0


@lru_cache(maxsize=64)
def _scenario_from_yaml(text: bytes) -> Scenario:
    import yaml

    return validate_scenario(yaml.safe_load(text.decode()))


def scenario_of(m: Model) -> Scenario:
    """The resolved scenario the Model was built from (read back from ``m.source``)."""
    return _scenario_from_yaml(m.source.tobytes())


def platform_of(m: Model):
    """The frozen :class:`sdhs.platform.Platform` of the Model's scenario (Python-side
    descriptions: limits, servo, geometry objects); the Model holds its arrays."""
    spec = scenario_of(m)
    return spec.platform.build(dt_ns=int(round(m.dt * 1e9)))


def sensor_of(m: Model):
    """The :class:`sdhs.sensor.ft_sensor.SensorParams` of the Model's scenario."""
    spec = scenario_of(m)
    return spec.sensor.build(m.dt)
