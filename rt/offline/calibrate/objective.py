"""The objective of a calibration: one crossing simulated with a parameter set (what a Dask worker runs),
and its residuals against the log.

Residuals, per compared sample of every fit crossing: the predicted motor shaft power of each drive minus
the logged engine power, over P_SCALE; with a GPS track and the vessel dynamics, the predicted speed minus
the logged speed over ground, over U_SCALE. The predicted power is clipped at 0: the engine log cannot
hold a negative torque (dbc/klitsa_daq.dbc Eng*_Trq range 0..5100 ft-lb).
"""
from __future__ import annotations

import functools

import numpy as np

P_SCALE_KW = 10.0   # kW per unit residual (assumption: a few 20 ft-lb torque steps of the DAQ at transit speed)
U_SCALE_M_S = 0.1   # m/s per unit residual (assumption: GPS speed over ground to about 0.1 m/s)


@functools.lru_cache(maxsize=4)
def _params(spec):
    from rt.base.params import resolve
    return resolve(spec)


def _run(window, params_spec, changes: dict, settings: dict):
    from rt.offline.runner import OfflineSim
    params = _params(params_spec)
    p = params.replace(**changes) if changes else params
    sim = OfflineSim(window, dt=settings["dt"], dynamics=settings["dynamics"], damping=settings["damping"],
                     params=p, soc0=1.0, record_every_s=0.1, charge="profile", fast=settings["fast"])
    return sim.run(None, progress=False)


def pseudo_log(window, params_spec, changes: dict, settings: dict) -> dict:
    """What the DAQ would have logged of the model itself on this window: its motor speeds and thruster
    angles as the references of a new window, its shaft powers and speed at the samples (the closure test
    of rt.offline.calibrate.fit)."""
    from plant.profiles import Profile
    res = _run(window, params_spec, changes, settings)
    s = res.series
    ts = np.asarray(s["t_s"], dtype=float)
    tw = np.asarray(window.t, dtype=float)
    cols = {k: list(v) for k, v in window.columns.items()}
    for j in (1, 2):
        cols[f"speed_ref_rpm_{j}"] = list(np.interp(tw, ts, np.asarray(s[f"speed_rpm_{j}"], dtype=float)))
        az = np.degrees(np.unwrap(np.radians(np.asarray(s[f"azimuth_deg_{j}"], dtype=float))))
        cols[f"azimuth_ref_deg_{j}"] = list(np.interp(tw, ts, az))
    u = np.interp(tw, ts, np.asarray(s["ship_speed_m_s"], dtype=float))
    if settings["dynamics"] != "prescribed":
        cols["surge_u_m_s"], cols["ship_speed_m_s"] = list(u), list(np.abs(u))
    t = settings["t"]
    return {"window": Profile(window.name + "-closure", list(tw), list(window.phase), cols),
            "p_exp": np.vstack([np.maximum(np.interp(t, ts, np.asarray(s[f"p_shaft_kw_{j}"], dtype=float)), 0.0)
                                for j in (1, 2)]),
            "speed": np.interp(t, ts, np.abs(np.asarray(s["ship_speed_m_s"], dtype=float)))}


def simulate(window, params_spec, changes: dict, settings: dict) -> dict:
    """The window's motor shaft powers and ship speed at its samples (`params_spec`: the --params the
    calibration started from, resolved here; `settings`: dt, fast, dynamics, damping, t - the sample
    times). Runs in a worker: plain arrays back."""
    res = _run(window, params_spec, changes, settings)
    s = res.series
    ts = np.asarray(s["t_s"], dtype=float)
    t = settings["t"]
    return {"p1": np.interp(t, ts, np.asarray(s["p_shaft_kw_1"], dtype=float)),
            "p2": np.interp(t, ts, np.asarray(s["p_shaft_kw_2"], dtype=float)),
            "u": np.interp(t, ts, np.abs(np.asarray(s["ship_speed_m_s"], dtype=float))),
            "trips": sum(res.summary.get("protection", {}).get("trips", {}).values())}


def residuals(cx, sim: dict, use_speed: bool) -> np.ndarray:
    """The residual vector of one crossing (module docstring)."""
    parts = [(np.maximum(sim["p1"], 0.0) - cx.p_exp[0]) / P_SCALE_KW,
             (np.maximum(sim["p2"], 0.0) - cx.p_exp[1]) / P_SCALE_KW]
    if use_speed and cx.speed is not None:
        parts.append((sim["u"] - cx.speed) / U_SCALE_M_S)
    return np.concatenate(parts)


def lag1(r: np.ndarray, n_parts: int) -> float:
    """Mean lag-1 autocorrelation of the residual channels of one crossing (each channel a block of r)."""
    out = []
    for x in np.array_split(r, n_parts):
        x = x - x.mean()
        d = float(np.dot(x, x))
        if len(x) > 2 and d > 0:
            out.append(float(np.dot(x[1:], x[:-1]) / d))
    return float(np.mean(out)) if out else 0.0
