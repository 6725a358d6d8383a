"""The arrays every mechanism type shares: their sizes, the scratch regions and the end codes.

A mechanism's arrays have fixed sizes whatever its type, so that every loop's state vector,
telemetry row and datagrams keep one layout; a type uses the first slots of each and names them
(its module's layouts, :mod:`sdhs.mechanism.types`):

* ``aux`` (:data:`NAUX`): the continuous states integrated with the bodies: :data:`NXM` of the
  type's own, then :data:`NDISS` energy accumulators (J): first the energy each dissipative
  element (dampers, friction) has taken out of the bodies and springs (>= 0), then, in the last
  :data:`NDRIVE` slots (from :data:`D_DRIVES`), the work each drive (a latch closing, a retraction
  motor) has put in; E_kin + E_stored + dissipated - drive work is constant;
* ``md`` (:data:`ND`): the discrete state (flags, phase, event times), changed only by the
  type's ``update`` between steps;
* the telemetry values (:data:`NTEL`) a type adds to every row;
* ``ws`` (:data:`NWS`): scratch, regions in :data:`SCRATCH`;
* the event functions (:data:`NEV`) a type's ``events`` kernel writes: quantities whose sign
  change (``> 0`` against ``<= 0``) is a kink of the force law or a discrete change of ``md``
  (unused slots 1.0).

Compiled kernels bake these numbers in; the kernel cache is kept per digest of the kernel sources
(sdhs._kernel_cache), so a change here compiles them again.
"""

from __future__ import annotations

from sdhs.layout import Block, Layout

NXM = 8  #: continuous mechanism states in aux
NDISS = 12  #: energy accumulators in aux (J): dissipative elements, then the drives
NDRIVE = 2  #: of these, the last NDRIVE: work the type's drives have put in (J)
D_DRIVES = NDISS - NDRIVE  #: the first drive accumulator (aux[NXM + D_DRIVES + j])
NAUX = NXM + NDISS
ND = 32  #: discrete state slots
NTEL = 20  #: mechanism telemetry columns
NWS = 128  #: scratch length
NEV = 24  #: event function slots

AUX = Layout("mechanism.aux", [
    Block("states", NXM, "-", "", "the type's own continuous states (its module names them)"),
    Block("dissipated", D_DRIVES, "J", "", "energy each dissipative element has taken out of the bodies and springs"),
    Block("drive_work", NDRIVE, "J", "", "work each drive (a latch closing, a retraction motor) has put in"),
])

#: Scratch regions: Q's pose relative to C where a type kernel reads it from ws (plane contact),
#: the wrench on Q, one contact's result, free room, the diagnostics that ``update`` and
#: ``telemetry`` read after an evaluation with diagnostics, and a sink for d aux/dt.
SCRATCH = Layout("mechanism.ws", [
    Block("p", 3, "m", "C", "position of Q's origin in C"),
    Block("R", 9, "-", "C", "R_CQ, row-major"),
    Block("v", 3, "m/s", "C", "velocity of Q's origin relative to C"),
    Block("w", 3, "rad/s", "C", "angular velocity of Q relative to C"),
    Block("wrench_Q", 6, "N, N m", "C", "wrench on Q: force, moment about Q's origin"),
    Block("contact", 12, "-", "", "one contact's result (contact_laws.point_contact)"),
    Block("tmp", 28, "-", "", "free for the type kernels"),
    Block("diag", 36, "-", "", "diagnostics written by an evaluation with diagnostics"),
    Block("daux", NAUX, "-", "", "d aux/dt sink"),
], size=NWS)
WS_P = SCRATCH.at("p")
WS_R = SCRATCH.at("R")
WS_V = SCRATCH.at("v")
WS_W = SCRATCH.at("w")
WS_WQ = SCRATCH.at("wrench_Q")
WS_RES = SCRATCH.at("contact")
WS_TMP = SCRATCH.at("tmp")
WS_DIAG = SCRATCH.at("diag")
WS_DAUX = SCRATCH.at("daux")
NDIAG = SCRATCH.block("diag").size

# ---- end codes returned by a type's update (0 = go on)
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
