"""The paper's units as pure compiled tick kernels on (Model, Data): the DCU, the SCU and the simulated docking simulator (rig)."""
