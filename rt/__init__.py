"""The runtime: everything that owns a socket, a timer or a process around the pure plant and controllers.

Layers, top to bottom; a module may import from its own room and from the rooms below it, never from a
room above (tests/unit/rt/test_layers.py checks it):

    rt.cli        the `beips` command line: one module per command
    rt.run        orchestration: the launcher, process supervision, the test bench, the offline runner,
                  summaries and plots
    rt.nodes      the bus nodes: the plant node, the controller nodes and their adapters, command
                  supervision, plausibility, fault injection
    rt.telemetry  the observer: frames to Rerun
    rt.timing     the fixed-step loop, the lockstep protocol, real-time process knobs
    rt.frames     frames <-> signals: the DBC database, the codec, end-to-end protection
    rt.bus        transports: bus URLs, the zenoh python-can interface, the gateway, the CAN log recorder

`rt.nodes` and `rt.telemetry` are siblings: neither imports the other. Everything in `rt` may import
`plant`, `controllers` and `dbc`; those never import `rt`.

Output: modules below `rt.cli` report diagnostics through `logging` (the CLI shows them on stderr as
`name: message`) and return results; `rt.cli` prints results, and the launcher's and supervisor's
progress lines go through the `echo` callable they are given.
"""
