"""Index layout of the flat arrays the dynamics kernels share (constants apart from state).

Body parameters ``bp`` (float64, length :data:`NBP`)::

    M_A, M_B            masses (kg)
    J_A, JI_A           A's inertia about its centroid in A, and its inverse (row-major 3x3)
    J_B, JI_B           the same for B
    P_AG_A              static frame G's origin on A, in A (m)
    R_AG                G's orientation on A (row-major 3x3), R_GA its transpose
    P_AG_G              = R_GA P_AG_A
    P_BP_B              plate centre P on B, in B (the platform carries B's mechanism half)
    P_BS_B, R_BS        sensor origin and orientation on B
    G_IS_A              1.0 if R_AG is the identity (G's axes are A's), else 0.0

State ``x`` (float64, length :data:`NX`): :data:`NBODY` body entries, then the mechanism's
``aux`` (continuous states and dissipation integrals, see :mod:`sdhs.mechanism.kernel`).

``model = EXACT`` (both bodies inertial)::

    [0:3] p_NA_N  [3:6] v_NA_N  [6:10] q_NA  [10:13] w_NA_A
    [13:16] p_NB_N  [16:19] v_NB_N  [19:23] q_NB  [23:26] w_NB_B

``model = PAPER`` (the published reduced model, eq. 9-13)::

    [0:3] p_AB_G (R21)  [3:6] v_AB_G (its rate in G)  [6:9] Phi = (alpha, beta, gamma) of R_GB
    [9:12] w_NA_A (w1)  [12:15] w_NB_B (w2)  [15:18] p_NA_N  [18:21] v_NA_N  [21:25] q_NA  [25] unused
"""

from __future__ import annotations

from sdhs.mechanism.kernel import NAUX

EXACT = 0
PAPER = 1
MODELS = {"exact": EXACT, "paper": PAPER}

RK4 = 0
RK6 = 1
INTEGRATORS = {"rk4": RK4, "rk6": RK6}

# ---- body parameters
M_A = 0
M_B = 1
J_A = 2
JI_A = 11
J_B = 20
JI_B = 29
P_AG_A = 38
R_AG = 41
P_AG_G = 50
P_BP_B = 53
P_BS_B = 56
R_BS = 59
G_IS_A = 68
NBP = 69

# ---- exact state
XA_P, XA_V, XA_Q, XA_W = 0, 3, 6, 10
XB_P, XB_V, XB_Q, XB_W = 13, 16, 19, 23
# ---- paper state
XP_R, XP_V, XP_PHI, XP_W1, XP_W2, XP_PA, XP_VA, XP_QA = 0, 3, 6, 9, 12, 15, 18, 21

NBODY = 26
AUX = NBODY  #: first aux slot in x
NX = NBODY + NAUX

# ---- scratch vector ws (float64, length NWS_DYN) and matrices wm (NWM, 3, 3)
NWS_DYN = 80
NWM = 2
