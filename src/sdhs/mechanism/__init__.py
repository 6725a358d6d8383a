"""Docking mechanisms between the two bodies: contact laws, plane contact, 6-DOF buffer, probe/cone.

The type registry is :mod:`sdhs.mechanism.types` (code, name, config spec, builder, phases,
end reasons, first-touch search, telemetry columns of each type); the compiled interface is
:mod:`sdhs.mechanism.dispatch` (wrench / update / telemetry, chosen at compile time by the
type of the mechanism's constants); :func:`sdhs.mechanism.types.build` turns a scenario's
mechanism section into its constants; :mod:`sdhs.mechanism.initial_conditions` gives the bodies' initial
states from the paper's docking initial conditions. docs/mechanism.md has the models.
"""
