"""What a loop returns: :class:`RunResult` (the telemetry rows and how the run ended)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

END_OK = 0
END_NONFINITE = -1  #: the state became NaN/inf (a model or parameter error)
END_LOCKSTEP_TIMEOUT = -2  #: distributed lockstep: a unit's input did not come
END_KILLED = -3  #: distributed: the DCU ended without its final report
END_RUNAWAY = 80  #: HIL: + 1 + the index of the runaway limit exceeded (sdhs.units.dcu.runaway_check)
END_NO_CONTACT = 90  #: HIL: the approach ran out without a first touch
END_FK = 100  #: HIL: + FK status: the platform's forward kinematics failed

_FK_TEXT = {1: "not converged", 2: "singular", 3: "no descent", 4: "bad input"}
#: the runaway limits (sdhs.model.model.RUNAWAY_KEYS order) and what each bounds
_RUNAWAY_TEXT = (("compression_N", "compression"), ("tension_N", "tension"), ("shear_N", "shear"),
                 ("bending_N_m", "bending"), ("torsion_N_m", "torsion"), ("energy_J", "the loop's energy E_loop"))

LOOP_END_REASONS = {
    END_NONFINITE: "state became non-finite (NaN/inf): check parameters and step",
    END_LOCKSTEP_TIMEOUT: "lockstep timeout",
    END_KILLED: "the DCU ended without its final report (killed)",
    END_NO_CONTACT: "no first touch: the approach ran out without contact",
    **{END_FK + code: f"platform forward kinematics failed ({text})" for code, text in _FK_TEXT.items()},
    **{END_RUNAWAY + 1 + i: f"runaway: {text} above hil.limits.{key}" for i, (key, text) in enumerate(_RUNAWAY_TEXT)},
}


def end_reason(code: int, mechanism_reasons: dict | None = None) -> str:
    """The text of an end code: the loops' own (:data:`LOOP_END_REASONS`) or the mechanism type's."""
    if code == END_OK:
        return "completed"
    if code in LOOP_END_REASONS:
        return LOOP_END_REASONS[code]
    return (mechanism_reasons or {}).get(code, f"mechanism event {code}")


@dataclass
class RunResult:
    """One run: its Model, the telemetry (``data`` (n_rows, n_cols), one row per recorded step,
    columns named by ``columns``), the steps taken, the end code and its text, the wall time of
    the simulation proper (s) and the loop's final states (``extra``: ``md``, ``x``, ...)."""

    model: object
    columns: list[str]
    data: np.ndarray
    steps: int
    end_code: int
    end_reason: str
    wall_s: float
    extra: dict = field(default_factory=dict)

    def col(self, name: str) -> np.ndarray:
        """The column ``name`` (n_rows,)."""
        return self.data[:, self.columns.index(name)]
