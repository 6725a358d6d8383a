"""The per-step platform kernels allocate nothing (numba runtime allocation counters)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from numba.core.runtime import _nrt_python, rtsys

from sdhs.platform import paper_platform
from sdhs.platform import kinematics
from sdhs.platform import leg_commands
from sdhs.platform import limits as LM
from sdhs.platform import servo

PLATFORM = paper_platform()


@njit(cache=True)
def _loop_ik(n, geo, p, R, L, u):
    for _ in range(n):
        kinematics.ik_legs(geo, p, R, L, u)
        kinematics.ik_lengths(geo, p, R, L)


@njit(cache=True)
def _loop_jacobian(n, geo, p, R, L, J, ws):
    s = 0.0
    for _ in range(n):
        kinematics.leg_jacobian(geo, p, R, L, J)
        s += kinematics.jacobian_inverse_condition(geo, J, ws)
    return s


@njit(cache=True)
def _loop_fk(n, geo, L, p, R, fko, ws, info):
    st = 0
    for k in range(n):
        p[0] += 1e-5 * (k % 3)  # a fresh warm guess each time
        st += kinematics.fk_solve(geo, L, p, R, fko, ws, info)
    return st


@njit(cache=True)
def _loop_pose_check(n, geo, lim, p, R, ws, vals):
    f = 0
    for _ in range(n):
        f |= LM.pose_check(geo, lim, p, R, ws, vals)
    return f


@njit(cache=True)
def _loop_commands(n, geo, lim, q, state, ws, legs, rep, servo_p, sstate, actual):
    f = 0
    for k in range(n):
        q[0] += 1e-5
        f |= leg_commands.location_to_leg_commands(geo, lim, q, state, ws, legs, rep)
        f |= servo.servo_step(servo_p, sstate, legs, actual)
    return f


def _allocs(fn, *args):
    before = rtsys.get_allocation_stats()
    fn(*args)
    after = rtsys.get_allocation_stats()
    return after.alloc - before.alloc, after.mi_alloc - before.mi_alloc


@pytest.fixture(scope="module")
def stats():
    _nrt_python.memsys_enable_stats()
    yield
    _nrt_python.memsys_disable_stats()


def _cases():
    P = PLATFORM
    p = P.home_p_GP_G.copy()
    R = np.eye(3)
    L = P.home_legs.copy()
    ws = np.zeros(kinematics.NWS)
    q = np.concatenate([p, np.zeros(3)])
    return {
        "ik": (_loop_ik, (P.geo, p, R, np.empty(6), np.empty((6, 3)))),
        "jacobian+condition": (_loop_jacobian, (P.geo, p, R, np.empty(6), np.empty((6, 6)), ws)),
        "fk": (_loop_fk, (P.geo, L, p.copy(), R.copy(), P.fko, ws, np.empty(kinematics.NFKI))),
        "pose_check": (_loop_pose_check, (P.geo, P.lim, p, R, ws, np.empty(LM.NPV))),
        "q->legs+limiter+servo": (
            _loop_commands,
            (P.geo, P.lim, q, P.new_limiter_state(), ws, np.empty(6), np.empty(LM.NREP), P.servo_p, P.new_servo_state(), np.empty(6)),
        ),
    }


@pytest.mark.parametrize("name", list(_cases()))
def test_kernels_allocate_nothing_per_call(stats, name):
    fn, args = _cases()[name]
    fn(1, *args)  # compile
    one = _allocs(fn, 1, *args)
    many = _allocs(fn, 200, *args)
    # argument passing from Python costs the same fixed amount either way; the loop adds nothing
    assert many == one, f"{name}: {many} vs {one}"
