"""`beips run`: the bench - plant, controllers and telemetry as separate processes."""
from __future__ import annotations

HELP = "run the bench: plant + controllers (+ telemetry) as separate processes on one bus"
DESCRIPTION = """\
Start the plant, the built-in controllers and (when available) the telemetry node as separate OS
processes on one bus, supervise them, forward Ctrl-C/SIGTERM for a clean shutdown, and write the record:
can.blf and can.log (the CAN log, readable by python-can, cantools and can-utils), telemetry.rrd,
per-process logs, and summary.json (energies per phase vs thesis Table 34, SOC, bus voltage band,
converter switches, charge mode transitions, faults, timing). Exits non-zero if any process failed.

The default bus is a private Zenoh bench on loopback (the plant listens on a free 127.0.0.1 port, the
others connect): nothing to install, no vcan, no router.

examples:
  beips run                                   # LP1 crossing + its berth rapid charge, lockstep
  beips run --profile LP2 --record runs/lp2
  beips run --mode realtime --speed 10 --until 120
  beips run --bus socketcan:vcan0 --external DRV1_CTRL   # your ECU plays drive 1
"""


def add_arguments(p) -> None:
    p.add_argument("--profile", default="LP1", help="LP1, LP2, LP3, day or a profile CSV (default LP1)")
    p.add_argument("--bus", default=None, help="bus URL for every node (default: private Zenoh on loopback)")
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="lockstep")
    p.add_argument("--speed", type=float, default=1.0, help="real-time pacing factor (realtime mode)")
    p.add_argument("--rate", type=float, default=None, help="plant step rate [Hz]")
    p.add_argument("--external", nargs="*", default=[], metavar="NODE",
                   help="leave these nodes to external ECUs: CONV_CTRL CHG_CTRL DRV1_CTRL DRV2_CTRL HELM")
    p.add_argument("--until", type=float, default=None, help="stop at this sim time [s]")
    p.add_argument("--record", default=None, metavar="DIR", help="record directory (default runs/<time>-<profile>)")
    p.add_argument("--no-telemetry", action="store_true", help="do not start the telemetry node")
    p.add_argument("--restart", action="store_true", help="restart a controller process that dies")
    p.add_argument("--ack-timeout", type=float, default=5.0, help="lockstep acknowledge timeout [s]")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="SCHED_FIFO priority of the plant, the built-in controllers and the telemetry node (every "
                        "thread), when permitted - root or CAP_SYS_NICE; otherwise they run at normal priority "
                        "and the summary's timing.sched says why. 0: normal priority. Default 10 (lockstep LP1 "
                        "~1.2x faster on a 2-core box)")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    from rt.launcher import RunConfig, run as launch
    if args.rt_priority is not None and not 0 <= args.rt_priority <= 99:
        import sys
        print(f"beips run: --rt-priority {args.rt_priority} outside 0..99", file=sys.stderr)
        return 2
    cfg = RunConfig(profile=args.profile, bus=args.bus, mode=args.mode, speed=args.speed, rate=args.rate,
                    external=tuple(args.external), record=args.record, until=args.until,
                    telemetry=not args.no_telemetry, restart=args.restart, ack_timeout=args.ack_timeout,
                    progress=not args.no_progress,
                    **({} if args.rt_priority is None else {"rt_priority": args.rt_priority}))
    return launch(cfg)
