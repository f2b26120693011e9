"""`beips router`: a Zenoh router (a Python session) for a bench spread over machines."""
from __future__ import annotations

HELP = "run a Zenoh router for a bench spread over machines (TLS + user/password + access control)"
DESCRIPTION = """\
Run a Zenoh router from a zenoh 1.x JSON5 configuration file: one per machine of a bench spread over
machines. The bench nodes of the machine connect to it as clients on tcp/127.0.0.1; the routers join each
other over mutual TLS with user/password authentication, and their access control lets each node publish
only under its own source tag (docs/security.md).

The configuration is refused, with one line naming the file and the key, when zenoh refuses it or when
its mode is not "router", multicast scouting is not switched off, a certificate or user file is missing,
or a plain (unencrypted) endpoint is not on loopback. Prints where it listens and every session that
comes or goes; stops cleanly on Ctrl-C or SIGTERM.

--example-config prints the configuration of one machine (with, as comments, the files it needs and the
command line of each of its nodes) instead of running a router.

examples:
  beips router --example-config --host hil-a --nodes PLANT --peer hil-b=CONV_CTRL,CHG_CTRL,DRV1_CTRL,DRV2_CTRL \\
      --listen tls/192.168.10.1:7448 > router.json5
  beips router --example-config --host hil-b --nodes CONV_CTRL,CHG_CTRL,DRV1_CTRL,DRV2_CTRL --peer hil-a=PLANT \\
      --connect tls/192.168.10.1:7448 > router.json5
  beips router --config router.json5                                        # on hil-a
  beips router --config router.json5 --user hil-b --password-file /etc/beips/hil-b.pw   # on hil-b
"""

DEFAULT_LOG = "warn"


def add_arguments(p) -> None:
    p.add_argument("--config", metavar="FILE", help="zenoh 1.x JSON5 configuration of the router")
    p.add_argument("--user", metavar="NAME",
                   help="the router's own user name towards the routers it connects to (its machine name)")
    p.add_argument("--password-file", metavar="FILE",
                   help="that user's password, read from FILE so that it stays out of the configuration")
    p.add_argument("--log", default=DEFAULT_LOG, metavar="FILTER",
                   help="zenoh's log filter (RUST_LOG syntax; the RUST_LOG environment variable wins), e.g. "
                        "'warn,zenoh_transport=debug' to see refused credentials; default warn")
    g = p.add_argument_group("--example-config: print the configuration of one machine")
    g.add_argument("--example-config", action="store_true", help="print a configuration instead of running")
    g.add_argument("--host", metavar="NAME", help="this machine's name (its certificate CN and router user)")
    g.add_argument("--nodes", metavar="TAGS", help="its bench nodes, comma-separated source tags (e.g. PLANT)")
    g.add_argument("--peer", action="append", default=[], metavar="NAME=TAGS",
                   help="another machine and its nodes' tags (repeatable)")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="TLS endpoint the other machines connect to, e.g. tls/192.168.10.1:7448 (repeatable)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another machine's TLS endpoint, e.g. tls/192.168.10.1:7448 (repeatable)")
    g.add_argument("--port", type=int, default=7447, help="loopback port for the bench nodes (default 7447)")
    g.add_argument("--dir", default="/etc/beips", help="directory of certificates and credentials "
                                                      "(default /etc/beips)")
    g.add_argument("--channel", default="bench", help="bench channel (default bench)")


def _example(args) -> int:
    import sys

    from rt.bench.multihost import render, router_config
    if not args.host or not args.nodes:
        print("beips router: --example-config needs --host NAME and --nodes TAGS", file=sys.stderr)
        return 2
    peers = {}
    for spec in args.peer:
        name, sep, tags = spec.partition("=")
        if not sep or not name or not tags:
            print(f"beips router: --peer {spec!r}: use NAME=TAG,TAG,...", file=sys.stderr)
            return 2
        peers[name] = [t for t in tags.split(",") if t]
    nodes = [t for t in args.nodes.split(",") if t]
    if not 1 <= args.port <= 65535:
        print(f"beips router: --port {args.port} outside 1..65535", file=sys.stderr)
        return 2
    try:
        cfg = router_config(args.host, nodes, peers, args.listen, args.connect, port=args.port,
                            directory=args.dir, channel=args.channel)
    except ValueError as exc:
        print(f"beips router: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(render(cfg, args.host, nodes, port=args.port, directory=args.dir, channel=args.channel))
    return 0


def run(args) -> int:
    import signal
    import sys
    import time

    if args.example_config:
        return _example(args)
    if not args.config:
        print("beips router: give --config FILE (or --example-config to print one)", file=sys.stderr)
        return 2
    import zenoh

    from rt.bus.zenoh.router import Router, RouterConfigError, load_config
    try:
        rc = load_config(args.config, args.user, args.password_file)
    except RouterConfigError as exc:
        print(f"beips router: {exc}", file=sys.stderr)
        return 2
    zenoh.init_log_from_env_or(args.log)
    stop: list[int] = []
    old = {s: signal.signal(s, lambda signum, _frame: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        router = Router(rc)
    except RouterConfigError as exc:
        print(f"beips router: {exc}", file=sys.stderr)
        return 1
    try:
        print(f"[router] {router.zid} listening on {', '.join(rc.listen)}"
              + (f"; connecting to {', '.join(rc.connect)}" if rc.connect else ""), flush=True)
        while not stop:
            for line in router.events():
                print(f"[router] {line}", flush=True)
            time.sleep(0.2)
    finally:
        router.close()
        for s, h in old.items():
            signal.signal(s, h)
    print("[router] stopped", flush=True)
    return 0
