"""Per-step outputs of the docking dynamics: the telemetry row and the DCU's location q.

The base telemetry columns (docs/telemetry.md) are, in order, :data:`BASE_COLUMNS`; the
mechanism's dissipation accumulators (``E_diss_<element>``) and its own telemetry values
follow (names from :class:`sdhs.mechanism.build.MechanismModel`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sdhs.dynamics import layout as L
from sdhs.dynamics.integrators import NSTAGE_MAX
from sdhs.dynamics.two_body import (
    M_RGB,
    W_F,
    W_PAB,
    W_PGB,
    W_VGB,
    W_WGB,
    body_to_sensor_wrench,
    deriv_diag,
    inertial_states_from_kinematics,
    kinetic_energy,
    momentum,
    plate_location,
    relative_kinematics,
)
from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.mechanism.kernel import NAUX, NDISS, NTEL, NWS, NXM, mech_telemetry_diag


def _xyz(name):
    return [f"{name}_{a}" for a in "xyz"]


BASE_COLUMNS: list[str] = (
    ["t"]
    + _xyz("p_NA_N") + _xyz("v_NA_N") + [f"q_NA_{a}" for a in "wxyz"] + _xyz("w_NA_A")
    + _xyz("p_NB_N") + _xyz("v_NB_N") + [f"q_NB_{a}" for a in "wxyz"] + _xyz("w_NB_B")
    + _xyz("p_AB_G") + _xyz("v_AB_G") + ["phi_alpha", "phi_beta", "phi_gamma"] + _xyz("w_AB_B")
    + _xyz("p_GP_G")
    + _xyz("F_B_G") + _xyz("M_B_G") + _xyz("F_S_S") + _xyz("M_S_S")
    + ["E_kin", "E_stored", "E_diss", "E_total"]
    + _xyz("P_N") + _xyz("L_N")
)  # fmt: skip
C_T = 0
C_PAB = BASE_COLUMNS.index("p_AB_G_x")
C_VAB = BASE_COLUMNS.index("v_AB_G_x")
C_PHI = BASE_COLUMNS.index("phi_alpha")
C_WAB = BASE_COLUMNS.index("w_AB_B_x")
C_PGP = BASE_COLUMNS.index("p_GP_G_x")
C_FBG = BASE_COLUMNS.index("F_B_G_x")
C_FSS = BASE_COLUMNS.index("F_S_S_x")
C_EKIN = BASE_COLUMNS.index("E_kin")
C_PN = BASE_COLUMNS.index("P_N_x")
NBASE = len(BASE_COLUMNS)
C_DISS = NBASE
C_TEL = NBASE + NDISS
NCOL = NBASE + NDISS + NTEL


def column_names(diss_names=(), tel_names=()) -> list[str]:
    """All NCOL column names (unused mechanism slots named ``diss_i`` / ``mech_i``)."""
    d = [f"E_diss_{diss_names[i]}" if i < len(diss_names) else f"diss_{i}" for i in range(NDISS)]
    m = [tel_names[i] if i < len(tel_names) else f"mech_{i}" for i in range(NTEL)]
    return BASE_COLUMNS + d + m


class Workspace:
    """Scratch arrays of one loop (allocated once, reused every step)."""

    def __init__(self):
        self.kbuf = np.zeros((NSTAGE_MAX, L.NX))
        self.xt = np.zeros(L.NX)
        self.ws = np.zeros(L.NWS_DYN)
        self.wm = np.zeros((L.NWM, 3, 3))
        self.mws = np.zeros(NWS)
        self.xi = np.zeros(L.NBODY)
        self.out = np.zeros(16)
        self.ext = np.zeros(6)  #: the sensor's wrench: zero (the ideal loop has none)

    def stepping(self):
        """The scratch of sdhs.loops.ideal.simulate."""
        return self.kbuf, self.xt, self.ws, self.wm, self.mws

    def recording(self):
        """The scratch of sdhs.loops.ideal.record_rows (and row_pump)."""
        return self.kbuf, self.xt, self.ws, self.wm, self.mws, self.xi, self.out, self.ext


@njit(cache=True, _nrt=False)
def fill_row(model, bp, mtype, mp, md, x, ext, t, kbuf, xt, ws, wm, mws, xi, out, row):
    """Write the telemetry row (NCOL values) of state x at time t. Returns the stored energy."""
    stored = deriv_diag(model, bp, mtype, mp, md, x, ext, ws, wm, mws, kbuf[NSTAGE_MAX - 1])
    record_row(model, bp, mtype, mp, md, x, t, stored, ws, wm, mws, xi, out, row)
    return stored


@njit(cache=True, _nrt=False)
def record_row(model, bp, mtype, mp, md, x, t, stored, ws, wm, mws, xi, out, row):
    """:func:`fill_row` from an evaluation already made: ws, wm and mws as :func:`deriv_diag` left
    them for this x and md (relative kinematics, wrench, mechanism diagnostics), ``stored`` the
    energy it returned."""
    row[C_T] = t
    # wrench on B (in G, about B's centroid) is in ws[W_F:W_F+6] after deriv
    for i in range(6):
        row[C_FBG + i] = ws[W_F + i]
    R_GB = wm[M_RGB]
    body_to_sensor_wrench(bp, ws, out)
    for i in range(6):
        row[C_FSS + i] = out[i]
    inertial_states_from_kinematics(model, x, ws, wm, xi)
    for i in range(L.NBODY):
        row[1 + i] = xi[i]
    for i in range(3):
        row[C_PAB + i] = ws[W_PAB + i]
        row[C_VAB + i] = ws[W_VGB + i]
        # w_AB_B = R_BG w_GB_G
        row[C_WAB + i] = R_GB[0, i] * ws[W_WGB] + R_GB[1, i] * ws[W_WGB + 1] + R_GB[2, i] * ws[W_WGB + 2]
    if model == L.PAPER:
        for i in range(3):
            row[C_PHI + i] = x[L.XP_PHI + i]
    else:
        R_to_cardan_yzx(R_GB, out)
        for i in range(3):
            row[C_PHI + i] = out[i]
    plate_location(bp, ws, wm, out)
    for i in range(3):
        row[C_PGP + i] = out[i]
    ekin = kinetic_energy(bp, xi)
    ediss = 0.0
    for i in range(NDISS):
        row[C_DISS + i] = x[L.AUX + NXM + i]
        ediss += x[L.AUX + NXM + i]
    row[C_EKIN] = ekin
    row[C_EKIN + 1] = stored
    row[C_EKIN + 2] = ediss
    row[C_EKIN + 3] = ekin + stored + ediss
    momentum(bp, xi, ws, out)
    for i in range(6):
        row[C_PN + i] = out[i]
    # the mechanism's own values, from the diagnostics the evaluation left in mws
    if mtype >= 0:
        mech_telemetry_diag(
            mtype,
            mp,
            md,
            x[L.AUX : L.AUX + NAUX],
            ws[W_PGB : W_PGB + 3],
            R_GB,
            ws[W_VGB : W_VGB + 3],
            ws[W_WGB : W_WGB + 3],
            mws,
            row[C_TEL : C_TEL + NTEL],
        )
    else:
        for i in range(NTEL):
            row[C_TEL + i] = 0.0


@njit(cache=True, _nrt=False)
def location_q(model, bp, x, ws, wm, out_q):
    """The DCU's platform location q = (p_GP_G, Phi) of state x (the paper's eq. 14), into out_q (6)."""
    relative_kinematics(model, bp, x, ws, wm)
    plate_location(bp, ws, wm, out_q[0:3])
    if model == L.PAPER:
        for i in range(3):
            out_q[3 + i] = x[L.XP_PHI + i]
    else:
        R_to_cardan_yzx(wm[M_RGB], out_q[3:6])
