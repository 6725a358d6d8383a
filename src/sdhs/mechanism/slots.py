"""Array sizes, scratch regions and end codes shared by every mechanism kernel.

The run loop reads the sizes from :mod:`sdhs.mechanism.kernel` (which re-exports them).
Compiled kernels bake these numbers in when they are compiled; the kernel cache is kept per
digest of the kernel sources, this module included (sdhs._kernel_cache), so a change here
compiles them again.
"""

from __future__ import annotations

NXM = 8  #: continuous mechanism states in aux
NDISS = 12  #: dissipation accumulators in aux (J)
NAUX = NXM + NDISS
ND = 32  #: discrete state slots
NTEL = 20  #: mechanism telemetry columns
NWS = 128  #: scratch length

# ---- scratch regions of ws used by the dispatch (kernel.py) and the type kernels
WS_P = 0  #: [0:3]  position of Q's origin in C
WS_R = 3  #: [3:12] R_CQ, row-major
WS_V = 12  #: [12:15] velocity of Q's origin relative to C, in C
WS_W = 15  #: [15:18] angular velocity of Q relative to C, in C
WS_WQ = 18  #: [18:24] wrench on Q: force, moment about Q's origin, in C
WS_RES = 24  #: [24:36] one contact's result (contact_laws.point_contact)
WS_TMP = 36  #: [36:64] free for the type kernels
WS_DIAG = 64  #: [64:100] diagnostics written by eval, read by update and telemetry
WS_DAUX = 100  #: [100:100+NAUX] d aux/dt sink when telemetry/update re-run eval

# ---- end codes returned by mech_update (0 = go on)
END_NONE = 0
END_ALIGNED = 1  #: the docking reached the aligned state (only if the scenario asks to stop there)
END_BOUNCED_OFF = 2  #: the probe backed out of the cone through its mouth without capture
END_ESCAPED = 3  #: the probe left the cone's capture region sideways (outside the mouth)
END_OUT_OF_STROKE = 4  #: the buffer ran into an end stop after capture
END_NO_CAPTURE = 5  #: no capture within the capture timeout after the first contact (stalled in the cone)

END_NAMES = {
    END_ALIGNED: "aligned",
    END_BOUNCED_OFF: "bounced off the cone without capture",
    END_ESCAPED: "escaped the cone without capture",
    END_OUT_OF_STROKE: "buffer out of stroke",
    END_NO_CAPTURE: "no capture within the capture timeout",
}
END_FAILURES = frozenset({END_BOUNCED_OFF, END_ESCAPED, END_OUT_OF_STROKE, END_NO_CAPTURE})

assert WS_DAUX + NAUX <= NWS
