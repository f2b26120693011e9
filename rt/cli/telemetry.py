"""`beips telemetry`: the bus-sniffing Rerun telemetry node."""
from __future__ import annotations

HELP = "decode the bus and log it to Rerun (.rrd file, desktop viewer, web viewer on 127.0.0.1)"
DESCRIPTION = """\
Listen to a CAN bus (never sending), decode every frame with dbc/klitsa_daq.dbc and dbc/beips_hil.dbc,
and log it to Rerun with batched columnar logging on a `sim_time` timeline (SimClock, or Plant_Timing
without SimClock) and a `wall_time` timeline. A default blueprint (power flow, battery, DC bus, drives,
thrusters, vessel track, plant timing, faults) is sent with the recording.

Sinks (any combination; at least one):
  --save FILE.rrd      write a recording file (valid after SIGINT/SIGTERM: the node flushes and closes it;
                       written without footer (constant memory) and compacted with its footer added
                       at exit by `rerun rrd optimize` (--no-optimize skips that; --footer writes it live;
                       a second SIGINT/SIGTERM stops at once, without the compaction))
  --spawn              start the desktop viewer (needs DISPLAY or WAYLAND_DISPLAY), bound to 127.0.0.1
  --connect URL        stream to a running viewer/server, e.g. rerun+http://127.0.0.1:9876/proxy
  --serve              host the web viewer (--web-port, default 9090) and a gRPC server (--grpc-port,
                       default 9876), both on 127.0.0.1 only; open the printed URL in a browser
Without any sink option: --spawn if a display exists, else an error.

Rerun analytics are switched off for the viewer/server processes (see rt.telemetry.sinks.analytics_off_env).
"""


def add_arguments(parser) -> None:
    parser.add_argument("--bus", required=True,
                        help="bus URL, e.g. zenoh:bench, socketcan:vcan0, virtual:x; on a bench's zenoh bus, "
                             "'&stream=log' reads the plant's batched log stream (the same frames, far fewer "
                             "Zenoh samples; what `beips run` does)")
    parser.add_argument("--save", metavar="FILE.rrd", help="save the recording to this .rrd file")
    parser.add_argument("--spawn", action="store_true", help="spawn the desktop Rerun viewer")
    parser.add_argument("--connect", metavar="URL", help="connect to a running viewer (rerun+http://HOST:PORT/proxy)")
    parser.add_argument("--serve", action="store_true", help="serve the web viewer and gRPC on 127.0.0.1")
    parser.add_argument("--web-port", type=int, default=9090, help="web viewer HTTP port for --serve (9090)")
    parser.add_argument("--grpc-port", type=int, default=9876, help="gRPC port for --serve (9876)")
    parser.add_argument("--viewer-port", type=int, default=9876, help="gRPC port of the --spawn viewer (9876)")
    parser.add_argument("--flush-hz", type=float, default=4.0,
                        help="send_columns batches per second (4); one per second while frames come faster than "
                             "twice the bench's real-time rate (a fast lockstep run)")
    parser.add_argument("--track-hz", type=float, default=1.0, help="vessel track segments per sim second (1)")
    parser.add_argument("--server-memory-limit", default="1GiB", help="--serve gRPC buffer for late viewers")
    parser.add_argument("--footer", action="store_true",
                        help="write the .rrd footer/manifest while recording (memory grows ~50 MB/min: "
                             "short runs only; default off)")
    parser.add_argument("--no-optimize", action="store_true",
                        help="at exit, do not compact the .rrd and add its footer (`rerun rrd optimize`, about "
                             "0.1 s per MB; without it the file has no footer: `rerun rrd verify --check-footers false` checks "
                             "it)")
    parser.add_argument("--app-id", default="beips", help="Rerun application id (beips)")
    parser.add_argument("--recording-id", default=None, help="Rerun recording id (default: random)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--events", metavar="FILE.jsonl", default=None,
                        help="also log the lines of a plant's side file (can.events.jsonl in a record directory: "
                             "live parameter and helm changes) under /log/events; `beips run` passes its own")
    parser.add_argument("--stats", action="store_true",
                        help="print the node counters as JSON at exit (one line; `time_use`: where its time went)")
    from rt.config.options import add_priority_argument
    add_priority_argument(parser, "`beips run` gives it the plant's and the controllers' priority, so that it "
                                  "keeps up with a lockstep run (at normal priority it would only get what they "
                                  "leave). Default 0: normal priority")


def run(args) -> int:
    import sys

    from rt.base.check import ConfigError, check_number
    from rt.timing.realtime import run_at_priority
    try:
        check_number(args.duration, "--duration", 0.0, lo_open=True, unit="s")
    except ConfigError as exc:
        print(f"beips telemetry: {exc}", file=sys.stderr)
        return 2
    # before Rerun and the bus start their threads: they then run at that priority too
    return run_at_priority("beips telemetry", args.rt_priority, lambda rt: _run(args))


class _Held:
    """What a telemetry run holds, for its clean-up: the recording, its sinks, the node, the old handlers."""

    def __init__(self, rec, old):
        self.rec, self.old, self.sinks, self.node = rec, old, None, None


def _run(args) -> int:
    import os
    import signal
    import threading

    from rt.telemetry.sinks import analytics_off_env

    os.environ.update(analytics_off_env())          # before rerun is imported
    # the footerless live .rrd is intended (optimized at exit): silence the SDK's warning about it
    os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")
    import rerun  # noqa: F401

    from rt.telemetry.sinks import new_recording
    stop = threading.Event()
    signalled: list[int] = []

    def _on_signal(signum, _frame):
        signalled.append(signum)
        if len(signalled) == 1:  # (a re-entrant Event.set from a second signal would deadlock)
            stop.set()

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    held = _Held(new_recording(args.app_id, args.recording_id), old)
    rc = 0
    try:
        rc = _listen(args, held, stop)
    finally:
        # "at once": a second signal, one of them SIGINT (the launcher's Ctrl-C, a user's second Ctrl-C).
        # SIGTERM twice is no hurry: PR_SET_PDEATHSIG repeats it as the dying launcher's threads exit
        end = _finish(args, held, hurry=lambda: len(signalled) > 1 and signal.SIGINT in signalled)
    return rc or end


def _listen(args, held: _Held, stop) -> int:
    """Open the sinks and the node, and log until stopped (a signal, --duration, a dead listener); the
    exit status."""
    import sys
    import time

    from rt.bus.urls import BusOpenError, BusURLError
    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import has_display, open_sinks
    spawn = args.spawn
    if not (args.save or args.spawn or args.connect or args.serve):
        if not has_display():
            print("beips telemetry: no sink given and no display: use --save FILE.rrd, --serve (web viewer "
                  "on 127.0.0.1), --connect URL or --spawn", file=sys.stderr)
            return 2
        spawn = True
    try:
        held.sinks = sinks = open_sinks(held.rec, save=args.save, spawn=spawn, connect=args.connect,
                                        serve=args.serve, web_port=args.web_port, grpc_port=args.grpc_port,
                                        viewer_port=args.viewer_port, server_memory_limit=args.server_memory_limit,
                                        write_footer=args.footer)
    except (OSError, RuntimeError, TimeoutError) as exc:
        print(f"beips telemetry: cannot open the Rerun sink: {exc}", file=sys.stderr)
        return 1
    for m in sinks.messages:
        print(f"beips telemetry: {m}", file=sys.stderr, flush=True)
    if not (sinks.save or sinks.grpc_url):
        print("beips telemetry: no usable sink", file=sys.stderr)
        return 2
    try:
        held.node = node = TelemetryNode(args.bus, held.rec, flush_hz=args.flush_hz, track_hz=args.track_hz,
                                         events_file=args.events)
    except (BusURLError, BusOpenError) as exc:
        print(f"beips telemetry: {exc}", file=sys.stderr)
        return 2
    node.start()
    print(f"beips telemetry: listening on {args.bus}" + (f", saving to {sinks.save}" if sinks.save else ""),
          file=sys.stderr, flush=True)
    end = None if args.duration is None else time.monotonic() + args.duration     # checked in run()
    while not stop.is_set():
        if end is not None and time.monotonic() >= end:
            break
        if node.error is not None or (node._thread is not None and not node._thread.is_alive()):
            print(f"beips telemetry: listener died: {node.error!r}", file=sys.stderr)
            break
        stop.wait(0.2)
    return 0


def _finish(args, held: _Held, *, hurry) -> int:
    """Stop the node (frames still queued are logged), close the recording - a .rrd deleted meanwhile is put
    back, one that could not be written (a full disk) is said in one line - and compact it, unless the node
    was stopped twice with a SIGINT among them (`hurry()`: the launcher's Ctrl-C sends SIGTERM and SIGINT),
    which means at once. The
    exit status (rt.base.storage.EXIT_STORAGE if the recording could not be written)."""
    import json
    import signal
    import sys

    from rt.base.storage import EXIT_STORAGE, restore_deleted
    rc = 0
    if held.node is not None:
        # frames still queued (a reader that fell behind has up to the transport's buffers, ~10 MB, of
        # the log stream waiting) are logged too: until the bus is quiet for 0.5 s, at most 120 s
        st = held.node.stop(drain_s=0.5 if hurry() else 120.0, quiet_s=0.5)
        if args.stats:
            print(json.dumps(st), flush=True)          # one line (the launcher reads its time_use)
        print(f"beips telemetry: {st['frames']} frames, {st['decoded']} decoded, {st['errors']} "
              f"undecodable, {st['rows']} rows, {st['flushes']} flushes", file=sys.stderr)
    save = held.sinks.save if held.sinks is not None else None
    try:
        held.rec.flush(timeout_sec=2.0 if hurry() else 10.0)
    except RuntimeError as exc:      # the SDK's file writer stopped: the disk is full, a file-size limit
        print(f"beips telemetry: {save or 'the recording'}: the writer stopped ({exc}: a full disk or a "
              f"file-size limit); what it wrote before stays readable", file=sys.stderr)
        rc = EXIT_STORAGE
    finally:
        if save and restore_deleted(save):
            print(f"beips telemetry: {save} was deleted while recording: put back", file=sys.stderr)
        held.rec.disconnect()
        if held.sinks is not None:
            held.sinks.close()
        for s, h in held.old.items():
            signal.signal(s, h)
    if not args.no_optimize and save and rc == 0:
        if hurry():
            print("beips telemetry: stopped twice: not compacting (the unoptimized file is kept)", file=sys.stderr)
        else:
            _optimize(save)
    return rc


def _optimize(path: str) -> None:
    """Compact the recording and add its footer, saying so (an LP1 run's file takes about a minute);
    SIGTERM/SIGINT meanwhile stop the compaction and keep the valid, unoptimized file."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from rt.telemetry.sinks import optimize_budget_s, optimize_rrd

    busy = [True]

    def _interrupt(signum, _frame):
        if busy[0]:                   # only while rerun runs: optimize_rrd then kills it, removes its output
            raise KeyboardInterrupt

    mb = os.path.getsize(path) / 1e6 if os.path.exists(path) else 0.0
    print(f"beips telemetry: compacting {path} ({mb:.0f} MB; `rerun rrd optimize`, allowing "
          f"{optimize_budget_s(path):.0f} s)", file=sys.stderr, flush=True)
    old = {s: signal.signal(s, _interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    try:
        try:
            optimize_rrd(path)
        finally:
            busy[0] = False
        print(f"beips telemetry: compacted in {time.monotonic() - t0:.0f} s to "
              f"{os.path.getsize(path) / 1e6:.0f} MB", file=sys.stderr)
    except (OSError, RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"beips telemetry: {exc} (the unoptimized file is kept)", file=sys.stderr)
    except KeyboardInterrupt:
        print("beips telemetry: compaction interrupted (the unoptimized file is kept)", file=sys.stderr)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
