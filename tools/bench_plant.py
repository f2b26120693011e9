#!/usr/bin/env python3
"""Cost of one plant step of the M.V. Klitsa BEIPS (issue 3 performance) and of each controller step.

The plant and the controllers are driven by the offline runner (rt/offline/runner.py) through LP1 so the state is a
realistic closed-loop one: the runner first warms up at 10 ms to a chosen point of the profile, is then
re-timed to the step under test, and every component's `step()` is wrapped with `time.perf_counter_ns()`
for the measured stretch. Measured states:

  transit   LP1 from t = 300 s (steady transit, two converters / one converter, drives near 1500 rpm)
  charge    LP1 from the berth rapid charge (shore connected, CC charge at 5C, charger carrying the load)

Per component (median / p99 in microseconds, per call):
  BEIPS:      battery, charger, dc_grid (two DC/DC converters + bus capacitor), islanding (hotel DC/AC),
              drive1, drive2 (PMSM + inverter current loop)
  ship side:  thruster1/2, drivetrain1/2, hull (and 'ship' = all of it incl. glue)
  controllers: load_sharing, charge, drive1, drive2 (one call each, at whatever period they run)
  plant_total: one KlitsaPlant.step (all of the above plant parts + the glue in plant/klitsa.py),
              measured in a separate pass WITHOUT the per-component wrappers (so it has no wrapper cost)
  beips_plus_drives: sum of the per-step medians of the BEIPS parts (the issue-3 target < 150 us)
  runner_step: one OfflineSim.step() (plant + controllers + profile sampling + accumulation + recording)

    python tools/bench_plant.py                     # 1 ms and 10 ms, 20000 steps per state
    python tools/bench_plant.py --steps 5000 --json /tmp/bench_plant.json
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rt.offline.runner import OfflineSim  # noqa: E402

BEIPS = ("battery", "charger", "dc_grid", "islanding", "drive1", "drive2")
SHIP = ("thruster1", "thruster2", "drivetrain1", "drivetrain2", "hull", "ship")
CTRL = ("ctrl_load_sharing", "ctrl_charge", "ctrl_drive1", "ctrl_drive2")


def retime(sim: OfflineSim, dt: float) -> None:
    """Change the step of a running OfflineSim (keeps the sim time; controllers keep their periods)."""
    t = sim.k * sim.dt
    sim.dt = float(dt)
    sim.k = int(round(t / dt))
    from rt.offline.runner import controller_periods
    per = controller_periods()
    sim._every = {k: max(1, int(round(v / dt))) for k, v in per.items()}
    sim._cdt = {k: sim._every[k] * dt for k in per}
    sim.record_every = max(1, int(round(0.1 / dt)))


def _wrap(obj, name: str, log: dict) -> None:
    """Replace obj.step by a timed wrapper appending ns per call to log[name]."""
    inner = obj.step
    rec = log.setdefault(name, []).append
    ns = time.perf_counter_ns

    def step(*a, **kw):
        t0 = ns()
        r = inner(*a, **kw)
        rec(ns() - t0)
        return r
    obj.step = step


def _unwrap(obj) -> None:
    if "step" in getattr(obj, "__dict__", {}):
        del obj.step


def _components(sim: OfflineSim):
    pl = sim.plant
    sh = pl.ship
    return [("battery", pl.battery), ("charger", pl.charger), ("dc_grid", pl.grid),
            ("islanding", pl.islanding), ("drive1", pl.drives[0]), ("drive2", pl.drives[1]),
            ("thruster1", sh.thrusters[0]), ("thruster2", sh.thrusters[1]),
            ("drivetrain1", sh.drives[0]), ("drivetrain2", sh.drives[1]), ("hull", sh.hull), ("ship", sh),
            ("ctrl_load_sharing", sim.conv_ctrl), ("ctrl_charge", sim.chg_ctrl),
            ("ctrl_drive1", sim.drv_ctrl[0]), ("ctrl_drive2", sim.drv_ctrl[1])]


def _stats(xs: list[int]) -> dict:
    if not xs:
        return {"n": 0}
    s = sorted(xs)
    n = len(s)
    return {"n": n, "median_us": round(s[n // 2] / 1e3, 2), "p99_us": round(s[min(n - 1, int(0.99 * n))] / 1e3, 2),
            "mean_us": round(statistics.fmean(s) / 1e3, 2)}


def wrapper_overhead_ns(n: int = 20000) -> float:
    """Median cost of the timing wrapper itself around a no-op step (subtracted from nothing; reported)."""
    class Noop:
        def step(self, dt, inp):
            return None
    o = Noop()
    log: dict = {}
    _wrap(o, "noop", log)
    for _ in range(n):
        o.step(0.0, None)
    return statistics.median(log["noop"])


def measure(state: str, t_start: float, dt: float, steps: int, profile: str = "LP1") -> dict:
    sim = OfflineSim(profile, dt=0.01)
    n_warm = int(round(t_start / 0.01))
    for _ in range(n_warm):
        sim.step()
    retime(sim, dt)
    for _ in range(min(200, steps)):          # settle after the step change
        sim.step()
    gc.collect()
    # pass 1: whole plant step and whole runner step, no wrappers
    plant = sim.plant
    inner = plant.step
    tot: list[int] = []
    ns = time.perf_counter_ns

    def timed_plant_step(dt_, inp):
        t0 = ns()
        r = inner(dt_, inp)
        tot.append(ns() - t0)
        return r
    runner: list[int] = []
    plant.step = timed_plant_step
    for _ in range(steps):
        t0 = ns()
        sim.step()
        runner.append(ns() - t0)
    del plant.step
    # pass 2: per component
    log: dict = {}
    comps = _components(sim)
    for name, obj in comps:
        _wrap(obj, name, log)
    for _ in range(steps):
        sim.step()
    for _, obj in comps:
        _unwrap(obj)
    res = {name: _stats(log.get(name, [])) for name, _ in comps}
    res["plant_total"] = _stats(tot)
    res["runner_step"] = _stats(runner)
    res["beips_plus_drives_sum_of_medians_us"] = round(sum(res[k]["median_us"] for k in BEIPS), 2)
    res["ship_side_sum_of_medians_us"] = res["ship"]["median_us"]
    ctrl_per_step = 0.0
    for k in CTRL:
        if res[k]["n"]:
            ctrl_per_step += res[k]["median_us"] * res[k]["n"] / steps
    res["controllers_per_plant_step_us"] = round(ctrl_per_step, 2)   # medians x call rate
    glue = res["plant_total"]["median_us"] - res["beips_plus_drives_sum_of_medians_us"] - res["ship"]["median_us"]
    res["plant_glue_us"] = round(glue, 2)   # plant/klitsa.py bookkeeping (energy, inputs) = total - parts
    res["state"] = state
    res["t_start_s"] = t_start
    res["dt_s"] = dt
    res["steps"] = steps
    return res


def _print(r: dict) -> None:
    print(f"\n== {r['state']} (LP1 from t = {r['t_start_s']:.0f} s), dt = {r['dt_s']*1e3:g} ms, "
          f"{r['steps']} steps ==")
    print(f"  {'component':<20}{'calls':>8}{'median us':>11}{'p99 us':>9}")
    for k in BEIPS + SHIP + CTRL + ("plant_total", "runner_step"):
        s = r[k]
        if s["n"]:
            print(f"  {k:<20}{s['n']:>8}{s['median_us']:>11.1f}{s['p99_us']:>9.1f}")
        else:
            print(f"  {k:<20}{0:>8}{'-':>11}{'-':>9}")
    print(f"  BEIPS + two drives (sum of medians): {r['beips_plus_drives_sum_of_medians_us']:.1f} us "
          f"(target < 150 us)")
    print(f"  ship side: {r['ship_side_sum_of_medians_us']:.1f} us; klitsa.py glue: {r['plant_glue_us']:.1f} us; "
          f"controllers per plant step (median x call rate): {r['controllers_per_plant_step_us']:.1f} us")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="measured plant steps per state and step size")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.001, 0.01], help="plant steps [s] (default 1 and 10 ms)")
    ap.add_argument("--quick", action="store_true", help="smoke version: 2000 steps, transit only")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    a = ap.parse_args(argv)
    steps = 2000 if a.quick else a.steps
    states = [("transit", 300.0)] if a.quick else [("transit", 300.0), ("charge", 1650.0)]
    t_cpu0 = time.process_time()
    out = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
           "load_avg": os.getloadavg(), "wrapper_overhead_us": round(wrapper_overhead_ns() / 1e3, 3),
           "results": []}
    print(f"timing-wrapper overhead per call (included in the component figures): {out['wrapper_overhead_us']} us")
    for state, t0 in states:
        for dt in a.dt:
            r = measure(state, t0, dt, steps)
            _print(r)
            out["results"].append(r)
    out["cpu_s"] = round(time.process_time() - t_cpu0, 1)
    print(f"\nload average at start {out['load_avg']}; CPU {out['cpu_s']} s")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
        print(f"written {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
