"""Calibration of the uncertain sub-models (thesis Table 33) from logged days: `beips calibrate`.

    from rt.offline.calibrate import run_calibration
    res = run_calibration(["day1.blf"], gps=["day1.nmea"], groups=("damping", "thrust_deduction"),
                          out_dir="runs/cal")      # report.md, calibration.json, calibration.toml (overlay)

The pieces: knobs (the parameters a fit can move, their bounds and what informs them), data (the logs
through the replay chain, cut into crossings, fit / hold-out folds), objective (one crossing simulated, its
residuals), fit (least_squares, the parallel Jacobian, intervals, correlations, identifiability), report
(the before / after replays, report.md, the overlay). The hotel load is a direct estimate (a constant
fitted to the logged AC load), no simulation needed.
May import: rt.offline.replay, rt.offline.runner, rt.offline.studies.cluster (the Dask cluster), rt.base,
plant; numpy, scipy.
"""
from __future__ import annotations

from .data import CalibrationError

__all__ = ["CalibrationError", "run_calibration"]


def run_calibration(logs, gps=None, *, groups=("damping",), damping: str = "revised", folds: int = 2,
                    fold: int = 1, dt: float = 0.05, fast: bool = True, params=None, dynamics: str | None = None,
                    out_dir=None, executor: str = "serial", workers: int | None = None,
                    scheduler: str | None = None, max_evals: int = 200, gps_offset_s: float | None = None,
                    progress: bool = False, replays: bool = True) -> dict:
    """Fit, report, write (module docstring). `executor`: 'serial' (this process) or 'dask' (the local
    cluster of `beips sweep`, or `scheduler`). Returns the calibration record (calibration.json)."""
    from .run import calibrate
    return calibrate(logs, gps, groups=groups, damping=damping, folds=folds, fold=fold, dt=dt, fast=fast,
                     params=params, dynamics=dynamics, out_dir=out_dir, executor=executor, workers=workers,
                     scheduler=scheduler, max_evals=max_evals, gps_offset_s=gps_offset_s, progress=progress,
                     replays=replays)
