"""The runtime: everything that owns a socket, a timer or a process around the pure plant and controllers.

Rooms, top to bottom; a module may import from its own room and from the rooms below it, never from a
room above or beside it (tests/unit/rt/test_layers.py checks it, and that no room has a cycle inside):

    rt.cli        the `beips` command line: one module per command
    rt.bench      the processes of a run: launcher, supervision, test bench, in-process bench, multi-host
    rt.offline    the offline world: runner, plots, checks and validation, replay, calibration, studies, export
    rt.fmi        FMUs: the importer (an FMU as a controller node), the plant FMU (core, slave, export)
    rt.nodes      the bus nodes: the plant node (plant/) and the controller nodes (ctrl/)
    rt.telemetry  the observer: frames to Rerun
    rt.config     the configuration of every process (plant, controller, run) and its option tables
    rt.contract   the controller <-> plant contract: the wiring tables, the adapter, the registry
    rt.faults     fault injection: kinds, scenario files, the injector, process faults
    rt.control    the control plane: the key beips/control/<channel>, its server and client
    rt.summary    the energy accounting of a run and its summary
    rt.timing     the fixed-step loop, the lockstep protocol, real-time process knobs
    rt.frames     frames <-> signals: the DBC database, the codec, end-to-end protection
    rt.bus        transports: bus URLs, the zenoh python-can interface, the gateway, the CAN log recorder
    rt.base       the checks of user input, the bounded file loaders, parameter sets, the progress bar

Rooms on one line of docs/architecture.md are siblings and do not import each other (bench/offline,
nodes/telemetry, contract/faults/control/summary). Everything in `rt` may import `plant`, `controllers` and
`dbc`; those never import `rt`.

Output: modules below `rt.cli` report diagnostics through `logging` (the CLI shows them on stderr as
`name: message`) and return results; `rt.cli` prints results, and the launcher's and supervisor's
progress lines go through the `echo` callable they are given.
"""
