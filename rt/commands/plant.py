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
    p.add_argument("--bus", default="zenoh:bench", help="bus URL (default zenoh:bench)")
    p.add_argument("--profile", default="LP1", help="LP1, LP2, LP3, day or a profile CSV (default LP1)")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="lockstep")
    p.add_argument("--rate", type=float, default=None,
                   help="plant step rate [Hz] (default 100 in lockstep = 10 ms, 1000 in realtime)")
    p.add_argument("--speed", type=float, default=1.0, help="real-time pacing factor (realtime mode)")
    p.add_argument("--external", nargs="*", default=[], metavar="NODE",
                   help="nodes left to external ECUs: CONV_CTRL CHG_CTRL DRV1_CTRL DRV2_CTRL HELM")
    p.add_argument("--until", type=float, default=None, help="stop at this sim time [s] (default profile end)")
    p.add_argument("--vessel-dynamics", action="store_true", help="integrate the hull instead of prescribing speed")
    p.add_argument("--damping", choices=("revised", "linear"), default="revised")
    p.add_argument("--soc0", type=float, default=1.0)
    p.add_argument("--ack-timeout", type=float, default=5.0,
                   help="lockstep: seconds to wait for a controller's acknowledge before failing (default 5)")
    p.add_argument("--startup-timeout", type=float, default=120.0,
                   help="lockstep: seconds to wait at step 0 for every controller to join (default 120)")
    p.add_argument("--wait-log-reader", type=float, default=0.0, metavar="S",
                   help="zenoh: before the first step wait up to S s for a reader of the plant's log stream "
                        "(`beips telemetry --bus zenoh:...&stream=log`), so that it records from t = 0 "
                        "(the launcher sets this when it starts the telemetry node; default 0: do not wait)")
    p.add_argument("--faults", default=None, metavar="FILE",
                   help="fault scenario (JSON or TOML, timed events; see rt/faults.py)")
    p.add_argument("--overrun", choices=("continue", "skip", "halt"), default="continue",
                   help="realtime overrun policy (default continue)")
    p.add_argument("--record", default=None, metavar="DIR",
                   help="write can.blf, can.log and plant_summary.json into DIR")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run every thread of the process (Zenoh's too) at SCHED_FIFO priority N, 1..99, when "
                        "permitted (root or CAP_SYS_NICE; otherwise reported and ignored). Give the controllers "
                        "the same (`beips ctrl/telemetry --rt-priority N`; `beips run` does): the plant alone at "
                        "SCHED_FIFO slows lockstep down. Default 0: normal priority")
    p.add_argument("--gc", choices=("off", "freeze", "gen0", "disable"), default="off",
                   help="realtime: garbage collector of the loop (freeze: start-up heap frozen, automatic "
                        "collection off, collections in each step's idle time; gen0: automatic gen-0 only; "
                        "default off: Python's own)")
    p.add_argument("--mlock", action="store_true", help="realtime: mlockall the process (when permitted)")
    p.add_argument("--cpus", default=None, metavar="LIST",
                   help="realtime: pin the loop thread to these CPUs, e.g. 1 or 0,1 (when permitted)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--no-summary", action="store_true", help="do not print the summary at the end")


def run(args) -> int:
    from rt import lockstep
    from rt.lockstep import CONTROLLER_NODES
    from rt.plant_node import PlantNodeConfig
    from rt.rtutil import run_at_priority

    known = set(CONTROLLER_NODES) | {"HELM"}
    bad = [n for n in args.external if n not in known]
    if bad:
        print(f"beips plant: unknown --external node(s) {bad}; known: {' '.join(sorted(known))}", file=sys.stderr)
        return 2
    rate = lockstep.plant_rate_hz(args.mode, args.rate)
    if not (1.0 <= rate <= 10000.0):
        print(f"beips plant: --rate {rate} outside 1..10000 Hz", file=sys.stderr)
        return 2
    cfg = PlantNodeConfig(profile=args.profile, dt=1.0 / rate, mode=args.mode, speed=args.speed,
                          external=tuple(args.external),
                          dynamics="1dof" if args.vessel_dynamics else "prescribed", damping=args.damping,
                          soc0=args.soc0, until=args.until, ack_timeout_s=args.ack_timeout,
                          startup_timeout_s=args.startup_timeout, wait_log_s=args.wait_log_reader,
                          faults=args.faults,
                          record_dir=args.record, overrun_policy=args.overrun, progress=not args.no_progress)
    try:
        cpus = tuple(int(c) for c in args.cpus.split(",")) if args.cpus else None
    except ValueError:
        print(f"beips plant: --cpus {args.cpus!r}: give CPU numbers separated by commas, e.g. 0,1", file=sys.stderr)
        return 2
    if args.mode == "lockstep" and (args.gc != "off" or args.mlock or cpus):
        print("beips plant: --gc, --mlock and --cpus apply to the real-time loop (--mode realtime)", file=sys.stderr)
        return 2
    cfg.gc, cfg.lock_memory, cfg.cpus = args.gc, args.mlock, cpus
    return run_at_priority("beips plant", args.rt_priority, lambda rt: _run(args, cfg, rt))


def _run(args, cfg, rt) -> int:
    from rt.busurl import BusURLError, open_bus
    from rt.lockstep import LockstepTimeout
    from rt.plant_node import PlantNode, write_json
    from rt.summary import format_summary
    try:
        bus = open_bus(args.bus)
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
    rc = 0
    try:
        node.run()
    except LockstepTimeout as exc:
        print(f"beips plant: {exc}", file=sys.stderr)
        rc = 3
    finally:
        summary = node.summary()
        summary["timing"]["sched"] = rt.sched_label()
        summary["exit"] = "stopped" if node.stopped else ("lockstep timeout" if rc == 3 else "completed")
        node.close()
        bus.shutdown()
        if args.record:
            write_json(Path(args.record) / "plant_summary.json", summary)
    if not args.no_summary:
        print(format_summary(summary))
    return rc
