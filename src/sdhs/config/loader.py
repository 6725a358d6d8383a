"""Scenario loading: presets shipped in the package, YAML files, ``--set`` overrides, clear errors."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from sdhs.config.scenario import Scenario


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message is one line naming the field."""


def preset_names() -> list[str]:
    """The names of the presets shipped in ``sdhs.presets`` (file names without ``.yaml``), sorted."""
    files = resources.files("sdhs.presets")
    return sorted(p.name[: -len(".yaml")] for p in files.iterdir() if p.name.endswith(".yaml"))


def preset_text(name: str) -> str:
    """The YAML text of the preset ``name``; ScenarioError if there is no such preset."""
    if name not in preset_names():
        raise ScenarioError(f"scenario: no preset named {name!r} (presets: {', '.join(preset_names())})")
    return resources.files("sdhs.presets").joinpath(f"{name}.yaml").read_text()


def _read_yaml(text: str, where: str) -> dict:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" line {mark.line + 1}" if mark is not None else ""
        raise ScenarioError(f"{where}:{at} not valid YAML ({getattr(e, 'problem', e)})") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}: must be a YAML mapping of scenario keys")
    return data


def scenario_source(ref: str) -> tuple[dict, str]:
    """The raw mapping of a scenario given as a path or a preset name, and where it came from."""
    p = Path(ref)
    # a file is used as such; a preset name wins over a directory of the same name (`sdhs run
    # paper` from a folder that holds results/paper-like entries)
    if p.suffix in (".yaml", ".yml") or p.is_file() or (p.exists() and ref not in preset_names()):
        if not p.is_file():
            raise ScenarioError(f"scenario: file {ref} not found")
        return _read_yaml(p.read_text(), str(p)), str(p)
    return _read_yaml(preset_text(ref), f"preset {ref}"), f"preset {ref}"


def apply_overrides(data: dict, sets: list[str]) -> dict:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a raw scenario mapping."""
    for item in sets:
        if "=" not in item:
            raise ScenarioError(f"--set: expected key.path=value (got {item!r})")
        key, _, raw = item.partition("=")
        parts = [k for k in key.strip().split(".") if k]
        if not parts:
            raise ScenarioError(f"--set: empty key in {item!r}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ScenarioError(f"--set {key}: value {raw!r} is not valid YAML") from None
        node: Any = data
        for k in parts[:-1]:
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {key}: {k} is not a section")
            node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ScenarioError(f"--set {key}: {parts[-2]} is not a section")
        node[parts[-1]] = value
    return data


def format_validation_error(e: ValidationError) -> str:
    """One line: the first error's field path and message (an unknown key first: a typo'd key
    also makes its intended field look missing)."""
    errors = e.errors()
    err = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    # (tags in parentheses name the member of a tagged union, not a key)
    parts = [str(x) for x in err["loc"] if not str(x).startswith(("function-", "("))]
    if len(parts) > 1 and parts[0] == "mechanism":  # drop the discriminated union's tag
        parts.pop(1)
    loc = ".".join(parts)
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    more = f" (and {len(e.errors()) - 1} more)" if len(e.errors()) > 1 else ""
    got = err.get("input")
    got_s = ""
    if err["type"] not in ("missing", "extra_forbidden") and not isinstance(got, (dict, list)):
        got_s = f" (got {got!r})"
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    if loc and msg.startswith(loc.split(".")[0] + "."):  # the validator already named the full path
        return f"{msg}{got_s}{more}"
    return f"{loc or 'scenario'}: {msg}{got_s}{more}"


def validate_scenario(data: dict) -> Scenario:
    """The Scenario of a raw mapping; ScenarioError (one line, the first bad field) if it is invalid."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        raise ScenarioError(format_validation_error(e)) from None


def load_scenario(ref: str, sets: list[str] | None = None) -> Scenario:
    """The validated Scenario of a YAML path or preset name ``ref``, with the ``key.path=value``
    overrides ``sets`` applied; ScenarioError if the file, a preset, an override or the result is bad."""
    data, _ = scenario_source(ref)
    return validate_scenario(apply_overrides(data, list(sets or [])))


def scenario_yaml(s: Scenario) -> str:
    """The resolved scenario as YAML (every default written out)."""
    return yaml.dump(s.model_dump(mode="json"), Dumper=_DUMPER, sort_keys=False, default_flow_style=None, width=100)


# libyaml's emitter when PyYAML has it (the same text, twenty times faster: a campaign builds a model
# per run and each model keeps its scenario's YAML), else PyYAML's own
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
