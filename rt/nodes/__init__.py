"""The bus nodes, one subpackage each: the plant node (`plant/`: the Klitsa plant behind the bus, its
command supervision, status frames, monitors, live parameters) and the controller nodes (`ctrl/`: a
controller behind the bus by its contract, as an ECU, with input plausibility). What both use: the check
of who may send what (`identity`).

May import: rt.config, rt.contract, rt.faults, rt.control, rt.summary, rt.timing, rt.frames, rt.bus,
rt.base, plant, controllers, dbc. Not rt.telemetry (a sibling).
"""
