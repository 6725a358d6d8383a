"""The mechanism type registry: every type sdhs knows, by code, name and parameter class.

Adding a type (docs/mechanism.md, "Adding a mechanism type"): write its module (layouts, the
three kernels, ``build``, optionally ``touch``, and its :class:`~sdhs.mechanism.interface.MechanismType`
record ``TYPE``), add its scenario schema to :mod:`sdhs.config.mechanisms`, and list its
``TYPE`` here. Loops, summaries, reports and the monitor read everything else from the record.
"""

from __future__ import annotations

from sdhs.mechanism import buffer6, link, none, plane_contact, probe_cone
from sdhs.mechanism.interface import Built, MechanismType

TYPES: tuple[MechanismType, ...] = (none.TYPE, link.TYPE, plane_contact.TYPE, buffer6.TYPE, probe_cone.TYPE)

_BY_NAME = {t.name: t for t in TYPES}
_BY_CODE = {t.code: t for t in TYPES}
_BY_PARAMS = {t.params: t for t in TYPES}
assert len(_BY_NAME) == len(_BY_CODE) == len(_BY_PARAMS) == len(TYPES), "mechanism types: codes, names and params unique"
for _t in TYPES:
    assert _t.spec.model_fields["type"].default == _t.name, f"mechanism type {_t.name}: its spec's type key differs"


def by_name(name: str) -> MechanismType:
    """The type of scenario name ``name`` (``mechanism.type``); ValueError naming the known types if none."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"mechanism.type: unknown type {name!r} (known: {', '.join(_BY_NAME)})") from None


def by_code(code: int) -> MechanismType:
    """The type of telemetry code ``code``; ValueError if no type has it."""
    try:
        return _BY_CODE[int(code)]
    except KeyError:
        raise ValueError(f"mechanism type code {code!r} is not registered") from None


def of_params(params_class: type) -> MechanismType:
    """The type whose compiled constants are instances of ``params_class``."""
    try:
        return _BY_PARAMS[params_class]
    except KeyError:
        raise TypeError(f"{params_class!r} is not a registered mechanism parameter class") from None


def build(spec, p_AG_A, R_AG) -> tuple[MechanismType, Built]:
    """(type, its compiled constants) of a scenario's mechanism section."""
    t = by_name(spec.type)
    return t, t.build(spec, p_AG_A, R_AG)


def phase_names_of(type_name: str | None) -> tuple[str, ...]:
    """The phase names of a mechanism type by its name (empty for an unknown name or a type
    without phases)."""
    t = _BY_NAME.get(type_name or "")
    return t.phases if t is not None else ()


def captured_phases_of(type_name: str | None) -> tuple[str, ...]:
    """The phases in which a type's mechanism holds the bodies together (empty if unknown)."""
    t = _BY_NAME.get(type_name or "")
    return t.captured_phases if t is not None else ()


def failure_phases_of(type_name: str | None) -> tuple[str, ...]:
    """The phases a type's failed docking ends in (empty if unknown)."""
    t = _BY_NAME.get(type_name or "")
    return t.failure_phases if t is not None else ()
