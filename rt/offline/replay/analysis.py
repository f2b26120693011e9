"""The replay's comparison: predicted motor power and energy next to the logged ones, with the thesis' metrics.

- instantaneous relative error, thesis eq. 7-1: |P_exp - P_model| / P_exp per sample, its mean and max per
  phase and motor (Table 32); "initial start-up conditions and erroneous data points have been omitted"
  (ch. 7.4.1): the first `skip_start_s` of the log and samples with P_exp below `min_power_kw` (where the
  ratio is meaningless) are left out, and counted;
- energy error, thesis eq. 7-2 (printed "(81)" in the OCR'd text): |E_exp - E_model| / E_exp per phase, for
  both motors together as Table 34 and per motor.
The logged power is engine torque x engine speed from the DAQ (Eng*_Trq in ft-lb, Eng*_Speed in rpm); the
predicted one the motor shaft power (electromagnetic torque x motor speed, the Table 34 definition).
"""
from __future__ import annotations

import numpy as np

PHASES = ("transit", "manoeuvring", "berth")


def on_grid(series: dict, name: str, t: np.ndarray) -> np.ndarray:
    return np.interp(t, np.asarray(series["t_s"], dtype=float), np.asarray(series[name], dtype=float))


def compare(info, series: dict, *, skip_start_s: float = 10.0, min_power_kw: float = 5.0) -> dict:
    """Energy (eq. 7-2) and instantaneous (eq. 7-1) errors per phase, and both per crossing and phase."""
    g = info.grid
    t, phase, dt = g["t_s"], g["phase"], info.dt
    p_mod = [on_grid(series, f"p_shaft_kw_{j}", t) for j in (1, 2)]
    p_exp = [g["p_exp_kw_1"], g["p_exp_kw_2"]]
    keep = [(t >= skip_start_s) & (p_exp[j] >= min_power_kw) for j in (0, 1)]
    energy, inst = {}, {}
    for ph in PHASES:
        sel = phase == ph
        if not sel.any():
            continue
        e_exp = [float(p_exp[j][sel].sum() * dt / 3600.0) for j in (0, 1)]
        e_mod = [float(p_mod[j][sel].sum() * dt / 3600.0) for j in (0, 1)]
        tot_exp, tot_mod = sum(e_exp), sum(e_mod)
        energy[ph] = {"time_s": round(float(sel.sum() * dt), 1),
                      "logged_kwh": round(tot_exp, 3), "predicted_kwh": round(tot_mod, 3),
                      "rel_error": _rel(tot_exp, tot_mod),
                      "per_motor": [{"logged_kwh": round(e_exp[j], 3), "predicted_kwh": round(e_mod[j], 3),
                                     "rel_error": _rel(e_exp[j], e_mod[j])} for j in (0, 1)]}
        inst[ph] = [_inst(p_exp[j], p_mod[j], sel, keep[j]) for j in (0, 1)]
    per_crossing = []
    for c in np.unique(g["crossing"]):
        row = {"crossing": int(c)}
        for ph in PHASES:
            sel = (g["crossing"] == c) & (phase == ph)
            if sel.any():
                row[ph] = {"logged_kwh": round(float((p_exp[0][sel] + p_exp[1][sel]).sum() * dt / 3600.0), 3),
                           "predicted_kwh": round(float((p_mod[0][sel] + p_mod[1][sel]).sum() * dt / 3600.0), 3),
                           "instantaneous": [_inst(p_exp[j], p_mod[j], sel, keep[j]) for j in (0, 1)]}
        per_crossing.append(row)
    return {"energy": energy, "instantaneous": inst, "crossings": per_crossing,
            "settings": {"skip_start_s": skip_start_s, "min_power_kw": min_power_kw, "grid_s": dt}}


def _inst(p_exp, p_mod, sel, keep) -> dict:
    """Eq. 7-1 |P_exp - P_model| / P_exp over the samples of `sel` that `keep` allows: mean, max, counts."""
    use = sel & keep
    if not use.any():
        return {"samples": 0, "omitted": int(sel.sum()), "mean": None, "max": None}
    e = np.abs(p_exp[use] - p_mod[use]) / p_exp[use]
    return {"samples": int(use.sum()), "omitted": int(sel.sum() - use.sum()),
            "mean": round(float(e.mean()), 4), "max": round(float(e.max()), 4)}


def _rel(exp: float, mod: float):
    return round(abs(exp - mod) / exp, 4) if exp > 0 else None


def prediction(summary: dict, series: dict) -> dict:
    """The battery-electric day: SOC trace figures, shore energy, peak powers (from the offline run)."""
    v = np.asarray(series["v_batt"], dtype=float)
    i = np.asarray(series["i_batt"], dtype=float)
    p_batt = v * i / 1e3
    p_chg = v * np.asarray(series["charger_i_out"], dtype=float) / 1e3
    p_dc = np.asarray(series["p_dc_kw_1"], dtype=float) + np.asarray(series["p_dc_kw_2"], dtype=float)
    soc = summary["soc"]
    return {"soc": soc, "charge_energy_kwh": summary.get("charge_energy_kwh"),
            "peak_kw": {"battery_discharge": round(float(p_batt.max()), 1),
                        "battery_charge": round(float(-p_batt.min()), 1),
                        "charger": round(float(p_chg.max()), 1),
                        "converters": round(float(np.abs(np.asarray(series["p_conv_kw"], dtype=float)).max()), 1),
                        "drives_dc": round(float(p_dc.max()), 1)},
            "bus_voltage": summary.get("bus_voltage"), "protection": summary.get("protection")}
