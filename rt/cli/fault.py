"""`beips fault`: inject/clear/list faults on a running plant over the Zenoh control key."""
from __future__ import annotations

import json
import sys

HELP = "inject, clear or list faults on a running plant (Zenoh control key)"
DESCRIPTION = """\
Send fault-injection commands to a running plant node over Zenoh (key beips/control/<channel>/faults,
answered by the plant on the endpoint its bus listens on). Kinds (fields and effects: docs/faults.md):

  bus:     drop delay duplicate corrupt bad_crc stop (--message)   bus_off (--node)
  signal:  stuck offset noise (--message --signal --value)   frozen_counter (--message)
  plant:   conv_fail drive_phase azimuth_stuck (--index 1|2)   shore_lost   string_lost [--value N]
  process: kill (--node; the plant process kills it when run by `beips run`)

examples:
  beips fault --bus-control tcp/127.0.0.1:7447 --channel bench inject stop --message Drv1_Cmd --duration 2
  beips fault --bus-control tcp/127.0.0.1:7447 inject conv_fail --index 1
  beips fault --bus-control tcp/127.0.0.1:7447 clear --all
"""


def add_arguments(p) -> None:
    from rt.nodes.faults import KINDS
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


def add_control_arguments(p) -> None:
    """The options every control-key command shares (`beips fault`, `beips helm`)."""
    p.add_argument("--bus-control", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                   help="the plant's Zenoh endpoint (tcp/127.0.0.1:PORT; `beips run` prints it)")
    p.add_argument("--channel", default="bench", help="bus channel name (default bench)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the plant's answer")
    p.add_argument("--wait", type=float, default=30.0, metavar="S",
                   help="keep trying an endpoint that is not reachable yet, or a plant that does not answer yet, "
                        "for up to S seconds (a bench prints its endpoint while it starts; default 30, 0: once)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback endpoint (a bench spread over machines; see the README on TLS)")


def endpoint_error(args) -> str | None:
    """Why the control options cannot be used (one line), or None."""
    ep = args.bus_control
    if "/" not in ep or ":" not in ep:
        return f"--bus-control {ep!r}: expected an endpoint like tcp/127.0.0.1:7447"
    from rt.bus.urls import is_loopback
    if not is_loopback(ep) and not args.allow_remote:
        return (f"--bus-control {ep}: not a loopback endpoint (the bench listens on loopback only; pass "
                "--allow-remote for a TLS bench spread over machines)")
    if not (args.timeout > 0 and args.wait >= 0):
        return "--timeout must be > 0 and --wait >= 0 seconds"
    return None


def assignments(items: list[str], form: str) -> dict | str:
    """{NAME: number} from NAME=NUMBER items (whole numbers as int), or why not (one line naming `form`,
    e.g. "SIGNAL=NUMBER, e.g. Drv1SpeedRef=900")."""
    import math
    out = {}
    for item in items:
        name, eq, text = item.partition("=")
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not eq or not name or not math.isfinite(v):
            return f"{item!r}: expected {form}"
        out[name] = int(v) if v.is_integer() else v
    return out


def run(args) -> int:
    from rt.nodes.faults import send_control
    ep = args.bus_control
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
    res = send_control(ep, args.channel, cmd, timeout_s=args.timeout, wait_s=args.wait)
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
