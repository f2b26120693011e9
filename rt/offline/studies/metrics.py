"""One design point: build its scenario, run it offline (rt/offline/runner.py) and reduce it to metrics.

`run_point(base, point, constraints, days_per_year)` is what a Dask worker executes; it returns a plain
dict (JSON-able): {"status": "ok", "metrics": {...}} or {"status": "error", "error": "..."} - a failing
point never raises.

Energies are integrals over every plant step of the run (the runner's accounting and its RunTally), so
they are the same for any `record_s` and for the fast step policy; `record_s` sets only the sampling of
the SOC trace (rainflow) and of the peaks. Metrics:
  min_soc, dod_max (deepest rainflow cycle), soc_end; e_prop_kwh (propulsive motor energy, thesis
  Table 34 definition, summary energy_kwh), e_crossing_prop_kwh / _max_kwh (the same per crossing),
  e_batt_out_kwh (battery discharge energy), e_crossing_kwh / e_crossing_max_kwh (battery discharge per
  crossing, mean / largest), e_day_kwh (battery discharge per operating day), shore_kwh (charger output
  energy, summary charge_energy_kwh), shore_connected_s (time the charger delivered current);
  soc_deficit / e_deficit_kwh (what the run left the pack short of its start: (soc_start - soc_end) x
  the pack's nominal energy) and shore_day_total_kwh (shore energy per day with the deficit made good -
  the cost of a day that does not end recharged); peak battery discharge / charge power, peak charger
  power, peak converter power, converter utilisation (mean |P_conv| / installed, peak / installed);
  C-rates (|I| / pack Ah, thesis Table 18/19); charger_kw, converter_kw (installed ratings, costs of the
  Pareto front); cycle life (cycle_life.py).
Constraints: CHECKS below, one sentence each (the report prints them); `feasible` = all that apply.
A day that does not end recharged is not refused by default: its SOC deficit is a cost
(shore_day_total_kwh); the study's soc_end_min makes it a constraint.
A run of N crossings counts as crossings_per_day / N runs of the operating day (`runs_per_day`).
"""
from __future__ import annotations

import math
import traceback

TOL = 1e-3      # relative tolerance of the rating checks (recorded samples of a regulated quantity)
UNSERVED_KWH = 1e-3   # bus load the converters could not carry (plant/dcbus.py p_unserved) a feasible design leaves

# The constraint checks: column -> the sentence the report prints for it ({...}: the study's constraints).
CHECKS = {
    "ok_soc_window": "SOC within [{soc_min:g}, {soc_max:g}] all day",
    "ok_charger_power": "charger power within charger.p_max (thesis Table 29: 2.76 MW)",
    "ok_charger_current": "charger current within charger.i_max (thesis Table 29: 5000 A)",
    "ok_c_rate_discharge": "discharge C-rate within battery.c_rate_max_discharge (thesis Table 19: 3C)",
    "ok_c_rate_charge": "charge C-rate within battery.c_rate_max_charge (thesis ch. 5.2.4: 7C)",
    "ok_converter": "converter power within converter.n_converters x converter.p_rated (thesis Table 24: "
                    "2 x 300 kW) and no bus load unserved (at most 1 Wh)",
    "ok_no_trip": "no protection trip",
    "ok_recharged": "the day ends recharged: SOC at the end at least {soc_end_min:g} (checked when the study "
                    "sets soc_end_min; every point's SOC deficit is made good as shore energy in "
                    "shore_day_total_kwh, the Pareto front's energy cost)",
    "ok_life": "cycle life at least {life_years_min:g} years",
}


def check_sentences(constraints: dict, columns) -> list[str]:
    """The sentences of the checks among `columns` (those a table has), in CHECKS order."""
    return [CHECKS[c].format(**constraints) for c in CHECKS if c in columns]


def scenario(base: dict, point: dict, params=None):
    """(profile, runs_per_day) of a design point (`params`: its parameter set, for a replayed log)."""
    from plant.profiles import load_profile
    from .schedule import build_day, window, with_hotel
    if "log" in base:
        from rt.offline.replay import load_replay_profile
        prof = load_replay_profile(base["log"], gps_path=base.get("gps"), params=params)
    else:
        prof = load_profile(base["profile"])
    per_day = float(base["crossings_per_day"])
    if "schedule" in base:
        sch = base["schedule"]
        n = int(point.get("crossings", sch.get("crossings", base["crossings_per_day"])))
        prof = build_day(prof, n, point.get("berth_s", sch.get("berth_s")))
        if "crossings" in point:          # a crossings axis: the point's schedule is its operating day
            per_day = float(n)
    hotel = point.get("hotel_kw", base.get("hotel_kw"))
    if hotel is not None:
        prof = with_hotel(prof, hotel)
    if base.get("start", 0.0) > 0:
        prof = window(prof, base["start"])
    n_run = max(1, len(set(int(c) for c in prof.columns["crossing"])))
    return prof, per_day / n_run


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
    t_end = min(until, prof.duration) if until else prof.duration
    res = sim.run(t_end, progress=False)
    res.summary["bus_unserved_kwh"] = sim.plant.energy.bus_unserved / 3.6e6   # load the converters could not carry
    curve = base.get("cycle_life")
    return reduce(res.summary, res.series, p, runs_per_day, days_per_year, constraints, curve=curve)


def reduce(summary: dict, series: dict, p, runs_per_day: float, days_per_year: float, constraints: dict,
           curve=None) -> dict:
    """The metrics of one run (module docstring) from its summary (with the runner's `tally`) and series."""
    from .cycle_life import life_summary
    soc = series["soc"]
    m = {"sim_s": summary.get("sim_time_s"),
         "min_soc": min(soc) if soc else math.nan,
         "soc_end": soc[-1] if soc else math.nan}
    m.update(_energies(summary, p, runs_per_day))
    m.update(_peaks(series, p))
    m.update(_sizes(p))
    m["trips"] = sum(summary.get("protection", {}).get("trips", {}).values())
    m["energy_balance_rel_error"] = summary.get("energy_balance_rel_error")
    m.update(life_summary(soc, runs_per_day, days_per_year, curve))
    ok = _checks(m, summary, soc, p, constraints)
    m.update(ok)
    m["feasible"] = all(ok.values())
    return {k: (float(x) if isinstance(x, float) else x) for k, x in m.items()}


def _energies(summary: dict, p, runs_per_day: float) -> dict:
    """Energies of the run, per crossing and per day, from the per-step integrals."""
    tally = summary["tally"]
    dis = tally["battery_discharge_kwh"]
    e_out = sum(dis.values())
    n_cross = max(1, len(dis), len(summary.get("crossings") or ()))
    soc = summary["soc"]
    deficit = max(0.0, soc["start"] - soc["end"])
    e_def = deficit * _battery_kwh(p)
    shore = summary.get("charge_energy_kwh", 0.0)
    m = {"e_prop_kwh": round(sum(summary.get("energy_kwh", {}).values()), 6),
         "e_unserved_kwh": summary.get("bus_unserved_kwh", 0.0),
         "e_batt_out_kwh": e_out,
         "e_crossing_kwh": e_out / n_cross,
         "e_crossing_max_kwh": max(dis.values(), default=0.0),
         "e_day_kwh": e_out * runs_per_day,
         "shore_kwh": shore,
         "shore_day_kwh": shore * runs_per_day,
         "shore_connected_s": tally["charging_s"],
         "soc_deficit": deficit,
         "e_deficit_kwh": e_def,
         "shore_day_total_kwh": (shore + e_def) * runs_per_day,
         "conv_util_mean": (tally["converter_abs_energy_kwh"] * 3.6e6 / tally["time_s"] / _installed_w(p))
         if tally["time_s"] > 0 else 0.0,
         "crossings_in_run": n_cross,
         "runs_per_day": runs_per_day}
    tot = [c.get("energy_kwh_total") for c in summary.get("crossings") or ()]
    if tot and all(isinstance(x, (int, float)) for x in tot):     # the runner's per-crossing accounting
        m["e_crossing_prop_kwh"] = sum(tot) / len(tot)
        m["e_crossing_prop_max_kwh"] = max(tot)
    else:
        m["e_crossing_prop_kwh"] = m["e_prop_kwh"] / n_cross
        m["e_crossing_prop_max_kwh"] = m["e_crossing_prop_kwh"]
    return m


def _installed_w(p) -> float:
    return int(p.converter.n_converters) * float(p.converter.p_rated)     # plant/dcbus.py DCGrid


def _battery_kwh(p) -> float:
    from plant.battery import pack_ratings
    return pack_ratings(p.battery).energy_nom_Wh / 1e3


def _peaks(series: dict, p) -> dict:
    """Peaks of the recorded samples (record_s), not of every step."""
    v, i, ich, pconv = series["v_batt"], series["i_batt"], series["charger_i_out"], series["p_conv_kw"]
    p_batt = [a * b / 1e3 for a, b in zip(v, i)]                  # kW, + discharge
    p_chg = [a * b / 1e3 for a, b in zip(v, ich)]
    from plant.battery import pack_ratings
    cap_ah = pack_ratings(p.battery).capacity_Ah
    conv = max((abs(x) for x in pconv), default=0.0)
    return {"p_batt_dis_max_kw": max(p_batt, default=0.0), "p_batt_chg_max_kw": -min(p_batt, default=0.0),
            "p_charger_max_kw": max(p_chg, default=0.0), "i_charger_max_a": max(ich, default=0.0),
            "p_conv_max_kw": conv, "conv_util_peak": conv / (_installed_w(p) / 1e3),
            "c_rate_dis_max": max(i, default=0.0) / cap_ah, "c_rate_chg_max": -min(i, default=0.0) / cap_ah}


def _sizes(p) -> dict:
    """Pack size and the installed ratings a design pays for."""
    return {"battery_modules": int(p.battery.n_series) * int(p.battery.n_parallel),
            "battery_kwh": _battery_kwh(p),
            "charger_kw": float(p.charger.p_max) / 1e3,
            "converter_kw": _installed_w(p) / 1e3}


def _checks(m: dict, summary: dict, soc, p, constraints: dict) -> dict:
    ok = {
        "ok_soc_window": constraints["soc_min"] <= m["min_soc"] and max(soc, default=0) <= constraints["soc_max"],
        "ok_charger_power": m["p_charger_max_kw"] <= float(p.charger.p_max) / 1e3 * (1 + TOL),
        "ok_charger_current": m["i_charger_max_a"] <= float(p.charger.i_max) * (1 + TOL),
        "ok_c_rate_discharge": m["c_rate_dis_max"] <= float(p.battery.c_rate_max_discharge) * (1 + TOL),
        "ok_c_rate_charge": m["c_rate_chg_max"] <= float(p.battery.c_rate_max_charge) * (1 + TOL),
        "ok_converter": m["p_conv_max_kw"] <= _installed_w(p) / 1e3 * (1 + TOL) and m["e_unserved_kwh"] <= UNSERVED_KWH,
        "ok_no_trip": m["trips"] == 0,
    }
    if constraints.get("soc_end_min") is not None:
        ok["ok_recharged"] = m["soc_end"] >= constraints["soc_end_min"]
    if constraints.get("life_years_min") is not None:
        ok["ok_life"] = m["life_years"] >= constraints["life_years_min"]
    return ok
