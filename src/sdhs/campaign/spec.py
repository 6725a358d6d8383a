"""The campaign schema (pydantic v2; unknown keys are errors), its presets and loading.

A campaign is one YAML document (docs/campaign.md)::

    name: paper-lateral
    base: paper                              # a preset name or a scenario file (relative to this file)
    set: {run.duration: 4.0}                 # fixed overrides of the base
    method: grid                             # grid | monte_carlo | boundary | worst_case
    keys:                                    # the dispersed keys (indexed components: key[i])
      initial.relative.lateral_offset[0]: {linspace: [0.0, 0.3, 7]}
      initial.relative.approach_velocity[0]: {values: [0.05, 0.1]}
    criteria:                                # pass/fail of each run, on its outcome
      compression: {quantity: compression_N, max: 3500}
"""

from __future__ import annotations

import math
import re
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal, Union

import yaml
from pydantic import Discriminator, Field, Tag, ValidationError, model_validator

from sdhs.config.loader import ScenarioError, apply_overrides, format_validation_error, scenario_source, validate_scenario
from sdhs.config.types import PosFloat, Strict

#: outcome quantities a criterion or the worst-case search may name (sdhs.campaign.outcome)
QUANTITIES = (
    "peak_force_N", "peak_torque_Nm", "compression_N", "tension_N", "shear_N", "bending_Nm", "torsion_Nm",
    "max_buffer_stroke_m", "capture_time_s", "first_contact_s", "energy_residual_J",
)
KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*(\[\d+\])?$")


class CampaignError(ValueError):
    """A campaign spec (or its base scenario) is invalid; the message is one line naming the key."""


class Values(Strict):
    """Grid axis: the listed values."""

    values: list[float] = Field(..., min_length=1)


class Linspace(Strict):
    """Grid axis: ``[start, stop, count]``, both ends included."""

    linspace: tuple[float, float, Annotated[int, Field(ge=1, le=100000)]]


def _low_below_high(self):
    """A form's [low, high] must be a range: high > low."""
    if not self.high > self.low:
        raise ValueError(f"high: must be > low (got low {self.low}, high {self.high})")
    return self


class Uniform(Strict):
    """Monte Carlo: uniform on [low, high]."""

    dist: Literal["uniform"]
    low: float
    high: float

    _range = model_validator(mode="after")(_low_below_high)


class Normal(Strict):
    """Monte Carlo: normal with ``mean`` and ``std``."""

    dist: Literal["normal"]
    mean: float
    std: PosFloat


class TruncNormal(Strict):
    """Monte Carlo: normal with ``mean`` and ``std``, truncated to [low, high]."""

    dist: Literal["truncnorm"]
    mean: float
    std: PosFloat
    low: float
    high: float

    _range = model_validator(mode="after")(_low_below_high)


class Range(Strict):
    """Boundary and worst-case methods: the key's search interval [low, high]."""

    low: float
    high: float

    _range = model_validator(mode="after")(_low_below_high)


_KINDS = {"values": Values, "linspace": Linspace, "uniform": Uniform, "normal": Normal, "truncnorm": TruncNormal,
          "range": Range}


def _kind(v) -> str | None:
    """Which form a key's entry takes, from the keys it holds (so that an error names that form's
    fields, not every other form's)."""
    if isinstance(v, dict):
        for k in ("values", "linspace"):
            if k in v:
                return f"({k})"
        if "dist" in v:
            return f"({v['dist']})" if v["dist"] in ("uniform", "normal", "truncnorm") else None
        return "(range)"
    return next((f"({n})" for n, t in _KINDS.items() if isinstance(v, t)), None)


#: one dispersed key: a grid axis, a distribution or a search range
KeySpec = Annotated[
    Union[tuple(Annotated[t, Tag(f"({n})")] for n, t in _KINDS.items())],  # type: ignore[valid-type]
    Discriminator(_kind, custom_error_type="key_form",
                  custom_error_message="give values: [...], linspace: [start, stop, count], "
                                       "dist: uniform|normal|truncnorm (with its parameters) or low/high"),
]
#: a grid axis (boundary.across)
AxisSpec = Annotated[
    Union[Annotated[Values, Tag("(values)")], Annotated[Linspace, Tag("(linspace)")]],
    Discriminator(_kind, custom_error_type="axis_form", custom_error_message="give values: [...] or linspace: [start, stop, count]"),
]


class MonteCarlo(Strict):
    """``n`` runs, seeded; ``edges``: draw the uniform and truncated keys from the arcsine law
    (Beta(1/2, 1/2) on the range), which puts the most cases at the range ends."""

    n: int = Field(100, ge=1, le=10_000_000)
    seed: int = 0
    edges: bool = False


class Boundary(Strict):
    """Locate the capture boundary by bisection along ``key`` (its range in ``keys``), once for
    each value of ``across`` (a grid axis of one other key; none: one bisection), to ``tol``."""

    key: str
    tol: PosFloat
    across: dict[str, AxisSpec] = Field(default_factory=dict, max_length=1)


class WorstCase(Strict):
    """scipy.optimize.differential_evolution over the ``keys`` ranges: ``maximise`` or
    ``minimise`` one outcome quantity (failed or errored runs score worst)."""

    maximise: Literal[QUANTITIES] | None = None  # type: ignore[valid-type]
    minimise: Literal[QUANTITIES] | None = None  # type: ignore[valid-type]
    popsize: int = Field(8, ge=2, le=1000)
    maxiter: int = Field(10, ge=1, le=10000)
    seed: int = 0
    tol: float = Field(0.01, ge=0.0)

    @model_validator(mode="after")
    def _one(self):
        if (self.maximise is None) == (self.minimise is None):
            raise ValueError("give one of maximise or minimise")
        return self


class Criterion(Strict):
    """A pass/fail limit on one outcome quantity: ``quantity <= max``; with ``above`` and
    ``for_s``: the quantity may exceed ``above`` for at most ``for_s`` seconds (a dynamic limit)."""

    quantity: Literal[QUANTITIES]  # type: ignore[valid-type]
    max: float
    above: float | None = None
    for_s: PosFloat | None = None

    @model_validator(mode="after")
    def _pair(self):
        if (self.above is None) != (self.for_s is None):
            raise ValueError("above and for_s go together")
        if self.above is not None and self.quantity not in SERIES:
            raise ValueError(f"above/for_s: only for {', '.join(SERIES)}")
        return self


#: quantities that are a time series too (for a criterion's ``above``/``for_s``)
SERIES = ("compression_N", "tension_N", "shear_N", "bending_Nm", "torsion_Nm")


class CampaignSpec(Strict):
    """A whole campaign (docs/campaign.md)."""

    name: str = Field(..., min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")
    description: str = ""
    base: str = "paper"
    set: dict[str, object] = Field(default_factory=dict)
    method: Literal["grid", "monte_carlo", "boundary", "worst_case"]
    keys: dict[str, KeySpec] = Field(..., min_length=1)
    monte_carlo: MonteCarlo = MonteCarlo()
    boundary: Boundary | None = None
    worst_case: WorstCase | None = None
    criteria: dict[str, Criterion] = Field(default_factory=dict)
    batch: int = Field(0, ge=0, le=100000, description="runs per task (0: chosen from the run count and workers)")

    @model_validator(mode="after")
    def _consistent(self):
        for k in list(self.keys) + list(self.set):
            if not KEY_RE.match(k):
                raise ValueError(f"keys: {k!r} is not a key path (a.b.c or a.b.c[i])")
        kinds = {
            "grid": (Values, Linspace),
            "monte_carlo": (Uniform, Normal, TruncNormal),
            "boundary": (Range, Values, Linspace),
            "worst_case": (Range,),
        }[self.method]
        for k, v in self.keys.items():
            if not isinstance(v, kinds):
                allowed = {"grid": "values or linspace", "monte_carlo": "dist: uniform|normal|truncnorm",
                           "boundary": "low/high (the bisected key) or values/linspace (fixed)",
                           "worst_case": "low/high"}[self.method]
                raise ValueError(f"keys.{k}: method {self.method} takes {allowed}")
        if self.method == "boundary":
            if self.boundary is None:
                raise ValueError("boundary: required by method boundary (key, tol)")
            b = self.boundary
            if b.key not in self.keys or not isinstance(self.keys[b.key], Range):
                raise ValueError(f"boundary.key: {b.key!r} must be one of keys, given as low/high")
            for k, v in self.keys.items():
                if k != b.key and not (isinstance(v, Values) and len(v.values) == 1):
                    raise ValueError(f"keys.{k}: method boundary fixes the other keys (values: [one value]); "
                                     "sweep one with boundary.across")
            for k in b.across:
                if not KEY_RE.match(k) or k == b.key:
                    raise ValueError(f"boundary.across: {k!r} must be another key path")
        if self.method == "worst_case" and self.worst_case is None:
            raise ValueError("worst_case: required by method worst_case (maximise or minimise)")
        return self


def preset_names() -> list[str]:
    """The campaign presets shipped in ``sdhs.campaign.presets``, sorted."""
    return sorted(p.name[:-5] for p in resources.files("sdhs.campaign.presets").iterdir() if p.name.endswith(".yaml"))


def preset_text(name: str) -> str:
    """A shipped campaign preset's YAML text; CampaignError naming the presets if there is none so called."""
    if name not in preset_names():
        raise CampaignError(f"campaign: no preset named {name!r} (presets: {', '.join(preset_names())})")
    return resources.files("sdhs.campaign.presets").joinpath(f"{name}.yaml").read_text()


def load_campaign(ref: str) -> tuple[CampaignSpec, Path | None]:
    """The validated campaign of a YAML path or preset name, and the folder its base scenario path
    is relative to (None for a preset). CampaignError (one line naming the key) if invalid."""
    p = Path(ref)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        if not p.is_file():
            raise CampaignError(f"campaign: file {ref} not found")
        text, where, folder = p.read_text(), str(p), p.resolve().parent
    else:
        text, where, folder = preset_text(ref), f"preset {ref}", None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise CampaignError(f"{where}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise CampaignError(f"{where}: must be a YAML mapping of campaign keys")
    return parse_campaign(data), folder


def parse_campaign(data: dict) -> CampaignSpec:
    """The validated CampaignSpec of a mapping; CampaignError (one line, the key named) if invalid."""
    try:
        return CampaignSpec.model_validate(data)
    except ValidationError as e:
        raise CampaignError(format_validation_error(e)) from None


def split_key(key: str) -> tuple[str, int | None]:
    """``a.b.c[2]`` -> ("a.b.c", 2); ``a.b`` -> ("a.b", None)."""
    m = re.match(r"^(.*)\[(\d+)\]$", key)
    return (m.group(1), int(m.group(2))) if m else (key, None)


def set_key(data: dict, key: str, value) -> None:
    """Set a scenario key path (an indexed component of a list too) in a raw mapping."""
    path, idx = split_key(key)
    if idx is None:
        apply_overrides(data, [f"{path}={yaml.safe_dump(value, default_flow_style=True).strip()}"])
        return
    parts = path.split(".")
    node = data
    for k in parts[:-1]:
        if not isinstance(node.get(k, {}), dict):
            raise CampaignError(f"keys.{key}: {k} is not a section")
        node = node.setdefault(k, {})
    seq = node.get(parts[-1])
    if not isinstance(seq, list):
        raise CampaignError(f"keys.{key}: {path} is not a list in the base scenario (give the whole vector there first)")
    if idx >= len(seq):
        raise CampaignError(f"keys.{key}: index {idx} out of range (the list has {len(seq)})")
    seq = list(seq)
    seq[idx] = value
    node[parts[-1]] = seq


def base_mapping(spec: CampaignSpec, folder: Path | None) -> dict:
    """The raw base scenario with the campaign's fixed overrides, checked once (ScenarioError
    becomes CampaignError naming ``base`` or ``set``)."""
    ref = spec.base
    if folder is not None and (folder / ref).is_file():
        ref = str(folder / ref)
    try:
        data, _ = scenario_source(ref)
    except ScenarioError as e:
        raise CampaignError(f"base: {e}") from None
    for k, v in spec.set.items():
        set_key(data, k, v)
    try:
        resolved = validate_scenario(data).model_dump(mode="json")
    except ScenarioError as e:
        raise CampaignError(f"set: the base scenario with these overrides is invalid: {e}") from None
    # a vector the base leaves to its default is written out, so that its components can be dispersed
    keys = list(spec.keys) + (list(spec.boundary.across) if spec.boundary is not None else [])
    for k in keys:
        path, idx = split_key(k)
        if idx is not None and get_key(data, path) is None and isinstance(get_key(resolved, path), list):
            set_key(data, path, get_key(resolved, path))
    return data


def get_key(data: dict, key: str):
    """The value at a key path (an indexed component too) in a raw mapping, or None if absent."""
    path, idx = split_key(key)
    node = data
    for k in path.split("."):
        if not isinstance(node, dict) or k not in node:
            return None
        node = node[k]
    if idx is not None:
        return node[idx] if isinstance(node, list) and idx < len(node) else None
    return node


def check_keys(spec: CampaignSpec, base: dict) -> None:
    """Every dispersed key (and boundary.across) names a number of the base scenario: set it to
    the base's own value (or, where the base leaves it to its default, to the key's first sample)
    and validate. CampaignError naming ``keys.K`` otherwise, before any run."""
    import copy

    keys = dict(spec.keys)
    if spec.boundary is not None:
        keys.update(spec.boundary.across)
    for k, v in keys.items():
        data = copy.deepcopy(base)
        value = get_key(data, k)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            value = _sample(v)
        try:
            set_key(data, k, float(value))
            validate_scenario(data)
        except ScenarioError as e:
            raise CampaignError(f"keys.{k}: not a number of the base scenario ({e})") from None
        except CampaignError as e:
            raise CampaignError(str(e)) from None


def _sample(v) -> float:
    if isinstance(v, (Values, Linspace)):
        return grid_axis(v)[0]
    if isinstance(v, (Normal, TruncNormal)):
        return v.mean
    return 0.5 * (v.low + v.high)


def resolved_yaml(spec: CampaignSpec, base: dict) -> str:
    """campaign.yaml: the spec with every default written out and the base scenario resolved inline."""
    doc = spec.model_dump(mode="json")
    doc["base_scenario"] = base
    return yaml.safe_dump(doc, sort_keys=False)


def grid_axis(v: Values | Linspace) -> list[float]:
    """A grid axis's values: the listed ones, or linspace's count from start to stop, both included."""
    if isinstance(v, Values):
        return [float(x) for x in v.values]
    a, b, n = v.linspace
    return [a] if n == 1 else [a + (b - a) * i / (n - 1) for i in range(n)]


def finite(x: float) -> bool:
    """True for a finite int or float."""
    return isinstance(x, (int, float)) and math.isfinite(x)
