"""The ideal loop's compiled kernel against the loop written out plainly, and its determinism.

The compiled loop (sdhs.loops.ideal.simulate) evaluates each accepted state once and takes from
that one evaluation the mechanism's events, the telemetry row and the next step's first RK stage;
its right-hand side is compiled with fused multiply-add and reassociation (sdhs.math.fp.FAST).
The reference below runs RK4 in NumPy from Python, every stage through the plain-IEEE
``rhs_kernel``, the events and the row on their own evaluation. The discrete behaviour (phases,
event times) must be the same to the step, every number the same to 1e-10 of its column's scale.
The loop runs on the calling thread alone: the same rows to the bit whatever the chunking.
"""

import numpy as np
import pytest
from numba import njit

from sdhs import build_model, load_scenario, make_data, run_ideal
from sdhs.dynamics import outputs
from sdhs.dynamics.bodies import M_A, M_B
from sdhs.dynamics.state import AUX, NX, XA_V, XB_V
from sdhs.dynamics.two_body import evaluate_kernel, normalize_state, rhs_kernel
from sdhs.loops import ideal
from sdhs.mechanism import dispatch
from sdhs.mechanism import probe_cone as PC
from sdhs.mechanism.slots import NAUX


@njit(cache=True)
def _update(src, md, aux, mws, t):
    return dispatch.update(src, md, aux, mws, t)


def rk4_step(m, d, x):
    """The classical RK4 step written out in NumPy, every stage through the plain rhs."""
    f = lambda y, k: rhs_kernel(m.dynamics, m.body, m.mech, y, d.md, k, d.mws)  # noqa: E731
    dt = m.dt
    k1, k2, k3, k4 = (np.zeros(NX) for _ in range(4))
    f(x, k1)
    f(x + 0.5 * dt * k1, k2)
    f(x + 0.5 * dt * k2, k3)
    f(x + dt * k3, k4)
    x += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    normalize_state(m.dynamics, x)


def separate_evaluations(m):
    """Each step: an RK4 step, the events on the accepted state (their own evaluation), the row
    on a fresh evaluation with the updated md. Returns (rows, the final Data)."""
    d = make_data(m)
    x = d.x
    rows = np.zeros((m.n_steps + 1, outputs.NCOL))
    dx = np.zeros(NX)

    def row(t, r):
        u = evaluate_kernel(m.dynamics, m.body, m.mech, x, d.md, dx, d.ws, d.wm, d.mws)
        outputs.record_row(m.dynamics, m.body, m.mech, x, d.md, t, u, d.ws, d.wm, d.mws, d.xi, d.out, r)

    row(0.0, rows[0])
    for k in range(1, m.n_steps + 1):
        rk4_step(m, d, x)
        t = k * m.dt
        evaluate_kernel(m.dynamics, m.body, m.mech, x, d.md, dx, d.ws, d.wm, d.mws)
        code = _update(m.mech, d.md, x[AUX : AUX + NAUX], d.mws, t)
        row(t, rows[k])
        if code != 0:
            return rows[: k + 1], d
    return rows, d


@pytest.fixture(scope="module")
def paper_to_alignment():
    """The paper case from the approach through first contact, capture, latch and retraction start,
    its events sampled on the grid (run.locate_events=false), as the plain loop below samples them
    (the located events: tests/test_event_location.py, against closed forms)."""
    m = build_model(load_scenario("paper", ["run.duration=3.0", "run.locate_events=false"]))
    return m, run_ideal(m), separate_evaluations(m)


REL = 1e-10  #: of a column's scale; the two computations differ in rounding only (about 3e-13 seen)


def column_scales(m, rows):
    """Each column's largest magnitude over the run; for the total momentum (zero up to rounding)
    the bodies' momentum magnitude, and that times 1 m for the angular momentum."""
    scale = np.abs(rows).max(axis=0)
    va, vb = rows[:, 1 + XA_V : 1 + XA_V + 3], rows[:, 1 + XB_V : 1 + XB_V + 3]
    p = float((m.body[M_A] * np.linalg.norm(va, axis=1) + m.body[M_B] * np.linalg.norm(vb, axis=1)).max())
    scale[outputs.C_PN : outputs.C_PN + 6] = np.maximum(scale[outputs.C_PN : outputs.C_PN + 6], p)
    return np.maximum(scale, 1e-300)


def test_compiled_loop_equals_separate_evaluations(paper_to_alignment):
    m, r, (rows, d) = paper_to_alignment
    assert r.extra["md"][PC.MD_LATCHED] == 1.0  # the run covers the contacts and the capture
    assert r.data.shape == (rows.shape[0], ideal.NCOL_IDEAL) and r.columns[outputs.NCOL :] == ideal.EVENT_COLUMNS
    # location off: no event located, the event columns at their "none" values
    assert (r.data[:, ideal.C_EVENTS] == 0.0).all() and (r.data[:, ideal.C_T_EVENT] == -1.0).all()
    data = r.data[:, : outputs.NCOL]  # the base row, as the plain loop writes it
    ph = r.columns.index("phase")
    assert np.array_equal(data[:, ph], rows[:, ph])  # the same phase at every step
    times = list(PC.MD_TIMES) + [PC.MD_PHASE, PC.MD_LATCHED, PC.MD_RETRACTING, PC.MD_RETDONE, PC.MD_END]
    assert np.array_equal(r.extra["md"][times], d.md[times])  # the events at the same steps
    scale = column_scales(m, rows)
    err = np.abs(data - rows) / scale
    worst = int(err.max(axis=0).argmax())
    assert err.max() <= REL, f"{r.columns[worst]}: {err.max():.2e} of its scale"
    assert np.allclose(r.extra["x"], d.x, rtol=REL, atol=REL * np.abs(d.x).max())
    assert np.allclose(r.extra["md"], d.md, rtol=REL, atol=0.0)
    # every body rate took part (the comparison is not trivially of zeros)
    assert np.all(np.abs(rows[:, 1 : 1 + AUX]).max(axis=0) > 0.0)


@pytest.mark.parametrize(
    "sets",
    [
        ["run.duration=2.5"],  # several chunks, the short last one
        ["run.duration=2.5", "run.record_every=3"],
        ["initial.relative.approach_velocity=[0.35,0,0]", "run.record_every=3"],  # ends at step 527 (out of stroke)
    ],
)
def test_rows_do_not_depend_on_the_chunking(monkeypatch, sets):
    """run_ideal steps in chunks of CHUNK_STEPS between progress calls; chunks of 7 steps give
    the same rows to the bit, also when the run ends between two recorded steps."""
    m = build_model(load_scenario("paper", sets))
    calls = []
    whole = run_ideal(m, lambda k, n: calls.append(k))
    assert calls[-1] == whole.steps and len(calls) == -(-whole.steps // ideal.CHUNK_STEPS)
    monkeypatch.setattr(ideal, "CHUNK_STEPS", 7)
    chunked = run_ideal(m)
    assert (chunked.steps, chunked.end_code) == (whole.steps, whole.end_code)
    assert np.array_equal(chunked.data, whole.data)
    re = m.record_every
    last = whole.steps if whole.end_code != 0 else whole.steps // re * re  # a run's end is recorded
    if whole.end_code != 0:  # a located event ended it inside its last step: the row is at the event
        t_end = whole.data[-1, 0]
        assert (last - 1) * m.dt < t_end < last * m.dt and t_end == whole.data[-1, ideal.C_T_EVENT]
    else:
        assert whole.data[-1, 0] == pytest.approx(last * m.dt)
    assert np.all(np.diff(whole.data[:, 0]) > 0)  # no row left empty


def test_a_model_runs_the_same_twice_and_is_not_changed():
    """The Model is constant (read-only arrays) and every run starts from a fresh Data."""
    m = build_model(load_scenario("paper", ["run.duration=0.8"]))
    x0 = m.x0.copy()
    a, b = run_ideal(m), run_ideal(m)
    assert np.array_equal(a.data, b.data)
    assert np.array_equal(m.x0, x0)
    with pytest.raises(ValueError):
        m.x0[0] = 1.0
