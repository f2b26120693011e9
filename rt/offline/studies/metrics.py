"""One design point: build its scenario, run it offline (rt/offline/runner.py) and reduce it to metrics.

`run_point(base, point, constraints, days_per_year)` is what a Dask worker executes; it returns a plain
dict (JSON-able): {"status": "ok", "metrics": {...}} or {"status": "error", "error": "..."} - a failing
point never raises.

Metrics (from the run summary and the series recorded every `record_s`):
  min_soc, dod_max (deepest rainflow cycle), soc_end; e_prop_kwh (propulsive motor energy, thesis
  Table 34 definition, summary energy_kwh), e_crossing_prop_kwh / _max_kwh (the same per crossing: the
  runner's summary "crossings" when it has them, else the run's total / crossings), e_batt_out_kwh
  (battery discharge energy), e_crossing_kwh / e_crossing_max_kwh (battery discharge per crossing, mean /
  largest), e_day_kwh (battery discharge per operating day), shore_kwh (charger output
  energy, summary charge_energy_kwh), shore_connected_s; peak battery discharge / charge power, peak
  charger power, peak converter power, converter utilisation (mean |P_conv| / installed, peak /
  installed); C-rates (|I| / pack Ah, thesis Table 18/19); cycle life (cycle_life.py).
Constraints (ok_* columns, feasible = all): SOC window [soc_min, soc_max]; charger power <= charger.p_max
and current <= charger.i_max (Table 29); discharge / charge C-rate <= battery.c_rate_max_discharge /
c_rate_max_charge; converter power <= n_converters x converter.p_rated (Table 24) and no bus load left
unserved (e_unserved_kwh <= 1 Wh: the DC bus at its floor because the converters were at their limits);
no protection trip; optional
life_years >= life_years_min. Peaks are of the recorded samples (record_s), not of every step.
"""
from __future__ import annotations

import math
import traceback

TOL = 1e-3      # relative tolerance of the rating checks (recorded samples of a regulated quantity)
UNSERVED_KWH = 1e-3   # bus load the converters could not carry (plant/dcbus.py p_unserved) a feasible design leaves


def scenario(base: dict, point: dict, params=None):
    """(profile, runs_per_day) of a design point (`params`: its parameter set, for a replayed log)."""
    from plant.profiles import load_profile
    from .schedule import build_day, window, with_hotel
    if "log" in base:
        from rt.offline.replay import load_replay_profile
        prof = load_replay_profile(base["log"], gps_path=base.get("gps"), params=params)
    else:
        prof = load_profile(base["profile"])
    runs_per_day = 1.0 if max(prof.columns["crossing"]) > 1 else float(base["crossings_per_day"])
    if "schedule" in base:
        sch = base["schedule"]
        n = int(point.get("crossings", sch.get("crossings", base["crossings_per_day"])))
        prof = build_day(prof, n, point.get("berth_s", sch.get("berth_s")))
        runs_per_day = 1.0
    hotel = point.get("hotel_kw", base.get("hotel_kw"))
    if hotel is not None:
        prof = with_hotel(prof, hotel)
    if base.get("start", 0.0) > 0:
        prof = window(prof, base["start"])
    return prof, runs_per_day


def params_of(base: dict, point: dict):
    """The point's parameter set: the base set with the point's dotted keys. A point that changes
    converter.p_rated and leaves the load-sharing thresholds alone gets them scaled with the rating: the
    thesis' rule is "above 270 kW, or 90 % output" of a 300 kW unit (ch. 5.2.2), so a 150 kW unit cuts in
    the next at 135 kW with a 10 kW band instead of running overloaded up to 270 kW."""
    from rt.base.params import resolve
    p = resolve(base.get("params"))
    changes = {k: v for k, v in point.items() if "." in k}
    if "converter.p_rated" in changes and not {"ctrl_converter.p_cut_in", "ctrl_converter.p_hysteresis"} & set(changes):
        r = float(changes["converter.p_rated"]) / float(p.converter.p_rated)
        changes["ctrl_converter.p_cut_in"] = float(p.ctrl_converter.p_cut_in) * r
        changes["ctrl_converter.p_hysteresis"] = float(p.ctrl_converter.p_hysteresis) * r
    return p.replace(**changes) if changes else p


def run_point(base: dict, point: dict, constraints: dict, days_per_year: float = 365.0) -> dict:
    try:
        return {"status": "ok", "metrics": _run(base, point, constraints, days_per_year)}
    except Exception as exc:          # a failing point is recorded, it does not stop the study
        tb = traceback.format_exc(limit=3).strip().splitlines()
        return {"status": "error", "error": f"{type(exc).__name__}: {exc}", "where": tb[-3:]}


def _run(base: dict, point: dict, constraints: dict, days_per_year: float) -> dict:
    from rt.offline.runner import OfflineSim
    p = params_of(base, point)
    prof, runs_per_day = scenario(base, point, p)
    sim = OfflineSim(prof, dt=base["dt"], dynamics=base["dynamics"], damping=point.get("damping", base["damping"]),
                     params=p, soc0=point.get("soc0", base["soc0"]), record_every_s=base["record_s"],
                     charge=point.get("charge", base["charge"]),
                     **({"fast": True, **({"fast_dt": base["fast_dt"]} if "fast_dt" in base else {})}
                        if base.get("fast") else {}))
    until = base.get("until")
    res = sim.run(min(until, prof.duration) if until else None, progress=False)
    res.summary["bus_unserved_kwh"] = sim.plant.energy.bus_unserved / 3.6e6   # load the converters could not carry
    return reduce(res.summary, res.series, p, prof, base["record_s"], runs_per_day, days_per_year, constraints)


def reduce(summary: dict, series: dict, p, prof, record_s: float, runs_per_day: float, days_per_year: float,
           constraints: dict) -> dict:
    from .cycle_life import life_summary
    t = series["t_s"]
    soc = series["soc"]
    v, i = series["v_batt"], series["i_batt"]
    ich = series["charger_i_out"]
    pconv = series["p_conv_kw"]
    n = len(t)
    h = record_s / 3600.0
    p_batt = [v[k] * i[k] / 1e3 for k in range(n)]                # kW, + discharge
    p_chg = [v[k] * ich[k] / 1e3 for k in range(n)]
    cap_ah = float(p.battery.module_capacity_Ah) * int(p.battery.n_parallel)
    n_conv = int(p.converter.n_converters)                         # plant/dcbus.py DCGrid
    installed_kw = n_conv * float(p.converter.p_rated) / 1e3
    e_out = sum(x for x in p_batt if x > 0) * h
    cross = [prof.sample(x).crossing for x in t]
    per = {}
    for k in range(n):
        if p_batt[k] > 0:
            per[cross[k]] = per.get(cross[k], 0.0) + p_batt[k] * h
    n_cross = max(1, len(set(cross)))
    shore_s = sum(record_s for k in range(n) if ich[k] > 0)
    m = {
        "sim_s": summary.get("sim_time_s"),
        "min_soc": min(soc) if soc else math.nan,
        "soc_end": soc[-1] if soc else math.nan,
        "e_prop_kwh": round(sum(summary.get("energy_kwh", {}).values()), 6),
        "e_unserved_kwh": summary.get("bus_unserved_kwh", 0.0),
        "e_batt_out_kwh": e_out,
        "e_crossing_kwh": e_out / n_cross,
        "e_crossing_max_kwh": max(per.values(), default=0.0),
        "e_day_kwh": e_out * runs_per_day,
        "shore_kwh": summary.get("charge_energy_kwh", 0.0),
        "shore_day_kwh": summary.get("charge_energy_kwh", 0.0) * runs_per_day,
        "shore_connected_s": shore_s,
        "p_batt_dis_max_kw": max(p_batt, default=0.0),
        "p_batt_chg_max_kw": -min(p_batt, default=0.0),
        "p_charger_max_kw": max(p_chg, default=0.0),
        "i_charger_max_a": max(ich, default=0.0),
        "p_conv_max_kw": max((abs(x) for x in pconv), default=0.0),
        "conv_util_mean": (sum(abs(x) for x in pconv) / n / installed_kw) if n else 0.0,
        "conv_util_peak": max((abs(x) for x in pconv), default=0.0) / installed_kw,
        "c_rate_dis_max": max(i, default=0.0) / cap_ah,
        "c_rate_chg_max": -min(i, default=0.0) / cap_ah,
        "battery_modules": int(p.battery.n_series) * int(p.battery.n_parallel),
        "battery_kwh": float(p.battery.module_energy_kWh) * int(p.battery.n_series) * int(p.battery.n_parallel),
        "crossings_in_run": n_cross,
        "trips": sum(summary.get("protection", {}).get("trips", {}).values()),
        "energy_balance_rel_error": summary.get("energy_balance_rel_error"),
    }
    cs = summary.get("crossings")
    tot = [c.get("energy_kwh_total") for c in cs] if isinstance(cs, list) else []
    if tot and all(isinstance(x, (int, float)) for x in tot):     # the runner's per-crossing accounting
        m["e_crossing_prop_kwh"] = sum(tot) / len(tot)
        m["e_crossing_prop_max_kwh"] = max(tot)
    else:
        m["e_crossing_prop_kwh"] = m["e_prop_kwh"] / n_cross
        m["e_crossing_prop_max_kwh"] = m["e_crossing_prop_kwh"]
    m.update(life_summary(soc, runs_per_day, days_per_year))
    ok = {
        "ok_soc_window": constraints["soc_min"] <= m["min_soc"] and max(soc, default=0) <= constraints["soc_max"],
        "ok_charger_power": m["p_charger_max_kw"] <= float(p.charger.p_max) / 1e3 * (1 + TOL),
        "ok_charger_current": m["i_charger_max_a"] <= float(p.charger.i_max) * (1 + TOL),
        "ok_c_rate_discharge": m["c_rate_dis_max"] <= float(p.battery.c_rate_max_discharge) * (1 + TOL),
        "ok_c_rate_charge": m["c_rate_chg_max"] <= float(p.battery.c_rate_max_charge) * (1 + TOL),
        "ok_converter": m["p_conv_max_kw"] <= installed_kw * (1 + TOL) and m["e_unserved_kwh"] <= UNSERVED_KWH,
        "ok_no_trip": m["trips"] == 0,
    }
    if constraints.get("life_years_min") is not None:
        ok["ok_life"] = m["life_years"] >= constraints["life_years_min"]
    m.update(ok)
    m["feasible"] = all(ok.values())
    return {k: (float(x) if isinstance(x, float) else x) for k, x in m.items()}
