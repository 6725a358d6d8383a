import copy

import pytest

pytest_plugins = ["host_stalls", "pytester"]

FREE_FLIGHT = {
    "name": "t",
    "run": {"duration": 10.0, "step": 0.001, "model": "exact", "integrator": "rk4"},
    "active": {
        "mass": 13000.0,
        "inertia": [[1.0e5, 2.0e3, -1.5e3], [2.0e3, 1.2e5, 1.0e3], [-1.5e3, 1.0e3, 0.9e5]],
        "initial": {"p_N": [0, 0, 0], "v_N": [0, 0, 0], "q_N": [1, 0, 0, 0], "w_B": [0.01, -0.02, 0.03]},
    },
    "passive": {
        "mass": 1300.0,
        "inertia": [[800, 20, -15], [20, 1100, 10], [-15, 10, 1300]],
        "initial": {"p_N": [5.0, 0.2, -0.1], "v_N": [-0.05, 0.003, 0.001], "q_N": [1, 0, 0, 0], "w_B": [-0.004, 0.002, 0.001]},
    },
    "mechanism": {
        "type": "link", "attach_active": [1.0, 0.0, 0.0], "attach_passive": [-0.5, 0.05, 0.0],
        "stiffness": 2000.0, "damping": 150.0, "rest_length": 2.5,
    },
}


@pytest.fixture
def free_flight():
    """The free-flight example scenario as a mapping (a fresh copy per test)."""
    return copy.deepcopy(FREE_FLIGHT)
