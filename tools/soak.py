"""Soak test (not part of `make test`): run the bench for a long time with periodic random fault
injection and report memory growth, overruns, faults detected vs injected (all must be detected) and
that every safe state recovered.

    python tools/soak.py --sim-hours 10                 # lockstep, in-process (plant + 4 controllers on a
                                                        # virtual bus, rt/bench/inprocess.py), 'day' profile
    python tools/soak.py --minutes 5                    # the same, stopped after 5 wall minutes
    python tools/soak.py --realtime --minutes 60        # real time at 100 Hz, controllers as processes (Bench)

Every `--every` sim seconds (default 20) one fault is drawn (seeded) from the catalogue below, held for
`--hold` s, then cleared; `--settle` s later the bench must be back in normal operation (no command
timed out, no protection latched, converters/drives not in FAULT, bus within 5 % of 750 V). If it is not,
the check is repeated every 0.5 s for up to `--grace` s more (real time on a loaded 2-core box: a
restarted controller process can need more than the settle time to import and join, and a loop that
catches up after a stall makes every command look stale for a moment); the extra time is reported per
fault (`late_s`) and as a maximum. Exit status 1 if a fault went undetected or a safe state did not
recover within settle + grace.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import resource
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))



def rss_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# (spec, what to read before/during, detection predicate)
def catalogue(realtime: bool):
    cmds = ["Drv1_Cmd", "Drv2_Cmd", "Conv_Cmd"]
    cat = []
    for m in cmds:
        cat.append(({"kind": "stop", "message": m}, lambda n, a, b: b["timeouts"] > a["timeouts"]))
        cat.append(({"kind": "bad_crc", "message": m}, lambda n, a, b: b["bad_crc"] > a["bad_crc"]))
        cat.append(({"kind": "corrupt", "message": m}, lambda n, a, b: b["bad_crc"] > a["bad_crc"]))
        cat.append(({"kind": "duplicate", "message": m}, lambda n, a, b: b["repeated"] > a["repeated"]))
        cat.append(({"kind": "drop", "message": m, "prob": 0.3},
                    lambda n, a, b: b["lost"] > a["lost"] or b["timeouts"] > a["timeouts"]))
    cat.append(({"kind": "bus_off", "node": "DRV2_CTRL"}, lambda n, a, b: b["timeouts"] > a["timeouts"]))
    for i in (1, 2):
        cat.append(({"kind": "conv_fail", "index": i}, lambda n, a, b, i=i: b[f"conv{i}_fault_seen"]))
        cat.append(({"kind": "drive_phase", "index": i}, lambda n, a, b, i=i: b[f"drv{i}_fault_seen"]))
    cat.append(({"kind": "string_lost", "value": 1}, lambda n, a, b: b["cap_min"] < a["cap"] - 1.0))
    cat.append(({"kind": "shore_lost"}, lambda n, a, b: b["shore_off_seen"]))
    if realtime:
        # controllers are processes: their plausibility detections reach the plant as Fault acknowledges
        def fault_acks(node_name):
            return lambda n, a, b: b["fault_acks"].get(node_name, 0) > a["fault_acks"].get(node_name, 0)
        for i in (1, 2):
            m = f"Drv{i}_Status"
            cat.append(({"kind": "offset", "message": m, "signal": "Speed", "value": 40.0}, fault_acks(f"DRV{i}_CTRL")))
            cat.append(({"kind": "noise", "message": m, "signal": "Speed", "value": 20.0}, fault_acks(f"DRV{i}_CTRL")))
        cat.append(({"kind": "offset", "message": "Batt_Status", "signal": "Vbatt", "value": 10.0},
                    fault_acks("CONV_CTRL")))
        # process fault: the controller is killed, the plant's command timeout is the detection, the soak
        # restarts it (Bench.restart) when the hold ends
        cat.append(({"kind": "kill", "node": "DRV1_CTRL"}, lambda n, a, b: b["timeouts"] > a["timeouts"]))
        cat.append(({"kind": "kill", "node": "CONV_CTRL"}, lambda n, a, b: b["timeouts"] > a["timeouts"]))
    if not realtime:
        cat.append(({"kind": "frozen_counter", "message": "Helm_Cmd"},
                    lambda n, a, b: b["ctrl_repeated"] > a["ctrl_repeated"]))
        # signal faults on supervised status signals: the controllers' plausibility counters
        # (rt/nodes/ctrl/plausibility.py; the in-process rig's nodes are built with plausibility=True below)
        def implaus(msg, rule):
            return lambda n, a, b: b["implausible"].get((msg, rule), 0) > a["implausible"].get((msg, rule), 0)
        for i in (1, 2):
            m = f"Drv{i}_Status"
            pair = f"pair:Speed~Eng{i}_Signals.Eng{i}_Speed"
            cat.append(({"kind": "offset", "message": m, "signal": "Speed", "value": 40.0}, implaus(m, pair)))
            cat.append(({"kind": "noise", "message": m, "signal": "Speed", "value": 20.0}, implaus(m, pair)))
            # stuck at 0 rpm: the pair rule (the shaft turns) or, at standstill, nothing to see - any rule
            cat.append(({"kind": "stuck", "message": m, "signal": "Speed", "value": 0.0},
                        lambda n, a, b, m=m: b["implausible_msg"].get(m, 0) > a["implausible_msg"].get(m, 0)
                        or b["drv_speed_at_rest"][m]))
        cat.append(({"kind": "offset", "message": "Batt_Status", "signal": "Vbatt", "value": 10.0},
                    implaus("Batt_Status", "rate:Vbatt+Ibatt")))
        cat.append(({"kind": "noise", "message": "Batt_Status", "signal": "Ibatt", "value": 100.0},
                    implaus("Batt_Status", "rate:Vbatt+Ibatt")))
        cat.append(({"kind": "stuck", "message": "Batt_Status", "signal": "SOC", "value": 0.05},
                    implaus("Batt_Status", "rate:SOC")))
    return cat


def snapshot(node, ctrls=None) -> dict:
    s = node.codec.stats
    d = {"timeouts": node.faults["timeouts"], "bad_crc": s.bad_crc, "repeated": s.counter_repeated,
         "lost": s.frames_lost, "cap": node.plant.battery.capacity_Ah}
    d["ctrl_repeated"] = sum(cn.codec.stats.counter_repeated for cn, _ in (ctrls or {}).values())
    imp: dict = {}
    per_msg: dict = {}
    for cn, _ in (ctrls or {}).values():
        for m, c in getattr(cn.stats, "implausible", {}).items():
            for r, k in c.items():
                imp[(m, r)] = imp.get((m, r), 0) + k
                per_msg[m] = per_msg.get(m, 0) + k
    d["implausible"], d["implausible_msg"] = imp, per_msg
    d["fault_acks"] = dict(node.ctrl_fault_acks)
    # a stuck-at-0 speed while the motor really is (nearly) at rest is not observable
    d["drv_speed_at_rest"] = {f"Drv{j + 1}_Status": abs(node.plant.out.ship.motor_speed_rpm[j]) < 1.0 for j in (0, 1)}
    return d


class During:
    """Flags sampled every step while a fault is active."""

    def __init__(self, node):
        self.node = node
        self.d = {"conv1_fault_seen": False, "conv2_fault_seen": False, "drv1_fault_seen": False,
                  "drv2_fault_seen": False, "shore_off_seen": False, "cap_min": node.plant.battery.capacity_Ah}

    def sample(self):
        n, d = self.node, self.d
        o = n.plant.out
        d["conv1_fault_seen"] |= o.grid.conv1.mode == 3
        d["conv2_fault_seen"] |= o.grid.conv2.mode == 3
        for j in (0, 1):
            d[f"drv{j + 1}_fault_seen"] |= bool(n._signals(f"Drv{j + 1}_Status")["Fault"])   # noqa: SLF001
        d["shore_off_seen"] |= not n.inp.shore_connected
        d["cap_min"] = min(d["cap_min"], n.plant.battery.capacity_Ah)


def healthy(node) -> list[str]:
    bad = [f"{m} timed out" for m, st in node.cmds.items() if st.timed_out]
    o = node.plant.out
    pr = o.protection
    if pr.battery_trip or pr.conv_trip or any(pr.drive_trip) or pr.charger_trip:
        bad.append(f"protection latched {node.fault_summary()['protection']}")
    if node.commands.conv_tripped:
        bad.append("converters tripped (command timeout)")
    if o.grid.conv1.mode == 3 or o.grid.conv2.mode == 3:
        bad.append("converter in FAULT")
    if abs(o.grid.v_bus - 750.0) > 0.05 * 750.0:
        bad.append(f"bus {o.grid.v_bus:.1f} V")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0, help="wall-time limit (default 60)")
    ap.add_argument("--sim-hours", type=float, default=None, help="sim-time limit (lockstep)")
    ap.add_argument("--realtime", action="store_true", help="real time, controllers as processes")
    ap.add_argument("--profile", default="day")
    ap.add_argument("--every", type=float, default=20.0, help="sim s between faults")
    ap.add_argument("--hold", type=float, default=2.0, help="fault duration, sim s")
    ap.add_argument("--settle", type=float, default=5.0, help="sim s after clearing before the health check")
    ap.add_argument("--grace", type=float, default=10.0,
                    help="sim s more the health check may wait for a late recovery (reported)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None, help="write the report here too")
    a = ap.parse_args(argv)
    rng = random.Random(a.seed)
    cat = catalogue(a.realtime)
    t_wall0 = time.monotonic()
    wall_end = t_wall0 + a.minutes * 60.0
    sim_end = a.sim_hours * 3600.0 if a.sim_hours else float("inf")

    if a.realtime:
        from rt.bench.testbench import Bench
        bench = Bench(profile=a.profile, mode="realtime", soc0=0.8).start()
        node, ctrls = bench.plant, {}
        _ = bench.injector                  # wires the plant injector's kill hook to bench.kill
        node.tap = None            # Bench keeps every frame for bench.signal(): not for an hour-long run
        node.run(until=60.0, condition=lambda: node.t > 2.0 and all(
            st.signals is not None and not st.timed_out for st in node.cmds.values()))

        def advance(dt, per_step=None):
            # one loop run per interval (re-creating the loop every step would itself cause timeouts)
            node.run(until=node.t + dt, condition=(lambda: per_step() and False) if per_step else None)
    else:
        from rt.bench.inprocess import InProcessBench as Rig
        rig = Rig(profile=a.profile, soc0=0.8)
        node, ctrls = rig.node, rig.ctrls

        def advance(dt, per_step=None):
            for _ in range(int(round(dt / node.dt))):
                rig.step()
                if per_step is not None:
                    per_step()
    inj = node.fault_injector()
    sim_end = min(sim_end, node.profile.duration - a.every)
    advance(a.every)           # warm-up
    rss0 = rss_mb()
    results = []
    mem = [(round(node.t), round(rss0, 1))]
    while time.monotonic() < wall_end and node.t < sim_end:
        spec, detect = cat[rng.randrange(len(cat))]
        before = snapshot(node, ctrls)
        f = inj.add(dict(spec, duration=a.hold))
        dur = During(node)
        advance(a.hold + 0.5, dur.sample)
        after = {**snapshot(node, ctrls), **dur.d}
        ok_detect = bool(detect(node, before, after))
        if spec["kind"] == "kill":
            bench.restart(spec["node"])             # the recovery under test: a restarted ECU rejoins
        advance(a.settle)
        problems = healthy(node)
        late = 0.0
        while problems and late < a.grace - 1e-9:
            advance(0.5)
            late += 0.5
            problems = healthy(node)
        results.append({"t": round(f.t_on or 0, 2), "fault": f.describe(), "detected": ok_detect,
                        "recovered": not problems, "problems": problems, "late_s": late})
        if not ok_detect or problems or late:
            print(f"[soak] t={node.t:.0f}s {f.describe()}: detected={ok_detect} late={late:.1f}s "
                  f"problems={problems}", flush=True)
        rest = a.every - a.hold - 0.5 - a.settle - late
        if rest > 0:
            advance(rest)
        if len(results) % 10 == 0:
            mem.append((round(node.t), round(rss_mb(), 1)))
            print(f"[soak] sim {node.t / 3600:.2f} h, wall {(time.monotonic() - t_wall0) / 60:.1f} min, "
                  f"{len(results)} faults, RSS {mem[-1][1]:.1f} MB", flush=True)
    rss1 = rss_mb()
    timing = node.timing()
    summary = node.fault_summary()
    rep = {
        "mode": "realtime" if a.realtime else "lockstep (in-process)", "profile": a.profile, "seed": a.seed,
        "sim_s": round(node.t, 1), "wall_s": round(time.monotonic() - t_wall0, 1),
        "faults_injected": len(results), "faults_detected": sum(r["detected"] for r in results),
        "safe_states_recovered": sum(r["recovered"] for r in results),
        "by_kind": {}, "rss_mb_start": round(rss0, 1), "rss_mb_end": round(rss1, 1),
        "rss_growth_mb_per_sim_h": round((rss1 - rss0) / max(node.t / 3600.0, 1e-9), 2),
        # growth after warm-up (first sample after 10 faults: imports, caches and the first allocations done)
        "rss_growth_mb_per_sim_h_after_warmup": (
            round((rss1 - mem[1][1]) / max((node.t - mem[1][0]) / 3600.0, 1e-9), 2) if len(mem) > 2 else None),
        "memory_samples": mem, "overruns": timing.get("overruns"), "exec_max_us": timing.get("exec_max_us"),
        "protection_trips": summary["protection"]["trips"], "command_timeouts": summary["command_timeouts"],
        "failures": [r for r in results if not (r["detected"] and r["recovered"])],
        "recovered_late": [r for r in results if r["recovered"] and r["late_s"] > 0],
        "max_late_s": max((r["late_s"] for r in results), default=0.0),
    }
    for r in results:
        k = r["fault"].split()[0]
        d = rep["by_kind"].setdefault(k, [0, 0, 0])
        d[0] += 1
        d[1] += r["detected"]
        d[2] += r["recovered"]
    if a.realtime:
        bench.stop()
    else:
        rig.close()
    print(json.dumps(rep, indent=2))
    if a.json:
        Path(a.json).write_text(json.dumps(rep, indent=2) + "\n")
    return 0 if not rep["failures"] else 1


if __name__ == "__main__":
    sys.exit(main())
