"""Per-step outputs of the docking dynamics: the telemetry row and the DCU's platform location q.

The row's layout is :data:`ROW` (docs/telemetry.md's column table is made from it): the base
columns, then the mechanism's energy accumulators (its dissipative elements' ``E_diss_<element>``,
then its drives' ``W_in_<drive>``) and its :data:`NTEL` own values, named per type
(:func:`column_names`). The energy balance of a row: ``E_total = E_kin + E_stored + E_diss - W_in``
is constant, where ``W_in`` is the sum of the ``W_in_<drive>`` columns.
"""

from __future__ import annotations

from numba import njit
from numba.extending import overload

from sdhs.dynamics import bodies
from sdhs.dynamics.state import AUX, NBODY, PAPER_CODE, XP_PHI
from sdhs.dynamics.two_body import (
    M_RGB,
    W_F,
    W_PAB,
    W_RGB,
    W_VGB,
    W_WGB,
    _is_measured,
    inertial_states_from_kinematics,
    kinetic_energy,
    momentum,
    plate_location,
    wrench_to_sensor,
)
from sdhs.layout import Block, Layout, quat, scalar, vec3
from sdhs.math.rotations import R_to_cardan_yzx
from sdhs.mechanism import dispatch as mechanism
from sdhs.mechanism.slots import D_DRIVES, NAUX, NDISS, NDRIVE, NTEL, NXM

ROW = Layout("telemetry.row", [
    scalar("t", "s", "time"),
    vec3("p_NA_N", "m", "N", "A's centroid position"),
    vec3("v_NA_N", "m/s", "N", "A's centroid velocity"),
    quat("q_NA", "A's attitude (scalar first)"),
    vec3("w_NA_A", "rad/s", "A", "A's body rate"),
    vec3("p_NB_N", "m", "N", "B's centroid position"),
    vec3("v_NB_N", "m/s", "N", "B's centroid velocity"),
    quat("q_NB", "B's attitude (scalar first)"),
    vec3("w_NB_B", "rad/s", "B", "B's body rate"),
    vec3("p_AB_G", "m", "G", "relative position of B's centroid from A's (the paper's R21)"),
    vec3("v_AB_G", "m/s", "G", "its rate as seen in G"),
    Block("phi", 3, "rad", "", "Cardan y-z-x angles of R_GB (the paper's Phi)", ("alpha", "beta", "gamma")),
    vec3("w_AB_B", "rad/s", "B", "angular velocity of B relative to A (the paper's w21)"),
    vec3("p_GP_G", "m", "G", "the platform location of eq. 14 (with Phi, the paper's q)"),
    vec3("F_B_G", "N", "G", "the mechanism's force on B (the DCU: the measured one)"),
    vec3("M_B_G", "N m", "G", "its moment about B's centroid"),
    vec3("F_S_S", "N", "S", "the same wrench at the sensor origin S (what the F/T sensor reads)"),
    vec3("M_S_S", "N m", "S", "its moment about S"),
    scalar("E_kin", "J", "kinetic energy of both bodies"),
    scalar("E_stored", "J", "energy stored in the mechanism's springs"),
    scalar("E_diss", "J", "energy the mechanism's dissipative elements have taken out so far"),
    scalar("E_total", "J", "E_kin + E_stored + E_diss - W_in, W_in the sum of the W_in_<drive> columns (constant to the integrator's accuracy)"),
    vec3("P_N", "N s", "N", "total linear momentum"),
    vec3("L_N", "N m s", "N", "total angular momentum about N's origin"),
    Block("E_diss_element", D_DRIVES, "J", "", "energy taken out so far by each dissipative element of the mechanism (named per type)"),
    Block("W_in_drive", NDRIVE, "J", "", "work put in so far by each drive of the mechanism (named per type)"),
    Block("mechanism", NTEL, "-", "", "the mechanism type's own values (named per type)"),
])
C_T = ROW.at("t")
C_BODIES = ROW.at("p_NA_N")  #: the NBODY inertial-state columns start here (exact layout)
C_PAB = ROW.at("p_AB_G")
C_VAB = ROW.at("v_AB_G")
C_PHI = ROW.at("phi")
C_WAB = ROW.at("w_AB_B")
C_PGP = ROW.at("p_GP_G")
C_FBG = ROW.at("F_B_G")
C_FSS = ROW.at("F_S_S")
C_EKIN = ROW.at("E_kin")
C_ESTORED = ROW.at("E_stored")
C_EDISS = ROW.at("E_diss")
C_ETOTAL = ROW.at("E_total")
C_PN = ROW.at("P_N")
C_LN = ROW.at("L_N")
C_DISS = ROW.at("E_diss_element")  #: the NDISS accumulators: D_DRIVES dissipated, then NDRIVE drives' work
C_WIN = ROW.at("W_in_drive")
C_TEL = ROW.at("mechanism")
NCOL = ROW.size
NBASE = C_DISS
BASE_COLUMNS: list[str] = ROW.columns()[:NBASE]
assert C_PAB - C_BODIES == NBODY


def column_names(diss_names=(), tel_names=(), drive_names=()) -> list[str]:
    """All NCOL column names (unused mechanism slots named ``diss_i`` / ``drive_j`` / ``mech_i``)."""
    d = [f"E_diss_{diss_names[i]}" if i < len(diss_names) else f"diss_{i}" for i in range(D_DRIVES)]
    w = [f"W_in_{drive_names[j]}" if j < len(drive_names) else f"drive_{j}" for j in range(NDRIVE)]
    m = [tel_names[i] if i < len(tel_names) else f"mech_{i}" for i in range(NTEL)]
    return BASE_COLUMNS + d + w + m


def _row_telemetry(src, md, aux, mws, out):
    raise NotImplementedError("compiled code only")


@overload(_row_telemetry, jit_options={"fastmath": False, "_nrt": False})
def _row_telemetry_impl(src, md, aux, mws, out):
    if _is_measured(src):  # the DCU has no mechanism of its own

        def zeros(src, md, aux, mws, out):
            for i in range(NTEL):
                out[i] = 0.0

        return zeros
    return lambda src, md, aux, mws, out: mechanism.telemetry(src, md, aux, mws, out)


@njit(cache=True, _nrt=False, fastmath=False)
def record_row(dyn, bp, src, x, md, t, stored, ws, wm, mws, xi, out, row):
    """Write the telemetry row (NCOL,) of state x of model ``dyn`` (bodies ``bp``) at time t from its evaluation
    (:func:`sdhs.dynamics.two_body.evaluate` with the same ``src`` and md: its kinematics and
    wrench in ws/wm, the mechanism's diagnostics in mws, ``stored`` the energy it returned).
    ``xi`` (NBODY,) and ``out`` (16,) are scratch."""
    row[C_T] = t
    # wrench on B (in G, about B's centroid)
    for i in range(6):
        row[C_FBG + i] = ws[W_F + i]
    R_GB = wm[M_RGB]
    wrench_to_sensor(bp, ws, W_RGB, ws[W_F], ws[W_F + 1], ws[W_F + 2], ws[W_F + 3], ws[W_F + 4], ws[W_F + 5], out, 0)
    for i in range(6):
        row[C_FSS + i] = out[i]
    inertial_states_from_kinematics(dyn, x, ws, wm, xi)
    for i in range(NBODY):
        row[C_BODIES + i] = xi[i]
    for i in range(3):
        row[C_PAB + i] = ws[W_PAB + i]
        row[C_VAB + i] = ws[W_VGB + i]
        # w_AB_B = R_BG w_GB_G
        row[C_WAB + i] = R_GB[0, i] * ws[W_WGB] + R_GB[1, i] * ws[W_WGB + 1] + R_GB[2, i] * ws[W_WGB + 2]
    if dyn.code == PAPER_CODE:
        for i in range(3):
            row[C_PHI + i] = x[XP_PHI + i]
    else:
        R_to_cardan_yzx(R_GB, out)
        for i in range(3):
            row[C_PHI + i] = out[i]
    plate_location(bp, ws, out)
    for i in range(3):
        row[C_PGP + i] = out[i]
    ekin = kinetic_energy(bp, xi)
    ediss = 0.0
    for i in range(D_DRIVES):
        row[C_DISS + i] = x[AUX + NXM + i]
        ediss += x[AUX + NXM + i]
    win = 0.0
    for i in range(D_DRIVES, NDISS):
        row[C_DISS + i] = x[AUX + NXM + i]
        win += x[AUX + NXM + i]
    row[C_EKIN] = ekin
    row[C_ESTORED] = stored
    row[C_EDISS] = ediss
    row[C_ETOTAL] = ekin + stored + ediss - win
    momentum(bp, xi, out)
    for i in range(6):
        row[C_PN + i] = out[i]
    _row_telemetry(src, md, x[AUX : AUX + NAUX], mws, row[C_TEL : C_TEL + NTEL])


@njit(cache=True, _nrt=False, fastmath=False)
def location_q(dyn, bp, ws, wm, x, out_q):
    """The DCU's platform location q = (p_GP_G (m), Phi (rad)) (6,) of state x of model ``dyn``,
    the paper's eq. 14, from its kinematics in ws/wm (:func:`sdhs.dynamics.two_body.put_kinematics`)."""
    plate_location(bp, ws, out_q[0:3])
    if dyn.code == PAPER_CODE:
        for i in range(3):
            out_q[3 + i] = x[XP_PHI + i]
    else:
        R_to_cardan_yzx(wm[M_RGB], out_q[3:6])



@njit(cache=True, _nrt=False, fastmath=False)
def plate_twist(bp, ws, out_tw):
    """The plate's twist (v_P_G, w_GP_G) (6,) from the relative kinematics in ws (P rides on B)."""
    g = W_RGB
    p = bodies.P_BP_B
    rx = ws[g + 0] * bp[p] + ws[g + 1] * bp[p + 1] + ws[g + 2] * bp[p + 2]
    ry = ws[g + 3] * bp[p] + ws[g + 4] * bp[p + 1] + ws[g + 5] * bp[p + 2]
    rz = ws[g + 6] * bp[p] + ws[g + 7] * bp[p + 1] + ws[g + 8] * bp[p + 2]
    wx, wy, wz = ws[W_WGB], ws[W_WGB + 1], ws[W_WGB + 2]
    out_tw[0] = ws[W_VGB] + wy * rz - wz * ry
    out_tw[1] = ws[W_VGB + 1] + wz * rx - wx * rz
    out_tw[2] = ws[W_VGB + 2] + wx * ry - wy * rx
    out_tw[3] = wx
    out_tw[4] = wy
    out_tw[5] = wz
