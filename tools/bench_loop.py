#!/usr/bin/env python3
"""Benchmark of rt.timing.loop.FixedStepLoop at 1 kHz against a hand-rolled ``time.sleep(dt)`` loop.

Phases, run one after the other in the same process (each ``--seconds`` long, ``--rate`` Hz, with a busy
loop of ``--work-us`` per step as dummy work):

  naive     ``while: work(); time.sleep(dt)`` - the hand-rolled baseline;
  loop      FixedStepLoop (absolute deadlines, sleep-then-spin), no OS knobs;
  loop-rt   FixedStepLoop inside rt.timing.realtime.realtime_context (SCHED_FIFO, CPU affinity, mlockall,
            gc freeze + idle gen-0 collection, timer slack 1 ns) - whatever is permitted;
  probe     (optional, ``--probe S``) a pure busy-spin reading the clock, reporting gaps > 0.5 ms: stalls
            of the (virtual) CPU that no user-space loop can avoid; ``probe-rt`` the same under the
            loop-rt knobs (SCHED_FIFO: what remains is hypervisor/host preemption, not guest load).

Figures per phase: step execution median/p99/max, wake-up lateness p50/p99/max, overrun count and
percentage, drift at the end, wall time. For the FixedStepLoop, lateness = start - absolute deadline and an
overrun = a step that finished after the next deadline. For the naive loop (which has no deadlines) the
lateness is start_k - (start_{k-1} + dt), an overrun is a step interval longer than 2 dt (lateness > one
period), and the drift is the accumulated (start_last - start_0) - (n - 1) dt. ``overrun_events`` counts
bursts of consecutive overruns once (a 20 ms stall under policy "continue" flags ~20 catch-up steps as
overruns - as Simulink Real-Time counts ~20 missed timer ticks - but is one event; the naive loop never
catches up, so each stall is one overrun there, paid for in drift). For the FixedStepLoop the drift is
the last step's start minus its grid deadline t0 + (n-1) P: ~0 under "continue"; under ``--policy skip``
it is skipped * P, the amount by which sim time stretched behind wall time.

The FixedStepLoop step also calls ``loop.stats()`` once a second (as the plant does to publish timing);
its cost is reported.

    python tools/bench_loop.py --seconds 20 --work-us 100 --json /tmp/bench_loop.json
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from array import array

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from rt.timing.loop import FixedStepLoop          # noqa: E402
from rt.timing.realtime import realtime_context     # noqa: E402

clock = time.perf_counter_ns


def busy(ns: int) -> None:
    end = clock() + ns
    while clock() < end:
        pass


def pct(sorted_vals, q: float) -> float:
    n = len(sorted_vals)
    if n == 0:
        return 0.0
    i = min(n - 1, max(0, int(math.ceil(q / 100.0 * n)) - 1))
    return float(sorted_vals[i])


def summarize(exec_ns, late_ns, overruns: int, n: int, drift_ns: float, wall_s: float, **extra) -> dict:
    ex = sorted(exec_ns)
    la = sorted(late_ns)
    d = {
        "steps": n,
        "exec_median_us": pct(ex, 50) / 1e3, "exec_p99_us": pct(ex, 99) / 1e3,
        "exec_max_us": ex[-1] / 1e3 if ex else 0.0,
        "late_p50_us": pct(la, 50) / 1e3, "late_p99_us": pct(la, 99) / 1e3,
        "late_max_us": la[-1] / 1e3 if la else 0.0,
        "late_over_200us": sum(1 for v in la if v > 200_000),
        "overruns": overruns, "overrun_pct": 100.0 * overruns / n if n else 0.0,
        "drift_ms": drift_ns / 1e6, "wall_s": wall_s,
    }
    d.update(extra)
    return d


def run_naive(rate: float, n: int, work_ns: int) -> dict:
    dt = 1.0 / rate
    dt_ns = 1e9 / rate
    st = array("q", bytes(8 * n))
    en = array("q", bytes(8 * n))
    sleep = time.sleep
    t_begin = time.perf_counter()
    for k in range(n):
        s = clock()
        busy(work_ns)
        e = clock()
        st[k] = s
        en[k] = e
        sleep(dt)
    wall = time.perf_counter() - t_begin
    exec_ns = [en[k] - st[k] for k in range(n)]
    late = [st[k] - (st[k - 1] + dt_ns) for k in range(1, n)]
    overruns = sum(1 for v in late if v > dt_ns)
    drift = (st[n - 1] - st[0]) - (n - 1) * dt_ns
    return summarize(exec_ns, late, overruns, n, drift, wall, overrun_events=overruns,
                     achieved_rate_hz=(n - 1) / ((st[n - 1] - st[0]) / 1e9))


def run_fixed(rate: float, n: int, work_ns: int, args, idle_fn=None) -> dict:
    stats_cost = []
    box = {}

    def step(k, t):
        busy(work_ns)
        if k % int(rate) == 0 and k:
            t0 = clock()
            box["loop"].stats()
            stats_cost.append(clock() - t0)

    loop = FixedStepLoop(1.0 / rate, step, overrun_policy=args.policy, spin_s=args.spin_us * 1e-6,
                         record_len=n + 1, stats_window=1000, idle_fn=idle_fn)
    box["loop"] = loop
    t_begin = time.perf_counter()
    loop.run(n)
    wall = time.perf_counter() - t_begin
    r = loop.records()
    P = loop.wall_period_ns
    drift = float(r["start_ns"][-1] - (loop.t0_ns + (n - 1) * P))
    full = loop.stats(window=n)
    ov = r["overrun"]
    events = int(ov[0]) + int((ov[1:] & ~ov[:-1]).sum())     # bursts of consecutive overruns
    sc = sorted(stats_cost)
    return summarize(r["exec_ns"].tolist(), r["lateness_ns"].tolist(), int(full.overruns), n, drift,
                     wall, skipped=loop.skipped, overrun_events=events,
                     stats_call_median_us=pct(sc, 50) / 1e3, stats_call_max_us=(sc[-1] / 1e3 if sc else 0),
                     loop_stats=full.as_dict())


def run_probe(seconds: float) -> dict:
    end = clock() + int(seconds * 1e9)
    prev = clock()
    gaps = []
    while True:
        now = clock()
        if now - prev > 500_000:
            gaps.append(now - prev)
        prev = now
        if now > end:
            break
    gaps.sort()
    return {"seconds": seconds, "gaps_over_0p5ms": len(gaps),
            "gaps_over_1ms": sum(1 for g in gaps if g > 1_000_000),
            "gap_max_ms": gaps[-1] / 1e6 if gaps else 0.0,
            "gaps_per_s": len(gaps) / seconds}


COLS = [("steps", "{:.0f}"), ("exec_median_us", "{:.1f}"), ("exec_p99_us", "{:.1f}"),
        ("exec_max_us", "{:.0f}"), ("late_p50_us", "{:.1f}"), ("late_p99_us", "{:.1f}"),
        ("late_max_us", "{:.0f}"), ("late_over_200us", "{:.0f}"), ("overruns", "{:.0f}"),
        ("overrun_pct", "{:.3f}"), ("overrun_events", "{:.0f}"), ("drift_ms", "{:.3f}"), ("wall_s", "{:.2f}")]


def print_table(results: dict) -> None:
    names = [p for p in results if p not in ("probe", "probe-rt", "config", "rt_report")]
    w = 16
    print(f"{'':18}" + "".join(f"{p:>{w}}" for p in names))
    for key, fmt in COLS:
        print(f"{key:18}" + "".join(f"{fmt.format(results[p][key]):>{w}}" for p in names))
    for p in names:
        if "stats_call_median_us" in results[p]:
            print(f"{p}: loop.stats() call median {results[p]['stats_call_median_us']:.1f} us, "
                  f"max {results[p]['stats_call_max_us']:.1f} us; skipped slots {results[p]['skipped']}")
    if "naive" in results:
        print(f"naive: achieved rate {results['naive']['achieved_rate_hz']:.1f} Hz")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each phase (default 60)")
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate in Hz (default 1000)")
    ap.add_argument("--work-us", type=float, default=100.0, help="busy work per step in us (default 100)")
    ap.add_argument("--spin-us", type=float, default=200.0, help="FixedStepLoop spin margin (default 200)")
    ap.add_argument("--policy", default="continue", choices=("continue", "skip", "halt"))
    ap.add_argument("--phases", default="naive,loop,loop-rt",
                    help="comma list of naive, loop, loop-rt (default all three)")
    ap.add_argument("--knobs", choices=("off", "on", "both"), default=None,
                    help="shortcut: off = naive,loop; on = naive,loop-rt; both = all (default)")
    ap.add_argument("--priority", type=int, default=80, help="SCHED_FIFO priority for loop-rt")
    ap.add_argument("--cpu", type=int, default=None, help="CPU for loop-rt (default: the last one)")
    ap.add_argument("--no-mlock", action="store_true", help="do not mlockall in loop-rt")
    ap.add_argument("--probe", type=float, default=0.0, help="also run a pure-spin stall probe (s)")
    ap.add_argument("--json", metavar="FILE", help="write all figures as JSON")
    args = ap.parse_args(argv)

    phases = [p.strip() for p in args.phases.split(",") if p.strip()]
    if args.knobs == "off":
        phases = ["naive", "loop"]
    elif args.knobs == "on":
        phases = ["naive", "loop-rt"]
    elif args.knobs == "both":
        phases = ["naive", "loop", "loop-rt"]
    n = int(round(args.seconds * args.rate))
    work_ns = int(args.work_us * 1e3)
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    results: dict = {"config": {"seconds": args.seconds, "rate_hz": args.rate, "work_us": args.work_us,
                                "spin_us": args.spin_us, "policy": args.policy, "steps": n,
                                "cpus": os.cpu_count(), "python": sys.version.split()[0],
                                "loadavg_before": os.getloadavg()}}
    print(f"bench_loop: {args.rate:.0f} Hz, {args.seconds:g} s per phase, work {args.work_us:g} us, "
          f"phases {phases}", flush=True)
    for ph in phases:
        print(f"  running {ph} ...", flush=True)
        if ph == "naive":
            results[ph] = run_naive(args.rate, n, work_ns)
        elif ph == "loop":
            results[ph] = run_fixed(args.rate, n, work_ns, args)
        elif ph == "loop-rt":
            with realtime_context(priority=args.priority, cpus=[cpu], lock_memory=not args.no_mlock,
                                  gc="freeze", timer_slack_ns=1) as rep:
                print(f"  rtutil: {rep}", flush=True)
                results[ph] = run_fixed(args.rate, n, work_ns, args, idle_fn=rep.idle)
                results[ph]["gc_idle_collections"] = list(rep.idle.collections) if rep.idle else None
            results["rt_report"] = rep.as_dict()
        else:
            ap.error(f"unknown phase {ph!r}")
    if args.probe > 0:
        print("  running probe ...", flush=True)
        results["probe"] = run_probe(args.probe)
        print("  running probe-rt ...", flush=True)
        with realtime_context(priority=args.priority, cpus=[cpu], lock_memory=not args.no_mlock,
                              gc="freeze", timer_slack_ns=1):
            results["probe-rt"] = run_probe(args.probe)
    results["config"]["loadavg_after"] = os.getloadavg()
    print()
    print_table(results)
    for name in ("probe", "probe-rt"):
        if name in results:
            pr = results[name]
            print(f"{name}: {pr['gaps_over_0p5ms']} clock gaps > 0.5 ms in {pr['seconds']:g} s of pure "
                  f"spinning ({pr['gaps_over_1ms']} > 1 ms, max {pr['gap_max_ms']:.1f} ms)")
    print("targets: p99 wake-up lateness < 200 us, overruns < 0.1 % at 1 kHz")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
