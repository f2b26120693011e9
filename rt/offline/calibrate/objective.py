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


def simulate(window, params_spec, changes: dict, settings: dict) -> dict:
    """The window's motor shaft powers and ship speed at its samples (`params_spec`: the --params the
    calibration started from, resolved here; `settings`: dt, fast, dynamics, damping, t - the sample
    times). Runs in a worker: plain arrays back."""
    from rt.offline.runner import OfflineSim
    params = _params(params_spec)
    p = params.replace(**changes) if changes else params
    sim = OfflineSim(window, dt=settings["dt"], dynamics=settings["dynamics"], damping=settings["damping"],
                     params=p, soc0=1.0, record_every_s=0.1, charge="profile", fast=settings["fast"])
    res = sim.run(None, progress=False)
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
