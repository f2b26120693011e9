"""FMI: FMUs in and out of the bench - the importer that lets a co-simulation FMU play a controller node
(`importer`, `beips ctrl fmu`, `beips run --fmu`), and the plant exported as an FMU (`plant_core`: the
plant node behind FMI-style variables; `slave`: its pythonfmu class; `export`: `beips fmu export`).

May import: rt.nodes, rt.config, rt.contract and every room below; plant, controllers, dbc.
"""
