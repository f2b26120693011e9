"""The logged days of a calibration, cut into crossings and split into fit and hold-out sets.

Each log goes through the replay chain (rt.offline.replay: read and check the log, the GPS track, phases,
the plant's inputs) once; its crossings become windows of that profile, each simulated on its own (so they
run in parallel), compared on a grid of RESID_S with the logged engine power and, with a track, the logged
speed over ground. Crossings are numbered 1, 2, ... over all logs in the order given; with K folds,
crossing i belongs to fold (i - 1) % K + 1 and the chosen fold is the hold-out set.
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

RESID_S = 1.0       # s between compared samples (assumption: the drive cycles' 1 s resolution, ch. 6.2)
SKIP_S = 10.0       # s left out at the start of each window (the model's start-up, as eq. 7-1's omission)
ACCEL_M_S2 = 0.01   # m/s^2: |du/dt| of the logged speed above this counts as an acceleration (assumption:
                    # a tenth of the ramp-up's 0.07 m/s^2, LP1)
ACCEL_WINDOW_S = 10.0   # s over which that slope is taken


class CalibrationError(ValueError):
    """The logs or the request cannot give a calibration; the message names why."""


@dataclass
class Day:
    log: Path
    gps: Path | None
    profile: object                    # plant.profiles.Profile of the whole log
    info: object                       # rt.offline.replay.profile.ReplayInfo
    date: str                          # UTC date of the log's first frame, or "undated"
    health: dict


@dataclass
class Crossing:
    index: int                         # 1.. over all logs
    day: int                           # index into the days
    number: int                        # crossing number within its log
    fold: int
    window: object                     # plant.profiles.Profile of the crossing alone, t from 0
    t: np.ndarray                      # compared sample times (window time)
    p_exp: np.ndarray                  # (2, n) logged engine power [kW]
    speed: np.ndarray | None           # logged speed over ground [m/s]
    hotel_kw: np.ndarray               # logged AC load on the samples [kW]
    phase: np.ndarray
    accel_s: float = 0.0               # time the logged speed changes faster than ACCEL_M_S2
    holdout: bool = False
    meta: dict = field(default_factory=dict)


def load_days(logs, gps, params, gps_offset_s=None) -> list[Day]:
    """Every log (and its track) through the replay chain; no charge at the berths (the fit compares the
    propulsion only)."""
    from rt.offline.replay.daqlog import EPOCH_MIN, read_daq_log
    from rt.offline.replay.gps import read_track
    from rt.offline.replay.profile import build_profile
    days = []
    for i, lp in enumerate(logs):
        log = read_daq_log(lp)
        gp = gps[i] if gps else None
        trk = read_track(gp) if gp else None
        prof, info = build_profile(log, trk, params=params, name=Path(lp).stem, charge=0, gps_offset_s=gps_offset_s)
        date = (_dt.datetime.fromtimestamp(log.t_first, tz=_dt.timezone.utc).strftime("%Y-%m-%d")
                if log.t_first > EPOCH_MIN else "undated")
        days.append(Day(Path(lp), Path(gp) if gp else None, prof, info, date, log.health()))
    return days


def _window(prof, a: int, b: int, name: str):
    from plant.profiles import Profile
    t0 = prof.t[a]
    return Profile(name, [t - t0 for t in prof.t[a:b]], list(prof.phase[a:b]),
                   {k: list(v[a:b]) for k, v in prof.columns.items()})


def _accel_s(v: np.ndarray, dt: float) -> float:
    """Time [s] the speed changes faster than ACCEL_M_S2, the slope taken over ACCEL_WINDOW_S (a GPS
    speed's noise of a few cm/s is then well under the threshold)."""
    k = max(1, int(round(ACCEL_WINDOW_S / dt / 2)))
    if len(v) <= 2 * k:
        return 0.0
    slope = (v[2 * k:] - v[:-2 * k]) / (2 * k * dt)
    return float(np.sum(np.abs(slope) > ACCEL_M_S2) * dt)


def crossings(days: list[Day], folds: int, fold: int) -> list[Crossing]:
    """The crossings of all days, each with its window, compared samples and fold."""
    out = []
    for d, day in enumerate(days):
        g = day.info.grid
        cr = np.asarray(g["crossing"])
        for c in np.unique(cr):
            idx = np.flatnonzero(cr == c)
            a, b = int(idx[0]), int(idx[-1]) + 1
            if b - a < 20:
                continue
            i = len(out) + 1
            win = _window(day.profile, a, b, f"{day.log.stem}#{int(c)}")
            tg = np.asarray(g["t_s"][a:b]) - g["t_s"][a]
            keep = np.flatnonzero(np.isclose(np.mod(tg + 1e-9, RESID_S), 0.0, atol=1e-6) & (tg >= SKIP_S))
            sel = a + keep
            sp = None if g["speed_m_s"] is None else np.asarray(g["speed_m_s"])[sel]
            accel = 0.0
            if g["speed_m_s"] is not None:
                accel = _accel_s(np.asarray(g["speed_m_s"])[a:b], day.info.dt)
            out.append(Crossing(i, d, int(c), (i - 1) % folds + 1, win, tg[keep],
                                np.vstack([np.asarray(g["p_exp_kw_1"])[sel], np.asarray(g["p_exp_kw_2"])[sel]]),
                                sp, np.asarray(g["hotel_kw"])[sel], np.asarray(g["phase"])[sel], accel))
            out[-1].holdout = folds > 1 and out[-1].fold == fold
    if not out:
        raise CalibrationError("no crossing long enough to compare in the logs given")
    return out
