"""`beips helm`: change the built-in HELM's set-points of a running bench over the Zenoh control key."""
from __future__ import annotations

import sys

HELP = "set, clear or show the helm set-points (speed, azimuth, clutch, shore) of a running bench"
DESCRIPTION = """\
Override what the built-in HELM node sends (Helm_Cmd: Drv1SpeedRef Drv2SpeedRef [rpm], Az1Ref Az2Ref [deg],
Clutch1 Clutch2 [0/1]; Helm_ShoreCmd: ShoreConnReq [0/1], ChargeModeReq) while a bench runs, from the next
step on; `clear` gives the set-points back to the load profile. Each value is checked against its DBC
range; a change is written into the plant's fault log (summary.json `faults.log`). Uses the same control
key and endpoint as `beips fault` (`beips run` prints it). Not for a bench whose HELM is external.

examples:
  beips helm --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token set Drv1SpeedRef=900 Drv2SpeedRef=900
  beips helm --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token set Az1Ref=30
  beips helm --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token clear
  beips helm --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token get
"""


def add_arguments(p) -> None:
    from rt.control.client import add_arguments
    add_arguments(p)
    sub = p.add_subparsers(dest="op", metavar="OP", required=True)
    s = sub.add_parser("set", help="override set-points: SIGNAL=VALUE ...")
    s.add_argument("values", nargs="+", metavar="SIGNAL=VALUE")
    sub.add_parser("clear", help="back to the load profile's set-points")
    sub.add_parser("get", help="show the overrides in force")


def run(args) -> int:
    from rt.base.check import assignments
    from rt.control.client import endpoint_error, request
    why = endpoint_error(args)
    cmd: dict = {"op": "helm"}
    if args.op == "set":
        vals = assignments(args.values, "SIGNAL=NUMBER, e.g. Drv1SpeedRef=900")
        if isinstance(vals, str):
            why = why or vals
        else:
            cmd["set"] = vals
    elif args.op == "clear":
        cmd["clear"] = True
    if why:
        print(f"beips helm: {why}", file=sys.stderr)
        return 2
    res = request(args, cmd)
    if not res.get("ok"):
        print(f"beips helm: {res.get('error', res)}", file=sys.stderr)
        return 1
    over = res.get("override") or {}
    print(f"t = {res.get('t', 0.0):.2f} s: " + (", ".join(f"{k} = {v:g}" for k, v in over.items())
                                              if over else "the load profile's set-points"))
    return 0
