"""Shared field types for the scenario schema."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Quat = Annotated[list[float], Field(min_length=4, max_length=4)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]
PosFloat = Annotated[float, Field(gt=0.0)]
NonNegFloat = Annotated[float, Field(ge=0.0)]


class Strict(BaseModel):
    """Base of every schema section: unknown keys are errors, every number is finite (vectors
    and matrices included), values are checked on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


def number_or_word(v, words: tuple, ok, allowed: str):
    """A field that takes a finite number or one of ``words`` (``None`` among them for null):
    the word as it is, else the number as a float (YAML reads 1e3 as a string: parsed here);
    ValueError("must be ``allowed``") if it is neither or ``ok(number)`` is false."""
    if v in words:
        return v
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            pass
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (ok(v) and v < float("inf")):
        raise ValueError(f"must be {allowed}")
    return float(v)

