"""Capture latch and phase logic of the probe/cone mechanism, one update at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from sdhs.config.mechanisms import ProbeConeMechanism
from sdhs.mechanism import dispatch
from sdhs.mechanism import probe_cone
from sdhs.mechanism import slots
from sdhs.mechanism import types as mech_types

TOL = 0.001  # radial tolerance, below the bore clearance of 3 mm


def model(**changes):
    spec = ProbeConeMechanism()
    spec.latch.radial_tolerance = TOL
    for path, value in changes.items():
        obj = spec
        *head, last = path.split("__")
        for h in head:
            obj = getattr(obj, h)
        setattr(obj, last, value)
    return mech_types.build(spec, np.zeros(3), np.eye(3))[1], spec


class State:
    """One mechanism with its md/aux, B placed so that the rest tip centre sits at (xi, rho) in the cone."""

    def __init__(self, m):
        self.m = m
        self.md = m.md0.copy()
        self.aux = m.aux0.copy()
        self.ws = np.zeros(slots.NWS)
        mp = m.params.p
        self.S = mp[probe_cone.P_SOCKET:probe_cone.P_SOCKET + 3]
        self.tip_B = mp[probe_cone.P_BASE:probe_cone.P_BASE + 3] + mp[probe_cone.P_L] * mp[probe_cone.P_U:probe_cone.P_U + 3]

    def pose(self, xi, rho, phi=0.0, speed=0.05):
        """B's pose (R = I) with the head centre, at the current buffer state, at (xi, rho, phi),
        as the mechanism kernels take it: (p_GB_G, R_GB row-major, v_GB_G, w_GB_G) tuples."""
        mp, a = self.m.params.p, self.aux
        head_B = (mp[probe_cone.P_BASE:probe_cone.P_BASE + 3] + (mp[probe_cone.P_L] - a[probe_cone.X_R] - a[probe_cone.X_S]) * mp[probe_cone.P_U:probe_cone.P_U + 3]
                  + a[probe_cone.X_D1] * mp[probe_cone.P_V1:probe_cone.P_V1 + 3] + a[probe_cone.X_D2] * mp[probe_cone.P_V2:probe_cone.P_V2 + 3])
        X = self.S + np.array([xi, rho * math.cos(phi), rho * math.sin(phi)])
        p = tuple(float(c) for c in X - head_B)
        return p, tuple(np.eye(3).ravel()), (float(speed), 0.0, 0.0), (0.0, 0.0, 0.0)

    def update(self, t, xi, rho, phi=0.0, speed=0.05):
        pose = self.pose(xi, rho, phi, speed)
        dispatch.wrench(self.m.params, self.md, self.aux, pose, self.ws, np.zeros(slots.NAUX), True)
        return dispatch.update(self.m.params, self.md, self.aux, self.ws, t)

    def eval(self, xi, rho, phi=0.0, speed=0.05):
        pose = self.pose(xi, rho, phi, speed)
        da = np.zeros(slots.NAUX)
        u, F, M = dispatch.wrench(self.m.params, self.md, self.aux, pose, self.ws, da, False)
        return u, np.array([*F, *M]), da

    @property
    def phase(self):
        return int(self.md[probe_cone.MD_PHASE])


@settings(max_examples=80, deadline=None)
@given(
    xi=st.floats(-0.02, 0.009).filter(lambda x: abs(x) > 1e-9),  # the pose round trip moves xi by ~1e-16
    rho=st.floats(0.0, 0.0029).filter(lambda r: abs(r - TOL) > 1e-9),
    phi=st.floats(-math.pi, math.pi),
    speed=st.floats(0.0, 1.0),
)
def test_latch_engages_only_inside_its_tolerances(xi, rho, phi, speed):
    m, spec = model()
    s = State(m)
    s.update(0.1, xi, rho, phi, speed)
    inside = xi >= 0.0 and rho <= TOL and speed <= spec.latch.max_speed
    assert (s.md[probe_cone.MD_LATCHED] == 1.0) == inside
    if inside:
        assert s.phase == probe_cone.PHASE_CAPTURED and s.md[probe_cone.MD_T_CAPTURE] == 0.1
        assert s.md[probe_cone.MD_HC:probe_cone.MD_HC + 3] == pytest.approx([xi, rho * math.cos(phi), rho * math.sin(phi)], abs=1e-12)
    else:
        assert s.phase in (probe_cone.PHASE_FREE, probe_cone.PHASE_CONTACT)


def test_latch_does_not_engage_against_a_wall():
    m, _ = model(latch__radial_tolerance=0.003)
    s = State(m)
    # pressed against the bottom face: inside the radial tolerance, but touching
    s.update(0.1, m.params.p[probe_cone.P_XIB] - m.params.p[probe_cone.P_RT] + 1e-4, 0.0)
    assert s.md[probe_cone.MD_LATCHED] == 0.0 and s.phase == probe_cone.PHASE_CONTACT
    s.update(0.2, 0.002, 0.0)
    assert s.md[probe_cone.MD_LATCHED] == 1.0


def test_engagement_is_continuous_in_energy_and_force():
    m, spec = model()
    s = State(m)
    u0, w0, _ = s.eval(0.0005, 0.0008, 0.3)
    assert u0 == 0.0 and np.abs(w0).max() == 0.0  # past the pawls, inside the clearance: nothing acts
    s.update(0.5, 0.0005, 0.0008, 0.3)
    assert s.md[probe_cone.MD_LATCHED] == 1.0
    u1, w1, da = s.eval(0.0005, 0.0008, 0.3)
    assert u1 == 0.0 and np.abs(w1).max() == 0.0  # the grip starts at zero
    assert da[probe_cone.X_LAM] == pytest.approx(1.0 / spec.latch.closing_time)
    assert da[probe_cone.X_S] == 0.0  # the buffer is at rest
    # half closed, the head 1 mm on: the joint pulls it back and the closing books its work in,
    # the rate at which closing the jaws raises the joint's stored energy: dU/dlam * lam_dot
    s.aux[probe_cone.X_LAM] = 0.5
    u2, w2, da = s.eval(0.0015, 0.0008, 0.3)
    assert w2[0] < 0.0 and u2 > 0.0
    h = 1e-6
    s.aux[probe_cone.X_LAM] = 0.5 + h
    u_hi = s.eval(0.0015, 0.0008, 0.3)[0]
    s.aux[probe_cone.X_LAM] = 0.5 - h
    u_lo = s.eval(0.0015, 0.0008, 0.3)[0]
    du_dt = (u_hi - u_lo) / (2.0 * h) * da[probe_cone.X_LAM]
    assert du_dt > 0.0 and da[slots.NXM + probe_cone.D_LATCH] == pytest.approx(du_dt, rel=1e-6)


def test_phases_capture_to_aligned_and_end_code():
    m, spec = model(end_on_aligned=True, alignment__hold_time=0.3)
    s = State(m)
    assert s.update(0.01, -0.5, 0.0) == 0 and s.phase == probe_cone.PHASE_FREE
    assert s.update(0.02, -0.005, 0.0) == 0 and s.phase == probe_cone.PHASE_CONTACT  # in the pawls' zone
    assert s.md[probe_cone.MD_T_CONTACT] == 0.02
    s.update(0.03, 0.0002, 0.0)
    assert s.phase == probe_cone.PHASE_CAPTURED
    s.aux[probe_cone.X_LAM] = 1.0
    s.update(0.05, 0.0002, 0.0, speed=0.0)
    assert s.phase == probe_cone.PHASE_CUSHIONING and s.md[probe_cone.MD_T_CUSHION] == 0.05
    delay = spec.retraction.delay
    s.update(0.05 + 0.5 * delay, 0.0002, 0.0, speed=0.0)
    assert s.md[probe_cone.MD_RETRACTING] == 0.0
    s.update(0.05 + delay, 0.0002, 0.0, speed=0.0)
    assert s.md[probe_cone.MD_RETRACTING] == 1.0 and s.md[probe_cone.MD_T_RET0] == 0.05 + delay
    _, _, da = s.eval(0.0002, 0.0, speed=0.0)
    assert da[probe_cone.X_R] == spec.retraction.speed
    s.aux[probe_cone.X_R] = spec.retraction.travel
    s.update(3.0, 0.0002, 0.0, speed=0.0)
    assert s.md[probe_cone.MD_RETRACTING] == 0.0 and s.md[probe_cone.MD_RETDONE] == 1.0 and s.md[probe_cone.MD_T_RET1] == 3.0
    _, _, da = s.eval(0.0002, 0.0, speed=0.0)
    assert da[probe_cone.X_R] == 0.0
    # aligned once the tolerances hold for hold_time; moving too fast resets the clock
    assert s.update(3.1, 0.0002, 0.0, speed=0.0) == 0
    assert s.update(3.3, 0.0002, 0.0, speed=0.1) == 0
    assert s.update(3.35, 0.0002, 0.0, speed=0.0) == 0
    assert s.update(3.6, 0.0002, 0.0, speed=0.0) == 0
    assert s.update(3.65, 0.0002, 0.0, speed=0.0) == slots.END_ALIGNED
    assert s.phase == probe_cone.PHASE_ALIGNED and s.md[probe_cone.MD_T_ALIGNED] == 3.65


@pytest.mark.parametrize("end_on_failure", [True, False])
def test_out_of_stroke_after_capture(end_on_failure):
    m, spec = model(end_on_failure=end_on_failure)
    s = State(m)
    s.update(0.1, 0.0002, 0.0)
    s.aux[probe_cone.X_S] = spec.buffer.stroke_max + 1e-4
    code = s.update(0.2, 0.0002, 0.0)
    assert code == (slots.END_OUT_OF_STROKE if end_on_failure else 0)
    assert s.phase == probe_cone.PHASE_OUT_OF_STROKE and s.md[probe_cone.MD_T_FAIL] == 0.2
    assert s.update(0.3, 0.0002, 0.0) == 0  # terminal: reported once


def test_bounce_escape_and_timeout():
    m, spec = model()
    xim, rt, esc = m.params.p[probe_cone.P_XIM], m.params.p[probe_cone.P_RT], spec.escape_margin
    out = xim - rt - esc - 0.01
    s = State(m)
    s.update(0.1, -0.3, 0.0)
    assert s.update(0.2, out, 0.1, speed=-0.05) == 0  # never touched: not a failure
    s.update(0.3, -0.005, 0.0)  # touched (pawls)
    assert s.update(0.4, out, 0.1, speed=+0.05) == 0  # out in front, but coming in
    assert s.update(0.5, out, 0.1, speed=-0.05) == slots.END_BOUNCED_OFF
    s = State(m)
    s.update(0.3, -0.005, 0.0)
    assert s.update(0.5, out, m.params.p[probe_cone.P_RM] + 0.05, speed=-0.05) == slots.END_ESCAPED
    s = State(m)
    s.update(1.0, -0.005, 0.0)
    assert s.update(1.0 + spec.capture_timeout - 0.01, -0.02, 0.0) == 0
    assert s.update(1.0 + spec.capture_timeout + 0.01, -0.02, 0.0) == slots.END_NO_CAPTURE
    assert s.phase == probe_cone.PHASE_STALLED


def test_hunt_crossley_onset_speed_is_recorded_per_contact():
    m, _ = model()
    s = State(m)
    xb = m.params.p[probe_cone.P_XIB] - m.params.p[probe_cone.P_RT]
    s.update(0.1, xb + 1e-4, 0.0, speed=0.07)  # bottom contact, approaching at 0.07
    assert s.md[probe_cone.MD_V0 + 3] == pytest.approx(0.07)
    s.update(0.2, xb + 2e-4, 0.0, speed=0.01)  # still in contact: keeps the onset speed
    assert s.md[probe_cone.MD_V0 + 3] == pytest.approx(0.07)
    s.update(0.3, xb - 1e-3, 0.0, speed=-0.01)  # left: forgotten
    assert s.md[probe_cone.MD_V0 + 3] == 0.0


def test_validation_messages_name_the_field():
    with pytest.raises(ValidationError, match=r"mechanism\.latch\.radial_tolerance"):
        s = ProbeConeMechanism().model_dump()
        s["latch"]["radial_tolerance"] = 0.01
        ProbeConeMechanism(**s)
    with pytest.raises(ValidationError, match=r"mechanism\.probe\.tip_radius"):
        s = ProbeConeMechanism().model_dump()
        s["probe"]["tip_radius"] = 0.04
        ProbeConeMechanism(**s)
    with pytest.raises(ValidationError, match="extra"):
        ProbeConeMechanism(cone={"socket": [0, 0, 0], "colour": "red"})
