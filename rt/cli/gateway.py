"""`beips gateway`: forward CAN frames both ways between two buses."""
from __future__ import annotations

HELP = "forward CAN frames both ways between two buses (e.g. a zenoh bench and a real can0)"
DESCRIPTION = """\
Forward CAN frames both ways between bus A and bus B, without echo loops, counting frames per
direction. Bus URLs: socketcan:can0, zenoh:CHANNEL[?connect=...&listen=...&mode=...],
virtual:NAME, or <python-can interface>:<channel>[@bitrate] (e.g. pcan:PCAN_USBBUS1@500000).

examples:
  beips gateway --a zenoh:bench --b socketcan:can0
  beips gateway --a zenoh:bench --b pcan:PCAN_USBBUS1@500000 --filter 0x100-0x1FF,0x300
Stops cleanly on Ctrl-C or SIGTERM and prints the final counts.
"""


def add_arguments(parser) -> None:
    parser.add_argument("--a", required=True, metavar="URL", help="bus A URL")
    parser.add_argument("--b", required=True, metavar="URL", help="bus B URL")
    parser.add_argument("--filter", metavar="IDS", default=None,
                        help="forward only these IDs (both directions): comma list of hex/decimal "
                             "IDs and inclusive ranges, e.g. 0x100-0x1FF,0x300")
    parser.add_argument("--stats-interval", type=float, default=5.0, metavar="S",
                        help="print counts every S seconds (0: only at exit; default 5)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: run until Ctrl-C/SIGTERM)")
    parser.add_argument("--json", action="store_true", help="print counts as JSON lines")


def run(args) -> int:
    import signal
    import sys
    import threading

    from rt.bus.gateway import parse_id_filter
    from rt.bus.urls import BusURLError, parse_bus_url

    try:
        spec_a, spec_b = parse_bus_url(args.a), parse_bus_url(args.b)
        id_filter = parse_id_filter(args.filter)
    except (BusURLError, ValueError) as exc:
        print(f"beips gateway: {exc}", file=sys.stderr)
        return 2
    if args.stats_interval < 0:
        print("beips gateway: --stats-interval must be >= 0", file=sys.stderr)
        return 2
    stop = threading.Event()
    signalled = []

    def on_signal(signum, frame):  # noqa: ARG001
        if signalled:        # re-entrant Event.set from a second signal would deadlock
            return
        signalled.append(signum)
        stop.set()
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _serve(args, spec_a, spec_b, id_filter, stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _serve(args, spec_a, spec_b, id_filter, stop) -> int:
    """Open both buses, forward until `stop` (or --duration), printing the counts every --stats-interval."""
    import json
    import sys
    import time

    from rt.bus.gateway import Gateway
    from rt.bus.urls import open_bus
    bus_a = bus_b = gw = None
    t0 = time.monotonic()

    def emit(final: bool) -> None:
        elapsed = time.monotonic() - t0
        if args.json:
            print(json.dumps({"final": final, "elapsed": round(elapsed, 3), **gw.stats()}), flush=True)
        else:
            print(f"[{elapsed:8.1f} s] {'final: ' if final else ''}{gw.format_stats()}", flush=True)
    try:
        try:
            bus_a = open_bus(spec_a, receive_own_messages=False)
            bus_b = open_bus(spec_b, receive_own_messages=False)
        except Exception as exc:  # a clear message, not a traceback
            print(f"beips gateway: cannot open bus: {exc}", file=sys.stderr)
            return 1
        gw = Gateway(bus_a, bus_b, id_filter=id_filter,
                     on_error=lambda d, e: print(f"gateway {d}: {e}", file=sys.stderr))
        gw.start()
        if not args.json:
            print(f"gateway up: a={spec_a} <-> b={spec_b}" + (f" filter={id_filter}" if id_filter else ""),
                  flush=True)
        else:
            print(json.dumps({"up": True, "a": str(spec_a), "b": str(spec_b),
                              "filter": str(id_filter) if id_filter else None}), flush=True)
        next_stats = t0 + args.stats_interval if args.stats_interval > 0 else float("inf")
        deadline = t0 + args.duration if args.duration is not None else float("inf")
        while not stop.is_set():
            now = time.monotonic()
            if now >= deadline:
                break
            if now >= next_stats:
                emit(False)
                next_stats += args.stats_interval
            stop.wait(max(0.0, min(next_stats, deadline, now + 0.5) - now))
    finally:
        if gw is not None:
            gw.stop()
        for bus in (bus_a, bus_b):
            if bus is not None:
                bus.shutdown()
    emit(True)
    return 0
