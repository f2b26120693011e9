"""FMI: FMUs in and out of the bench - the importer that lets a co-simulation FMU play a controller node
(`model`: what an FMU file says; `units`; `instance`: one FMU instance, every type through its own call;
`importer`: the signal map, the checks before a run, `FmuAdapter`; `lsbus`, `lsbus_node`: an FMI-LS-BUS
CAN FMU exchanging frames; `beips ctrl fmu`, `beips run --fmu`), and the plant exported as a native FMU
(`plant_core`: the plant node behind FMI-style variables; `plant_model`: its variables and model
description; `plant_server`: the plant process the FMU's C code starts; `native/`: that C code; `export`:
`beips fmu export`). docs/fmi.md is the user's page.

May import: rt.nodes, rt.config, rt.contract and every room below; plant, controllers, dbc.
"""
