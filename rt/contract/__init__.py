"""The controller <-> plant contract: one table per controller of which plant output feeds which
controller input and which command signal drives which plant input (`wiring`), the adapter that puts a
pure controller behind the bus by its table (`adapters`) and the built-in controller nodes (`registry`).
Every path that connects a controller to the plant reads these tables: the controller nodes, the plant
node's command application, the offline runner, the FMU importer.

May import: rt.timing, rt.frames, rt.bus, rt.base, plant, controllers, dbc.
"""
