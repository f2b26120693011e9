"""`beips plant`: the plant process behind the bus."""
from __future__ import annotations

import signal
import sys
from pathlib import Path


HELP = "run the plant process (fixed-step loop, rest-bus, command supervision) on a bus"
DESCRIPTION = """\
Run the Klitsa plant as a node on a bus. Every step it decodes the commands (counter/CRC/timeout checked),
advances the physics and sends every plant message of both DBC files at its DBC cycle time (the thesis DAQ
messages too), plus the helm commands from the profile unless HELM is external.

modes:
  lockstep  deterministic SIL: sends SimClock after each step's status frames and advances only when
            every controller due at that step has acknowledged it (default step 10 ms)
  realtime  fixed-step loop with absolute deadlines at --rate Hz, paced at --speed x real time

examples:
  beips plant --bus zenoh:bench --profile LP1 --mode lockstep
  beips plant --bus socketcan:vcan0 --rate 1000 --mode realtime --external DRV1_CTRL
"""


def add_arguments(p) -> None:
    from rt.config.processes import PlantNodeConfig
    PlantNodeConfig.add_arguments(p)


def run(args) -> int:
    from rt.config.processes import PlantNodeConfig
    from rt.timing.realtime import run_at_priority

    cfg = PlantNodeConfig.from_args(args)     # ConfigError: `beips plant: ...`, exit status 2 (rt/cli/__init__.py)
    return run_at_priority("beips plant", cfg.rt_priority, lambda rt: _run(cfg, rt))


def _run(cfg, rt) -> int:
    from rt.bus.urls import BusURLError, open_bus
    from rt.timing.lockstep import LockstepTimeout
    from rt.nodes.plant.node import PlantNode, write_json
    from rt.summary.render import format_summary
    try:
        bus = open_bus(cfg.bus)
    except (BusURLError, OSError, ValueError) as exc:
        print(f"beips plant: {exc}", file=sys.stderr)
        return 2
    try:
        node = PlantNode(bus, cfg)
    except Exception as exc:  # noqa: BLE001 - bad profile/parameters: report clearly
        bus.shutdown()
        print(f"beips plant: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum, frame):
        node.stop()
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    rc, detail, why = 0, None, "lockstep timeout"
    try:
        node.run()
    except LockstepTimeout as exc:
        print(f"beips plant: {exc}", file=sys.stderr)
        rc, detail = 3, str(exc)
        if getattr(exc, "refused", None):
            why = "join refused"
    finally:
        summary = node.summary()
        summary["timing"]["sched"] = rt.sched_label()
        summary["exit"] = "stopped" if node.stopped else (why if rc == 3 else "completed")
        if detail:
            summary["exit_detail"] = detail          # who did not acknowledge / join, or who was refused
        node.close()
        bus.shutdown()
        if cfg.record_dir:
            write_json(Path(cfg.record_dir) / "plant_summary.json", summary)
    if cfg.print_summary:
        print(format_summary(summary))
    return rc
