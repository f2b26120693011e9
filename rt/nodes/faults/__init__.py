"""Fault injection: one mechanism for the in-process API, the test API (rt/run/testbench.py), scenario
files with timed events and the CLI (`beips fault ...`, carried over a Zenoh control key).

    spec.py      the kinds, Fault, validate / make_fault, load_scenario (scenario files)
    injector.py  FaultInjector: holds faults, applied by the plant node every step
    control.py   the Zenoh control key (ControlServer, send_control) and the `kill` process hooks

The kinds, their fields, the scenario file format and what detects each fault are described for users
in docs/faults.md. Import from here: `from rt.nodes import faults; faults.for_bench(bench)`.
"""
from rt.nodes.faults.control import (CONTROL_KEY, ControlServer, bench_killer, control_key, for_bench,
                                     pidfile_killer, send_control, zenoh_client_config)
from rt.nodes.faults.injector import FaultInjector
from rt.nodes.faults.spec import (BUS_KINDS, FIELDS, KINDS, NEVER_DROPPED, PLANT_KINDS, PROCESS_KINDS,
                                  SIGNAL_KINDS, Fault, FaultSpecError, load_scenario, make_fault, validate)

__all__ = [
    "BUS_KINDS", "CONTROL_KEY", "FIELDS", "KINDS", "NEVER_DROPPED", "PLANT_KINDS", "PROCESS_KINDS", "SIGNAL_KINDS",
    "ControlServer", "Fault", "FaultInjector", "FaultSpecError", "bench_killer", "control_key", "for_bench",
    "load_scenario", "make_fault", "pidfile_killer", "send_control", "validate", "zenoh_client_config",
]
