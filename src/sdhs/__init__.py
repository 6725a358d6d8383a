"""sdhs: space docking hybrid simulation.

Public API (imported lazily, so that ``import sdhs`` stays fast)::

    from sdhs import load_scenario, build_model, run_ideal
    spec = load_scenario("free-flight-example", ["run.duration=2"])
    result = run_ideal(build_model(spec))
    result.col("p_AB_G_x")
"""

__version__ = "0.1.0"

from sdhs import _kernel_cache

KERNEL_CACHE_DIR = _kernel_cache.configure()

_LAZY = {
    "load_scenario": "sdhs.config.loader",
    "validate_scenario": "sdhs.config.loader",
    "ScenarioError": "sdhs.config.loader",
    "Scenario": "sdhs.config.scenario",
    "build_model": "sdhs.model",
    "make_data": "sdhs.model",
    "Model": "sdhs.model",
    "Data": "sdhs.model",
    "ModelError": "sdhs.model",
    "run_ideal": "sdhs.loops.ideal",
    "run_hil": "sdhs.loops.hil",
    "RunResult": "sdhs.loops.result",
    "summarize": "sdhs.loops.summary",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sdhs' has no attribute {name!r}")


__all__ = sorted(_LAZY)
