"""Wrench and twist transfer between points and frames.

A wrench is (F, M_a): a force F and the moment M_a about a point a, both in one frame.
A twist is (v_a, w): the velocity of the (body-fixed) point a and the angular velocity.
Moving the reference point from a to b, with ``p_ba = p_a - p_b`` (from b to a):

    wrench:  M_b = M_a + p_ba x F            F unchanged
    twist:   v_b = v_a + w x (p_b - p_a) = v_a - w x p_ba

so that the power F.v + M.w is the same at every point. Changing the frame of expression
multiplies both 3-vectors by the rotation matrix. Numba-compiled, allocation-free, with
allocating wrappers (:func:`moment_transferred`, :func:`velocity_transferred`) for set-up
code and tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def transfer_wrench(F, M_a, p_ba, out_M_b):
    """out_M_b = M_a + p_ba x F (moment about b of the wrench given about a; same frame)."""
    out_M_b[0] = M_a[0] + p_ba[1] * F[2] - p_ba[2] * F[1]
    out_M_b[1] = M_a[1] + p_ba[2] * F[0] - p_ba[0] * F[2]
    out_M_b[2] = M_a[2] + p_ba[0] * F[1] - p_ba[1] * F[0]


@njit(cache=True, fastmath=False)
def transfer_twist(v_a, w, p_ba, out_v_b):
    """out_v_b = v_a - w x p_ba (velocity of body point b from that of body point a)."""
    out_v_b[0] = v_a[0] - (w[1] * p_ba[2] - w[2] * p_ba[1])
    out_v_b[1] = v_a[1] - (w[2] * p_ba[0] - w[0] * p_ba[2])
    out_v_b[2] = v_a[2] - (w[0] * p_ba[1] - w[1] * p_ba[0])


@njit(cache=True, fastmath=False)
def rotate_wrench(R_YX, F_X, M_X, out_F_Y, out_M_Y):
    """Express a wrench given in X in frame Y: F_Y = R_YX F_X, M_Y = R_YX M_X."""
    for i in range(3):
        out_F_Y[i] = R_YX[i, 0] * F_X[0] + R_YX[i, 1] * F_X[1] + R_YX[i, 2] * F_X[2]
        out_M_Y[i] = R_YX[i, 0] * M_X[0] + R_YX[i, 1] * M_X[1] + R_YX[i, 2] * M_X[2]


def moment_transferred(F, M_a, p_ba) -> np.ndarray:
    """M_b (3,) = M_a + p_ba x F: the moment about b of the wrench (F, M_a) given about a; F, M_a,
    p_ba = p_a - p_b (3,) in one frame (N, N m, m)."""
    out = np.empty(3)
    transfer_wrench(np.asarray(F, float), np.asarray(M_a, float), np.asarray(p_ba, float), out)
    return out


def velocity_transferred(v_a, w, p_ba) -> np.ndarray:
    """v_b (3,) = v_a - w x p_ba: the velocity of body point b from that of body point a, with w the
    body's angular velocity and p_ba = p_a - p_b (3,) in one frame (m/s, rad/s, m)."""
    out = np.empty(3)
    transfer_twist(np.asarray(v_a, float), np.asarray(w, float), np.asarray(p_ba, float), out)
    return out
