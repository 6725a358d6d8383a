"""Model (every constant) and Data (every mutable thing): :func:`build_model`, :func:`make_data`."""

from sdhs.model.build import ModelError, build_model, has_hil, paper_state_from_exact, platform_of, scenario_of, sensor_of
from sdhs.model.model import Data, Model, make_data

__all__ = [
    "Data",
    "Model",
    "ModelError",
    "build_model",
    "has_hil",
    "make_data",
    "paper_state_from_exact",
    "platform_of",
    "scenario_of",
    "sensor_of",
]
