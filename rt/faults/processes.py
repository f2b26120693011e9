"""Process faults: the hooks that carry out a `kill` fault - under `beips run` (`pidfile_killer`: the
launcher's pids.json) and on the test bench of rt/bench/testbench.py (`bench_killer`, `for_bench`)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from rt.faults.injector import FaultInjector
from rt.faults.spec import Fault, FaultSpecError


def pidfile_killer(path: Path, sig: int | None = None) -> Callable[[Fault], None]:
    """Process hook for a plant run by `beips run`: SIGKILL the node named by the fault, its pid taken from
    the launcher's pids.json (the launcher then reports it and, with --restart, restarts it)."""
    import os
    import signal as _signal

    def kill(f: Fault) -> None:
        pids = json.loads(Path(path).read_text())
        if f.node not in pids:
            raise FaultSpecError(f"kill: no process {f.node!r} in {path} ({', '.join(sorted(pids))})")
        os.kill(int(pids[f.node]), sig or _signal.SIGKILL)
    return kill


def bench_killer(bench, sig: int | None = None) -> Callable[[Fault], None]:
    """Process hook for rt/bench/testbench.py: kill a controller process of the Bench (`bench.sup`)."""
    import signal as _signal

    def kill(f: Fault) -> None:
        p = bench.sup.procs.get(f.node)
        if p is None or p.popen is None:
            raise FaultSpecError(f"kill: the bench runs no process {f.node!r} ({', '.join(bench.sup.procs)})")
        p.popen.send_signal(sig or _signal.SIGKILL)
    return kill


def for_bench(bench) -> FaultInjector:
    """The fault injector of a started Bench's plant, with the process hook wired to its supervisor:
    `inj = faults.for_bench(bench); inj.add("stop", message="Drv1_Cmd", duration=1); inj.add("kill",
    node="DRV1_CTRL")`."""
    if hasattr(bench, "injector"):        # rt.run.testbench.Bench: its kill hook marks the kill as deliberate
        return bench.injector
    inj = bench.plant.fault_injector()
    inj.process_hook = bench_killer(bench)
    return inj
