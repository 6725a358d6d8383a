"""Stewart platform kinematics: inverse kinematics, Jacobian, conditioning, forward kinematics.

Pose of the plate: ``p_GP_G`` (3,) position of P's origin relative to G's origin, in G (m);
``R_GP`` (3, 3) rotation from P components to G components. Leg i (base joint ``a_i`` in G,
plate joint ``b_i`` in P, see :mod:`sdhs.platform.geometry`):

    r_i = R_GP b_i                 plate joint relative to P's origin, in G
    d_i = p_GP_G + r_i - a_i       leg vector, base joint to plate joint, in G
    L_i = |d_i|,  u_i = d_i / L_i  leg length (m) and unit direction

Jacobian. With the plate twist ``(v_P_G, w_GP_G)`` (velocity of P's origin, d/dt p_GP_G, and
the plate's angular velocity relative to G, both in G), the leg rates are

    dL_i/dt = u_i . v_P_G + (r_i x u_i) . w_GP_G,   i.e.  dL/dt = J (v_P_G, w_GP_G)

so row i of the (6, 6) Jacobian ``J`` is ``(u_i, r_i x u_i)``. The same matrix maps a small
pose change ``(dp, dtheta)`` with ``R <- expm(skew(dtheta)) R`` (dtheta in G) to the leg length
change, which is what forward kinematics uses.

Conditioning: the inverse condition number ``sigma_min / sigma_max`` of
``J diag(1, 1, 1, 1/l, 1/l, 1/l)``, l = the geometry's characteristic length, in [0, 1]; 0 at a
singularity.

Forward kinematics: damped Newton iteration on the rotation manifold, see :func:`fk_solve`.

All kernels are numba-compiled and allocate nothing; ``ws`` is scratch space of length
:data:`NWS` (no meaning between calls; the regions a kernel uses are the layouts
:data:`FK_WS` and :data:`INVERSE_CONDITION_WS`). The options and results of forward
kinematics are the layouts :data:`FKO` and :data:`FKI`. The Python functions at the end
validate input and allocate their results, for set-up code, tests and scripts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sdhs.layout import Block, Layout, mat3, scalar, vec3
from sdhs.math.rotations import mat_mat
from sdhs.platform.geometry import GEO_BASE, GEO_CHAR_LENGTH, GEO_PLATE, StewartGeometry

#: Scratch length the kinematics kernels need: every scratch layout of the platform fits in it
#: (one ``ws`` serves kernels that run one after the other).
NWS = 160

# ---- scratch regions (flat array ``ws``) ---------------------------------------------------
FK_WS = Layout(
    "platform.fk_ws",
    [
        Block("jacobian", 36, "-", "G", "leg Jacobian J at the iterate (6x6, row-major)"),
        Block("elimination", 42, "-", "", "augmented matrix [J | rhs] of solve6 (6x7, row-major)"),
        Block("residual", 6, "m", "", "leg length residual f at the iterate"),
        Block("step", 6, "m, rad", "G", "Newton step (dp, dtheta)"),
        Block("lengths", 6, "m", "", "leg lengths at the iterate or the trial pose"),
        vec3("trial_position", "m", "G", "p_GP_G of the trial pose"),
        mat3("trial_rotation", "", "R_GP of the trial pose"),
        mat3("step_rotation", "G", "expm(skew(lambda dtheta))"),
        Block("trial_residual", 6, "m", "", "-f for the solve, then the residual at the trial pose"),
    ],
    size=NWS,
    doc="scratch of fk_solve",
)
FKW_JACOBIAN = FK_WS.at("jacobian")
FKW_ELIMINATION = FK_WS.at("elimination")
FKW_RESIDUAL = FK_WS.at("residual")
FKW_STEP = FK_WS.at("step")
FKW_LENGTHS = FK_WS.at("lengths")
FKW_TRIAL_POSITION = FK_WS.at("trial_position")
FKW_TRIAL_ROTATION = FK_WS.at("trial_rotation")
FKW_STEP_ROTATION = FK_WS.at("step_rotation")
FKW_TRIAL_RESIDUAL = FK_WS.at("trial_residual")

INVERSE_CONDITION_WS = Layout(
    "platform.inverse_condition_ws",
    [Block("gram", 36, "-", "", "length-scaled J^T J (6x6, row-major), diagonalised in place")],
    size=NWS,
    doc="scratch of jacobian_inverse_condition",
)
ICW_GRAM = INVERSE_CONDITION_WS.at("gram")

# ---- forward kinematics options (flat array ``fko``), info (``fki``) and result codes ------
FKO = Layout(
    "platform.fko",
    [
        scalar("max_iterations", "-", "Newton iterations allowed"),
        scalar("tol_length", "m", "converged when max |leg length residual| <= this ..."),
        scalar("tol_step", "m, rad", "... and the Newton step is <= this in position (m) and rotation (rad)"),
        scalar("max_step_position", "m", "a step moves P's origin by at most this"),
        scalar("max_step_rotation", "rad", "a step turns the plate by at most this"),
    ],
    doc="forward kinematics options, built by FKOptions.as_array",
)
FKO_MAX_ITERATIONS = FKO.at("max_iterations")
FKO_TOL_LENGTH = FKO.at("tol_length")
FKO_TOL_STEP = FKO.at("tol_step")
FKO_MAX_STEP_POSITION = FKO.at("max_step_position")
FKO_MAX_STEP_ROTATION = FKO.at("max_step_rotation")
NFKO = FKO.size

FKI = Layout(
    "platform.fki",
    [
        scalar("iterations", "-", "steps taken"),
        scalar("residual", "m", "max |leg length residual| at the returned pose"),
        scalar("step", "m, rad", "size of the last step taken: max(|dp| m, |dtheta| rad)"),
    ],
    doc="forward kinematics info, written by fk_solve",
)
FKI_ITERATIONS = FKI.at("iterations")
FKI_RESIDUAL = FKI.at("residual")
FKI_STEP = FKI.at("step")
NFKI = FKI.size

FK_CONVERGED = 0
FK_MAX_ITERATIONS = 1
FK_SINGULAR = 2
FK_NO_DESCENT = 3
FK_BAD_INPUT = 4

FK_STATUS_TEXT = {
    FK_CONVERGED: "converged",
    FK_MAX_ITERATIONS: "not converged within the iteration limit",
    FK_SINGULAR: "the Jacobian is singular at an iterate (the platform is at or near a singularity)",
    FK_NO_DESCENT: "the line search found no step that lowers the residual (no pose fits these lengths nearby, or ill-conditioned)",
    FK_BAD_INPUT: "non-finite input or a leg length <= 0",
}

#: Armijo constant of the line search: accept lambda when |f(x + lambda d)|^2 <= (1 - 2 c lambda) |f(x)|^2.
_ARMIJO_C = 1e-4
_MAX_HALVINGS = 40
#: A pivot below this fraction of the largest Jacobian entry counts as singular.
_PIVOT_REL_TOL = 1e-14


# ---- inverse kinematics and Jacobian -------------------------------------------------------


@njit(cache=True, fastmath=False)
def ik_lengths(geo, p_GP_G, R_GP, out_lengths):
    """Leg lengths ``out_lengths`` (6,) in m of the pose (p_GP_G (3,) m in G, R_GP (3, 3))."""
    for i in range(6):
        b0 = geo[GEO_PLATE + 3 * i]
        b1 = geo[GEO_PLATE + 3 * i + 1]
        b2 = geo[GEO_PLATE + 3 * i + 2]
        d0 = p_GP_G[0] + R_GP[0, 0] * b0 + R_GP[0, 1] * b1 + R_GP[0, 2] * b2 - geo[GEO_BASE + 3 * i]
        d1 = p_GP_G[1] + R_GP[1, 0] * b0 + R_GP[1, 1] * b1 + R_GP[1, 2] * b2 - geo[GEO_BASE + 3 * i + 1]
        d2 = p_GP_G[2] + R_GP[2, 0] * b0 + R_GP[2, 1] * b1 + R_GP[2, 2] * b2 - geo[GEO_BASE + 3 * i + 2]
        out_lengths[i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True, fastmath=False)
def ik_legs(geo, p_GP_G, R_GP, out_lengths, out_u_G):
    """Leg lengths ``out_lengths`` (6,) m and unit leg directions ``out_u_G`` (6, 3), base to plate, in G."""
    for i in range(6):
        b0 = geo[GEO_PLATE + 3 * i]
        b1 = geo[GEO_PLATE + 3 * i + 1]
        b2 = geo[GEO_PLATE + 3 * i + 2]
        d0 = p_GP_G[0] + R_GP[0, 0] * b0 + R_GP[0, 1] * b1 + R_GP[0, 2] * b2 - geo[GEO_BASE + 3 * i]
        d1 = p_GP_G[1] + R_GP[1, 0] * b0 + R_GP[1, 1] * b1 + R_GP[1, 2] * b2 - geo[GEO_BASE + 3 * i + 1]
        d2 = p_GP_G[2] + R_GP[2, 0] * b0 + R_GP[2, 1] * b1 + R_GP[2, 2] * b2 - geo[GEO_BASE + 3 * i + 2]
        L = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        out_lengths[i] = L
        out_u_G[i, 0] = d0 / L
        out_u_G[i, 1] = d1 / L
        out_u_G[i, 2] = d2 / L


@njit(cache=True, fastmath=False)
def leg_jacobian(geo, p_GP_G, R_GP, out_lengths, out_J):
    """Leg lengths ``out_lengths`` (6,) m and the Jacobian ``out_J`` (6, 6) at a pose.

    Row i = (u_i, r_i x u_i): dL/dt (m/s) = J @ (v_P_G (m/s), w_GP_G (rad/s)), both in G.
    """
    for i in range(6):
        b0 = geo[GEO_PLATE + 3 * i]
        b1 = geo[GEO_PLATE + 3 * i + 1]
        b2 = geo[GEO_PLATE + 3 * i + 2]
        r0 = R_GP[0, 0] * b0 + R_GP[0, 1] * b1 + R_GP[0, 2] * b2
        r1 = R_GP[1, 0] * b0 + R_GP[1, 1] * b1 + R_GP[1, 2] * b2
        r2 = R_GP[2, 0] * b0 + R_GP[2, 1] * b1 + R_GP[2, 2] * b2
        d0 = p_GP_G[0] + r0 - geo[GEO_BASE + 3 * i]
        d1 = p_GP_G[1] + r1 - geo[GEO_BASE + 3 * i + 1]
        d2 = p_GP_G[2] + r2 - geo[GEO_BASE + 3 * i + 2]
        L = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u0 = d0 / L
        u1 = d1 / L
        u2 = d2 / L
        out_lengths[i] = L
        out_J[i, 0] = u0
        out_J[i, 1] = u1
        out_J[i, 2] = u2
        out_J[i, 3] = r1 * u2 - r2 * u1
        out_J[i, 4] = r2 * u0 - r0 * u2
        out_J[i, 5] = r0 * u1 - r1 * u0


@njit(cache=True, fastmath=False)
def symmetric_eigen_extremes(A, n):
    """(lambda_min, lambda_max) of the symmetric (n, n) matrix A by cyclic Jacobi rotations.

    A is overwritten (it ends nearly diagonal). Allocation-free; for small n (here 6).
    """
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale += A[i, j] * A[i, j]
    for _sweep in range(50):
        off = 0.0
        for p in range(n - 1):
            for q in range(p + 1, n):
                off += A[p, q] * A[p, q]
        if off <= 1e-32 * scale:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                if theta >= 0.0:
                    t = 1.0 / (theta + math.sqrt(theta * theta + 1.0))
                else:
                    t = -1.0 / (-theta + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):
                    apk = A[p, k]
                    aqk = A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
    lmin = A[0, 0]
    lmax = A[0, 0]
    for i in range(1, n):
        if A[i, i] < lmin:
            lmin = A[i, i]
        if A[i, i] > lmax:
            lmax = A[i, i]
    return lmin, lmax


@njit(cache=True, fastmath=False)
def jacobian_inverse_condition(geo, J, ws):
    """Inverse condition number sigma_min / sigma_max (in [0, 1]) of J diag(1,1,1,1/l,1/l,1/l).

    J (6, 6) from :func:`leg_jacobian`; l = ``geo[GEO_CHAR_LENGTH]`` (m) makes the rotation
    columns dimensionless like the translation columns. 0 at a singularity. Scratch: ``ws``
    as :data:`INVERSE_CONDITION_WS`.
    """
    A = ws[ICW_GRAM : ICW_GRAM + 36].reshape((6, 6))
    inv_l = 1.0 / geo[GEO_CHAR_LENGTH]
    for a in range(6):
        sa = 1.0 if a < 3 else inv_l
        for b in range(a, 6):
            sb = 1.0 if b < 3 else inv_l
            s = 0.0
            for i in range(6):
                s += J[i, a] * J[i, b]
            A[a, b] = s * sa * sb
            A[b, a] = A[a, b]
    lmin, lmax = symmetric_eigen_extremes(A, 6)
    if lmax <= 0.0 or lmin <= 0.0:
        return 0.0
    return math.sqrt(lmin / lmax)


# ---- forward kinematics --------------------------------------------------------------------


@njit(cache=True, fastmath=False)
def rotation_exp(w0, w1, w2, out):
    """out (3, 3) = expm(skew(w)), the rotation by |w| rad about w (Rodrigues)."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-16:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    # R = I + a [w]x + b [w]x^2,  [w]x^2 = w w^T - |w|^2 I
    out[0, 0] = 1.0 + b * (w0 * w0 - th2)
    out[1, 1] = 1.0 + b * (w1 * w1 - th2)
    out[2, 2] = 1.0 + b * (w2 * w2 - th2)
    out[0, 1] = -a * w2 + b * w0 * w1
    out[1, 0] = a * w2 + b * w0 * w1
    out[0, 2] = a * w1 + b * w0 * w2
    out[2, 0] = -a * w1 + b * w0 * w2
    out[1, 2] = -a * w0 + b * w1 * w2
    out[2, 1] = a * w0 + b * w1 * w2


@njit(cache=True, fastmath=False)
def orthonormalize(R):
    """Gram-Schmidt on the columns of R (3, 3) in place; removes round-off drift."""
    n = math.sqrt(R[0, 0] * R[0, 0] + R[1, 0] * R[1, 0] + R[2, 0] * R[2, 0])
    for i in range(3):
        R[i, 0] /= n
    d = R[0, 0] * R[0, 1] + R[1, 0] * R[1, 1] + R[2, 0] * R[2, 1]
    for i in range(3):
        R[i, 1] -= d * R[i, 0]
    n = math.sqrt(R[0, 1] * R[0, 1] + R[1, 1] * R[1, 1] + R[2, 1] * R[2, 1])
    for i in range(3):
        R[i, 1] /= n
    R[0, 2] = R[1, 0] * R[2, 1] - R[2, 0] * R[1, 1]
    R[1, 2] = R[2, 0] * R[0, 1] - R[0, 0] * R[2, 1]
    R[2, 2] = R[0, 0] * R[1, 1] - R[1, 0] * R[0, 1]


@njit(cache=True, fastmath=False)
def solve6(J, rhs, M, out_x):
    """Solve J x = rhs (6 x 6) by Gaussian elimination with partial pivoting, M (6, 7) scratch.

    Returns False (and leaves out_x undefined) if a pivot is below _PIVOT_REL_TOL times the
    largest |J| entry.
    """
    scale = 0.0
    for i in range(6):
        for j in range(6):
            M[i, j] = J[i, j]
            if abs(J[i, j]) > scale:
                scale = abs(J[i, j])
        M[i, 6] = rhs[i]
    if not scale > 0.0:
        return False
    tol = _PIVOT_REL_TOL * scale
    for col in range(6):
        piv = col
        best = abs(M[col, col])
        for r in range(col + 1, 6):
            if abs(M[r, col]) > best:
                best = abs(M[r, col])
                piv = r
        if not best > tol:
            return False
        if piv != col:
            for c in range(col, 7):
                tmp = M[col, c]
                M[col, c] = M[piv, c]
                M[piv, c] = tmp
        inv = 1.0 / M[col, col]
        for r in range(col + 1, 6):
            fac = M[r, col] * inv
            if fac != 0.0:
                for c in range(col, 7):
                    M[r, c] -= fac * M[col, c]
    for r in range(5, -1, -1):
        s = M[r, 6]
        for c in range(r + 1, 6):
            s -= M[r, c] * out_x[c]
        out_x[r] = s / M[r, r]
    return True


@njit(cache=True, fastmath=False)
def _residual(L, lengths, f):
    fmax = 0.0
    fsq = 0.0
    for i in range(6):
        f[i] = L[i] - lengths[i]
        fsq += f[i] * f[i]
        if abs(f[i]) > fmax:
            fmax = abs(f[i])
    return fmax, fsq


@njit(cache=True, fastmath=False)
def fk_solve(geo, lengths, p_GP_G, R_GP, fko, ws, out_info):
    """Forward kinematics: the pose whose leg lengths are ``lengths`` (6,) m, nearest the guess.

    ``p_GP_G`` (3,) and ``R_GP`` (3, 3) hold the guess on entry (in realtime: the last pose)
    and the solution on return. Options ``fko`` (layout :data:`FKO`), scratch ``ws``
    (:data:`NWS`, regions :data:`FK_WS`), ``out_info`` (layout :data:`FKI`): iterations, final
    max residual (m), last step.
    Returns a status FK_* (0 = converged); on failure the pose is the last iterate.

    Method: Newton on the residual f_i = L_i(p, R) - lengths_i with the update
    p <- p + dp, R <- expm(skew(dtheta)) R, where J (dp, dtheta) = -f and J is the leg
    Jacobian. Damped so that it stays in the assembly mode of the guess: each step is scaled
    down to at most FKO_MAX_STEP_POSITION / FKO_MAX_STEP_ROTATION, then halved until the
    squared residual drops (Armijo). Converged when max |f| <= FKO_TOL_LENGTH and the Newton
    step from the current iterate (the estimate of the remaining error) is <= FKO_TOL_STEP in
    both position (m) and rotation (rad); that last step is applied.
    """
    J = ws[FKW_JACOBIAN : FKW_JACOBIAN + 36].reshape((6, 6))
    M = ws[FKW_ELIMINATION : FKW_ELIMINATION + 42].reshape((6, 7))
    f = ws[FKW_RESIDUAL : FKW_RESIDUAL + 6]
    delta = ws[FKW_STEP : FKW_STEP + 6]
    L = ws[FKW_LENGTHS : FKW_LENGTHS + 6]
    pt = ws[FKW_TRIAL_POSITION : FKW_TRIAL_POSITION + 3]
    Rt = ws[FKW_TRIAL_ROTATION : FKW_TRIAL_ROTATION + 9].reshape((3, 3))
    E = ws[FKW_STEP_ROTATION : FKW_STEP_ROTATION + 9].reshape((3, 3))
    ft = ws[FKW_TRIAL_RESIDUAL : FKW_TRIAL_RESIDUAL + 6]
    out_info[FKI_ITERATIONS] = 0.0
    out_info[FKI_RESIDUAL] = math.inf
    out_info[FKI_STEP] = 0.0
    for i in range(6):
        if not (math.isfinite(lengths[i]) and lengths[i] > 0.0):
            return FK_BAD_INPUT
    for i in range(3):
        if not math.isfinite(p_GP_G[i]):
            return FK_BAD_INPUT
        for j in range(3):
            if not math.isfinite(R_GP[i, j]):
                return FK_BAD_INPUT
    max_iter = int(fko[FKO_MAX_ITERATIONS])
    tol_len = fko[FKO_TOL_LENGTH]
    tol_step = fko[FKO_TOL_STEP]
    max_dp = fko[FKO_MAX_STEP_POSITION]
    max_dth = fko[FKO_MAX_STEP_ROTATION]

    leg_jacobian(geo, p_GP_G, R_GP, L, J)
    fmax, fsq = _residual(L, lengths, f)
    it = 0
    status = FK_MAX_ITERATIONS
    last_step = 0.0
    while True:
        for i in range(6):
            ft[i] = -f[i]
        if not solve6(J, ft, M, delta):
            status = FK_SINGULAR
            break
        dp = math.sqrt(delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2])
        dth = math.sqrt(delta[3] * delta[3] + delta[4] * delta[4] + delta[5] * delta[5])
        if fmax <= tol_len and dp <= tol_step and dth <= tol_step:
            rotation_exp(delta[3], delta[4], delta[5], E)
            mat_mat(E, R_GP, Rt)
            orthonormalize(Rt)
            for i in range(3):
                p_GP_G[i] += delta[i]
                for j in range(3):
                    R_GP[i, j] = Rt[i, j]
            it += 1
            last_step = max(dp, dth)
            status = FK_CONVERGED
            break
        if it >= max_iter:
            break
        lam = 1.0
        if dp * lam > max_dp:
            lam = max_dp / dp
        if dth * lam > max_dth:
            lam = max_dth / dth
        accepted = False
        for _h in range(_MAX_HALVINGS):
            for i in range(3):
                pt[i] = p_GP_G[i] + lam * delta[i]
            rotation_exp(lam * delta[3], lam * delta[4], lam * delta[5], E)
            mat_mat(E, R_GP, Rt)
            orthonormalize(Rt)
            ik_lengths(geo, pt, Rt, L)
            _fm, ftsq = _residual(L, lengths, ft)
            if ftsq <= (1.0 - 2.0 * _ARMIJO_C * lam) * fsq:
                accepted = True
                break
            lam *= 0.5
        if not accepted:
            status = FK_NO_DESCENT
            break
        for i in range(3):
            p_GP_G[i] = pt[i]
            for j in range(3):
                R_GP[i, j] = Rt[i, j]
        it += 1
        last_step = lam * max(dp, dth)
        leg_jacobian(geo, p_GP_G, R_GP, L, J)
        fmax, fsq = _residual(L, lengths, f)
    ik_lengths(geo, p_GP_G, R_GP, L)
    fmax, fsq = _residual(L, lengths, f)
    out_info[FKI_ITERATIONS] = it
    out_info[FKI_RESIDUAL] = fmax
    out_info[FKI_STEP] = last_step
    return status


# ---- batch kernels (set-up code: planners, checks) -----------------------------------------


@njit(cache=True, fastmath=False)
def ik_batch(geo, p_GP_G, R_GP, out_lengths, out_u_G):
    """IK over n poses: p_GP_G (n, 3), R_GP (n, 3, 3) -> out_lengths (n, 6) m, out_u_G (n, 6, 3)."""
    for k in range(p_GP_G.shape[0]):
        ik_legs(geo, p_GP_G[k], R_GP[k], out_lengths[k], out_u_G[k])


# ---- Python API ----------------------------------------------------------------------------


@dataclass(frozen=True)
class FKOptions:
    """Forward kinematics options (see :func:`fk_solve`); ``as_array()`` gives the kernel's ``fko``."""

    max_iterations: int = 50
    tol_length: float = 1e-12
    tol_step: float = 1e-10
    max_step_position: float = 0.05
    max_step_rotation: float = 0.05

    def __post_init__(self):
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError(f"fk.max_iterations: must be an integer >= 1 (got {self.max_iterations})")
        for name in ("tol_length", "tol_step", "max_step_position", "max_step_rotation"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"fk.{name}: must be > 0 (got {value})")

    def as_array(self) -> np.ndarray:
        """The options as the kernel's ``fko`` array (NFKO,) float64, layout :data:`FKO`."""
        fko = np.empty(NFKO)
        fko[FKO_MAX_ITERATIONS] = self.max_iterations
        fko[FKO_TOL_LENGTH] = self.tol_length
        fko[FKO_TOL_STEP] = self.tol_step
        fko[FKO_MAX_STEP_POSITION] = self.max_step_position
        fko[FKO_MAX_STEP_ROTATION] = self.max_step_rotation
        return fko


@dataclass(frozen=True, eq=False)
class FKResult:
    """Result of :func:`forward_kinematics`.

    ``p_GP_G`` (3,) m and ``R_GP`` (3, 3): the pose (the last iterate if not converged);
    ``iterations``: Newton steps taken; ``converged``; ``status``: an FK_* code; ``residual``:
    max |leg length error| at the returned pose (m); ``message``: the status in words.
    """

    p_GP_G: np.ndarray
    R_GP: np.ndarray
    iterations: int
    converged: bool
    status: int
    residual: float

    @property
    def message(self) -> str:
        return FK_STATUS_TEXT.get(self.status, f"unknown status {self.status}")


def as_vector3(name: str, value) -> np.ndarray:
    """``value`` as a new float64 array (3,); ValueError naming ``name`` unless it is a finite
    3-vector."""
    arr = np.array(value, dtype=np.float64).reshape(-1) if np.ndim(value) else None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be a finite 3-vector (got {value!r})")
    return arr


def as_rotation(name: str, value, tol: float = 1e-8) -> np.ndarray:
    """``value`` as a C-contiguous float64 (3, 3) rotation matrix; ValueError naming ``name``
    unless it is finite with max |R^T R - I| <= ``tol`` and det(R) >= 0."""
    arr = np.array(value, dtype=np.float64)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be a finite (3, 3) rotation matrix (got shape {arr.shape})")
    err = float(np.max(np.abs(arr.T @ arr - np.eye(3))))
    if err > tol or np.linalg.det(arr) < 0.0:
        raise ValueError(f"{name}: must be a proper rotation (|R^T R - I| = {err:.3g}, det = {np.linalg.det(arr):.6g})")
    return np.ascontiguousarray(arr)


def inverse_kinematics(geometry: StewartGeometry, p_GP_G, R_GP) -> np.ndarray:
    """Leg lengths (6,) m of the plate pose (p_GP_G (3,) m in G, R_GP (3, 3))."""
    out = np.empty(6)
    ik_lengths(geometry.geo, as_vector3("p_GP_G", p_GP_G), as_rotation("R_GP", R_GP), out)
    return out


def leg_unit_vectors(geometry: StewartGeometry, p_GP_G, R_GP) -> np.ndarray:
    """Unit leg directions (6, 3), base joint to plate joint, in G."""
    lengths = np.empty(6)
    u = np.empty((6, 3))
    ik_legs(geometry.geo, as_vector3("p_GP_G", p_GP_G), as_rotation("R_GP", R_GP), lengths, u)
    return u


def jacobian(geometry: StewartGeometry, p_GP_G, R_GP) -> np.ndarray:
    """The (6, 6) leg Jacobian: dL/dt = J @ (v_P_G, w_GP_G); row i = (u_i, r_i x u_i)."""
    lengths = np.empty(6)
    J = np.empty((6, 6))
    leg_jacobian(geometry.geo, as_vector3("p_GP_G", p_GP_G), as_rotation("R_GP", R_GP), lengths, J)
    return J


def inverse_condition(geometry: StewartGeometry, p_GP_G, R_GP) -> float:
    """sigma_min / sigma_max of the length-scaled Jacobian at the pose (0 = singular, 1 = isotropic)."""
    J = jacobian(geometry, p_GP_G, R_GP)
    return float(jacobian_inverse_condition(geometry.geo, J, np.empty(NWS)))


def forward_kinematics(geometry: StewartGeometry, lengths, p_guess, R_guess, options: FKOptions | None = None) -> FKResult:
    """The pose with leg lengths ``lengths`` (6,) m nearest the guess (p_guess (3,) m, R_guess (3, 3)).

    Never fails silently: check ``result.converged`` (``result.message`` says why not).
    """
    L = np.array(lengths, dtype=np.float64).reshape(-1)
    if L.shape != (6,):
        raise ValueError(f"lengths: must have shape (6,) (got {np.shape(lengths)})")
    p = as_vector3("p_guess", p_guess).copy()
    R = as_rotation("R_guess", R_guess, tol=1e-6).copy()
    fko = (options or FKOptions()).as_array()
    info = np.empty(NFKI)
    status = int(fk_solve(geometry.geo, L, p, R, fko, np.empty(NWS), info))
    return FKResult(p, R, int(info[FKI_ITERATIONS]), status == FK_CONVERGED, status, float(info[FKI_RESIDUAL]))
