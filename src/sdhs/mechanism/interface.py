"""What a mechanism type is: the record each type module fills and :mod:`sdhs.mechanism.types` registers.

A mechanism is an internal element between the active body A and the passive body B: its
massless parts exert an equal and opposite wrench on the two bodies, and it sees only the
relative motion, expressed in the static frame G (fixed to A). A type provides three (or four) compiled
kernels with one signature each (its only entry points), all taking the relative pose of B as
tuples, ``pose = (p_GB_G (3), R_GB (9, row-major), v_GB_G (3), w_GB_G (3))``:

* ``wrench(p, md, aux, pose, ws, daux, diag) -> (U, F_B_G (3), M_B_G (3))``: the stored energy
  (J) and the wrench on B (force, and moment about B's centroid, in G); ``daux`` (NAUX,) is
  overwritten with d aux/dt. With ``diag`` the evaluation also leaves in ``ws`` the diagnostics
  that ``update`` and ``telemetry`` read (``ws`` has no meaning between calls otherwise).
* ``update(p, md, aux, ws, t) -> code``: the discrete events after an accepted step at time t,
  from the diagnostics of that state (left by ``wrench`` with ``diag``); changes ``md`` only,
  returns 0 or an end code (:mod:`sdhs.mechanism.slots`).
* ``telemetry(p, md, aux, ws, out)``: the type's NTEL telemetry values (unused ones 0), from
  the diagnostics of an evaluation with diagnostics.
* ``events(p, md, aux, ws, t, g)`` (optional): the type's event functions into g (NEV,), from
  the diagnostics of an evaluation with diagnostics at time t: one quantity per kink of the
  force law or discrete change of ``update`` (a contact's penetration, its unclipped force, the
  latch condition's margin, a stroke minus its limit, the time minus a scheduled start), whose
  sign change (``> 0`` against ``<= 0``) the ideal loop locates inside the step
  (:mod:`sdhs.loops.ideal`); unused slots 1.0. A type without one has no events to locate.

``p`` is the type's parameter array (its own layout), ``md`` (ND,) the discrete state, ``aux``
(NAUX,) the continuous states (:mod:`sdhs.mechanism.slots`). In a loop's compiled code the type
is chosen at compile time from the class of ``Model.mech`` (:mod:`sdhs.mechanism.dispatch`), so a
loop compiles the kernels of its scenario's mechanism alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class Column:
    """A telemetry column a mechanism type adds: name, unit, meaning."""

    name: str
    unit: str
    doc: str


@dataclass(frozen=True)
class Built:
    """A type's compiled constants for one scenario: the parameter tuple (an instance of the
    type's ``params`` class, which wraps its read-only array ``p``), the initial discrete state
    (ND,) and continuous states (NAUX,), and derived numbers for reports (``info``)."""

    params: Any
    md0: np.ndarray
    aux0: np.ndarray
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class MechanismType:
    """One mechanism type: everything the rest of sdhs needs to know about it.

    ``code``: its number in telemetry and summaries; ``name``: the scenario's ``mechanism.type``;
    ``spec``: its scenario schema (pydantic, :mod:`sdhs.config.mechanisms`); ``params``: the
    NamedTuple class of its compiled constants (the dispatch's compile-time tag);
    ``build(spec, p_AG_A, R_AG) -> Built``; ``wrench``, ``update``, ``telemetry``: its kernels
    (module docstring); ``dissipation``: the names of its dissipative elements' energy
    accumulators ``aux[NXM + i]`` (telemetry ``E_diss_<name>``, J, taken out); ``drives``: the names
    of its drives' work accumulators ``aux[NXM + D_DRIVES + j]`` (telemetry ``W_in_<name>``, J, put
    in; :mod:`sdhs.mechanism.slots`); ``columns``: its telemetry columns; ``phases``: the names of
    its phase codes (``md[phase_slot]``), empty for a type without phases; ``captured_phases``:
    those in which the mechanism holds the bodies together; ``failure_phases``: those a failed
    docking ends in; ``event_slots``: event name -> md
    slot of its time (s, -1 before it happens); ``end_reasons``: end code -> text, and
    ``failures``, the codes that fail a run; ``events``, ``event_names``: its event
    functions' kernel (module docstring) and their names (slot i of g is ``event_names[i]``);
    ``touch``: ``(built, spec, relative, R_GB) ->
    p_GB_G`` of the first-touch pose for the paper's relative initial conditions, None if the type
    has no contact to touch (docs/mechanism.md); ``extrema``: columns whose run minimum and
    maximum go into the summary (``max_<column>_<unit>``).
    """

    code: int
    name: str
    spec: type
    params: type
    build: Callable[..., Built]
    wrench: Callable
    update: Callable
    telemetry: Callable
    events: Callable | None = None
    event_names: tuple[str, ...] = ()
    dissipation: tuple[str, ...] = ()
    drives: tuple[str, ...] = ()
    columns: tuple[Column, ...] = ()
    phases: tuple[str, ...] = ()
    captured_phases: tuple[str, ...] = ()
    failure_phases: tuple[str, ...] = ()
    phase_slot: int = -1
    event_slots: dict = field(default_factory=dict)
    end_reasons: dict = field(default_factory=dict)
    failures: frozenset = frozenset()
    touch: Callable | None = None
    extrema: tuple[str, ...] = ()
    doc: str = ""

    @property
    def telemetry_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)
