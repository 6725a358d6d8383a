"""sdhs inside other tools: the DCU and the full-digital docking as FMI 2.0 co-simulation units.

:func:`sdhs.fmi.export.export_fmu` (``sdhs fmu export``) writes the FMU; the slaves it holds are
:mod:`sdhs.fmi.slaves`; the variables (names, units, descriptions from the telemetry layout and
the scenario schema) :mod:`sdhs.fmi.variables`. docs/fmi.md has the rest.
"""
