"""Fault injection: one mechanism for the in-process API, the test API (rt/bench/testbench.py), scenario
files with timed events and the CLI (`beips fault ...`, carried over the control plane, rt/control).

    spec.py       the kinds, Fault, validate / make_fault, load_scenario (scenario files)
    injector.py   FaultInjector: holds faults, applied by the plant node every step; its `submit` answers
                  the control ops inject, clear and list
    processes.py  the hooks that carry out a `kill` fault (under `beips run`: the launcher's kill channel;
                  on the test bench)

The kinds, their fields, the scenario file format and what detects each fault are described for users
in docs/faults.md. Import from here: `from rt import faults; faults.for_bench(bench)`.

May import: rt.timing, rt.frames, rt.bus, rt.base, plant, dbc.
"""
from rt.faults.injector import FaultInjector
from rt.faults.processes import bench_killer, for_bench, killer_from_env, launcher_killer
from rt.faults.spec import (BUS_KINDS, FIELDS, KINDS, NEVER_DROPPED, PLANT_KINDS, PROCESS_KINDS, SIGNAL_KINDS,
                            Fault, FaultSpecError, load_scenario, make_fault, validate)

OPS = ("inject", "clear", "list")       # the control ops FaultInjector.submit answers
# the fields each takes (rt/control/server.py checks them before the handler; inject: make_fault does)
OP_FIELDS = {"inject": None, "clear": {"id": (int, type(None))}, "list": {}}

__all__ = [
    "BUS_KINDS", "FIELDS", "KINDS", "NEVER_DROPPED", "OPS", "OP_FIELDS", "PLANT_KINDS", "PROCESS_KINDS", "SIGNAL_KINDS",
    "Fault", "FaultInjector", "FaultSpecError", "bench_killer", "for_bench", "load_scenario", "make_fault",
    "killer_from_env", "launcher_killer", "validate",
]
