"""`beips fault`: inject/clear/list faults on a running plant over the Zenoh control key."""
from __future__ import annotations

import json
import sys

HELP = "inject, clear or list faults on a running plant (Zenoh control key)"
DESCRIPTION = """\
Send fault-injection commands to a running plant node over Zenoh (key beips/control/<channel>,
answered by the plant on the endpoint its bus listens on), each with the run's token (--token-file: the
control.token the plant writes into its record directory, readable by its user only; `beips run` prints
the command). Kinds (fields and effects: docs/faults.md):

  bus:     drop delay duplicate corrupt bad_crc stop (--message)   bus_off (--node)
  signal:  stuck offset noise (--message --signal --value)   frozen_counter (--message)
  plant:   conv_fail drive_phase azimuth_stuck (--index 1|2)   shore_lost   string_lost [--value N]
  process: kill (--node; the launcher of `beips run` kills the process it started as that node)

examples:
  beips fault --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token --channel bench \\
      inject stop --message Drv1_Cmd --duration 2
  beips fault --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token inject conv_fail --index 1
  beips fault --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token clear --all
"""


def add_arguments(p) -> None:
    from rt.faults import KINDS
    from rt.control.client import add_arguments as add_control_arguments
    add_control_arguments(p)
    sub = p.add_subparsers(dest="op", metavar="OP", required=True)
    i = sub.add_parser("inject", help="inject a fault")
    i.add_argument("kind", choices=KINDS, metavar="KIND", help=f"one of: {', '.join(KINDS)}")
    i.add_argument("--message")
    i.add_argument("--signal")
    i.add_argument("--node")
    i.add_argument("--index", type=int)
    i.add_argument("--value", type=float)
    i.add_argument("--prob", type=float)
    i.add_argument("--seed", type=int)
    i.add_argument("--bit", type=int)
    i.add_argument("--start", type=float, help="sim time to start (default: now)")
    i.add_argument("--duration", type=float, help="seconds (default: until cleared)")
    c = sub.add_parser("clear", help="end a fault (by id) or all")
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--id", type=int)
    g.add_argument("--all", action="store_true")
    sub.add_parser("list", help="list the faults the plant holds")


def run(args) -> int:
    from rt.control.client import endpoint_error, request
    why = endpoint_error(args)
    if why:
        print(f"beips fault: {why}", file=sys.stderr)
        return 2
    if args.op == "inject":
        cmd = {"op": "inject", "kind": args.kind}
        for k in ("message", "signal", "node", "index", "value", "prob", "seed", "bit", "start", "duration"):
            v = getattr(args, k)
            if v is not None:
                cmd[k] = v
    elif args.op == "clear":
        cmd = {"op": "clear", "id": None if args.all else args.id}
    else:
        cmd = {"op": "list"}
    res = request(args, cmd)
    if not res.get("ok"):
        print(f"beips fault: {res.get('error', res)}", file=sys.stderr)
        return 1
    if args.op == "inject":
        print(f"injected #{res['id']}: {res['fault']}")
    elif args.op == "clear":
        print(f"cleared {res['cleared']} fault(s)")
    else:
        print(json.dumps(res, indent=2, default=str))
    return 0
