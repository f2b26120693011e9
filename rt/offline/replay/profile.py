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


@dataclass
class ReplayInfo:
    t0: float                            # log time of the profile's t = 0
    dt: float                            # grid step [s]
    dynamics: str                        # 'prescribed' (GPS) or '1dof'
    phases: list = field(default_factory=list)     # (phase, start_s, end_s, crossing)
    notes: list = field(default_factory=list)
    grid: dict = field(default_factory=dict)       # logged series on the grid (numpy arrays)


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


def detect_berths(grid, speed, eng, idle_rpm) -> np.ndarray:
    dt = grid[1] - grid[0]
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


def build_profile(log, track=None, *, params, name: str = "replay", charge: int = CHARGE_FULL):
    dt = 0.1 if "Eng1_Signals" not in log.messages else _grid_step(log)
    grid_abs = np.arange(log.t_first, log.t_last + 1e-9, dt)
    n = len(grid_abs)
    if n < 20:
        raise ValueError(f"{log.path}: {log.duration:.1f} s of DAQ data - too short to replay")
    s = log.series
    eng = np.vstack([_on_grid(s, f"Eng{j}_Signals.Eng{j}_Speed", grid_abs, default=0.0) for j in (1, 2)])
    az = [np.degrees(np.unwrap(np.radians(_on_grid(s, f"Thrust{j}_Signals.Thrst_Pos_Act", grid_abs, default=0.0))))
          for j in (1, 2)]
    clutch = [_on_grid(s, f"Thrust{j}_Signals.Clutch_Ena", grid_abs, default=1.0, hold=True) for j in (1, 2)]
    notes = []
    hotel = _on_grid(s, "ElecPower_Signals.Elec_Pwr_Act", grid_abs)
    if hotel is None:
        hotel = np.full(n, float(params.hotel.p_mean) / 1e3)
        notes.append(f"no usable ElecPower_Signals: hotel load held at the mean {params.hotel.p_mean / 1e3:g} kW "
                     "(hotel.p_mean)")
    speed, surge = None, None
    if track is not None:
        tt = track.t if track.absolute else track.t + log.t_first
        if track.absolute and (tt[-1] < log.t_first - 60 or tt[0] > log.t_last + 60):
            tt = track.t - track.t[0] + log.t_first
            notes.append("the GPS track's UTC times do not overlap the log's timestamps: aligned by its first fix "
                         "to the log's first frame")
        speed = np.interp(grid_abs, tt, track.speed_m_s)
        if track.surge_u_m_s is not None:
            surge = np.interp(grid_abs, tt, track.surge_u_m_s)
    idle = float(params.drivetrain.idle_motor_rpm)
    berth = detect_berths(grid_abs, speed if surge is None else np.abs(surge), eng, idle)
    phase = np.where(berth, "berth", "transit").astype(object)
    crossing = np.ones(n, dtype=int)
    segs = _runs(~berth)
    signed = np.zeros(n)
    for c, (a, b) in enumerate(segs, start=1):
        e = a + _transit_end(eng[:, a:b], dt)
        phase[e:b] = "manoeuvring"
        crossing[a:] = c
        if speed is not None:
            # thrust along +x: azimuth 0 deg pushes toward -x (plant/thruster.py), thrust ~ n^2
            thrust_x = sum(-np.cos(np.radians(az[j][a:b])) * eng[j, a:b] ** 2 for j in (0, 1))
            signed[a:b] = speed[a:b] * (1.0 if thrust_x.sum() >= 0 else -1.0)
    if speed is not None and surge is None:
        surge = signed
    rec = _recipe()
    shore = np.zeros(n)
    for a, b in _runs(berth):
        on = a + int(round(rec["shore_delay"] / dt))
        off = b - int(round(rec["shore_release"] / dt)) if b < n else b
        if off > on:
            shore[on:off] = 1.0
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
    t_rel = (grid_abs - grid_abs[0]).round(6)
    prof = Profile(name, list(map(float, t_rel)), list(phase), {k: list(map(float, v)) for k, v in cols.items()})
    info = ReplayInfo(t0=float(grid_abs[0]), dt=dt, dynamics="prescribed" if speed is not None else "1dof",
                      notes=notes)
    info.phases = _phase_list(t_rel, phase, crossing)
    p_exp = [eng[j] * 2 * math.pi / 60 * _on_grid(s, f"Eng{j + 1}_Signals.Eng{j + 1}_Trq", grid_abs, default=0.0) * FTLB_NM / 1e3
             for j in (0, 1)]
    info.grid = {"t_s": t_rel, "phase": phase, "p_exp_kw_1": p_exp[0], "p_exp_kw_2": p_exp[1],
                 "eng_rpm_1": eng[0], "eng_rpm_2": eng[1], "speed_m_s": speed, "crossing": crossing}
    return prof, info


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
