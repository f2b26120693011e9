"""`beips calibrate`'s work, in order: the logs into crossings and folds, the fit on the fit crossings (in
parallel on Dask or here), the hotel estimate, the identifiability hints from the data, the overlay, the
replays of every log before and after, the report (rt.offline.calibrate.report)."""
from __future__ import annotations

import logging

import numpy as np

from .data import CalibrationError, crossings, load_days

log = logging.getLogger("beips.calibrate")
MIN_ACCEL_S = 30.0     # s of acceleration in the fit data below which the surge inertia is not learnt (assumption)


def calibrate(logs, gps, *, groups, damping, folds, fold, dt, fast, params, dynamics, out_dir, executor, workers,
              scheduler, max_evals, gps_offset_s, progress, replays) -> dict:
    """The calibration record (calibration.json); writes report.md, calibration.json, calibration.toml."""
    from rt.base.params import resolve
    from .knobs import knobs_for
    p = resolve(params)
    if gps and len(gps) != len(logs):
        raise CalibrationError(f"{len(logs)} logs but {len(gps)} GPS tracks: give one track per log, or none")
    if not 1 <= fold <= folds:
        raise CalibrationError(f"fold {fold} outside 1..{folds}")
    knobs = knobs_for(groups, damping, p)
    days = load_days(logs, gps, p, gps_offset_s)
    cx = crossings(days, folds, fold)
    fit_cx = [c for c in cx if not c.holdout]
    if not fit_cx:
        raise CalibrationError(f"no crossing left to fit: all {len(cx)} are in the hold-out fold")
    has_gps = all(d.gps for d in days)
    sim_knobs = [k for k in knobs if k.group != "hotel"]
    dyn = dynamics or ("1dof" if any(k.dynamics for k in sim_knobs) or not has_gps else "prescribed")
    use_speed = dyn != "prescribed" and has_gps
    settings = {"dt": dt, "fast": fast, "dynamics": dyn, "damping": damping}
    rec = {"request": {"groups": list(groups), "damping": damping, "folds": folds, "fold": fold, "dt": dt,
                       "fast": fast, "dynamics": dyn, "speed_residuals": use_speed, "params": p.name,
                       "params_file": None if p.overlay_path is None else str(p.overlay_path),
                       "max_evals": max_evals},
           "logs": [{"file": str(d.log), "gps": None if d.gps is None else str(d.gps), "date": d.date,
                     "notes": d.info.notes + d.health.get("notes", [])} for d in days],
           "crossings": [{"index": c.index, "log": days[c.day].log.name, "number": c.number, "fold": c.fold,
                          "set": "hold-out" if c.holdout else "fit", "duration_s": round(c.window.duration, 1),
                          "acceleration_s": round(c.accel_s, 1)} for c in cx],
           "estimates": [], "warnings": _data_warnings(knobs, fit_cx, has_gps, use_speed, dyn)}
    x = np.ones(len(sim_knobs))
    if sim_knobs:
        spec = None if params is None else str(params)
        fit = _fit(sim_knobs, p, spec, cx, fit_cx, settings, use_speed, executor, workers, scheduler, max_evals,
                   progress)
        x = fit.x
        rec["fit"] = {"status": fit.status, "message": str(fit.message), "cost_before": fit.cost0,
                      "cost_after": fit.cost, "evaluations": fit.evaluations, "iterations": fit.nfev,
                      "residual_lag1_autocorrelation": fit.rho, "wall_s": round(fit.wall_s, 1)}
        rec["estimates"] += _estimates(sim_knobs, p, fit.x, fit.estimates, fit.closure_bias)
        rec["correlation"] = {"knobs": [k.name for k in sim_knobs], "matrix": fit.corr}
        if fit.status == "interrupted":
            replays = False
            rec["warnings"].append("the fit was interrupted: the best point so far, without intervals (so not in "
                                   "the overlay) and without the before / after replays")
    if any(k.group == "hotel" for k in knobs):
        rec["estimates"] += _hotel(p, fit_cx, [k for k in knobs if k.group == "hotel"][0])
    from .report import write_all
    return write_all(rec, days, cx, p, settings, out_dir, replays=replays, gps_offset_s=gps_offset_s)


def _fit(knobs, p, spec, cx, fit_cx, settings, use_speed, executor, workers, scheduler, max_evals, progress):
    from rt.base.progress import progress as _progress
    from .fit import DaskMap, Problem, SerialMap, closure, run_fit, uncertainty
    windows = [c.window for c in cx]
    client = lc = None
    if executor == "dask":
        from rt.offline.studies.cluster import open_client
        client, lc = open_client(scheduler, workers)
        ex = DaskMap(client, windows)
    else:
        ex = SerialMap(windows)
    n = len(knobs)
    bar = _progress(max_evals, unit="eval", desc=f"calibrate {n} knob(s) on {len(fit_cx)} crossing(s)",
                    enabled=progress)
    def make_executor(wins):
        return DaskMap(client, wins) if client is not None else SerialMap(wins)
    try:
        problem = Problem(knobs, p, fit_cx, ex, settings, use_speed, bar, params_spec=spec)
        fit = run_fit(problem, max_evals)
        uncertainty(fit, knobs, 3 if use_speed else 2, len(fit_cx))
        if fit.status != "interrupted":
            closure(fit, knobs, p, spec, fit_cx, settings, use_speed, make_executor, max_evals, bar)
    finally:
        bar.close()
        ex.close()
        if client is not None:
            client.close()
        if lc is not None:
            lc.close()
    return fit


def _estimates(knobs, p, x, est, bias) -> list[dict]:
    """Per knob: the estimate, its 95 % interval, the closure bias and the stated tolerance (their sum)."""
    from .knobs import changes
    out = []
    for i, (k, xi, e) in enumerate(zip(knobs, x, est)):
        ch = changes(p, [k], [xi])
        b = None if bias is None else float(bias[i])
        ci = e.get("ci95")
        out.append({"knob": k.name, "group": k.group, "text": k.text, "learnt_from": k.learnt_from,
                    "bounds": [k.lo, k.hi], "bound_source": k.bound_source, "multiplier": float(xi),
                    "ci95_multiplier": ci, "closure_bias": b,
                    "tolerance": None if ci is None else ci + (abs(b) if b is not None else 0.0),
                    "identifiable": e.get("identifiable"), "why": e.get("why", ""),
                    "parameters": {key: {"base": getattr(p, key.partition('.')[0]).get(key.partition('.')[2]),
                                         "value": v, "unit": getattr(p, key.partition('.')[0]).units.get(
                                             key.partition('.')[2], "")} for key, v in ch.items()}})
    return out


def _hotel(p, fit_cx, knob) -> list[dict]:
    """The hotel load's mean: a constant fitted by least squares to the logged AC load of the fit
    crossings (its interval with the lag-1 autocorrelation of the load, as the simulated knobs)."""
    from scipy.optimize import least_squares
    from .fit import Z95
    from .objective import lag1
    h = np.concatenate([c.hotel_kw for c in fit_cx])
    base = float(p.hotel.p_mean) / 1e3
    res = least_squares(lambda x: x[0] * base - h, [1.0], bounds=([knob.lo], [knob.hi]))
    x = float(res.x[0])
    r = res.fun
    rho = float(np.clip(lag1(r, 1), 0.0, 0.99))
    se = float(np.sqrt(np.dot(r, r) / max(1, len(r) - 1) / len(r) * (1 + rho) / (1 - rho))) / base
    ok = Z95 * se < 0.5 * x
    return [{"knob": knob.name, "group": "hotel", "text": knob.text, "learnt_from": knob.learnt_from,
             "bounds": [knob.lo, knob.hi], "bound_source": knob.bound_source, "multiplier": x,
             "ci95_multiplier": Z95 * se, "closure_bias": 0.0, "tolerance": Z95 * se, "identifiable": ok, "why": "" if ok else "the logged load scatters too much",
             "parameters": {"hotel.p_mean": {"base": float(p.hotel.p_mean), "value": x * float(p.hotel.p_mean),
                                             "unit": p.hotel.units.get("p_mean", "")}}}]


def _data_warnings(knobs, fit_cx, has_gps, use_speed, dyn) -> list[str]:
    """What the data given cannot tell, before any fit (docs/calibration.md: which manoeuvres inform what)."""
    out = []
    hull = [k.name for k in knobs if k.dynamics]
    if hull and not use_speed:
        out.append(f"{', '.join(hull)}: " + ("no GPS track" if not has_gps else f"dynamics {dyn}")
                   + " - the logged speed is not compared, the hull acts on the fit only through the motor power")
    acc = sum(c.accel_s for c in fit_cx)
    for k in knobs:
        if k.group in ("mass", "added_mass") and has_gps and acc < MIN_ACCEL_S:
            out.append(f"{k.name}: the fit crossings hold {acc:.0f} s of acceleration (|du/dt| > 0.01 m/s^2 in the "
                       f"GPS speed), less than {MIN_ACCEL_S:g} s: the surge inertia is not identifiable from "
                       "transit-only data")
    if {"mass", "added_mass"} <= {k.group for k in knobs}:
        out.append("hull.mass and hull.soding_A11: the 1-DOF surge sees only their sum m + A11; expect them to "
                   "correlate")
    return out

