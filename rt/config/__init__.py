"""The configuration of the bench's processes: one dataclass per `beips` process command (the plant, a
controller, the launcher's run; `processes`) and the option tables they share with the command line
(`options`). Below every room that starts or runs a process, above the rooms whose knowledge it checks.

May import: rt.contract, rt.faults, rt.control, rt.summary, rt.timing, rt.frames, rt.bus, rt.base, plant,
controllers, dbc.
"""
