"""The bus nodes: the plant node (the Klitsa plant behind the bus), the controller nodes (a pure
controller of `controllers/` behind the bus, as an ECU), their adapters and registry, the process
configurations of `beips plant` and `beips ctrl`, command supervision, input plausibility and fault
injection.

May import: rt.timing, rt.frames, rt.bus, plant, controllers, dbc. Not rt.telemetry (a sibling).
"""
