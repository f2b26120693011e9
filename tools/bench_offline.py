#!/usr/bin/env python3
"""Offline-runner performance (issue 4): how fast `beips sim` (rt/offline/runner.py OfflineSim, prescribed speed,
revised damping) runs on this machine.

Figures (wall time and process CPU time; on a shared box the CPU time is the fairer figure):
  lp1_10ms     LP1 (2501 s) at 10 ms: wall, CPU, real-time factor (target: < 30 s, >= 60x)
  lp1_1ms      LP1 at 1 ms, estimated from a fraction of the profile (--frac-1ms, from t = 0, i.e. the
               ramp-up and transit) scaled by the step count; --full-1ms runs it all
  day_10ms     the 18-crossing day (42483 s) at 10 ms (target < 10 min), with per-crossing propulsive
               energies; --day-dt adds the day at coarser steps and the largest per-crossing relative
               energy difference against 10 ms (the test suite runs the day at 50 ms on this basis)
  day_fast     the day with the fast step policy (OfflineSim(fast=True)) beside the 10 ms reference, both
               in this run: wall and CPU time, and the per-crossing phase energies, minimum SOC and shore
               energy with their relative differences (criterion 0.1 %); --fast-day runs only this
  profile      cProfile top-15 (by own time) of LP1 at 10 ms over --profile-s sim seconds
  scaling      LP1 over the first --scale-s sim seconds at 1, 2, 5, 10, 20, 50, 100 ms: us per step and
               CPU per simulated second

    python tools/bench_offline.py                  # everything (the 10 ms day: several CPU minutes)
    python tools/bench_offline.py --quick          # smoke version (~1 min): fractions, no full day
    python tools/bench_offline.py --json /tmp/bench_offline.json
"""
from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import platform
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rt.offline.runner import OfflineSim  # noqa: E402


def timed_run(profile: str, dt: float, t_end: float | None = None) -> dict:
    sim = OfflineSim(profile, dt=dt)
    t_end = sim.profile.duration if t_end is None else t_end
    c0, w0 = time.process_time(), time.perf_counter()
    res = sim.run(t_end, progress=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return {"profile": profile, "dt_s": dt, "sim_s": round(t_end, 3), "steps": res.steps, "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2), "rtf_wall": round(t_end / wall, 1), "rtf_cpu": round(t_end / cpu, 1),
            "us_per_step_cpu": round(1e6 * cpu / max(res.steps, 1), 1),
            "energy_kwh": res.summary["energy_kwh"], "energy_balance_rel_error": res.summary["energy_balance_rel_error"]}


def day_run(dt: float) -> dict:
    """The full day, with the propulsive energy summed per crossing (boundaries from the profile)."""
    sim = OfflineSim("day", dt=dt, record_every_s=1.0)
    prof = sim.profile
    starts: dict[int, float] = {}
    for t, c in zip(prof.t, prof.columns["crossing"]):
        starts.setdefault(int(c), t)
    bounds = sorted(starts.items())
    n = int(math.floor(prof.duration / dt + 1e-9))
    per = {c: 0.0 for c, _ in bounds}
    plant = sim.plant
    nxt, cur = 0, bounds[0][0]
    c0, w0 = time.process_time(), time.perf_counter()
    for k in range(n):
        t = k * dt
        while nxt < len(bounds) and t >= bounds[nxt][1] - 1e-9:
            cur = bounds[nxt][0]
            nxt += 1
        sim.step()
        d0, d1 = plant.out.drives
        per[cur] += (d0.p_mech + d1.p_mech) * dt
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    b = plant.out.battery
    return {"dt_s": dt, "sim_s": prof.duration, "steps": n, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
            "rtf_cpu": round(prof.duration / cpu, 1), "us_per_step_cpu": round(1e6 * cpu / n, 1),
            "per_crossing_kwh": {c: round(v / 3.6e6, 4) for c, v in per.items()}, "soc_end": round(b.soc, 4),
            "energy_balance_rel_error": plant.energy_residual()[0] / plant.energy_residual()[1]}


def _timed_sim(profile: str, t_end: float | None, **kw) -> tuple[dict, dict]:
    sim = OfflineSim(profile, record_every_s=10.0, **kw)
    c0, w0 = time.process_time(), time.perf_counter()
    res = sim.run(t_end, progress=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return res.summary, {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "plant_steps": res.steps,
                         "sim_s": round(sim.k * sim.dt, 2),
                         "energy_balance_rel_error": res.summary["energy_balance_rel_error"]}


def _rel(a: float, b: float) -> float | None:
    return None if b == 0 else (a - b) / abs(b)


def day_compare(t_end: float | None = None, fast_dt: float | None = None, dt: float = 0.01,
                profile: str = "day") -> dict:
    """The fast day beside the dt reference (same run, same machine): speed and the accuracy criterion -
    per crossing and phase the propulsive motor energy, the minimum SOC and the shore energy, with the
    relative differences fast vs reference (phases under 0.01 kWh in the reference are not compared)."""
    from rt.offline.runner import FAST_DT
    fast_dt = FAST_DT if fast_dt is None else fast_dt
    s_ref, t_ref = _timed_sim(profile, t_end, dt=dt)
    s_fast, t_fast = _timed_sim(profile, t_end, dt=dt, fast=True, fast_dt=fast_dt)
    rows, worst = [], {"energy": (0.0, None), "soc_min": (0.0, None), "shore": (0.0, None)}
    for cr, cf in zip(s_ref["crossings"], s_fast["crossings"]):
        row = {"crossing": cr["crossing"], "ref": cr, "fast": cf, "rel_error": {}}
        for ph, e in cr["energy_kwh"].items():
            if e >= 0.01:
                r = _rel(cf["energy_kwh"][ph], e)
                row["rel_error"][ph] = r
                if abs(r) > abs(worst["energy"][0]):
                    worst["energy"] = (r, f"{cr['crossing']} {ph}")
        r = _rel(cf["soc_min"], cr["soc_min"])
        row["rel_error"]["soc_min"] = r
        if abs(r) > abs(worst["soc_min"][0]):
            worst["soc_min"] = (r, cr["crossing"])
        if cr["shore_energy_kwh"] >= 0.01:
            r = _rel(cf["shore_energy_kwh"], cr["shore_energy_kwh"])
            row["rel_error"]["shore"] = r
            if abs(r) > abs(worst["shore"][0]):
                worst["shore"] = (r, cr["crossing"])
        rows.append(row)
    return {"profile": profile, "dt_s": dt, "fast_dt_s": fast_dt, "t_end_s": t_end, "ref": t_ref, "fast": t_fast,
            "crossings": rows, "n_crossings": len(rows),
            "worst_energy_rel_error": worst["energy"][0], "worst_energy_where": worst["energy"][1],
            "worst_soc_min_rel_error": worst["soc_min"][0], "worst_soc_min_crossing": worst["soc_min"][1],
            "worst_shore_rel_error": worst["shore"][0], "worst_shore_crossing": worst["shore"][1],
            "soc_min_ref": s_ref["soc"]["min"], "soc_min_fast": s_fast["soc"]["min"],
            "criterion_rel": 1e-3,
            "speedup_cpu": round(t_ref["cpu_s"] / max(t_fast["cpu_s"], 1e-9), 1),
            "speedup_wall": round(t_ref["wall_s"] / max(t_fast["wall_s"], 1e-9), 1)}


def print_day_compare(d: dict) -> None:
    r, f = d["ref"], d["fast"]
    print(f"{d['profile']} over {r['sim_s']:.0f} s: {d['dt_s']*1e3:g} ms reference wall {r['wall_s']} s / CPU {r['cpu_s']} s "
          f"({r['plant_steps']} steps); fast (fast_dt {d['fast_dt_s']:g} s) wall {f['wall_s']} s / CPU {f['cpu_s']} s "
          f"({f['plant_steps']} steps): {d['speedup_cpu']}x (CPU)")
    print(f"  {'crossing':>8} {'transit':>16} {'manoeuvring':>16} {'berth':>16} {'min SOC':>18} {'shore kWh':>16}")
    for row in d["crossings"]:
        cr, cf, e = row["ref"], row["fast"], row["rel_error"]

        def cell(key, a, b):
            x = e.get(key)
            return f"{b:8.3f} {100*x:+.3f}%" if x is not None else f"{b:8.3f}      - "
        print(f"  {row['crossing']:>8} " + " ".join(cell(ph, cr["energy_kwh"][ph], cf["energy_kwh"][ph]).rjust(16)
                                                     for ph in ("transit", "manoeuvring", "berth"))
              + " " + cell("soc_min", cr["soc_min"], cf["soc_min"]).rjust(18)
              + " " + cell("shore", cr["shore_energy_kwh"], cf["shore_energy_kwh"]).rjust(16))
    print(f"  worst: phase energy {100*d['worst_energy_rel_error']:+.4f} % ({d['worst_energy_where']}), "
          f"min SOC {100*d['worst_soc_min_rel_error']:+.4f} %, shore {100*d['worst_shore_rel_error']:+.4f} % "
          f"(criterion 0.1 %)")


def profile_top(t_sim: float, n_top: int = 15) -> tuple[str, list]:
    sim = OfflineSim("LP1", dt=0.01)
    pr = cProfile.Profile()
    pr.enable()
    sim.run(t_sim, progress=False)
    pr.disable()
    s = io.StringIO()
    st = pstats.Stats(pr, stream=s).sort_stats("tottime")
    st.print_stats(n_top)
    rows = []
    for (fn, line, name), (cc, nc, tt, ct, _) in sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:n_top]:
        rows.append({"function": f"{Path(fn).name}:{line}({name})", "calls": nc, "tottime_s": round(tt, 3),
                     "cumtime_s": round(ct, 3), "share_tottime": round(tt / st.total_tt, 3)})
    return s.getvalue(), rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke version: LP1 10 ms over 500 s, no full day")
    ap.add_argument("--frac-1ms", type=float, default=0.1, help="fraction of LP1 run at 1 ms for the estimate")
    ap.add_argument("--full-1ms", action="store_true", help="run all of LP1 at 1 ms")
    ap.add_argument("--no-day", action="store_true", help="skip the full-day run")
    ap.add_argument("--day-dt", type=float, nargs="*", default=[0.05], help="also run the day at these steps")
    ap.add_argument("--profile-s", type=float, default=300.0, help="sim seconds under cProfile")
    ap.add_argument("--scale-s", type=float, default=300.0, help="sim seconds per step size in the scaling run")
    ap.add_argument("--fast-day", action="store_true", help="only the day_fast comparison")
    ap.add_argument("--fast-dt", type=float, default=None, help="macro step of the fast policy [s] (default FAST_DT)")
    ap.add_argument("--until", type=float, default=None, help="day_fast: stop at this sim time [s]")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.fast_day:
        d = day_compare(a.until, a.fast_dt)
        print_day_compare(d)
        if a.json:
            Path(a.json).write_text(json.dumps(d, indent=2, default=str) + "\n")
        return 0
    if a.quick:
        a.frac_1ms, a.no_day, a.profile_s, a.scale_s = 0.02, True, 60.0, 60.0
    out: dict = {"python": platform.python_version(), "cpus": os.cpu_count(), "load_avg_start": os.getloadavg()}

    r = timed_run("LP1", 0.01, 500.0 if a.quick else None)
    out["lp1_10ms"] = r
    print(f"LP1 at 10 ms{' (first 500 s)' if a.quick else ''}: wall {r['wall_s']} s, CPU {r['cpu_s']} s, "
          f"{r['rtf_wall']}x real time (wall) / {r['rtf_cpu']}x (CPU), {r['us_per_step_cpu']} us/step (CPU)")
    if a.quick:
        est = r["cpu_s"] * 2501.0 / 500.0
        out["lp1_10ms"]["full_estimate_cpu_s"] = round(est, 1)
        print(f"  full LP1 at 10 ms estimated {est:.1f} s CPU")

    dur = 2501.0
    t1 = dur if a.full_1ms else dur * a.frac_1ms
    r1 = timed_run("LP1", 0.001, t1)
    est = r1["cpu_s"] * dur / t1
    r1["full_estimate_cpu_s"] = round(est, 1)
    r1["estimated"] = not a.full_1ms
    out["lp1_1ms"] = r1
    print(f"LP1 at 1 ms: {t1:.0f} s of sim in wall {r1['wall_s']} s / CPU {r1['cpu_s']} s -> "
          f"{'measured' if a.full_1ms else 'estimated'} full LP1 {est:.0f} s CPU ({dur/est:.1f}x real time), "
          f"{r1['us_per_step_cpu']} us/step")

    if not a.no_day:
        days = {}
        for dt in [0.01] + [d for d in a.day_dt if d != 0.01]:
            d = day_run(dt)
            days[dt] = d
            print(f"day at {dt*1e3:g} ms: wall {d['wall_s']} s, CPU {d['cpu_s']} s ({d['cpu_s']/60:.1f} min, "
                  f"target < 10 min), {d['rtf_cpu']}x real time, {d['us_per_step_cpu']} us/step, SOC end {d['soc_end']}")
        ref = days[0.01]["per_crossing_kwh"]
        for dt, d in days.items():
            if dt == 0.01:
                continue
            diffs = {c: (d["per_crossing_kwh"][c] - ref[c]) / ref[c] for c in ref if ref[c] > 0}
            worst = max(diffs, key=lambda c: abs(diffs[c]))
            d["max_rel_diff_vs_10ms"] = round(diffs[worst], 6)
            d["worst_crossing"] = worst
            print(f"  per-crossing energy at {dt*1e3:g} ms vs 10 ms: largest difference {100*diffs[worst]:+.3f} % "
                  f"(crossing {worst})")
        out["day"] = {str(k): v for k, v in days.items()}

    txt, rows = profile_top(a.profile_s)
    out["profile_top15"] = rows
    print(f"\ncProfile, LP1 at 10 ms over {a.profile_s:.0f} s (by own time; profiling inflates call costs):")
    print(f"  {'function':<48}{'calls':>9}{'own s':>8}{'share':>7}{'cum s':>8}")
    for row in rows:
        print(f"  {row['function']:<48}{row['calls']:>9}{row['tottime_s']:>8.2f}{100*row['share_tottime']:>6.1f}%"
              f"{row['cumtime_s']:>8.2f}")

    print(f"\nscaling with step size (LP1, first {a.scale_s:.0f} s):")
    print(f"  {'dt ms':>6}{'steps':>9}{'CPU s':>8}{'us/step':>9}{'CPU s per sim h':>17}")
    sc = []
    for dt in (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1):
        r = timed_run("LP1", dt, a.scale_s)
        sc.append({k: r[k] for k in ("dt_s", "steps", "cpu_s", "wall_s", "us_per_step_cpu")})
        print(f"  {dt*1e3:>6g}{r['steps']:>9}{r['cpu_s']:>8.2f}{r['us_per_step_cpu']:>9.1f}"
              f"{r['cpu_s'] * 3600 / a.scale_s:>17.1f}")
    out["scaling"] = sc
    out["load_avg_end"] = os.getloadavg()
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=str) + "\n")
        print(f"written {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
