#!/usr/bin/env python3
"""One benchmark harness: every performance figure of the bench, each side by side with its baseline,
measured in the same run on this machine.

    .venv/bin/python tools/bench.py                    # full run (~25 min on a 2-core box)
    .venv/bin/python tools/bench.py --quick            # smoke check, < 2 min
    .venv/bin/python tools/bench.py --json bench.json  # also write every figure as JSON
    .venv/bin/python tools/bench.py --only offline,lockstep_zenoh --against main
                                                       # before/after: the same phases with main's code

With --against, each phase runs with that revision's code right after ours. A revision whose bench has no
priority rows (its lockstep ran at SCHED_FIFO by default) gives the normal-priority rows from its
lockstep_zenoh_normal_prio phase, or from its FIFO phase run without CAP_SYS_NICE (setpriv), where the
request for SCHED_FIFO is refused and the nodes run at normal priority.

Figures (row | ours | baseline | ratio = ours / baseline):

  step_cost        plant step cost per subsystem, median/p99 us, at dt = 1 ms and 10 ms (the LP1 profile
                   with the built-in controllers, as the offline runner drives it; each subsystem's step()
                   is timed by a wrapper). Baseline: the 150 us median budget for the electrical plant plus
                   two drives (PREAMBLE), and for the whole step the 1 ms real-time period.
  offline          offline LP1 (rt.offline.runner.OfflineSim, dt 10 ms) wall time and real-time factor; the full day
                   (run for at most --budget s of wall time and extrapolated if it would take longer - the
                   row says so). Baseline: real time (the profile duration). CPU time is reported too.
  day_fast         the 18-crossing day with the fast step policy (rt.offline.runner.OfflineSim(fast=True), macro
                   step 0.15 s, 10 ms around events) beside the 10 ms reference, both in this phase
                   (tools/bench_offline.py day_compare): wall and CPU time of each, and the accuracy - the
                   largest relative difference of the per-crossing phase energies, of the per-crossing
                   minimum SOC and of the per-crossing shore energy (criterion 0.1 %). Baseline: the 10 ms
                   day; target <= 60 s (moonshot 20 s). --quick runs the first 1200 s of the day.
  rt_loop          rt.timing.loop.FixedStepLoop at 1 kHz for 60 s (quick 10 s) against the naive
                   ``work(); time.sleep(dt)`` loop (tools/bench_loop.py run_fixed / run_naive), both doing
                   the same busy work: the plant step's measured 1 ms median. Execution and wake-up
                   lateness p50/p99/max, overruns, drift.
  plant_rt         the plant node (rt.nodes.plant.node.PlantNode, this process) in real-time mode at 1 kHz on a
                   Zenoh loopback bus: alone; with the four controller processes (`beips ctrl ... --mode
                   realtime`); with the controllers and the telemetry node (`beips telemetry`). Baseline:
                   the issue's targets (p99 lateness 200 us, overruns 0.1 %).
  lockstep_zenoh   lockstep LP1, plant + 4 controller processes at normal priority, the controllers on the
                   local fast path of the plant's Zenoh bus (the topology and priority of `beips run
                   --no-telemetry`), wall time and real-time factor; where the plant's wall time goes
                   (physics, status/clock send, waiting for acknowledges). Baseline: the 15x target.
  lockstep_zenoh_fifo
                   the same with the plant and the controllers at SCHED_FIFO priority 10 for every thread
                   (rt/timing/realtime.py process_priority; the controllers with `--rt-priority`): lockstep's
                   explicit opt-in. Baseline row: normal vs SCHED_FIFO.
  lockstep_zenoh_telemetry
                   lockstep_zenoh plus the telemetry node (`beips telemetry`, reading the plant's log stream)
                   and the plant recording the CAN log (can.blf + can.log): what `make run` does. Also each
                   node's CPU seconds per simulated minute.
  lockstep_zenoh_telemetry_fifo
                   the same at SCHED_FIFO priority 10.
  lockstep_zenoh_nofast
                   lockstep_zenoh with every frame over Zenoh (`beips run --no-fast-path`). Baseline row:
                   the local fast path vs Zenoh.
  lockstep_zenoh_untagged
                   lockstep_zenoh_nofast without Zenoh source tags (every process receives every frame).
  lockstep_zenoh_nolane
                   lockstep_zenoh_nofast without the lockstep lane (the charger reads every plant burst
                   instead of one batch per 100 ms step it acts on).
  lockstep_zenoh_callback
                   lockstep_zenoh_nofast with every zenoh bus in callback receive mode (rx_mode=callback:
                   zenoh-python's dispatch thread hands each frame to the receiver through a queue).
  lockstep_zenoh_multihost
                   the extra hop of a bench spread over machines, side by side in one phase: a short
                   segment (at most 120 s) on the one-host bench and through two `beips router`s joined
                   by mutual TLS + user/password with access control (on loopback), all at normal
                   priority. Wall time per plant step, both.
  lockstep_virtual the same with python-can's in-process `virtual` bus: plant and 4 ControllerNodes as
                   threads in one process (the transport floor). Baseline: the Zenoh figure.
                   Both lockstep figures stop after --budget s of wall time and extrapolate (said so).
  make_run         `make run` on a fresh clone (git clone of HEAD, or of --against's revision for its row):
                   `make venv` (the install, pip's download cache as on this machine; --extra
                   '{"cold_cache": true}' for an empty one) then `make run`, each timed. Baseline: the
                   3-minute target. Full run only.
  rtt              frame round trip p50/p99 over the zenoh python-can interface (two processes, echo)
                   against raw Zenoh pub/sub with the same 36-byte payload and the same thread structure
                   (the cost our layer adds).
  vcan_rtt         the same echo over SocketCAN vcan0 inside the tools/vcan-vm micro-VM, against our zenoh
                   interface inside the same VM ('n/a' in --quick, or where the VM cannot be had).
  telemetry        telemetry node sustained frames/s at 5x the nominal rates of both DBC files
                   (tools/bench_telemetry.py). Baseline: the offered load.
  bus_load         bus load of the DBC set at 500 kbit/s (rt.frames.database.bus_load) vs the 40 % budget.

Each phase runs in its own subprocess (``--phase NAME --out FILE``) so that one phase cannot disturb the
next (heap, threads, sockets) and a failing phase becomes an 'n/a' row with the reason. Networking is
loopback only: Zenoh with explicit tcp/127.0.0.1 endpoints and scouting off. ``--smoke`` (or env
BEIPS_BENCH_SMOKE=1) shrinks every duration to ~1 s and skips the VM: for the harness test only.
"""
from __future__ import annotations

import argparse
import datetime
import gc
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
TOOLS = ROOT / "tools"

PHASES = ("bus_load", "step_cost", "offline", "day_fast", "rt_loop", "plant_rt",
          "lockstep_zenoh", "lockstep_zenoh_fifo", "lockstep_zenoh_telemetry", "lockstep_zenoh_telemetry_fifo",
          "lockstep_zenoh_nofast", "lockstep_zenoh_untagged", "lockstep_zenoh_nolane", "lockstep_zenoh_callback",
          "lockstep_zenoh_multihost", "lockstep_virtual", "make_run", "rtt", "vcan_rtt", "telemetry")

# durations per mode
MODES = {
    "full": dict(step_n=20000, offline_lp1=None, day=True, loop_s=60.0, plant_rt_s=60.0, lockstep_until=None,
                 rtt_n=5000, vcan=True, telemetry_s=30.0, budget=300.0, phase_timeout=1500.0, day_fast_until=None,
                 day_fast_timeout=3600.0),
    "quick": dict(step_n=3000, offline_lp1=150.0, day=False, loop_s=10.0, plant_rt_s=4.0, lockstep_until=60.0,
                  rtt_n=1000, vcan=False, telemetry_s=4.0, budget=25.0, phase_timeout=120.0, day_fast_until=1200.0,
                  day_fast_timeout=600.0),
    "smoke": dict(step_n=300, offline_lp1=5.0, day=False, loop_s=1.0, plant_rt_s=1.0, lockstep_until=2.0,
                  rtt_n=100, vcan=False, telemetry_s=1.0, budget=20.0, phase_timeout=90.0, day_fast_until=5.0,
                  day_fast_timeout=90.0),
}

STEP_BUDGET_US = 150.0            # PREAMBLE: electrical plant + two drives, median, CPython
LATE_P99_TARGET_US = 200.0        # issue 5
OVERRUN_TARGET_PCT = 0.1          # issue 5
LOCKSTEP_RTF_TARGET = 15.0        # lockstep LP1 with telemetry at normal priority (moonshot 25x)
LOCKSTEP_RTF_MOONSHOT = 25.0
BUS_LOAD_BUDGET_PCT = 40.0
TELEMETRY_RATE_X = 5.0            # issue 6

ELECTRICAL = ("battery", "charger", "grid", "islanding", "drive1", "drive2")


# ---------------------------------------------------------------------------------------------------
# helpers
def pct(sorted_vals, q: float) -> float:
    n = len(sorted_vals)
    if n == 0:
        return float("nan")
    i = min(n - 1, max(0, int(math.ceil(q / 100.0 * n)) - 1))
    return float(sorted_vals[i])


def dist_us(ns_values) -> dict:
    v = sorted(ns_values)
    return {"n": len(v), "median_us": pct(v, 50) / 1e3, "p99_us": pct(v, 99) / 1e3,
            "max_us": (v[-1] / 1e3) if v else float("nan")}


def machine_info() -> dict:
    model = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        mem = next(int(line.split()[1]) for line in Path("/proc/meminfo").read_text().splitlines()
                   if line.startswith("MemTotal:")) / 1024 / 1024
    except (OSError, StopIteration):
        mem = None
    return {"cpu_model": model, "cores": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)),
            "python": sys.version.split()[0], "implementation": platform.python_implementation(),
            "platform": platform.platform(), "mem_gib": round(mem, 1) if mem else None,
            "hostname_hash": abs(hash(platform.node())) % 10000}


def proc_cpu_s(pid: int) -> float | None:
    """utime + stime of a live process [s]."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def free_port() -> int:
    from rt.bench.launcher import free_port as fp
    return fp()


def zenoh_urls(channel: str) -> tuple[str, str]:
    port = free_port()
    return (f"zenoh:{channel}?listen=tcp/127.0.0.1:{port}", f"zenoh:{channel}?connect=tcp/127.0.0.1:{port}")


def _wait_peers(bus, n: int, timeout: float) -> bool:
    w = getattr(bus, "wait_for_peers", None)
    if w is None:
        time.sleep(min(timeout, 2.0))
        return True
    return bool(w(n, timeout=timeout))


# ---------------------------------------------------------------------------------------------------
# phase: bus load
def ph_bus_load(cfg) -> dict:
    from rt.frames import database
    bl = database.bus_load(bitrate=500_000)
    d = bl.as_dict()
    return {"bitrate": 500_000, "total_percent": d["total_percent"], "bits_per_s": d["bits_per_s"],
            "messages": len(d["messages"]), "budget_percent": BUS_LOAD_BUDGET_PCT,
            "note": "worst-case bit-stuffed frames of both DBC files at their DBC cycle times"}


# ---------------------------------------------------------------------------------------------------
# phase: plant step cost per subsystem
def _timed(fn, bucket: list, clock=time.perf_counter_ns):
    def wrapper(*a, **kw):
        t0 = clock()
        r = fn(*a, **kw)
        bucket.append(clock() - t0)
        return r
    return wrapper


def step_cost(dt: float, n: int) -> dict:
    from rt.offline.runner import OfflineSim
    sim = OfflineSim("LP1", dt=dt)
    p = sim.plant
    parts = {"battery": p.battery, "charger": p.charger, "grid": p.grid, "islanding": p.islanding,
             "drive1": p.drives[0], "drive2": p.drives[1], "ship": p.ship}
    # warm-up from a representative point: skip the first 60 s of the profile at 10 ms (berth -> manoeuvre)
    warm = int(round(min(60.0, 0.2 * n * dt) / dt))
    for _ in range(warm):
        sim.step()
    buckets = {k: [] for k in parts}
    for k, obj in parts.items():
        obj.step = _timed(obj.step, buckets[k])          # instance attribute shadows the method
    total, ctrl_total = [], []
    p.step = _timed(p.step, total)
    step0 = sim.step
    clk = time.perf_counter_ns
    gc.collect()
    for _ in range(n):
        t0 = clk()
        step0()
        ctrl_total.append(clk() - t0)
    # overhead of one wrapper call (timer pair + closure), measured on a no-op, subtracted nowhere
    ov = []
    noop = _timed(lambda *a: None, ov)
    for _ in range(2000):
        noop(0, 0)
    res = {k: dist_us(v) for k, v in buckets.items()}
    res["plant_total"] = dist_us(total)
    res["offline_step_total"] = dist_us(ctrl_total)
    elec = [sum(buckets[k][i] for k in ELECTRICAL) for i in range(n)]
    res["electrical_plus_drives"] = dist_us(elec)
    res["timer_overhead_us"] = dist_us(ov)["median_us"]
    res["steps"] = n
    res["sim_start_s"] = warm * dt
    return res


def ph_step_cost(cfg) -> dict:
    return {"dt_1ms": step_cost(0.001, cfg["step_n"]), "dt_10ms": step_cost(0.01, max(cfg["step_n"] // 2, 100)),
            "baseline": f"{STEP_BUDGET_US:g} us median budget for the electrical plant + two drives (PREAMBLE)"}


# ---------------------------------------------------------------------------------------------------
# phase: offline LP1 and the day
def _offline(profile: str, t_end: float | None, budget_s: float | None) -> dict:
    from plant.profiles import load_profile
    from rt.offline.runner import OfflineSim
    prof = load_profile(profile)
    dur = prof.duration if t_end is None else min(prof.duration, t_end)
    sim = OfflineSim(profile)
    n = int(math.floor(dur / sim.dt + 1e-9))
    w0, c0 = time.perf_counter(), time.process_time()
    chunk = 1000
    done = 0
    stopped = False
    while done < n:
        m = min(chunk, n - done)
        for _ in range(m):
            sim.step()
        done += m
        if budget_s is not None and time.perf_counter() - w0 > budget_s and done < n:
            stopped = True
            break
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    sim_s = done * sim.dt
    rtf = sim_s / wall
    out = {"profile": profile, "profile_duration_s": prof.duration, "target_sim_s": dur, "sim_s": sim_s,
           "wall_s": wall, "cpu_s": cpu, "real_time_factor": rtf, "cpu_real_time_factor": sim_s / max(cpu, 1e-9),
           "dt_s": sim.dt, "extrapolated": stopped}
    if stopped:
        out["wall_s_estimated_full"] = dur / rtf
        out["note"] = (f"stopped after {wall:.0f} s wall at {sim_s:.0f} s sim (budget {budget_s:g} s); "
                       f"full-profile wall time extrapolated at the measured rate")
    return out


def ph_offline(cfg) -> dict:
    res = {"LP1": _offline("LP1", cfg["offline_lp1"], None)}
    if cfg["day"]:
        lp1 = res["LP1"]
        from plant.profiles import load_profile
        est = load_profile("day").duration / lp1["real_time_factor"]
        # brief: estimate from a fraction if the day would take more than 10 min
        res["day"] = _offline("day", None, cfg["budget"] if est > 600.0 else None)
        res["day"]["predicted_from_lp1_s"] = est
    else:
        res["day"] = {"skipped": "--quick: the full day is not run"}
    return res


def ph_day_fast(cfg) -> dict:
    import importlib.util
    spec = importlib.util.spec_from_file_location("bench_offline", TOOLS / "bench_offline.py")
    bo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bo)
    d = bo.day_compare(cfg.get("day_fast_until"), cfg.get("fast_dt"))
    for row in d["crossings"]:                 # keep the JSON small: the figures, not the whole summaries
        for k in ("ref", "fast"):
            row[k] = {x: row[k][x] for x in ("energy_kwh", "soc_min", "shore_energy_kwh")}
    return d


# ---------------------------------------------------------------------------------------------------
# phase: real-time loop vs naive sleep loop (tools/bench_loop.py)
def ph_rt_loop(cfg, work_us: float | None = None) -> dict:
    import importlib.util
    spec = importlib.util.spec_from_file_location("bench_loop", TOOLS / "bench_loop.py")
    bl = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bl)
    if work_us is None:
        work_us = cfg.get("work_us") or 100.0
    rate = 1000.0
    n = int(round(cfg["loop_s"] * rate))
    work_ns = int(work_us * 1e3)
    args = argparse.Namespace(policy="continue", spin_us=200.0)
    gc.collect()
    res = {"rate_hz": rate, "seconds": cfg["loop_s"], "work_us": work_us,
           "work_source": cfg.get("work_source", "default 100 us"),
           "naive": bl.run_naive(rate, n, work_ns)}
    gc.collect()
    fixed = bl.run_fixed(rate, n, work_ns, args)
    fixed.pop("loop_stats", None)
    res["fixed_step_loop"] = fixed
    return res


# ---------------------------------------------------------------------------------------------------
# phase: plant node in real-time mode at 1 kHz
def _ctrl_argvs(url_of, mode: str, **options) -> dict[str, list[str]]:
    """node -> the argv of its `beips ctrl` process, on the bus `url_of(node)` (rt/contract/registry.py)."""
    from rt.config.processes import CtrlConfig
    from rt.contract import registry
    from rt.bench.supervisor import beips_argv
    return {s.node: beips_argv(*CtrlConfig.for_spec(s, bus=url_of(s.node), mode=mode, quiet=True, **options).to_argv())
            for s in registry.builtin()}


def _plant_rt_once(seconds: float, with_ctrl: bool, with_tel: bool, tmp: Path, prio: int = 0) -> dict:
    from rt.bus.urls import open_bus
    from rt.nodes.plant.node import PlantNode
    from rt.config.processes import PlantNodeConfig
    from rt.bench.supervisor import Supervisor, beips_argv
    from rt.bench.launcher import PLANT_TAG, controller_url
    purl, nurl = zenoh_urls("benchrt")
    purl += f"&tag={PLANT_TAG}"          # the topology of `beips run` (rt/bench/launcher.py)
    bus = open_bus(purl)
    sup = Supervisor(echo=lambda *a: None)
    peers = 0
    try:
        if with_tel:
            sup.start("TELEMETRY", beips_argv("telemetry", "--bus", nurl + "&stream=log", "--save",
                                              str(tmp / "tel.rrd"), "--rt-priority", str(prio)),
                      essential=False, log_path=str(tmp / "telemetry.log"))
            peers += 1
        if with_ctrl:
            for node, argv in _ctrl_argvs(lambda n: controller_url(nurl, n, private_bus=True), "realtime",
                                          rt_priority=prio).items():
                sup.start(node, argv, log_path=str(tmp / f"{node}.log"))
                peers += 1
        joined = _wait_peers(bus, peers, 60.0) if peers else True
        if peers:
            time.sleep(0.5)
        cfg = PlantNodeConfig(profile="LP1", dt=0.001, mode="realtime", until=seconds, progress=False,
                              startup_grace_s=1.0)
        node = PlantNode(bus, cfg, echo=lambda *a: None)
        cpu_before = {p.name: proc_cpu_s(p.popen.pid) for p in sup.procs.values() if p.popen}
        gc.collect()
        c0 = time.process_time()
        node.run()
        cpu_plant = time.process_time() - c0
        cpu_after = {p.name: proc_cpu_s(p.popen.pid) for p in sup.procs.values() if p.popen}
        loop = node.loop
        r = loop.records()
        st = loop.stats(window=loop.count)
        ex = dist_us(r["exec_ns"].tolist())
        la = dist_us(r["lateness_ns"].tolist())
        fs = node.fault_summary()
        return {"seconds": seconds, "steps": int(loop.count), "peers_joined": joined,
                "exec_median_us": ex["median_us"], "exec_p99_us": ex["p99_us"], "exec_max_us": ex["max_us"],
                "late_p50_us": la["median_us"], "late_p99_us": la["p99_us"], "late_max_us": la["max_us"],
                "overruns": int(st.overruns), "overrun_pct": float(st.overrun_pct),
                "late_over_200us": int((r["lateness_ns"] > 200_000).sum()),
                "plant_cpu_s": cpu_plant,
                "children_cpu_s": {k: (None if cpu_after.get(k) is None or cpu_before.get(k) is None
                                       else cpu_after[k] - cpu_before[k]) for k in cpu_after},
                "rx_frames": int(node.codec.stats.rx_frames) if hasattr(node.codec.stats, "rx_frames") else None,
                "command_timeouts": fs["command_timeouts"]}
    finally:
        sup.stop_all()
        bus.shutdown()


def ph_plant_rt(cfg) -> dict:
    from rt.config.processes import NODE_RT_PRIORITY
    from rt.timing.realtime import process_priority
    with process_priority(NODE_RT_PRIORITY) as rep:     # the plant as `beips run` starts it (where permitted)
        res = _plant_rt(cfg, NODE_RT_PRIORITY)
    res["plant_sched"] = rep.sched_label()
    return res


def _plant_rt(cfg, prio: int) -> dict:
    s = cfg["plant_rt_s"]
    res = {"rate_hz": 1000.0, "bus": "zenoh loopback"}
    with tempfile.TemporaryDirectory(prefix="bench_prt_") as td:
        td = Path(td)
        res["alone"] = _plant_rt_once(s, False, False, td, prio)
        res["with_controllers"] = _plant_rt_once(s, True, False, td, prio)
        try:
            import rt.telemetry.node  # noqa: F401
        except Exception as exc:  # noqa: BLE001
            res["with_controllers_telemetry"] = {"na": f"rt.telemetry.node not importable: {exc}"}
        else:
            res["with_controllers_telemetry"] = _plant_rt_once(s, True, True, td, prio)
    return res


# ---------------------------------------------------------------------------------------------------
# phase: lockstep LP1
class _Acc:
    """Wraps PlantNode methods to account the lockstep step's wall time."""

    def __init__(self, node):
        self.t = {"drain_apply": 0, "send_due": 0, "physics": 0, "ack_wait": 0, "step_total": 0}
        clk = time.perf_counter_ns
        t = self.t

        def wrap(name, fn):
            def w(*a, **kw):
                t0 = clk()
                try:
                    return fn(*a, **kw)
                finally:
                    t[name] += clk() - t0
            return w
        node.send_due = wrap("send_due", node.send_due)
        node.physics_step = wrap("physics", node.physics_step)
        node.drain = wrap("drain_apply", node.drain)
        node.apply_commands = wrap("drain_apply", node.apply_commands)
        node.acks.wait = wrap("ack_wait", node.acks.wait)
        node.lockstep_step = wrap("step_total", node.lockstep_step)

    def reset(self) -> None:
        for k in self.t:
            self.t[k] = 0

    def breakdown(self, steps: int) -> dict:
        t = self.t
        other = t["step_total"] - t["drain_apply"] - t["send_due"] - t["physics"] - t["ack_wait"]
        tot = max(t["step_total"], 1)
        d = {k: {"s": v / 1e9, "us_per_step": v / 1e3 / max(steps, 1), "share_pct": 100.0 * v / tot}
             for k, v in (("physics", t["physics"]), ("send_due (status + SimClock encode/send)", t["send_due"]),
                          ("drain + apply commands", t["drain_apply"]),
                          ("waiting for acks (+ their decode)", t["ack_wait"]),
                          ("recorder, log stream and the rest", other))}
        d["step_total_s"] = t["step_total"] / 1e9
        return d


def _lockstep_run(node, t_end: float, budget: float) -> dict:
    w0 = time.perf_counter()
    c0 = time.process_time()
    stopped = {"v": False}

    def cond():
        if time.perf_counter() - w0 > budget:
            stopped["v"] = True
            return True
        return False
    node.run(until=t_end, condition=cond)
    wall = time.perf_counter() - w0
    return {"wall_s": wall, "cpu_s_this_process": time.process_time() - c0, "sim_s": node.t,
            "extrapolated": stopped["v"] and node.t < t_end - 1e-6}


def _plant_lockstep(bus, t_end: float, w_start: float, **cfg_kw):
    """The plant of a lockstep phase, in this process, run to its first acknowledged step: (node, acc,
    startup_s); startup = from `w_start` (process start) until all four controllers acknowledged."""
    from rt.nodes.plant.node import PlantNode
    from rt.config.processes import PlantNodeConfig
    node = PlantNode(bus, PlantNodeConfig(profile="LP1", dt=0.01, mode="lockstep", until=t_end, progress=False,
                                          ack_timeout_s=30.0, **cfg_kw), echo=lambda *a: None)
    acc = _Acc(node)
    node.run(until=0.01)
    startup = time.perf_counter() - w_start
    acc.reset()                         # the breakdown covers the steps after start-up
    return node, acc, startup


def _lockstep_result(run: dict, node, acc: _Acc, profile_dur: float, t_end: float, startup_s: float) -> dict:
    rtf = run["sim_s"] / run["wall_s"] if run["wall_s"] > 0 else float("nan")
    out = dict(run)
    out.update({"target_sim_s": t_end, "profile_duration_s": profile_dur, "real_time_factor": rtf,
                "steps": node.k, "startup_s": startup_s, "where_time_goes": acc.breakdown(node.k - 1),
                "faults": {k: v for k, v in node.fault_summary().items() if k not in ("log",)}})
    if run["extrapolated"]:
        out["wall_s_estimated_full"] = t_end / rtf
        out["note"] = (f"stopped after {run['wall_s']:.0f} s wall at {run['sim_s']:.0f} s sim (budget); full "
                       f"LP1 wall time extrapolated at the measured rate")
    return out


def _fifo_priority() -> int:
    """The SCHED_FIFO priority of the FIFO rows: `beips run --mode realtime`'s default."""
    from rt.config.processes import NODE_RT_PRIORITY
    return NODE_RT_PRIORITY


def ph_lockstep_zenoh(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=True, fast=True)


def ph_lockstep_zenoh_fifo(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=True, fast=True, rt_priority=_fifo_priority())


def ph_lockstep_zenoh_telemetry(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=True, fast=True, telemetry=True)


def ph_lockstep_zenoh_telemetry_fifo(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=True, fast=True, telemetry=True, rt_priority=_fifo_priority())


def ph_lockstep_zenoh_nofast(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=True, fast=False)


def ph_lockstep_zenoh_untagged(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=False, fast=False)


def ph_lockstep_zenoh_nolane(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=True, fast=False, lanes=False)


def ph_lockstep_zenoh_callback(cfg) -> dict:
    return _lockstep_zenoh(cfg, tagged=True, fast=False, rx_mode="callback")


def _lockstep_zenoh(cfg, tagged: bool, fast: bool, telemetry: bool = False, lanes: bool = True,
                    rx_mode: str | None = None, rt_priority: int = 0) -> dict:
    """`rt_priority`: SCHED_FIFO priority of the plant (this process) and the controllers (their
    `--rt-priority`, the telemetry node's too); 0: normal priority, `beips run`'s lockstep default.
    `fast`: the controllers reach the plant over the local fast path (rt/bus/zenoh/local.py), as on
    `beips run`'s private bus; otherwise every frame goes over Zenoh."""
    from rt.timing.realtime import process_priority
    with process_priority(rt_priority) as rep:     # before the bus opens, as `beips plant` does
        out = _lockstep_zenoh_run(cfg, tagged, fast, telemetry, lanes, rx_mode, rt_priority)
    out["plant_sched"] = rep.sched_label()
    return out


def _lockstep_urls(tagged: bool, fast: bool, rx_mode: str | None, lanes: bool, sock: str):
    """(plant URL, node -> controller URL) of a lockstep phase, as the launcher builds them."""
    from rt.bench.launcher import PLANT_TAG, controller_url
    purl, nurl = zenoh_urls("benchls")
    if rx_mode:
        purl, nurl = purl + f"&rx_mode={rx_mode}", nurl + f"&rx_mode={rx_mode}"
    if tagged:      # the topology of `beips run`: source tags on the private bus (rt/bench/launcher.py)
        purl += f"&tag={PLANT_TAG}" + (f"&local={sock}" if fast else "")

    def url_of(node_name):
        return (controller_url(nurl, node_name, private_bus=True, mode="lockstep" if lanes else None,
                               local=sock if fast else None) if tagged else nurl)
    return purl, nurl, url_of


def _lockstep_zenoh_run(cfg, tagged: bool, fast: bool, telemetry: bool, lanes: bool, rx_mode: str | None,
                        prio: int) -> dict:
    from plant.profiles import load_profile
    from rt.bus.urls import open_bus
    from rt.bench.launcher import TELEMETRY_JOIN_S, TELEMETRY_NICE
    from rt.bench.supervisor import Supervisor, beips_argv
    dur = load_profile("LP1").duration
    t_end = dur if cfg["lockstep_until"] is None else cfg["lockstep_until"]
    sup = Supervisor(echo=lambda *a: None)
    with tempfile.TemporaryDirectory(prefix="bench_ls_") as td:
        purl, nurl, url_of = _lockstep_urls(tagged, fast, rx_mode, lanes, str(Path(td) / "bus.sock"))
        w_start = time.perf_counter()
        bus = open_bus(purl)
        try:
            if telemetry:      # as `beips run`: the telemetry node reads the plant's log stream
                sup.start("TELEMETRY", beips_argv("telemetry", "--bus", nurl + "&stream=log", "--save",
                                                  str(Path(td) / "tel.rrd"), "--rt-priority", str(prio)),
                          essential=False, log_path=str(Path(td) / "telemetry.log"), nice=TELEMETRY_NICE)
            for node_name, argv in _ctrl_argvs(url_of, "lockstep", start_timeout=120.0, rt_priority=prio).items():
                sup.start(node_name, argv, log_path=str(Path(td) / f"{node_name}.log"))
            # the make-run topology records the CAN log too (can.blf + can.log), as `beips run` does
            node, acc, startup = _plant_lockstep(bus, t_end, w_start,
                                                 wait_log_s=TELEMETRY_JOIN_S if telemetry else 0.0,
                                                 record_dir=str(Path(td) / "rec") if telemetry else None)
            cpu0 = {p.name: proc_cpu_s(p.popen.pid) for p in sup.procs.values() if p.popen}
            run = _lockstep_run(node, t_end, cfg["budget"])
            cpu1 = {p.name: proc_cpu_s(p.popen.pid) for p in sup.procs.values() if p.popen}
            out = _lockstep_result(run, node, acc, dur, t_end, startup)
            out["controllers_cpu_s"] = {k: (None if cpu1.get(k) is None or cpu0.get(k) is None else cpu1[k] - cpu0[k])
                                        for k in cpu1}
            out["transport"] = ("zenoh tcp/127.0.0.1, plant in this process + 4 `beips ctrl --mode lockstep` processes"
                                + (", source tags (controllers receive only the plant's frames)" if tagged
                                   else ", no source tags (every process receives every frame)")
                                + (", the local fast path (Unix socket)" if fast else ""))
            for p in sup.poll():
                out.setdefault("controller_exits", {})[p.name] = p.returncode
            return out
        finally:
            sup.stop_all()
            bus.shutdown()


MULTIHOST_SEGMENT_S = 120.0      # sim seconds of LP1 at most, both topologies


def ph_lockstep_zenoh_multihost(cfg) -> dict:
    """The spread bench's extra hop, side by side: the same short lockstep LP1 segment on the one-host bench
    (`_lockstep_zenoh`, tagged, every frame over Zenoh) and through two `beips router`s joined by mutual TLS + user/password with
    access control (tools/multihost_lab.py, both on loopback here), every node their client. Everything at
    normal priority (the routers have no SCHED_FIFO option)."""
    if shutil.which("openssl") is None:
        return {"na": "needs the openssl command (the routers' certificates)"}
    t_end = min(cfg["lockstep_until"] or MULTIHOST_SEGMENT_S, MULTIHOST_SEGMENT_S)
    seg = dict(cfg, lockstep_until=t_end)
    out = {"target_sim_s": t_end, "one_host": _lockstep_zenoh(seg, tagged=True, fast=False)}
    try:
        out["two_routers"] = _lockstep_multihost_run(seg)
    except Exception as exc:  # noqa: BLE001 - an 'n/a' row with the reason
        out["two_routers"] = {"error": f"{type(exc).__name__}: {exc}"[:300]}
    a, b = out["two_routers"], out["one_host"]
    if "wall_s" in a and "wall_s" in b:
        for d in (a, b):
            d["wall_us_per_step"] = d["wall_s"] / max(d["steps"] - 1, 1) * 1e6
        out["extra_us_per_step"] = a["wall_us_per_step"] - b["wall_us_per_step"]
    return out


def _lockstep_multihost_run(cfg) -> dict:
    import importlib.util

    from plant.profiles import load_profile
    from rt.bus.urls import open_bus
    from rt.bench.multihost import node_url
    from rt.bench.supervisor import Supervisor, beips_argv
    spec = importlib.util.spec_from_file_location("multihost_lab", TOOLS / "multihost_lab.py")
    lab = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lab)
    t_end = cfg["lockstep_until"]
    sup = Supervisor(echo=lambda *a: None)
    bus = None
    with tempfile.TemporaryDirectory(prefix="bench_mh_") as td:
        ports = {"hil-a": free_port(), "hil-b": free_port()}
        ctrls = _ctrl_argvs(lambda n: "-", "lockstep", start_timeout=120.0)   # --bus set per machine below
        d = lab.make_lab(Path(td) / "lab", {"hil-a": ("127.0.0.1", ["PLANT"]), "hil-b": ("127.0.0.1", list(ctrls))},
                         port=ports, tls_port=free_port())
        try:
            w_start = time.perf_counter()
            logs = {m: Path(td) / f"router-{m}.log" for m in d}
            sup.start("ROUTER_A", beips_argv("router", "--config", str(d["hil-a"] / "router.json5")),
                      essential=False, log_path=str(logs["hil-a"]))
            sup.start("ROUTER_B", beips_argv("router", "--config", str(d["hil-b"] / "router.json5"), "--user", "hil-b",
                                             "--password-file", str(d["hil-b"] / "hil-b.pw")),
                      essential=False, log_path=str(logs["hil-b"]))
            deadline = time.monotonic() + 60
            while "certificate hil-a" not in (logs["hil-b"].read_text() if logs["hil-b"].exists() else ""):
                if time.monotonic() > deadline:
                    raise RuntimeError("the two routers did not join within 60 s")
                time.sleep(0.1)
            for name, argv in ctrls.items():
                argv[argv.index("--bus") + 1] = node_url(name, port=ports["hil-b"], directory=str(d["hil-b"]))
                sup.start(name, argv, log_path=str(Path(td) / f"{name}.log"))
            bus = open_bus(node_url("PLANT", port=ports["hil-a"], directory=str(d["hil-a"])))
            node, acc, startup = _plant_lockstep(bus, t_end, w_start)
            out = _lockstep_result(_lockstep_run(node, t_end, cfg["budget"]), node, acc,
                                   load_profile("LP1").duration, t_end, startup)
            out["transport"] = ("two `beips router`s on loopback joined by mutual TLS + user/password, access "
                                "control on; the plant in this process a client of one, the 4 controllers of the other")
            return out
        finally:
            sup.stop_all()
            if bus is not None:
                bus.shutdown()


def ph_lockstep_virtual(cfg) -> dict:
    from plant.profiles import load_profile
    from rt.bus.urls import open_bus
    from rt.contract import registry
    from rt.nodes.ctrl.node import ControllerNode
    dur = load_profile("LP1").duration
    t_end = dur if cfg["lockstep_until"] is None else cfg["lockstep_until"]
    chan = f"benchls{os.getpid()}"
    w_start = time.perf_counter()
    bus = open_bus(f"virtual:{chan}")
    nodes, threads = [], []
    for spec in registry.builtin():
        b = open_bus(f"virtual:{chan}")
        cn = ControllerNode(spec.make_adapter(), b)
        th = threading.Thread(target=cn.run_lockstep, kwargs={"idle_timeout": 60.0, "start_timeout": 60.0},
                              daemon=True)
        th.start()
        nodes.append((cn, b))
        threads.append(th)
    try:
        node, acc, startup = _plant_lockstep(bus, t_end, w_start)
        run = _lockstep_run(node, t_end, cfg["budget"])
        out = _lockstep_result(run, node, acc, dur, t_end, startup)
        out["transport"] = "python-can virtual bus, plant + 4 ControllerNode threads in one process (one GIL)"
        return out
    finally:
        for cn, _ in nodes:
            cn.stop()
        for th in threads:
            th.join(5.0)
        for _, b in nodes:
            b.shutdown()
        bus.shutdown()


# ---------------------------------------------------------------------------------------------------
# phase: `make run` on a fresh clone
def _clean_env(**extra) -> dict:
    """This environment without any virtualenv of ours (a fresh shell's), plus `extra`."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    env["PATH"] = os.pathsep.join(d for d in env.get("PATH", "").split(os.pathsep)
                                  if not (Path(d) / "activate").exists())
    env.update(extra)
    return env


def _timed_make(target: str, cwd: Path, env: dict, timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        p = subprocess.run(["make", "--no-print-directory", target], cwd=str(cwd), env=env, capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"wall_s": time.perf_counter() - t0, "error": f"make {target} timed out after {timeout:.0f} s"}
    d = {"wall_s": time.perf_counter() - t0, "exit": p.returncode}
    if p.returncode != 0:
        d["error"] = f"make {target} exited {p.returncode}: " + " | ".join((p.stderr or p.stdout).strip()
                                                                              .splitlines()[-3:])[:300]
    return d


def ph_make_run(cfg) -> dict:
    """`make run` on a fresh clone of revision `cfg['revision']` (default HEAD of this checkout): `make venv`
    (the install: venv, pip, every extra) then `make run` (the main job), each timed. pip's download cache
    is this machine's (`cold_cache`: a new empty one, everything downloaded)."""
    if cfg["mode"] != "full":
        return {"na": "full run only (a fresh install takes minutes)"}
    rev = cfg.get("revision") or "HEAD"
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", rev + "^{commit}"], capture_output=True,
                         text=True).stdout.strip()
    if not sha:
        return {"error": f"{rev} is not a revision of this repository"}
    with tempfile.TemporaryDirectory(prefix="bench_mr_") as td:
        clone = Path(td) / "clone"
        subprocess.run(["git", "clone", "--quiet", "--no-checkout", str(ROOT), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "--quiet", sha], check=True)
        env = _clean_env(CI="true", **({"PIP_CACHE_DIR": str(Path(td) / "pip-cache")} if cfg.get("cold_cache") else {}))
        out = {"revision": rev, "commit": sha[:12], "pip_cache": "empty" if cfg.get("cold_cache") else "this machine's"}
        out["install"] = _timed_make("venv", clone, env, cfg["phase_timeout"] * 0.5)
        if "error" in out["install"]:
            return dict(out, error=out["install"]["error"])
        out["run"] = _timed_make("run", clone, env, cfg["phase_timeout"] * 0.5)
        if "error" in out["run"]:
            return dict(out, error=out["run"]["error"])
        out["total_wall_s"] = out["install"]["wall_s"] + out["run"]["wall_s"]
        try:
            s = json.loads((clone / "runs" / "make-run" / "summary.json").read_text())
            out["sim_s"] = s.get("sim_time_s")
            out["nodes"] = (s.get("timing") or {}).get("nodes")
        except (OSError, ValueError):
            pass
        return out


# ---------------------------------------------------------------------------------------------------
# phase: frame round trip
PING_ID, PONG_ID = 0x101, 0x102


def _raw_config(connect: list[str], listen: list[str]):
    from rt.bus.zenoh import session
    return session.config("peer", connect, listen, listen_strict=bool(listen))  # the buses' config


def echo_main(kind: str, url_or_port: str, seconds: float) -> int:
    """Echo process: ours (python-can zenoh bus) or raw (zenoh pub/sub), or socketcan."""
    end = time.monotonic() + seconds
    if kind == "raw":
        import queue

        import zenoh
        sess = zenoh.open(_raw_config([f"tcp/127.0.0.1:{url_or_port}"], ["tcp/127.0.0.1:0"]))
        q = queue.SimpleQueue()
        sub = sess.declare_subscriber("bench/raw/ping", lambda s: q.put(s.payload.to_bytes()))
        pub = sess.declare_publisher("bench/raw/pong", congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)
        while time.monotonic() < end:
            try:
                p = q.get(timeout=0.2)
            except queue.Empty:
                continue
            if p == b"quit":
                break
            pub.put(p)
        sub.undeclare()
        sess.close()
        return 0
    import can

    from rt.bus.urls import open_bus
    bus = open_bus(url_or_port)
    try:
        while time.monotonic() < end:
            m = bus.recv(0.2)
            if m is None:
                continue
            if m.arbitration_id == PING_ID:
                if bytes(m.data) == b"quit\0\0\0\0":
                    break
                bus.send(can.Message(arbitration_id=PONG_ID, data=m.data, is_extended_id=False))
    finally:
        bus.shutdown()
    return 0


def _spawn_echo(kind: str, arg: str, seconds: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--echo", kind, "--echo-arg", arg,
                             "--echo-seconds", str(seconds)], cwd=str(ROOT))


def _reap(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Wait for the echo process to quit; kill it if it does not."""
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def rtt_bus(url: str, echo_url: str, n: int) -> dict:
    import can

    from rt.bus.urls import open_bus
    bus = open_bus(url)
    proc = _spawn_echo("bus", echo_url, 60.0 + n * 0.05)
    clk = time.perf_counter_ns
    try:
        if url.startswith("zenoh"):
            _wait_peers(bus, 1, 30.0)
        # until the first echo comes back
        ok = False
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end and not ok:
            bus.send(can.Message(arbitration_id=PING_ID, data=b"\xff" * 8, is_extended_id=False))
            m = bus.recv(0.1)
            ok = m is not None and m.arbitration_id == PONG_ID
        if not ok:
            raise RuntimeError("echo process did not answer")
        while bus.recv(0.05) is not None:
            pass
        rtts = []
        for i in range(n + 50):
            data = i.to_bytes(8, "little")
            t0 = clk()
            bus.send(can.Message(arbitration_id=PING_ID, data=data, is_extended_id=False))
            while True:
                m = bus.recv(2.0)
                if m is None:
                    raise RuntimeError(f"ping {i} lost")
                if m.arbitration_id == PONG_ID and bytes(m.data) == data:
                    break
            if i >= 50:
                rtts.append(clk() - t0)
        bus.send(can.Message(arbitration_id=PING_ID, data=b"quit\0\0\0\0", is_extended_id=False))
        d = dist_us(rtts)
        return {"n": n, "p50_us": d["median_us"], "p99_us": d["p99_us"], "max_us": d["max_us"]}
    finally:
        _reap(proc)
        bus.shutdown()


def rtt_raw(n: int) -> dict:
    import queue

    import zenoh

    import can
    from rt.bus.zenoh.wire import encode_frame
    port = free_port()
    sess = zenoh.open(_raw_config([], [f"tcp/127.0.0.1:{port}"]))
    q = queue.SimpleQueue()
    sub = sess.declare_subscriber("bench/raw/pong", lambda s: q.put(s.payload.to_bytes()))
    pub = sess.declare_publisher("bench/raw/ping", congestion_control=zenoh.CongestionControl.BLOCK,
                                 reliability=zenoh.Reliability.RELIABLE)
    proc = _spawn_echo("raw", str(port), 60.0 + n * 0.05)
    clk = time.perf_counter_ns
    try:
        ok = False
        t_end = time.monotonic() + 30.0
        warm = encode_frame(can.Message(arbitration_id=PING_ID, data=b"\xff" * 8, is_extended_id=False), 1, 0)
        while time.monotonic() < t_end and not ok:
            pub.put(warm)
            try:
                q.get(timeout=0.1)
                ok = True
            except queue.Empty:
                pass
        if not ok:
            raise RuntimeError("raw echo process did not answer")
        time.sleep(0.1)
        while not q.empty():
            q.get_nowait()
        rtts = []
        for i in range(n + 50):
            payload = encode_frame(can.Message(arbitration_id=PING_ID, data=i.to_bytes(8, "little"),
                                               is_extended_id=False), 1, i)      # same 36-byte payload
            t0 = clk()
            pub.put(payload)
            while True:
                r = q.get(timeout=2.0)
                if r == payload:
                    break
            if i >= 50:
                rtts.append(clk() - t0)
        pub.put(b"quit")
        d = dist_us(rtts)
        return {"n": n, "p50_us": d["median_us"], "p99_us": d["p99_us"], "max_us": d["max_us"],
                "payload_bytes": len(payload)}
    finally:
        _reap(proc)
        sub.undeclare()
        sess.close()


def ph_rtt(cfg) -> dict:
    n = cfg["rtt_n"]
    purl, nurl = zenoh_urls("benchrtt")
    return {"ours_zenoh_interface": rtt_bus(purl, nurl, n), "raw_zenoh": rtt_raw(n),
            "method": "ping from this process, echo in a second process; p50/p99 over n pings after 50 warm-up; "
                      "raw: zenoh pub/sub, subscriber callback -> SimpleQueue -> main thread (same as the bus)"}


def ph_vcan_inner(cfg) -> dict:
    """Runs inside the VM."""
    n = cfg["rtt_n"]
    out = {"socketcan_vcan0": rtt_bus("socketcan:vcan0", "socketcan:vcan0", n)}
    purl, nurl = zenoh_urls("benchrttvm")
    out["zenoh_in_vm"] = rtt_bus(purl, nurl, n)
    out["kernel"] = platform.release()
    return out


def ph_vcan_rtt(cfg) -> dict:
    if not cfg["vcan"]:
        return {"na": "skipped in --quick/--smoke"}
    vm = TOOLS / "vcan-vm"
    if os.environ.get("VCAN_VM") == "1":
        return ph_vcan_inner(cfg)
    if not shutil.which("qemu-system-x86_64"):
        return {"na": "qemu-system-x86_64 not installed (tools/ci-vcan.sh)"}
    share = Path(tempfile.mkdtemp(prefix="bench_vm_", dir=str(ROOT / ".cache") if (ROOT / ".cache").is_dir() else None))
    outf = share / "vcan.json"
    cmd = [sys.executable, str(vm), "--share", str(share), "--timeout", "400", "--",
           sys.executable, str(Path(__file__).resolve()), "--phase", "vcan_inner", "--mode", cfg["mode"],
           "--out", str(outf)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=str(ROOT), capture_output=True, text=True, timeout=500)
    wall = time.perf_counter() - t0
    try:
        if p.returncode == 125:
            return {"na": "vcan VM unavailable here: " + p.stderr.strip().splitlines()[-1][:200]}
        if p.returncode != 0 or not outf.exists():
            return {"na": f"vcan VM run failed (exit {p.returncode}): {(p.stderr or p.stdout).strip()[-300:]}"}
        res = json.loads(outf.read_text())
        res["vm_wall_s"] = wall
        return res
    finally:
        shutil.rmtree(share, ignore_errors=True)


# ---------------------------------------------------------------------------------------------------
# phase: telemetry
def ph_telemetry(cfg) -> dict:
    try:
        import rt.telemetry.node  # noqa: F401
    except Exception as exc:  # noqa: BLE001
        return {"na": f"rt.telemetry.node not importable: {exc}"}
    tool = TOOLS / "bench_telemetry.py"
    if not tool.exists():
        return {"na": "tools/bench_telemetry.py missing"}
    p = subprocess.run([sys.executable, str(tool), "--seconds", str(cfg["telemetry_s"]), "--rate",
                        str(TELEMETRY_RATE_X), "--sample", str(max(0.5, cfg["telemetry_s"] / 5)), "--json"],
                       cwd=str(ROOT), capture_output=True, text=True, timeout=cfg["telemetry_s"] + 120)
    txt = p.stdout
    i = 0 if txt.startswith("{") else txt.find("\n{") + 1
    if i < 0 or not txt[i:].strip().startswith("{"):
        return {"na": f"bench_telemetry gave no JSON (exit {p.returncode}): {p.stderr.strip()[-300:]}"}
    res = json.loads(txt[i:])
    res.pop("rss_samples", None)
    res["exit_status"] = p.returncode
    return res


PHASE_FN = {"bus_load": ph_bus_load, "step_cost": ph_step_cost, "offline": ph_offline, "day_fast": ph_day_fast,
            "rt_loop": ph_rt_loop,
            "plant_rt": ph_plant_rt, "lockstep_zenoh": ph_lockstep_zenoh,
            "lockstep_zenoh_fifo": ph_lockstep_zenoh_fifo,
            "lockstep_zenoh_telemetry_fifo": ph_lockstep_zenoh_telemetry_fifo,
            "lockstep_zenoh_nofast": ph_lockstep_zenoh_nofast, "make_run": ph_make_run,
            "lockstep_zenoh_untagged": ph_lockstep_zenoh_untagged,
            "lockstep_zenoh_nolane": ph_lockstep_zenoh_nolane,
            "lockstep_zenoh_callback": ph_lockstep_zenoh_callback,
            "lockstep_zenoh_telemetry": ph_lockstep_zenoh_telemetry,
            "lockstep_zenoh_multihost": ph_lockstep_zenoh_multihost, "lockstep_virtual": ph_lockstep_virtual,
            "rtt": ph_rtt, "vcan_rtt": ph_vcan_rtt, "vcan_inner": ph_vcan_inner, "telemetry": ph_telemetry}


# ---------------------------------------------------------------------------------------------------
# table
def _f(v, fmt="{:.1f}"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return fmt.format(v)


def _ratio(a, b):
    try:
        if a is None or b is None or b == 0 or not math.isfinite(a) or not math.isfinite(b):
            return "n/a"
        return f"{a / b:.2f}"
    except TypeError:
        return "n/a"


LOCKSTEP_ROWS = (("lockstep_zenoh", "Zenoh, 5 processes, normal priority"),
                 ("lockstep_zenoh_fifo", "Zenoh, 5 processes, SCHED_FIFO"),
                 ("lockstep_zenoh_telemetry", "Zenoh + telemetry (make run), normal priority"),
                 ("lockstep_zenoh_telemetry_fifo", "Zenoh + telemetry, SCHED_FIFO"),
                 ("lockstep_zenoh_nofast", "every frame over Zenoh, normal priority"),
                 ("lockstep_zenoh_untagged", "over Zenoh without source tags"),
                 ("lockstep_zenoh_nolane", "over Zenoh without the lane"),
                 ("lockstep_zenoh_callback", "over Zenoh, callback receive mode"),
                 ("lockstep_virtual", "virtual bus, 1 process"))

# side-by-side rows within one run: (what, phase, reference phase)
LOCKSTEP_PAIRS = (("+ telemetry, normal priority vs SCHED_FIFO", "lockstep_zenoh_telemetry",
                   "lockstep_zenoh_telemetry_fifo"),
                  ("normal priority vs SCHED_FIFO", "lockstep_zenoh", "lockstep_zenoh_fifo"),
                  ("local fast path vs every frame over Zenoh", "lockstep_zenoh", "lockstep_zenoh_nofast"),
                  ("over Zenoh, with vs without source tags", "lockstep_zenoh_nofast", "lockstep_zenoh_untagged"),
                  ("over Zenoh, with vs without the charger's lane", "lockstep_zenoh_nofast", "lockstep_zenoh_nolane"),
                  ("over Zenoh, channel vs callback receive mode", "lockstep_zenoh_nofast", "lockstep_zenoh_callback"),
                  ("Zenoh vs the virtual-bus floor", "lockstep_zenoh", "lockstep_virtual"))


def _node_cpu_per_sim_min(d: dict) -> dict[str, float]:
    """node -> CPU seconds per simulated minute in a lockstep phase (the plant: this process's CPU)."""
    minutes = d["sim_s"] / 60.0
    cpu = {"PLANT": d.get("cpu_s_this_process")}
    cpu.update(d.get("controllers_cpu_s") or {})
    return {k: v / minutes for k, v in cpu.items() if v is not None and minutes > 0}


def _lockstep_rows(R: dict, add, na) -> None:
    for ph, lab in LOCKSTEP_ROWS:
        d = R.get(ph, {})
        if "real_time_factor" not in d:
            na(f"lockstep LP1 {lab}", d)
            continue
        part = "" if d["target_sim_s"] >= d["profile_duration_s"] - 1e-6 else f" (first {d['target_sim_s']:.0f} s)"
        est = " (extrapolated)" if d.get("extrapolated") else ""
        wall = d.get("wall_s_estimated_full", d["wall_s"])
        target = d["target_sim_s"] / LOCKSTEP_RTF_TARGET
        add(f"lockstep LP1{part} {lab}: wall time [s]{est}", _f(wall), f"{_f(target)} ({LOCKSTEP_RTF_TARGET:g}x target)",
            _ratio(wall, target))
        add(f"lockstep LP1{part} {lab}: real-time factor", f"{_f(d['real_time_factor'])}x",
            f"{LOCKSTEP_RTF_TARGET:g}x (target; moonshot {LOCKSTEP_RTF_MOONSHOT:g}x)",
            _ratio(d["real_time_factor"], LOCKSTEP_RTF_TARGET))
    for ph, lab in (("lockstep_zenoh_telemetry", "+ telemetry, normal priority"),
                    ("lockstep_zenoh_telemetry_fifo", "+ telemetry, SCHED_FIFO")):
        d = R.get(ph, {})
        if "real_time_factor" in d:
            for node, v in sorted(_node_cpu_per_sim_min(d).items()):
                add(f"lockstep LP1 {lab}: {node} CPU s per simulated minute", _f(v, "{:.2f}"), "-", "-")
    for what, a_ph, b_ph in LOCKSTEP_PAIRS:
        a, b = R.get(a_ph, {}), R.get(b_ph, {})
        if "real_time_factor" in a and "real_time_factor" in b:
            add(f"lockstep RTF: {what}", f"{_f(a['real_time_factor'])}x", f"{_f(b['real_time_factor'])}x",
                _ratio(a["real_time_factor"], b["real_time_factor"]))
    for ph, lab in (("lockstep_zenoh", "normal priority"), ("lockstep_zenoh_telemetry", "+ telemetry")):
        w = R.get(ph, {}).get("where_time_goes")
        if w:
            add(f"lockstep {lab}: plant wall per step: physics / send / drain+apply / ack wait / rest [us]",
                " / ".join(_f(v["us_per_step"], "{:.0f}") for k, v in w.items() if isinstance(v, dict)), "-", "-")
    _multihost_rows(R.get("lockstep_zenoh_multihost", {}), add, na)


def _multihost_rows(lm: dict, add, na) -> None:
    if "extra_us_per_step" in lm:
        a, b = lm["two_routers"], lm["one_host"]
        add(f"lockstep LP1 (first {lm['target_sim_s']:.0f} s) wall per step [us]: two routers over TLS vs one host "
            f"(+{lm['extra_us_per_step']:.0f} us per step)", _f(a["wall_us_per_step"], "{:.0f}"),
            _f(b["wall_us_per_step"], "{:.0f}"), _ratio(a["wall_us_per_step"], b["wall_us_per_step"]))
    else:
        why = [d for d in (lm, lm.get("two_routers", {}), lm.get("one_host", {})) if "na" in d or "error" in d]
        na("lockstep LP1 two routers over TLS", why[0] if why else lm)


MAKE_RUN_TARGET_S = 180.0     # `make run` on a fresh clone, install included, 2 cores


def _make_run_rows(d: dict, add, na) -> None:
    if "total_wall_s" not in d:
        na("make run on a fresh clone", d)
        return
    cache = f"pip cache {d.get('pip_cache', '?')}"
    add(f"make run on a fresh clone, install included ({cache}): wall [s]", _f(d["total_wall_s"], "{:.0f}"),
        f"{MAKE_RUN_TARGET_S:g} (target)", _ratio(d["total_wall_s"], MAKE_RUN_TARGET_S))
    add(f"make run on a fresh clone: install (make venv, {cache}) / the run [s]",
        f"{_f(d['install']['wall_s'], '{:.0f}')} / {_f(d['run']['wall_s'], '{:.0f}')}", "-", "-")


def _rows_step_cost(R: dict, add, na) -> None:
    sc = R.get("step_cost", {})
    if "dt_1ms" in sc:
        for dtk, lab in (("dt_1ms", "1 ms"), ("dt_10ms", "10 ms")):
            d = sc[dtk]
            for part in ("battery", "charger", "grid", "islanding", "drive1", "drive2", "ship"):
                add(f"step cost {lab}: {part} median / p99 [us]",
                    f"{_f(d[part]['median_us'])} / {_f(d[part]['p99_us'])}", "-", "-")
            e = d["electrical_plus_drives"]
            add(f"step cost {lab}: electrical + 2 drives median / p99 [us]",
                f"{_f(e['median_us'])} / {_f(e['p99_us'])}", f"{STEP_BUDGET_US:g} (budget)",
                _ratio(e["median_us"], STEP_BUDGET_US))
            t = d["plant_total"]
            add(f"step cost {lab}: whole plant step median / p99 [us]", f"{_f(t['median_us'])} / {_f(t['p99_us'])}",
                "1000 (1 ms period)" if dtk == "dt_1ms" else "10000 (10 ms period)",
                _ratio(t["median_us"], 1000.0 if dtk == "dt_1ms" else 10000.0))
    else:
        na("plant step cost", sc)



def _rows_offline(R: dict, add, na) -> None:
    of = R.get("offline", {})
    for prof in ("LP1", "day"):
        d = of.get(prof)
        if not d or "wall_s" not in d:
            na(f"offline {prof}", d or of)
            continue
        part = "" if d["sim_s"] >= d["profile_duration_s"] - 1e-6 else f" (first {d['sim_s']:.0f} s)"
        wall = d.get("wall_s_estimated_full", d["wall_s"])
        est = " (extrapolated)" if d.get("extrapolated") else ""
        base = d["target_sim_s"] if not d.get("extrapolated") else d["profile_duration_s"]
        add(f"offline {prof}{part} wall time [s]{est}", _f(wall), f"{_f(base, '{:.0f}')} (real time)",
            _ratio(wall, base))
        add(f"offline {prof}{part} real-time factor (CPU-time RTF)",
            f"{_f(d['real_time_factor'])}x ({_f(d['cpu_real_time_factor'])}x)", "1x (real time)",
            _f(d["real_time_factor"], "{:.1f}"))



def _rows_fast_day(R: dict, add, na) -> None:
    df = R.get("day_fast", {})
    if "fast" in df:
        r, f = df["ref"], df["fast"]
        lab = "day" if df.get("t_end_s") is None else f"day (first {f['sim_s']:.0f} s)"
        add(f"day_fast: {lab} wall time [s], fast vs {df['dt_s']*1e3:g} ms", _f(f["wall_s"]), _f(r["wall_s"]),
            _ratio(f["wall_s"], r["wall_s"]))
        add(f"day_fast: {lab} CPU time [s], fast vs {df['dt_s']*1e3:g} ms", _f(f["cpu_s"]), _f(r["cpu_s"]),
            _ratio(f["cpu_s"], r["cpu_s"]))
        add(f"day_fast: {lab} plant steps", str(f["plant_steps"]), str(r["plant_steps"]),
            _ratio(f["plant_steps"], r["plant_steps"]))
        if df.get("t_end_s") is None:
            add("day_fast: day wall time vs the 60 s target [s]", _f(f["wall_s"]), "60 (target; moonshot 20)",
                _ratio(f["wall_s"], 60.0))
        crit = 100.0 * df["criterion_rel"]
        for key, name, where in (("worst_energy_rel_error", "per-crossing phase energy", "worst_energy_where"),
                                 ("worst_soc_min_rel_error", "per-crossing min SOC", "worst_soc_min_crossing"),
                                 ("worst_shore_rel_error", "per-crossing shore energy", "worst_shore_crossing")):
            v = 100.0 * abs(df[key])
            add(f"day_fast: {lab} {name}, largest |fast - ref| / ref [%] ({df['n_crossings']} crossings; at "
                f"{df[where] if df[where] is not None else '-'})", _f(v, "{:.4f}"), f"{crit:g} (criterion)", _ratio(v, crit))
    else:
        na("day_fast", df)



def _rows_rt_loop(R: dict, add, na) -> None:
    rl = R.get("rt_loop", {})
    if "naive" in rl:
        a, b = rl["fixed_step_loop"], rl["naive"]
        lab = f"1 kHz loop {rl['seconds']:g} s, {rl['work_us']:.0f} us work"
        for key, name in (("exec_median_us", "exec median"), ("exec_p99_us", "exec p99"), ("exec_max_us", "exec max"),
                          ("late_p50_us", "lateness p50"), ("late_p99_us", "lateness p99"),
                          ("late_max_us", "lateness max")):
            add(f"{lab}: {name} [us] (FixedStepLoop vs sleep(dt))", _f(a[key]), _f(b[key]), _ratio(a[key], b[key]))
        add(f"{lab}: overruns (%)", f"{a['overruns']} ({a['overrun_pct']:.3f} %)",
            f"{b['overruns']} ({b['overrun_pct']:.3f} %)", _ratio(a["overruns"], b["overruns"]))
        add(f"{lab}: drift at end [ms]", _f(a["drift_ms"], "{:.3f}"), _f(b["drift_ms"], "{:.3f}"),
            _ratio(a["drift_ms"], b["drift_ms"]))
    else:
        na("real-time loop", rl)



def _rows_plant_rt(R: dict, add, na) -> None:
    pr = R.get("plant_rt", {})
    for key, lab in (("alone", "alone"), ("with_controllers", "+ 4 controllers"),
                     ("with_controllers_telemetry", "+ controllers + telemetry")):
        d = pr.get(key)
        if not d or "late_p99_us" not in d:
            na(f"plant realtime 1 kHz {lab}", d or pr)
            continue
        L = f"plant realtime 1 kHz {d['seconds']:g} s {lab}"
        add(f"{L}: exec median / p99 / max [us]",
            f"{_f(d['exec_median_us'])} / {_f(d['exec_p99_us'])} / {_f(d['exec_max_us'], '{:.0f}')}", "1000 (period)",
            _ratio(d["exec_p99_us"], 1000.0))
        add(f"{L}: lateness p50 / p99 / max [us]",
            f"{_f(d['late_p50_us'])} / {_f(d['late_p99_us'])} / {_f(d['late_max_us'], '{:.0f}')}",
            f"p99 < {LATE_P99_TARGET_US:g} (target)", _ratio(d["late_p99_us"], LATE_P99_TARGET_US))
        add(f"{L}: overruns", f"{d['overruns']} ({d['overrun_pct']:.3f} %)", f"< {OVERRUN_TARGET_PCT:g} % (target)",
            _ratio(d["overrun_pct"], OVERRUN_TARGET_PCT))



def _rows_rtt(R: dict, add, na) -> None:
    rt_ = R.get("rtt", {})
    if "raw_zenoh" in rt_:
        a, b = rt_["ours_zenoh_interface"], rt_["raw_zenoh"]
        add("frame round trip p50 [us] (zenoh interface vs raw zenoh)", _f(a["p50_us"]), _f(b["p50_us"]),
            _ratio(a["p50_us"], b["p50_us"]))
        add("frame round trip p99 [us] (zenoh interface vs raw zenoh)", _f(a["p99_us"]), _f(b["p99_us"]),
            _ratio(a["p99_us"], b["p99_us"]))
    else:
        na("frame round trip zenoh", rt_)
    vr = R.get("vcan_rtt", {})
    if "socketcan_vcan0" in vr:
        a, b = vr["socketcan_vcan0"], vr["zenoh_in_vm"]
        add("frame round trip p50 / p99 [us], in VM: vcan0 vs zenoh interface",
            f"{_f(a['p50_us'])} / {_f(a['p99_us'])}", f"{_f(b['p50_us'])} / {_f(b['p99_us'])}",
            _ratio(a["p50_us"], b["p50_us"]))
    else:
        na("frame round trip vcan (VM)", vr)
    te = R.get("telemetry", {})
    if "frames_per_s" in te:
        add(f"telemetry sustained frames/s ({te['rate_x']:g}x nominal, {te['seconds']:g} s; dropped "
            f"{te['dropped']}, {te['cpu_us_per_frame']:.0f} us CPU/frame)",
            _f(te["frames_per_s"], "{:.0f}"), _f(te["expected_frames_per_s"], "{:.0f}") + " (offered)",
            _ratio(te["frames_per_s"], te["expected_frames_per_s"]))
    else:
        na("telemetry frames/s", te)
    bl = R.get("bus_load", {})
    if "total_percent" in bl:
        add("bus load of the DBC set at 500 kbit/s [%]", _f(bl["total_percent"]), f"{BUS_LOAD_BUDGET_PCT:g} (budget)",
            _ratio(bl["total_percent"], BUS_LOAD_BUDGET_PCT))
    else:
        na("bus load", bl)



def _rows_make_run(R: dict, add, na) -> None:
    _make_run_rows(R.get("make_run", {}), add, na)


ROW_SECTIONS = (_rows_step_cost, _rows_offline, _rows_fast_day, _rows_rt_loop, _rows_plant_rt, _lockstep_rows, _rows_make_run, _rows_rtt)


def build_rows(R: dict) -> list[tuple[str, str, str, str]]:
    """The table's rows from the phases' results (ours, or a baseline's: a result a section cannot read
    becomes an n/a row naming what it lacks)."""
    rows = []

    def add(fig, ours, base, ratio):
        rows.append((fig, ours, base, ratio))

    def na(prefix, d):
        reason = d.get("na") or d.get("error") or d.get("skipped") or "n/a"
        add(prefix, "n/a", "n/a", reason[:120])
    for section in ROW_SECTIONS:
        try:
            section(R, add, na)
        except (KeyError, TypeError, AttributeError) as exc:
            add(f"{section.__name__.strip('_').replace('_', ' ')}", "n/a", "n/a",
                f"result without {type(exc).__name__}: {exc}"[:120])
    return rows


def format_table(rows) -> str:
    out = ["| figure | ours | baseline | ratio |", "|---|---|---|---|"]
    out += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------------
def run_phase_subprocess(name: str, mode: str, extra: dict, timeout: float, root: Path = ROOT,
                         normal_only: bool = False) -> dict:
    """One phase in a child process, with the code of the checkout `root` (this one, or --against's).
    `normal_only`: the child cannot raise its scheduling priority (CAP_SYS_NICE dropped with setpriv): a
    phase that asks for SCHED_FIFO is refused it and runs at normal priority."""
    with tempfile.TemporaryDirectory(prefix="bench_ph_") as td:
        out = Path(td) / "out.json"
        cmd = [sys.executable, str(root / "tools" / "bench.py"), "--phase", name, "--mode", mode, "--out", str(out)]
        if normal_only:
            if shutil.which("setpriv") is None:
                return {"na": "needs setpriv (util-linux) to run this baseline at normal priority"}
            cmd = ["setpriv", "--bounding-set", "-sys_nice", "--"] + cmd
        if extra:
            cmd += ["--extra", json.dumps(extra)]
        env = dict(os.environ, PYTHONPATH=str(root)) if root != ROOT else None
        t0 = time.perf_counter()
        try:
            p = subprocess.run(cmd, cwd=str(root), capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            return {"error": f"phase {name} timed out after {timeout:.0f} s"}
        wall = time.perf_counter() - t0
        if p.returncode != 0 or not out.exists():
            tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
            return {"error": f"phase {name} failed (exit {p.returncode}): {' | '.join(tail)[:400]}"}
        res = json.loads(out.read_text())
        res["phase_wall_s"] = wall
        return res


def checkout(rev: str, into: Path) -> Path:
    """The tree of git revision `rev` of this repository, unpacked into `into` (git archive: no worktree)."""
    try:
        data = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], capture_output=True,
                              check=True).stdout
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        err = getattr(exc, "stderr", b"") or b""
        raise SystemExit(f"bench.py: --against {rev}: not a revision of this git repository "
                         f"({err.decode(errors='replace').strip() or exc})") from None
    import io
    import tarfile
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        tf.extractall(into, filter="data")
    return into


def before_after(rows, base_rows, rev: str) -> str:
    """The figures both runs have, ours beside the revision's: | figure | ours | REV | ratio |."""
    theirs = {a: b for a, b, _c, _d in base_rows}

    def num(v):
        m = re.match(r"\s*(-?[0-9.]+(?:e-?[0-9]+)?)", str(v))
        return float(m.group(1)) if m else None
    out = [f"| figure | ours | {rev} | ratio |", "|---|---|---|---|"]
    for a, b, _c, _d in rows:
        if a in theirs and not (b == "n/a" and theirs[a] == "n/a"):
            out.append(f"| {a} | {b} | {theirs[a]} | {_ratio(num(b), num(theirs[a]))} |")
    return "\n".join(out)


# the phases of a baseline whose bench predates the priority rows: phase -> (its phase, at normal priority
# only). Lockstep ran at SCHED_FIFO by default there; the normal-priority rows pair with its
# lockstep_zenoh_normal_prio, or with its FIFO phase run where it cannot raise its priority.
LEGACY_BASELINE = {"lockstep_zenoh": ("lockstep_zenoh_normal_prio", False),
                   "lockstep_zenoh_fifo": ("lockstep_zenoh", False),
                   "lockstep_zenoh_telemetry": ("lockstep_zenoh_telemetry", True),
                   "lockstep_zenoh_telemetry_fifo": ("lockstep_zenoh_telemetry", False),
                   "lockstep_zenoh_nofast": ("lockstep_zenoh_normal_prio", False),
                   "lockstep_zenoh_untagged": ("lockstep_zenoh_untagged", True),
                   "lockstep_zenoh_nolane": ("lockstep_zenoh_nolane", True),
                   "lockstep_zenoh_callback": ("lockstep_zenoh_callback", True)}


def baseline_phase(ph: str, mode: str, extra: dict, timeout: float, base_dir: Path, rev: str, cache: dict) -> dict:
    """Phase `ph` with the code of revision `rev` (unpacked in `base_dir`). `make_run` clones `rev` itself;
    a baseline bench without the priority rows runs its matching phase (LEGACY_BASELINE), once for all
    rows that share it."""
    if ph == "make_run":
        return run_phase_subprocess(ph, mode, dict(extra, revision=rev), timeout)
    legacy = '"lockstep_zenoh_fifo"' not in (base_dir / "tools" / "bench.py").read_text()
    name, normal_only = LEGACY_BASELINE.get(ph, (ph, False)) if legacy else (ph, False)
    key = (name, normal_only)
    if key not in cache:
        cache[key] = run_phase_subprocess(name, mode, extra, timeout, root=base_dir, normal_only=normal_only)
        if normal_only:
            cache[key]["run_as"] = "CAP_SYS_NICE dropped: its SCHED_FIFO request refused, normal priority"
    return cache[key]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke check, < 2 min")
    ap.add_argument("--smoke", action="store_true", help="harness test: ~1 s per figure, no VM")
    ap.add_argument("--json", metavar="FILE", help="write every figure as JSON")
    ap.add_argument("--only", help="comma list of phases to run (default all): " + ",".join(PHASES))
    ap.add_argument("--budget", type=float, default=None,
                    help="wall-time budget [s] of the long runs (day, lockstep) before extrapolating")
    ap.add_argument("--against", metavar="REV",
                    help="also run the chosen phases with the code of git revision REV (e.g. main, HEAD~3), each "
                         "phase right after ours, and print the figures side by side (before/after a change)")
    ap.add_argument("--phase", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--extra", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--echo", help=argparse.SUPPRESS)
    ap.add_argument("--echo-arg", help=argparse.SUPPRESS)
    ap.add_argument("--echo-seconds", type=float, default=60.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.echo:
        return echo_main(args.echo, args.echo_arg, args.echo_seconds)
    mode = args.mode or ("smoke" if args.smoke or os.environ.get("BEIPS_BENCH_SMOKE") == "1"
                         else "quick" if args.quick else "full")
    cfg = dict(MODES[mode])
    cfg["mode"] = mode
    if args.budget is not None:
        cfg["budget"] = args.budget
    if args.extra:
        cfg.update(json.loads(args.extra))

    if args.phase:                                 # child: one phase
        from rt.timing.realtime import SINGLE_THREAD_MATH
        os.environ.update(SINGLE_THREAD_MATH)      # numpy without a thread pool, as the nodes of `beips run`
        res = PHASE_FN[args.phase](cfg)
        Path(args.out).write_text(json.dumps(res, indent=1, default=float))
        return 0

    phases = [p.strip() for p in args.only.split(",")] if args.only else list(PHASES)
    unknown = set(phases) - set(PHASES)
    if unknown:
        ap.error(f"unknown phases {sorted(unknown)}")
    t_start = time.perf_counter()
    info = machine_info()
    info["loadavg_start"] = os.getloadavg()
    info["date_utc"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"bench ({mode}): {info['cpu_model']}, {info['cores']} cores, Python {info['python']}, "
          f"load average {' '.join(f'{x:.2f}' for x in info['loadavg_start'])}", flush=True)
    base_dir = None
    if args.against:
        base_dir = checkout(args.against, Path(tempfile.mkdtemp(prefix="bench_against_")))
    R: dict = {}
    B: dict = {}
    base_cache: dict = {}
    extra_common = {"budget": cfg["budget"]} if args.budget is not None else {}
    for ph in phases:
        print(f"  {ph} ...", end="", flush=True)
        extra = dict(extra_common)
        if ph == "rt_loop":           # the same work as the plant: the measured 1 ms step median
            sc = R.get("step_cost", {}).get("dt_1ms", {}).get("plant_total")
            if sc and math.isfinite(sc.get("median_us", float("nan"))):
                extra.update(work_us=round(sc["median_us"], 1),
                             work_source="busy-spin of the measured whole-plant step median at 1 ms")
        la0 = os.getloadavg()
        timeout = max(cfg["phase_timeout"], cfg["day_fast_timeout"]) if ph == "day_fast" else cfg["phase_timeout"]
        R[ph] = run_phase_subprocess(ph, mode, extra, timeout)
        R[ph]["loadavg_before"] = la0
        print(f" {R[ph].get('phase_wall_s', 0):.1f} s" + (f"  [{R[ph]['error']}]" if "error" in R[ph] else ""),
              flush=True)
        if base_dir is not None:
            print(f"  {ph} ({args.against}) ...", end="", flush=True)
            B[ph] = baseline_phase(ph, mode, extra, timeout, base_dir, args.against, base_cache)
            print(f" {B[ph].get('phase_wall_s', 0):.1f} s" + (f"  [{B[ph]['error']}]" if "error" in B[ph] else ""),
                  flush=True)
    info["loadavg_end"] = os.getloadavg()
    info["total_wall_s"] = time.perf_counter() - t_start
    rows = build_rows(R)
    table = format_table(rows)
    print()
    print(table)
    print()
    against = None
    if base_dir is not None:
        against = before_after(rows, build_rows(B), args.against)     # the same rows from its results
        print(f"before/after: this checkout vs {args.against}, phase by phase in the same run")
        print(against)
        print()
        shutil.rmtree(base_dir, ignore_errors=True)
    print(f"machine: {info['cpu_model']}, {info['cores']} cores, Python {info['python']}; load average "
          f"start {' '.join(f'{x:.2f}' for x in info['loadavg_start'])}, end "
          f"{' '.join(f'{x:.2f}' for x in info['loadavg_end'])}; total {info['total_wall_s']:.0f} s")
    doc = {"version": 1, "mode": mode, "machine": info, "config": cfg, "results": R,
           "table": [dict(zip(("figure", "ours", "baseline", "ratio"), r)) for r in rows],
           "table_markdown": table}
    if base_dir is not None:
        doc["against"] = {"revision": args.against, "results": B, "table_markdown": against}
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=1, default=float) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
