"""`beips param`: show or change the live plant parameters of a running bench over the Zenoh control key."""
from __future__ import annotations

import json
import sys

HELP = "show or change the live plant parameters (hotel, charger, converter, drive, protection) of a running bench"
DESCRIPTION = """\
Show the parameters that can change while a bench runs (`get`: value, unit, allowed range, source) or change
them (`set KEY=VALUE ...`, from the next step on). Structural parameters (string counts, capacities, tables,
machine constants) and the controllers' parameters stay as the run started. Each value is checked here and
again by the plant against the key's range; a refused change leaves everything as it was (exit status 2).
A change is written into the fault log (summary.json `faults.log`), the applied parameters (summary.json
`params.changed`, source "live: beips param set at t = ... s") and the CAN log's side file
`can.events.jsonl` in the record directory. Uses the same control key and endpoint as `beips fault` and
`beips helm` (`beips run` prints it). The keys, ranges and reasons: docs/running.md.

examples:
  beips param --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token get
  beips param --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token get charger.p_max hotel.load_scale
  beips param --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token set charger.p_max=1.5e6
  beips param --bus-control tcp/127.0.0.1:7447 --token-file RUN/control.token \\
      set hotel.load_scale=2 environment.current_speed=0.25
"""


def add_arguments(p) -> None:
    from rt.control.client import add_arguments
    add_arguments(p)
    p.add_argument("--json", action="store_true", help="print the plant's answer as JSON (full sources)")
    sub = p.add_subparsers(dest="op", metavar="OP")
    g = sub.add_parser("get", help="the live parameters (all, or KEY ...) with value, unit, range, source (default)")
    g.add_argument("keys", nargs="*", metavar="KEY")
    s = sub.add_parser("set", help="change live parameters: KEY=VALUE ...")
    s.add_argument("values", nargs="+", metavar="KEY=VALUE")


def _values(items: list[str]) -> dict | str:
    """{key: number} from KEY=VALUE items, each checked against the live registry; or why not (one line)."""
    from rt.base.check import assignments
    from rt.nodes.plant.live_params import LIVE, LiveParamError, _klitsa, base_value, check, unknown_key
    vals = assignments(items, "KEY=NUMBER, e.g. charger.p_max=1.5e6")
    if isinstance(vals, str):
        return vals
    out = {}
    for key, v in vals.items():
        if key not in LIVE:
            return unknown_key(key)
        try:
            out[key] = check(key, v, base_value(_klitsa(), key))
        except LiveParamError as exc:
            return str(exc)
    return out


def _table(rows: list[dict]) -> str:
    def val(r):
        s = f"{r['value']:g}"
        return s + (f" -> {r['pending']:g} (next step)" if "pending" in r else "")
    w = [max(len(x) for x in col) for col in zip(*([r["key"], val(r), r["unit"], r["range"]] for r in rows))]
    out = []
    for r in rows:
        src = r["source"] if len(r["source"]) <= 70 else r["source"][:67] + "..."
        out.append(f"{r['key']:<{w[0]}}  {val(r):>{w[1]}}  {r['unit']:<{w[2]}}  {r['range']:<{w[3]}}  {src}")
    return "\n".join(out)


def run(args) -> int:
    from rt.control.client import endpoint_error, request
    from rt.nodes.plant.live_params import LIVE, unknown_key
    why = endpoint_error(args)
    cmd: dict = {"op": "param"}
    if args.op == "set":
        vals = _values(args.values)
        if isinstance(vals, str):
            why = why or vals
        else:
            cmd["set"] = vals
    else:
        keys = getattr(args, "keys", None) or []
        bad = [k for k in keys if k not in LIVE]
        if bad:
            why = why or unknown_key(bad[0])
        cmd["get"] = keys
    if why:
        print(f"beips param: {why}", file=sys.stderr)
        return 2
    res = request(args, cmd)
    if not res.get("ok"):
        print(f"beips param: {res.get('error', res)}", file=sys.stderr)
        return 2 if res.get("refused") else 1
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    if args.op == "set":
        print(f"t = {res.get('t', 0.0):.2f} s: from the next step on")
    print(_table(res.get("params") or []))
    return 0
