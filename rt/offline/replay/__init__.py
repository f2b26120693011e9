"""Replay a logged day: a CAN log in the thesis DAQ layout (+ the GPS track) through the model.

    from rt.offline.replay import run_replay, load_replay_profile
    res = run_replay("day.blf", gps="gps.nmea", out_dir="runs/replay")   # report.md, figures, summary.json
    prof = load_replay_profile("day.blf", "gps.nmea")                   # the log as a load profile

The pieces: daqlog (read and check the log), gps (the track), profile (the log on a grid, phases detected,
the plant's inputs), analysis (thesis eq. 7-1 and Table 34 metrics, the battery-electric prediction),
report (report.md, figures, summary.json). The offline runner (rt.offline.runner) runs the plant.
May import: rt.offline.runner, rt.frames, plant, numpy; matplotlib only for figures.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from rt.offline.replay.daqlog import DaqLogError, read_daq_log
from rt.offline.replay.gps import GpsError, read_track

__all__ = ["DaqLogError", "GpsError", "ReplayResult", "load_replay_profile", "run_replay"]


@dataclass
class ReplayResult:
    summary: dict
    series: dict
    out_dir: Path | None
    files: list


def _params(params):
    from rt.base.params import resolve
    return params if params is not None and not isinstance(params, (str, Path)) else resolve(params)


def load_replay_profile(log_path, gps_path=None, *, params=None, gps_offset_s: float | None = None):
    """The log as a plant.profiles.Profile (phases detected, shore connection at each berth)."""
    from rt.offline.replay.profile import build_profile
    log = read_daq_log(log_path)
    trk = read_track(gps_path) if gps_path else None
    prof, _ = build_profile(log, trk, params=_params(params), name=Path(log_path).stem, gps_offset_s=gps_offset_s)
    return prof


def run_replay(log_path, gps=None, *, out_dir=None, dt: float = 0.05, damping: str = "revised", params=None,
               soc0: float = 1.0, charge: str = "full", skip_start_s: float = 10.0, min_power_kw: float = 5.0,
               dynamics: str | None = None, progress: bool = False, figures: bool = True,
               gps_offset_s: float | None = None, fast: bool = False) -> ReplayResult:
    """Read, check, replay, compare, write. `dynamics` None: prescribed speed with a GPS track, else 1-DOF."""
    from rt.offline.runner import OfflineSim
    from rt.offline.replay.analysis import compare, prediction
    from rt.offline.replay.profile import CHARGE_FULL, build_profile
    t_wall = time.perf_counter()
    p = _params(params)
    log = read_daq_log(log_path)
    trk = read_track(gps) if gps else None
    prof, info = build_profile(log, trk, params=p, name=Path(log_path).stem, gps_offset_s=gps_offset_s,
                               charge=0 if charge == "none" else CHARGE_FULL if charge == "full" else 1)
    dyn = dynamics or info.dynamics
    sim = OfflineSim(prof, dt=dt, dynamics=dyn, damping=damping, params=p, soc0=soc0, record_every_s=info.dt,
                     fast=fast)
    res = sim.run(progress=progress)
    cmp = compare(info, res.series, skip_start_s=skip_start_s, min_power_kw=min_power_kw)
    summary = {
        "log": log.health(), "gps": trk.health() if trk else None,
        "replay": {"dt_s": dt, "fast": fast, "dynamics": dyn, "damping": damping, "soc0": soc0, "charge": charge,
                   "params": {"set": p.name, "changed": dict(p.changes)}, "notes": info.notes,
                   "log_time_of_t0": info.t0, "gps_offset_s": gps_offset_s, "segments": info.segments},
        "phases": [{"phase": ph, "start_s": round(a, 1), "end_s": round(b, 1), "crossing": c}
                   for ph, a, b, c in info.phases],
        "comparison": cmp,
        "battery_electric": prediction(res.summary, res.series),
        "model": {k: res.summary.get(k) for k in ("energy_kwh", "energy_kwh_per_drive", "phase_time_s",
                                                   "energy_balance_rel_error", "charge_ends")},
        "wall_time_s": None,
    }
    summary["wall_time_s"] = round(time.perf_counter() - t_wall, 1)
    files = []
    if out_dir is not None:
        from rt.offline.replay.report import write_all
        files = write_all(Path(out_dir), summary, res.series, info, figures=figures)
    return ReplayResult(summary, res.series, None if out_dir is None else Path(out_dir), files)
