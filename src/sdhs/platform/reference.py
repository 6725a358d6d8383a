"""Plain NumPy/SciPy reference implementations of the platform kernels.

Short and obviously correct, vectorised where NumPy makes that natural, sharing no code
with the compiled kernels: the tests compare every kernel with them and the benchmark
(bench/bench_platform.py) times them against the kernels. Not for the realtime loop.
"""

from __future__ import annotations

import math

import numpy as np


def skew(v) -> np.ndarray:
    """The (3, 3) cross-product matrix of v (3,): skew(v) @ x = v x x."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotvec_to_R(w) -> np.ndarray:
    """expm(skew(w)) by Rodrigues' formula with NumPy (tests check it against scipy's expm)."""
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / th**2) * (K @ K)


def ik(base_G, plate_P, p_GP_G, R_GP):
    """Leg lengths (6,) and unit vectors (6, 3): d_i = p + R b_i - a_i."""
    d = p_GP_G + plate_P @ R_GP.T - base_G
    L = np.linalg.norm(d, axis=1)
    return L, d / L[:, None]


def jacobian(base_G, plate_P, p_GP_G, R_GP):
    """(6, 6): rows (u_i, (R b_i) x u_i)."""
    _L, u = ik(base_G, plate_P, p_GP_G, R_GP)
    r = plate_P @ R_GP.T
    return np.hstack([u, np.cross(r, u)])


def inverse_condition(J, char_length):
    """sigma_min / sigma_max of J (6, 6) diag(1, 1, 1, 1/l, 1/l, 1/l), l = ``char_length`` (m), by SVD."""
    s = np.linalg.svd(J @ np.diag([1.0, 1.0, 1.0, 1 / char_length, 1 / char_length, 1 / char_length]), compute_uv=False)
    return s[-1] / s[0]


def fk_newton(base_G, plate_P, lengths, p_guess, R_guess, max_iterations=50, tol_length=1e-12, tol_step=1e-10,
              max_step_position=0.05, max_step_rotation=0.05):
    """Damped Newton on the rotation manifold, as documented for the compiled fk_solve.

    Returns (p, R, iterations, converged).
    """
    p = np.array(p_guess, dtype=float)
    R = np.array(R_guess, dtype=float)
    L, _u = ik(base_G, plate_P, p, R)
    f = L - lengths
    it = 0
    while True:
        J = jacobian(base_G, plate_P, p, R)
        try:
            d = np.linalg.solve(J, -f)
        except np.linalg.LinAlgError:
            return p, R, it, False
        dp, dth = np.linalg.norm(d[:3]), np.linalg.norm(d[3:])
        if np.max(np.abs(f)) <= tol_length and dp <= tol_step and dth <= tol_step:
            return p + d[:3], rotvec_to_R(d[3:]) @ R, it + 1, True
        if it >= max_iterations:
            return p, R, it, False
        lam = min(1.0, max_step_position / dp if dp > 0 else 1.0, max_step_rotation / dth if dth > 0 else 1.0)
        fsq = f @ f
        for _ in range(40):
            pt = p + lam * d[:3]
            Rt = rotvec_to_R(lam * d[3:]) @ R
            ft = ik(base_G, plate_P, pt, Rt)[0] - lengths
            if ft @ ft <= (1.0 - 2e-4 * lam) * fsq:
                break
            lam *= 0.5
        else:
            return p, R, it, False
        p, R, f = pt, Rt, ft
        it += 1


def pose_check_values(base_G, plate_P, base_axis_G, plate_axis_P, char_length, p_GP_G, R_GP):
    """(lengths (6,), base joint angles (6,), plate joint angles (6,), inverse condition)."""
    L, u = ik(base_G, plate_P, p_GP_G, R_GP)
    ab = np.arccos(np.clip(np.sum(u * base_axis_G, axis=1), -1.0, 1.0))
    ap = np.arccos(np.clip(np.sum(u * (plate_axis_P @ R_GP.T), axis=1), -1.0, 1.0))
    return L, ab, ap, inverse_condition(jacobian(base_G, plate_P, p_GP_G, R_GP), char_length)


def braking_speed(distance, accel_max, dt):
    """Largest v with v dt + sum_k max(v - k a dt, 0) dt <= distance, by bisection.

    The distance covered is the arithmetic series dt * sum_{k=0..n} (v - k a dt) with
    n = floor(v / (a dt)); bracketed by the continuous bound v <= sqrt(2 a distance).
    """
    if distance <= 0.0:
        return 0.0

    def covered(v):
        n = math.floor(v / (accel_max * dt))
        return dt * ((n + 1) * v - accel_max * dt * n * (n + 1) / 2.0)

    lo, hi = 0.0, min(distance / dt, math.sqrt(2.0 * accel_max * distance)) * (1.0 + 1e-12)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if covered(mid) <= distance:
            lo = mid
        else:
            hi = mid
    return lo


def limiter(commands, initial, length_min, length_max, speed_max, accel_max, dt):
    """The limiter's rule, written plainly (one leg at a time, Python floats). Returns outputs (n, 6)."""
    cmds = np.asarray(commands, dtype=float)
    out = np.empty_like(cmds)
    for i in range(cmds.shape[1]):
        y, v, cp = float(initial[i]), 0.0, float(initial[i])
        for k in range(cmds.shape[0]):
            c = float(cmds[k, i])
            lag = cp - y
            v_ref = (c - cp) / dt + math.copysign(braking_speed(abs(lag), accel_max, dt), lag) if lag != 0.0 else (c - cp) / dt
            lo = max(v - accel_max * dt, -speed_max, -braking_speed(y - length_min, accel_max, dt))
            hi = min(v + accel_max * dt, speed_max, braking_speed(length_max - y, accel_max, dt))
            vn = min(max(v_ref, lo), hi)
            yn = y + vn * dt
            if yn > length_max or yn < length_min:
                yn = min(max(yn, length_min), length_max)
                vn = (yn - y) / dt
            v = vn
            y = yn
            cp = c
            out[k, i] = y
    return out


def servo_linear(commands, initial, bandwidth_hz, damping_ratio, delay_steps, dt):
    """Linear servo response at the step ends, via scipy.signal (ZOH discretisation, integer delay).

    commands (n, 6) held over each step; the response of x'' = w_n^2 (u - x) - 2 zeta w_n x'
    with u delayed by ``delay_steps`` loop steps, w_n from the -3 dB bandwidth.
    """
    from scipy import signal

    a = 1.0 - 2.0 * damping_ratio**2
    wn = 2.0 * math.pi * bandwidth_hz / math.sqrt(a + math.sqrt(a * a + 1.0))
    sysd = signal.cont2discrete(([wn * wn], [1.0, 2.0 * damping_ratio * wn, wn * wn]), dt, method="zoh")
    num, den = np.squeeze(sysd[0]), sysd[1]
    cmds = np.asarray(commands, dtype=float) - initial
    delayed = np.vstack([np.zeros((delay_steps, cmds.shape[1])), cmds])[: cmds.shape[0]]
    out = np.empty_like(cmds)
    for i in range(cmds.shape[1]):
        # output at the end of step k (time (k+1) dt) responds to inputs 0..k
        y = signal.lfilter(num, den, np.concatenate([delayed[:, i], [0.0]]))
        out[:, i] = y[1:]
    return out + initial
