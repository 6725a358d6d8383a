"""sdhs's Model and Data: every constant of a scenario, and every mutable thing of a run.

As MuJoCo's ``mjModel`` / ``mjData``: :class:`Model` holds what does not change during a run
(the bodies, the mechanism, the platform, the sensor, the loop's settings and codes, the step
``dt`` once, the initial state), frozen: a NamedTuple of read-only arrays and scalars, which
numba compiles against directly. :class:`Data` holds everything a run changes (the state, the
discrete states, the units' states, the random generator's state, the scratch). Every kernel
takes ``(m, d, ...inputs)`` or the arrays of them it needs. :func:`sdhs.model.build_model` makes
a Model from a scenario, :func:`make_data` a Data from a Model; one Model serves the ideal loop,
the in-process HIL loop, each distributed unit and many campaign runs (a Data each).

The flat arrays' layouts are registries (:mod:`sdhs.layout`): the bodies'
(:data:`sdhs.dynamics.bodies.BODY`), the state's (:mod:`sdhs.dynamics.state`), the mechanism
type's own (its module), the platform's and the sensor's (their modules), and the HIL constants
and the units' states below.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sdhs.dynamics.integrators import NSTAGE_MAX
from sdhs.dynamics.state import NBODY, NX, ExactModel, PaperModel
from sdhs.dynamics.two_body import NWM, NWS_DYN
from sdhs.layout import Block, Layout, quat, scalar
from sdhs.math.prng import rng_state
from sdhs.mechanism.slots import NAUX, ND, NEV, NWS
from sdhs.platform.kinematics import NWS as NWS_PLATFORM
from sdhs.platform.limits import LS_CMD, LS_V, LS_Y, NLS, NREP
from sdhs.platform.servo import SP_NBUF, SS_BUF, SS_STEP, SS_V, SS_X
from sdhs.sensor.ft_sensor import SP_DELAY, SS_RING

# ---- the HIL constants (Model.hil) ----------------------------------------------------------
COMP_NONE = 0
COMP_PREDICTION = 1
COMP_FORCE_CORRECTION = 2
COMPENSATIONS = {"none": COMP_NONE, "prediction": COMP_PREDICTION, "force_correction": COMP_FORCE_CORRECTION}
PASSIVITY_OBSERVER = 0  #: the energy observer E_loop only (nothing changed)
PASSIVITY_CONTROLLER = 1  #: the observer and the time-domain passivity controller
PASSIVITY_OFF = 2  #: neither: E_loop is not integrated
PASSIVITY_MODES = {"observer": PASSIVITY_OBSERVER, "controller": PASSIVITY_CONTROLLER, "off": PASSIVITY_OFF}

HIL = Layout("model.hil", [
    scalar("ideal_platform", "-", "1: legs follow the commands after delay_steps (no servo model)"),
    scalar("delay_steps", "-", "the ideal platform's transport delay, in steps"),
    scalar("trigger_force", "N", "|F| at the sensor that starts the DCU at first touch"),
    scalar("compensation", "-", "delay compensation: COMP_NONE, COMP_PREDICTION or COMP_FORCE_CORRECTION"),
    scalar("horizon", "s", "prediction horizon"),
    Block("k_correction", 6, "N/m, N m/rad", "G", "force correction's estimated contact stiffness (x, y, z; rotations)"),
    quat("q_AG", "G's orientation on A (the DCU's bumpless start)"),
    scalar("approach_time", "s", "the planner's time from home to the initial pose"),
    Block("limits", 6, "N, N m, J", "S", "runaway limits: compression, tension, shear (N), bending, torsion (N m), "
          "E_loop (J); inf = off (sdhs.units.dcu.runaway_check)"),
    scalar("passivity", "-", "hil.passivity: PASSIVITY_OBSERVER, PASSIVITY_CONTROLLER or PASSIVITY_OFF"),
])
HP_IDEAL = HIL.at("ideal_platform")
HP_DELAY = HIL.at("delay_steps")
HP_TRIGGER = HIL.at("trigger_force")
HP_COMP = HIL.at("compensation")
HP_HORIZON = HIL.at("horizon")
HP_KCORR = HIL.at("k_correction")
HP_QAG = HIL.at("q_AG")
HP_APPROACH = HIL.at("approach_time")
HP_LIMITS = HIL.at("limits")
HP_PASSIVITY = HIL.at("passivity")
#: the runaway limits in the order of the HP_LIMITS block (scenario keys hil.limits.<name>)
RUNAWAY_KEYS = ("compression_N", "tension_N", "shear_N", "bending_N_m", "torsion_N_m", "energy_J")
NHP = HIL.size

# ---- the DCU's discrete state (Data.dst) ----------------------------------------------------
DCU_STATE = Layout("model.dcu", [
    scalar("active", "-", "1 once the DCU has been triggered"),
    scalar("t_trigger", "s", "the trigger's time"),
    scalar("in_contact", "-", "1 while the measured force is above the trigger force"),
    # the passivity controller (sdhs.units.dcu.passivity_control, docs/hil.md "Passivity control")
    scalar("E_pc", "J", "energy the passivity controller has removed so far (>= 0, never decreases)"),
    scalar("alpha_pc", "N s/m", "the controller's damping in this tick (0: not acting)"),
    scalar("P_pc", "W", "the power its force delivers to the virtual bodies in this tick, -alpha |v_S|^2 (<= 0)"),
    scalar("alpha_pc_max", "N s/m", "the largest damping so far"),
    scalar("pc_ticks", "-", "ticks in which the controller acted"),
    scalar("pc_limited", "-", "ticks in which the force bound |F_pc| <= |F_meas| limited it"),
    Block("F_pc_S", 3, "N", "S", "the controller's force at the sensor origin, in S (this tick)", ("x", "y", "z")),
])
DST_ACTIVE = DCU_STATE.at("active")
DST_T_TRIGGER = DCU_STATE.at("t_trigger")
DST_IN_CONTACT = DCU_STATE.at("in_contact")
DST_E_PC = DCU_STATE.at("E_pc")
DST_ALPHA_PC = DCU_STATE.at("alpha_pc")
DST_P_PC = DCU_STATE.at("P_pc")
DST_ALPHA_PC_MAX = DCU_STATE.at("alpha_pc_max")
DST_PC_TICKS = DCU_STATE.at("pc_ticks")
DST_PC_LIMITED = DCU_STATE.at("pc_limited")
DST_F_PC = DCU_STATE.at("F_pc_S")
NDST = DCU_STATE.size

# ---- the docking simulator's state (Data.rig) -----------------------------------------------
NRING = 64  #: slots of the ideal platform's delay line
RIG = Layout("model.rig", [
    Block("legs", 6, "m", "", "actual leg lengths"),
    Block("legdot", 6, "m/s", "", "actual leg rates"),
    Block("twist", 6, "m/s, rad/s", "G", "actual plate twist (v_P_G, w_GP_G)"),
    Block("w_true_S", 6, "N, N m", "S", "true wrench at the sensor (F_S_S, M_S_S)"),
    Block("w_true_G", 6, "N, N m", "G", "true wrench on B, moment about B's centroid"),
    scalar("stored", "J", "the mechanism's stored energy"),
    scalar("fk_status", "-", "forward kinematics status of the last tick"),
    scalar("servo_flags", "-", "servo flags of the last tick"),
    scalar("sensor_flags", "-", "sensor flags of the last tick"),
    scalar("end", "-", "the mechanism's end code of the last tick"),
    scalar("delay_head", "-", "ring head of the ideal platform's delay line"),
    Block("ring", 12 * NRING, "m, m/s", "", "delay line of (legs, rates)"),
])
RIG_LEGS = RIG.at("legs")
RIG_LEGDOT = RIG.at("legdot")
RIG_TWIST = RIG.at("twist")
RIG_W_S = RIG.at("w_true_S")
RIG_W_G = RIG.at("w_true_G")
RIG_STORED = RIG.at("stored")
RIG_FK = RIG.at("fk_status")
RIG_SERVO = RIG.at("servo_flags")
RIG_SENSOR = RIG.at("sensor_flags")
RIG_END = RIG.at("end")
RIG_DELAY_HEAD = RIG.at("delay_head")
RIG_RING = RIG.at("ring")
NRIG = RIG.size

#: the rig's scratch (Data.rws): platform kernels, the mechanism's RK4 over a tick, B's relative state
RIG_SCRATCH = Layout("model.rig_scratch", [
    Block("platform", NWS_PLATFORM, "-", "", "platform kinematics scratch"),
    Block("lengths", 6, "m", "", "leg lengths"),
    Block("fk_info", 3, "-", "", "forward kinematics info"),
    Block("free", 1, "-", "", "unused"),
    Block("stages", 5 * NAUX, "-", "", "the mechanism's RK4 stages over a tick and their state"),
    Block("rel", 12, "-", "G", "B relative to G: p_GB_G, v_GB_G, w_GB_G, r_BP_G (R_GB p_BP_B)"),
    Block("free2", 4, "-", "", "unused"),
])
RWS_PWS = RIG_SCRATCH.at("platform")
RWS_L = RIG_SCRATCH.at("lengths")
RWS_INFO = RIG_SCRATCH.at("fk_info")
RWS_K = RIG_SCRATCH.at("stages")
RWS_REL = RIG_SCRATCH.at("rel")
NRWS = RIG_SCRATCH.size
NOUT = 16  #: the outputs' small scratch (Data.out)

# ---- the ideal loop's event location (Data.ev, Data.ev_log) ----------------------------------
EVENT_SCRATCH = Layout("model.events", [
    Block("x0", NX, "-", "", "the state at the start of the (sub)step"),
    Block("k0", NX, "-", "", "its derivative (the first RK stage)"),
    Block("xl", NX, "-", "", "the state at the lower end of the event's bracket"),
    Block("kl", NX, "-", "", "its derivative"),
    Block("g0", NEV, "-", "", "the event functions at the start of the (sub)step"),
    Block("g1", NEV, "-", "", "at its end"),
    Block("glo", NEV, "-", "", "at the lower end of the bracket"),
    Block("ghi", NEV, "-", "", "at its upper end"),
    Block("gt", NEV, "-", "", "at the trial time"),
    scalar("count", "-", "events located so far"),
    scalar("since_row", "-", "events located since the last telemetry row"),
    scalar("t_last", "s", "time of the last located event (-1 before one)"),
    scalar("substeps", "-", "restarts at located events so far"),
])
EV_X0 = EVENT_SCRATCH.at("x0")
EV_K0 = EVENT_SCRATCH.at("k0")
EV_XL = EVENT_SCRATCH.at("xl")
EV_KL = EVENT_SCRATCH.at("kl")
EV_G0 = EVENT_SCRATCH.at("g0")
EV_G1 = EVENT_SCRATCH.at("g1")
EV_GLO = EVENT_SCRATCH.at("glo")
EV_GHI = EVENT_SCRATCH.at("ghi")
EV_GT = EVENT_SCRATCH.at("gt")
EV_COUNT = EVENT_SCRATCH.at("count")
EV_SINCE_ROW = EVENT_SCRATCH.at("since_row")
EV_T_LAST = EVENT_SCRATCH.at("t_last")
EV_SUBSTEPS = EVENT_SCRATCH.at("substeps")
NEVS = EVENT_SCRATCH.size
NLOG = 4096  #: located events kept in Data.ev_log (time, event slot); more are counted only


class Model(NamedTuple):
    """Every constant of a scenario (read-only arrays; numba compiles against this type).

    Codes and loop settings: ``dynamics`` (sdhs.dynamics.state.EXACT / PAPER: a marker whose
    class selects the model's equations at compile time, its ``code`` 0 / 1), ``integrator``
    (RK4 / RK6), ``mech_code`` (the mechanism type's registry code), ``dt`` (s, the step of every
    loop: the ideal loop's step, the HIL tick, the servo's and the limiter's), ``n_steps``,
    ``record_every``, ``locate_events`` (1: the ideal loop locates the mechanism's events inside
    the step, ``run.locate_events``). Constants: ``body`` (BODY), ``mech`` (the mechanism type's parameter
    NamedTuple, whose class selects its kernels), ``hil`` (:data:`HIL`), the approach plan
    ``plan_q``, ``plan_twist`` (n, 6) (the plate's location q and twist per tick from home to the
    first touch, extended at the approach velocity; (0, 6) without HIL), the platform's ``geo``,
    ``lim``, ``servo``, ``fk`` arrays and home pose ``home_legs`` (6,), ``home_p`` (3,),
    ``home_R`` (3, 3), the sensor's ``sensor`` array and noise seed ``sensor_seed``. Initial
    state: ``x0`` (NX,), ``md0`` (ND,), ``aux0`` (NAUX,). ``source``: the resolved scenario as
    UTF-8 YAML bytes (sdhs.model.scenario_of reads it back).
    """

    dynamics: ExactModel | PaperModel
    integrator: int
    mech_code: int
    dt: float
    n_steps: int
    record_every: int
    locate_events: int
    body: np.ndarray
    mech: Any
    hil: np.ndarray
    plan_q: np.ndarray
    plan_twist: np.ndarray
    geo: np.ndarray
    lim: np.ndarray
    servo: np.ndarray
    fk: np.ndarray
    home_legs: np.ndarray
    home_p: np.ndarray
    home_R: np.ndarray
    sensor: np.ndarray
    sensor_seed: int
    x0: np.ndarray
    md0: np.ndarray
    aux0: np.ndarray
    source: np.ndarray


class Data(NamedTuple):
    """Everything a run changes (:func:`make_data`). Each loop uses its part.

    The dynamics: ``x`` (NX,) the state (the ideal loop's bodies and mechanism; the DCU's
    virtual bodies), ``md`` (ND,) the mechanism's discrete state, ``aux`` (NAUX,) the rig's
    mechanism's continuous states (the real mechanism, on the platform). Scratch of the
    dynamics: ``kbuf`` (NSTAGE_MAX, NX) the integrator's stages, ``xt`` (NX,), ``ws``
    (sdhs.dynamics.two_body.SCRATCH), ``wm`` (NWM, 3, 3), ``mws`` (the mechanism's, NWS),
    ``xi`` (NBODY,), ``out`` (NOUT,). The DCU: ``dst`` (:data:`DCU_STATE`), ``w_meas`` (6,) the
    sensor sample it uses, ``w_used`` (6,) the wrench it applied (after force correction),
    ``e_loop`` (1,) the energy observer (J), ``q``, ``twist``, ``twist_prev`` (6,) its location
    output. The SCU: ``q_cmd``, ``legs_cmd``, ``rates_cmd`` (6,), ``lim_state`` (the limiter's),
    scratch ``pws``, ``pm`` (2, 3, 3), ``rep`` (NREP,). The rig: ``rig`` (:data:`RIG`), the
    actual plate pose ``rig_p`` (3,), ``rig_R`` (3, 3), scratch ``rws`` (:data:`RIG_SCRATCH`)
    and the leg Jacobian ``rig_J`` (6, 6) and its solver's ``rig_M`` (6, 7) at the actual pose;
    the SCU's leg Jacobian at the commanded pose ``scu_J`` (6, 6); the servo's ``servo_state``, the sensor's ``sensor_state`` and its generator ``rng``
    (uint64[4], sdhs.math.prng). The ideal loop's event location: ``ev`` (:data:`EVENT_SCRATCH`)
    and the log of located events ``ev_log`` (NLOG, 2): (time (s), event slot) each.
    """

    x: np.ndarray
    md: np.ndarray
    aux: np.ndarray
    kbuf: np.ndarray
    xt: np.ndarray
    ws: np.ndarray
    wm: np.ndarray
    mws: np.ndarray
    xi: np.ndarray
    out: np.ndarray
    dst: np.ndarray
    w_meas: np.ndarray
    w_used: np.ndarray
    e_loop: np.ndarray
    q: np.ndarray
    twist: np.ndarray
    twist_prev: np.ndarray
    q_cmd: np.ndarray
    legs_cmd: np.ndarray
    rates_cmd: np.ndarray
    lim_state: np.ndarray
    pws: np.ndarray
    pm: np.ndarray
    rep: np.ndarray
    rig: np.ndarray
    rig_p: np.ndarray
    rig_R: np.ndarray
    rws: np.ndarray
    rig_J: np.ndarray
    rig_M: np.ndarray
    scu_J: np.ndarray
    servo_state: np.ndarray
    sensor_state: np.ndarray
    rng: np.ndarray
    ev: np.ndarray
    ev_log: np.ndarray


def plate_to_relative_into(body_p_BP_B, R_GP, p_GP_G, out) -> None:
    """B's relative state at rest from the plate pose (Python set-up; the rig's kernel does this
    per tick): out[0:3] p_GB_G, [3:6] v_GB_G = 0, [6:9] w_GB_G = 0, [9:12] R_GB p_BP_B."""
    for i in range(3):
        out[9 + i] = float(R_GP[i, 0]) * body_p_BP_B[0] + float(R_GP[i, 1]) * body_p_BP_B[1] + float(R_GP[i, 2]) * body_p_BP_B[2]
        out[i] = float(p_GP_G[i]) - out[9 + i]
        out[3 + i] = 0.0
        out[6 + i] = 0.0


def make_data(m: Model) -> Data:
    """A fresh Data for the Model: the initial state, every unit at rest at home."""
    from sdhs.dynamics.bodies import BODY
    from sdhs.sensor.ft_sensor import SENSOR_STATE

    home = np.array(m.home_legs, dtype=float)
    rig = np.zeros(NRIG)
    rig[RIG_LEGS : RIG_LEGS + 6] = home
    for j in range(NRING):
        rig[RIG_RING + 12 * j : RIG_RING + 12 * j + 6] = home
    rig_p = np.array(m.home_p, dtype=float)
    rig_R = np.array(m.home_R, dtype=float)
    rws = np.zeros(NRWS)
    plate_to_relative_into(m.body[BODY.span("p_BP_B")], rig_R, rig_p, rws[RWS_REL : RWS_REL + 12])
    lim_state = np.zeros(NLS)
    lim_state[LS_Y : LS_Y + 6] = home
    lim_state[LS_V : LS_V + 6] = 0.0
    lim_state[LS_CMD : LS_CMD + 6] = home
    nbuf = int(m.servo[SP_NBUF])
    servo_state = np.zeros(SS_BUF + 6 * nbuf)
    servo_state[SS_STEP] = 0.0
    servo_state[SS_X : SS_X + 6] = home
    servo_state[SS_V : SS_V + 6] = 0.0
    for s in range(nbuf):
        servo_state[SS_BUF + 6 * s : SS_BUF + 6 * s + 6] = home
    sensor_state = np.zeros(SS_RING + 6 * int(m.sensor[SP_DELAY]))
    assert SENSOR_STATE.size == SS_RING
    q = np.zeros(6)
    if m.plan_q.shape[0]:
        q[:] = m.plan_q[0]
    return Data(
        x=m.x0.copy(), md=m.md0.copy(), aux=m.aux0.copy(),
        kbuf=np.zeros((NSTAGE_MAX, NX)), xt=np.zeros(NX), ws=np.zeros(NWS_DYN), wm=np.zeros((NWM, 3, 3)),
        mws=np.zeros(NWS), xi=np.zeros(NBODY), out=np.zeros(NOUT),
        dst=np.zeros(NDST), w_meas=np.zeros(6), w_used=np.zeros(6), e_loop=np.zeros(1),
        q=q, twist=np.zeros(6), twist_prev=np.zeros(6),
        q_cmd=q.copy(), legs_cmd=home.copy(), rates_cmd=np.zeros(6),
        lim_state=lim_state, pws=np.zeros(NWS_PLATFORM), pm=np.zeros((2, 3, 3)), rep=np.zeros(NREP),
        rig=rig, rig_p=rig_p, rig_R=rig_R, rws=rws, rig_J=np.zeros((6, 6)), rig_M=np.zeros((6, 7)), scu_J=np.zeros((6, 6)),
        servo_state=servo_state, sensor_state=sensor_state, rng=rng_state(m.sensor_seed),
        ev=_event_scratch(), ev_log=np.zeros((NLOG, 2)),
    )


def _event_scratch() -> np.ndarray:
    ev = np.zeros(NEVS)
    ev[EV_T_LAST] = -1.0
    return ev
