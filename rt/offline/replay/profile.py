"""A logged day as a load profile: the DAQ series on the log's 10 Hz grid, phases detected from the log.

    prof, info = build_profile(log, track=None, params=p)    # plant.profiles.Profile + what was decided

What drives the replay (thesis ch. 7.1, the validation runs): the logged engine speeds are the motor speed
references (the motor replaces the engine on the gearbox input, thesis ch. 3.3.1.1), the logged thruster
positions the azimuth references, the logged clutch bits the clutches, the logged AC power the hotel load.
With a GPS track the logged speed over ground is prescribed ("no vessel dynamics"); its sign (the DAQ has no
heading) is the direction the thrusters pushed over the crossing - a double-ended ferry runs a whole crossing
one way. Without a track the hull model computes the speed ("vessel dynamics").

Phases (the thesis' transit / manoeuvring / berth of Tables 32 and 34):
- berth: the ship at rest - speed over ground below BERTH_SPEED for at least BERTH_MIN_S; without a track,
  both engines within IDLE_BAND of idle for at least BERTH_MIN_NO_GPS_S;
- transit: from leaving the berth until the engine speed first falls below PLATEAU_DROP of its crossing
  plateau (the 90th percentile of the crossing's engine speed) for DROP_HOLD_S, after having reached it;
- manoeuvring: from there until the next berth.
For the battery-electric prediction the shore charger connects shore_delay after a berth starts and
disconnects shore_release before it ends (plant/profiles/recipe.json, the profiles' own schedule).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from plant.profiles import CONTINUOUS, DISCRETE, PROFILE_DIR, Profile

BERTH_SPEED = 0.15          # m/s; assumption: above GPS speed noise at rest, below the 0.25 m/s touch speed of the profiles
BERTH_MIN_S = 20.0          # s; assumption: shorter stops are manoeuvres (the profiles' final approach pulses last < 15 s)
BERTH_MIN_NO_GPS_S = 45.0   # s; assumption: idle stretches of the manoeuvres last < 30 s in the thesis profiles (Figs. 94-99)
IDLE_BAND = 0.05            # fraction of idle speed; assumption
PLATEAU_Q = 90.0            # percentile of a crossing's engine speed taken as its transit plateau (assumption)
PLATEAU_DROP = 0.90         # transit ends below this fraction of the plateau (assumption: the ramp-down of ch. 6.2)
PLATEAU_REACH = 0.95
DROP_HOLD_S = 3.0
CHARGE_FULL = 2             # profile charge_request codes (plant/profiles/__init__.py)
GPS_MIN_COVER = 0.5         # a track must cover half the log's grid unless shifted (assumption: less is another day's)


@dataclass
class ReplayInfo:
    t0: float                            # log time of the profile's t = 0
    dt: float                            # grid step [s]
    dynamics: str                        # 'prescribed' (GPS) or '1dof'
    phases: list = field(default_factory=list)     # (phase, start_s, end_s, crossing)
    notes: list = field(default_factory=list)
    grid: dict = field(default_factory=dict)       # logged series on the grid (numpy arrays)
    segments: list = field(default_factory=list)   # the log's segments: log_t0/log_t1 and t0_s/t1_s on the profile


def _recipe() -> dict:
    return json.loads((PROFILE_DIR / "recipe.json").read_text())["common"]


def _on_grid(series, name, grid, default=None, hold=False):
    if name not in series:
        return None if default is None else np.full(len(grid), float(default))
    t, v = series[name]
    t, idx = np.unique(t, return_index=True)
    v = v[idx]
    if hold:
        i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
        return v[i]
    return np.interp(grid, t, v)


def _runs(mask: np.ndarray):
    """(start, stop) index pairs of the True runs of a boolean array."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def detect_berths(grid, speed, eng, idle_rpm, dt: float | None = None) -> np.ndarray:
    dt = grid[1] - grid[0] if dt is None else dt
    if speed is not None:
        rest, need = speed < BERTH_SPEED, BERTH_MIN_S
    else:
        rest = np.all(np.abs(eng - idle_rpm) <= IDLE_BAND * idle_rpm, axis=0)
        need = BERTH_MIN_NO_GPS_S
    berth = np.zeros(len(grid), dtype=bool)
    for a, b in _runs(rest):
        if (b - a) * dt >= need:
            berth[a:b] = True
    return berth


def _transit_end(seg_eng: np.ndarray, dt: float) -> int:
    """Index (within the segment) where transit ends."""
    top = seg_eng.max(axis=0)
    plateau = np.percentile(top, PLATEAU_Q)
    reached = np.flatnonzero(top >= PLATEAU_REACH * plateau)
    if plateau <= 0 or not len(reached):
        return len(top)
    hold = max(1, int(round(DROP_HOLD_S / dt)))
    low = top < PLATEAU_DROP * plateau
    for a, b in _runs(low[reached[0]:]):
        if b - a >= hold:
            return reached[0] + a
    return len(top)


def build_profile(log, track=None, *, params, name: str = "replay", charge: int = CHARGE_FULL,
                  gps_offset_s: float | None = None):
    """(Profile, ReplayInfo) of a log (module docstring); the log's segments are joined end to start."""
    dt = _grid_step(log)
    grid_abs, seg_rows = _grid(log, dt)
    n = len(grid_abs)
    if n < 20:
        raise ValueError(f"{log.path}: {log.duration:.1f} s of DAQ data - too short to replay")
    s = log.series
    eng = np.vstack([_on_grid(s, f"Eng{j}_Signals.Eng{j}_Speed", grid_abs, default=0.0) for j in (1, 2)])
    az = [np.degrees(np.unwrap(np.radians(_on_grid(s, f"Thrust{j}_Signals.Thrst_Pos_Act", grid_abs, default=0.0))))
          for j in (1, 2)]
    clutch = [_on_grid(s, f"Thrust{j}_Signals.Clutch_Ena", grid_abs, default=1.0, hold=True) for j in (1, 2)]
    notes = [] if len(seg_rows) < 2 else [f"{len(seg_rows)} segments (logger off between them) joined end to start"]
    hotel = _on_grid(s, "ElecPower_Signals.Elec_Pwr_Act", grid_abs)
    if hotel is None:
        hotel = np.full(n, float(params.hotel.p_mean) / 1e3)
        notes.append(f"no usable ElecPower_Signals: hotel load held at the mean {params.hotel.p_mean / 1e3:g} kW "
                     "(hotel.p_mean)")
    speed, surge = _track_on_grid(track, log, grid_abs, notes, gps_offset_s)
    idle = float(params.drivetrain.idle_motor_rpm)
    berth = detect_berths(grid_abs, speed if surge is None else np.abs(surge), eng, idle, dt=dt)
    phase, crossing, signed = _phases(berth, eng, az, speed, dt)
    if speed is not None and surge is None:
        surge = signed
    shore = _shore(berth, dt)
    cols = {
        "speed_ref_rpm_1": eng[0], "speed_ref_rpm_2": eng[1],
        "azimuth_ref_deg_1": az[0], "azimuth_ref_deg_2": az[1],
        "ship_speed_m_s": np.zeros(n) if speed is None else np.abs(surge),
        "surge_u_m_s": np.zeros(n) if surge is None else surge,
        "route_s_m": np.zeros(n) if surge is None else np.cumsum(np.abs(surge)) * dt,
        "hotel_kw": hotel, "clutch_1": clutch[0], "clutch_2": clutch[1], "berth_restraint": berth * 1.0,
        "shore_connected": shore, "charge_request": shore * charge, "crossing": crossing * 1.0,
    }
    assert set(cols) == set(CONTINUOUS + DISCRETE)
    t_rel = (np.arange(n) * dt).round(6)
    prof = Profile(name, list(map(float, t_rel)), list(phase), {k: list(map(float, v)) for k, v in cols.items()})
    info = ReplayInfo(t0=float(grid_abs[0]), dt=dt, dynamics="prescribed" if speed is not None else "1dof",
                      notes=notes)
    info.segments = [{"log_t0": float(grid_abs[a]), "log_t1": float(grid_abs[b - 1]), "t0_s": float(t_rel[a]),
                      "t1_s": float(t_rel[b - 1])} for a, b in seg_rows]
    info.phases = _phase_list(t_rel, phase, crossing)
    p_exp = [eng[j] * 2 * math.pi / 60 * _on_grid(s, f"Eng{j + 1}_Signals.Eng{j + 1}_Trq", grid_abs, default=0.0) * FTLB_NM / 1e3
             for j in (0, 1)]
    info.grid = {"t_s": t_rel, "phase": phase, "p_exp_kw_1": p_exp[0], "p_exp_kw_2": p_exp[1],
                 "eng_rpm_1": eng[0], "eng_rpm_2": eng[1], "speed_m_s": speed, "crossing": crossing,
                 "log_t": grid_abs, "hotel_kw": hotel}
    return prof, info


def _grid(log, dt: float) -> tuple[np.ndarray, list]:
    """The replay grid in log time: each segment of the log on a dt grid, the segments one after the other
    (row ranges [(a, b)] of each)."""
    segs = log.segments or [(log.t_first, log.t_last)]
    parts, rows, k = [], [], 0
    for a, b in segs:
        g = np.arange(a, b + 1e-9, dt)
        parts.append(g)
        rows.append((k, k + len(g)))
        k += len(g)
    return np.concatenate(parts), rows


def _phases(berth, eng, az, speed, dt):
    """(phase, crossing, signed speed) on the grid: berth / transit / manoeuvring (module docstring)."""
    n = len(berth)
    phase = np.where(berth, "berth", "transit").astype(object)
    crossing = np.ones(n, dtype=int)
    signed = np.zeros(n)
    for c, (a, b) in enumerate(_runs(~berth), start=1):
        e = a + _transit_end(eng[:, a:b], dt)
        phase[e:b] = "manoeuvring"
        crossing[a:] = c
        if speed is not None:
            # thrust along +x: azimuth 0 deg pushes toward -x (plant/thruster.py), thrust ~ n^2
            thrust_x = sum(-np.cos(np.radians(az[j][a:b])) * eng[j, a:b] ** 2 for j in (0, 1))
            signed[a:b] = speed[a:b] * (1.0 if thrust_x.sum() >= 0 else -1.0)
    return phase, crossing, signed


def _shore(berth, dt) -> np.ndarray:
    """Shore connection: shore_delay after a berth starts to shore_release before it ends (recipe.json)."""
    rec = _recipe()
    n = len(berth)
    shore = np.zeros(n)
    for a, b in _runs(berth):
        on = a + int(round(rec["shore_delay"] / dt))
        off = b - int(round(rec["shore_release"] / dt)) if b < n else b
        if off > on:
            shore[on:off] = 1.0
    return shore


def _utc(t: float) -> str:
    import datetime as _dt
    if t < 1e8:
        return f"{t:.1f} s"
    return _dt.datetime.fromtimestamp(t, tz=_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def _track_on_grid(track, log, grid_abs, notes: list, offset_s: float | None):
    """(speed over ground, signed surge or None) of the GPS track on the grid. A track that covers less
    than GPS_MIN_COVER of the log is refused (GpsError) unless an offset is given."""
    if track is None:
        return None, None
    from rt.offline.replay.gps import GpsError
    from rt.offline.replay.daqlog import EPOCH_MIN
    tt = track.t if track.absolute else track.t + log.t_first
    if offset_s is not None:
        tt = tt + float(offset_s)
        notes.append(f"GPS track shifted by {offset_s:+g} s (--gps-offset)")
    elif track.absolute and log.t_first < EPOCH_MIN:
        raise GpsError(f"{track.path}: the track has UTC times, the log relative timestamps (from 0 s): give "
                       "--gps-offset SECONDS (the UTC time of the log's 0 s as epoch seconds, negated) to align them")
    cover = float(np.mean((grid_abs >= tt[0] - 1.0) & (grid_abs <= tt[-1] + 1.0)))
    if cover < GPS_MIN_COVER and offset_s is None:
        raise GpsError(f"{track.path}: the track ({_utc(tt[0])} to {_utc(tt[-1])}) covers {100 * cover:.0f} % of the "
                       f"log ({_utc(grid_abs[0])} to {_utc(grid_abs[-1])}) - another day's track? Give --gps-offset "
                       "SECONDS to shift it onto the log")
    if cover < 0.99:
        notes.append(f"the GPS track covers {100 * cover:.0f} % of the log; its first / last speed is held beyond it")
    speed = np.interp(grid_abs, tt, track.speed_m_s)
    surge = None if track.surge_u_m_s is None else np.interp(grid_abs, tt, track.surge_u_m_s)
    return speed, surge


FTLB_NM = 0.3048 * 4.4482216152605   # 1 ft-lbf in N m (exact: international foot x pound-force)


def _grid_step(log) -> float:
    from rt.frames.database import cycle_time_s
    from rt.offline.replay.daqlog import daq_database
    return cycle_time_s(daq_database().get_message_by_name("Eng1_Signals")) or 0.1


def _phase_list(t, phase, crossing) -> list:
    out, a = [], 0
    for i in range(1, len(t) + 1):
        if i == len(t) or phase[i] != phase[a]:
            out.append((str(phase[a]), float(t[a]), float(t[i - 1]), int(crossing[a])))
            a = i
    return out
