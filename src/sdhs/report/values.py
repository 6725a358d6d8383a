"""Numbers as the reports show them: finite floats or nothing, JSON-safe values."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def number(v) -> float | None:
    """v as a finite float, else None (JSON null, strings, NaN, booleans)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def json_safe(obj):
    """obj with numpy scalars/arrays made plain and every non-finite float replaced by None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [json_safe(v) for v in obj.tolist()]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj
