#!/usr/bin/env python3
"""Benchmark the telemetry node under the full bus load of both DBC files at N x nominal rates.

    .venv/bin/python tools/bench_telemetry.py --seconds 60            # 5x rates, zenoh, sender process
    .venv/bin/python tools/bench_telemetry.py --seconds 600 --json    # the issue's 10-minute run

A sender process (this file with --sender) sends every message of dbc/klitsa_daq.dbc and
dbc/beips_hil.dbc at `--rate` x its DBC cycle time (GenMsgCycleTime) over `zenoh:` on a loopback port;
this process runs the TelemetryNode (listener thread -> decode -> batched send_columns -> .rrd file) and
reports:

  frames/s sustained   frames the node decoded / wall time of the run
  CPU per frame        time.process_time() of this process (node thread + zenoh + Rerun SDK threads) /
                       frames
  dropped frames       frames sent - frames received, plus alive-counter gaps (codec frames_lost);
                       must be 0
  RSS over time        VmRSS every --sample s; growth over the second half of the run in MB/min

`--bus virtual` runs the sender as a thread in this process instead (CPU then includes the sender).
Exit status 1 if frames were dropped or undecodable.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


# ---------------------------------------------------------------------------------------------------
def _frames_for(codec, m, variants: int = 10) -> list:
    """Pre-encoded frames of message `m`: `variants` x counter period (16) frames, cycled by the sender,
    so alive counters stay continuous and CRCs valid. Values sweep the DBC range; flags stay 0."""
    from rt.frames import database
    cnt = database.counter_signal(m)
    n = variants * (1 << cnt.length) if cnt is not None else variants
    out = []
    for k in range(n):
        vals = {}
        for j, s in enumerate(m.signals):
            if database.is_counter_signal(s.name) or database.is_crc_signal(s.name):
                continue
            lo = s.minimum if s.minimum is not None else 0.0
            hi = s.maximum if s.maximum is not None else 1.0
            if s.choices or s.length == 1 or s.name in ("Fault", "CmdTimeout", "Overrun"):
                v = lo                                   # healthy bus: flags and states constant
            else:
                v = lo + (hi - lo) * (0.5 + 0.4 * math.sin(2 * math.pi * (k / n) + j))
            if s.scale == 1 and s.offset == 0 and not s.is_float:
                v = int(round(v))
            vals[s.name] = v
        out.append(codec.encode(m.name, vals))
    return out


def sender(bus, seconds: float, rate: float, stop: threading.Event | None = None) -> dict:
    """Send every message at rate x nominal for `seconds`. Returns {message: frames sent}."""
    from rt.frames.codec import Codec
    codec = Codec()
    db = codec.db
    sched = []          # [next due, period, name, frames, index]
    t0 = time.monotonic()
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        if not m.cycle_time:
            continue
        period = m.cycle_time / 1000.0 / rate
        frames = None if m.name == "SimClock" else _frames_for(codec, m)
        sched.append([t0, period, m.name, frames, 0])
    sent = {e[2]: 0 for e in sched}
    step = 0
    end = t0 + seconds
    send = bus.send
    while True:
        now = time.monotonic()
        if now >= end or (stop is not None and stop.is_set()):
            break
        nxt = end
        for e in sched:
            while e[0] <= now:
                if e[3] is None:        # SimClock: live, one step per frame
                    f = codec.encode("SimClock", {"StepIndex": step, "SimTime": round(step * 0.01, 4)})
                    step += 1
                else:
                    f = e[3][e[4]]
                    e[4] = (e[4] + 1) % len(e[3])
                send(f)
                sent[e[2]] += 1
                e[0] += e[1]
            nxt = min(nxt, e[0])
        delay = nxt - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return sent


def nominal_rate(rate: float) -> float:
    from rt.frames.database import default_database
    return sum(rate * 1000.0 / m.cycle_time for m in default_database().messages if m.cycle_time)


def _sender_main(args) -> int:
    from rt.bus.urls import open_bus
    bus = open_bus(f"zenoh:{args.chan}?connect=tcp/127.0.0.1:{args.port}")
    try:
        if not bus.wait_for_peers(1, timeout=30):
            print(json.dumps({"error": "no peer"}), flush=True)
            return 1
        sent = sender(bus, args.seconds, args.rate)
        time.sleep(0.5)
    finally:
        bus.shutdown()
    print(json.dumps({"sent": sent}), flush=True)
    return 0


# ---------------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="duration of the load (default 60)")
    ap.add_argument("--rate", type=float, default=5.0, help="multiple of the DBC cycle rates (default 5)")
    ap.add_argument("--bus", choices=("zenoh", "virtual"), default="zenoh")
    ap.add_argument("--flush-hz", type=float, default=4.0)
    ap.add_argument("--sample", type=float, default=5.0, help="RSS sampling period, s (default 5)")
    ap.add_argument("--save", help="keep the recording at this path (default: temporary file, deleted)")
    ap.add_argument("--footer", action="store_true",
                    help="FileSink(write_footer=True): the SDK then keeps a manifest entry per chunk in memory")
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    ap.add_argument("--sender", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--chan", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    from rt.telemetry.sinks import analytics_off_env
    os.environ.update(analytics_off_env())
    os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")
    if args.sender:
        return _sender_main(args)

    import can
    import rerun as rr

    from rt.telemetry.node import TelemetryNode
    from rt.telemetry.sinks import new_recording

    tmpdir = tempfile.TemporaryDirectory(prefix="bench_telemetry_")
    path = args.save or os.path.join(tmpdir.name, "bench.rrd")
    rec = new_recording("beips_bench")
    rec.set_sinks(rr.FileSink(path, write_footer=args.footer))
    expect = nominal_rate(args.rate)
    print(f"load: {expect:.0f} frames/s ({args.rate:g} x nominal, both DBC files) for {args.seconds:g} s "
          f"over {args.bus}", file=sys.stderr)

    sender_proc = sender_thread = None
    sent_box: dict = {}
    if args.bus == "zenoh":
        import socket
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        chan = f"bench_{os.getpid()}"
        from rt.bus.urls import open_bus
        bus = open_bus(f"zenoh:{chan}?listen=tcp/127.0.0.1:{port}")
    else:
        chan = f"bench_{os.getpid()}"
        bus = can.Bus(interface="virtual", channel=chan)
        txbus = can.Bus(interface="virtual", channel=chan)

    node = TelemetryNode(bus, rec, flush_hz=args.flush_hz)
    rss = [(0.0, rss_mb())]
    node.start()
    cpu0, t0 = time.process_time(), time.monotonic()
    if args.bus == "zenoh":
        sender_proc = subprocess.Popen([sys.executable, __file__, "--sender", "--chan", chan, "--port", str(port),
                                        "--seconds", str(args.seconds), "--rate", str(args.rate)],
                                       stdout=subprocess.PIPE, text=True, cwd=ROOT,
                                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    else:
        sender_thread = threading.Thread(target=lambda: sent_box.update(sent=sender(txbus, args.seconds, args.rate)))
        sender_thread.start()

    last_frames, next_sample = 0, t0 + args.sample
    table = []
    while True:
        done = (sender_proc.poll() is not None) if sender_proc else (not sender_thread.is_alive())
        if done:
            break
        time.sleep(0.05)
        now = time.monotonic()
        if now >= next_sample:
            st = node.logger.stats
            r = rss_mb()
            rss.append((now - t0, r))
            table.append((now - t0, st.frames, (st.frames - last_frames) / args.sample, r))
            print(f"t={now - t0:6.1f} s  frames {st.frames:9d}  {table[-1][2]:7.0f} frames/s  RSS {r:7.1f} MB",
                  file=sys.stderr, flush=True)
            last_frames = st.frames
            next_sample += args.sample
    if sender_proc:
        out, _ = sender_proc.communicate(timeout=60)
        sent_box.update(json.loads(out.strip().splitlines()[-1]))
    # let the node catch up with what is queued
    total_sent = sum(sent_box.get("sent", {}).values())
    deadline = time.monotonic() + 30
    while node.logger.stats.frames < total_sent and time.monotonic() < deadline:
        time.sleep(0.05)
    t_end = time.monotonic()
    stats = node.stop(drain_s=1.0)
    cpu = time.process_time() - cpu0
    elapsed = t_end - t0
    rec.flush()
    rec.disconnect()
    if args.bus == "virtual":
        txbus.shutdown()
        bus.shutdown()
    else:
        bus.shutdown()
    rss.append((elapsed, rss_mb()))

    # sustained throughput: frames decoded between the first and the last RSS/throughput sample
    if len(table) >= 2:
        sustained = (table[-1][1] - table[0][1]) / (table[-1][0] - table[0][0])
        min_rate = min(r for _, _, r, _ in table[1:])
    else:
        sustained = min_rate = stats["decoded"] / elapsed
    half = [p for p in rss if p[0] >= elapsed / 2]
    growth = ((half[-1][1] - half[0][1]) / max(half[-1][0] - half[0][0], 1e-9) * 60.0) if len(half) >= 2 else math.nan
    dropped = total_sent - stats["frames"]
    res = {
        "seconds": args.seconds, "rate_x": args.rate, "bus": args.bus, "expected_frames_per_s": expect,
        "frames_sent": total_sent, "frames_received": stats["frames"], "frames_decoded": stats["decoded"],
        "dropped": dropped, "counter_frames_lost": stats["codec"]["frames_lost"],
        "undecodable": stats["errors"], "frames_per_s": sustained, "frames_per_s_min_sample": min_rate,
        "cpu_s": cpu, "cpu_us_per_frame": 1e6 * cpu / max(stats["frames"], 1),
        "cpu_percent_of_one_core": 100.0 * cpu / elapsed, "rows": stats["rows"], "flushes": stats["flushes"],
        "rss_mb_start": rss[0][1], "rss_mb_end": rss[-1][1], "rss_mb_max": max(r for _, r in rss),
        "rss_growth_mb_per_min_second_half": growth, "rrd_mb": os.path.getsize(path) / 1e6,
        "rss_samples": [(round(t, 1), round(r, 1)) for t, r in rss],
    }
    tmpdir.cleanup()
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"frames sent {total_sent}, received {stats['frames']}, dropped {dropped}, counter gaps "
              f"{res['counter_frames_lost']}, undecodable {res['undecodable']}")
        print(f"sustained {res['frames_per_s']:.0f} frames/s (lowest {args.sample:g} s sample {min_rate:.0f}; "
              f"offered {expect:.0f}); CPU {res['cpu_us_per_frame']:.1f} "
              f"us/frame ({res['cpu_percent_of_one_core']:.0f} % of one core)")
        print(f"RSS start {res['rss_mb_start']:.0f} MB, end {res['rss_mb_end']:.0f} MB, max {res['rss_mb_max']:.0f} MB, "
              f"growth over the second half {growth:+.1f} MB/min; .rrd {res['rrd_mb']:.1f} MB")
    return 0 if dropped == 0 and res["counter_frames_lost"] == 0 and res["undecodable"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
