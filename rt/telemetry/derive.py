"""The physical views the telemetry logger derives from decoded messages (power flow, battery, DC bus,
drives, thrusters, vessel track, plant timing), one function per DBC message, registered in VIEWS.

A view is called for every decoded frame of its message with the logger `lg`, the frame's signals `s`
(physical DBC units) and its wall time `w`. It buffers samples with `lg.emit(path, w, value)` (on the
logger's current sim time `lg.sim`), writes fault-log lines with `lg.log_fault(key, level, text, w)` and
keeps what it needs between frames in `lg.view_state` (a ViewState). A view that raises is logged and
skipped; the frame is still logged under /can.

To add a view: write its function under `@view("Message")` (`@view("Msg1", "Msg2")` for the same
message of units 1, 2: the function then takes the unit number after `w`) and give its scalar entities a
display name in NAMES. The entity layout is described in docs/telemetry.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable

import numpy as np

View = Callable[[Any, dict, float], None]

#: message name -> view
VIEWS: dict[str, View] = {}


def view(*messages: str) -> Callable[[Callable], Callable]:
    """Register the decorated function as the view of `messages` (several: one per unit, numbered from 1)."""
    def register(fn: Callable) -> Callable:
        for unit, name in enumerate(messages, 1):
            VIEWS[name] = fn if len(messages) == 1 else partial(fn, unit=unit)
        return fn
    return register


@dataclass(slots=True)
class ViewState:
    """What the views keep between frames (one per logger)."""
    track_dt: float                      # sim s per vessel-track segment (inf: no track)
    clock_dt: float                      # plant step (SimClock cycle time), for the Plant_Timing fallback clock
    have_clock: bool = False             # a SimClock frame was seen: the step counter is not used
    sim0: tuple[float, float] | None = None   # (sim, wall) at the first clock, for lag_ms
    timing_last_step: int | None = None
    timing_steps: int = 0                # unwrapped 24-bit Plant_Timing.StepCount
    vdc: float | None = None             # latest DC-bus voltage
    p: dict[str, float] = field(default_factory=dict)   # latest power of each branch [kW]
    track_pts: list[tuple[float, float]] = field(default_factory=list)
    track_last: tuple[float, float] | None = None
    track_t0: float | None = None
    plant_faults_last: dict[str, int] | None = None


def new_state(db, track_hz: float = 1.0) -> ViewState:
    """The views' initial state for a DBC database and a vessel-track rate (segments per sim second)."""
    try:
        ct = db.get_message_by_name("SimClock").cycle_time
        clock_dt = ct / 1000.0 if ct else 0.01
    except KeyError:
        clock_dt = 0.01
    return ViewState(track_dt=1.0 / track_hz if track_hz > 0 else math.inf, clock_dt=clock_dt)


# ------------------------------------------------------------------------------------------ clocks, timing
@view("SimClock")
def sim_clock(lg, s, w):
    v = lg.view_state
    lg.sim = float(s["SimTime"])
    v.have_clock = True
    if v.sim0 is None:
        v.sim0 = (lg.sim, w)


@view("Plant_Timing")
def plant_timing(lg, s, w):
    v = lg.view_state
    if not v.have_clock:                 # fallback clock: unwrapped 24-bit step counter x step period
        step = int(s["StepCount"])
        if v.timing_last_step is not None:
            v.timing_steps += (step - v.timing_last_step) % (1 << 24)
        else:
            v.timing_steps = step
        v.timing_last_step = step
        lg.sim = v.timing_steps * v.clock_dt
        if v.sim0 is None:
            v.sim0 = (lg.sim, w)
    lg.emit("/timing/exec_last_us", w, s["ExecLast"])
    lg.emit("/timing/exec_max_us", w, s["ExecMax"])
    lg.emit("/timing/overruns", w, s["Overruns"])
    if v.sim0 is not None:
        lg.emit("/timing/lag_ms", w, ((w - v.sim0[1]) - (lg.sim - v.sim0[0])) * 1e3)


@view("Plant_Faults")
def plant_faults(lg, s, w):
    v = lg.view_state
    cur = {k: int(s[k]) for k in ("Timeouts", "CrcErrors", "CounterErrors", "DlcErrors", "UnknownIds")}
    last = v.plant_faults_last
    v.plant_faults_last = cur
    if last is None:
        if any(cur.values()):
            lg.log_fault("plant_faults", "WARN", "PLANT receive-side counters at start: "
                         + ", ".join(f"{k} {n}" for k, n in cur.items() if n), w)
        return
    for k, n in cur.items():
        dn = (n - last[k]) % 4096
        if dn:
            lg.log_fault(f"plant_faults.{k}", "WARN", f"PLANT saw {dn} new {k} (counter {n})", w)


# ------------------------------------------------------------------------------------------ power flow
@view("Batt_Status")
def battery(lg, s, w):
    p = s["Vbatt"] * s["Ibatt"] / 1e3
    lg.view_state.p["battery"] = p
    lg.emit("/power/battery", w, p)
    lg.emit("/battery/soc", w, s["SOC"] * 100.0)
    lg.emit("/battery/voltage", w, s["Vbatt"])
    lg.emit("/battery/current", w, s["Ibatt"])
    lg.emit("/battery/temperature", w, s["Temp"])


@view("DcBus_Status")
def dc_bus(lg, s, w):
    v = lg.view_state
    v.vdc = s["Vdc"]
    lg.emit("/dcbus/voltage", w, s["Vdc"])
    lg.emit("/dcbus/converters_active", w, s["ConvActive"])
    p = v.p
    if "battery" in p and "drive1" in p and "drive2" in p:
        loss = (p["battery"] + p.get("charger", 0.0) - p["drive1"] - p["drive2"] - p.get("hotel", 0.0))
        lg.emit("/power/losses", w, loss)


@view("Conv_Cmd")
def converter_command(lg, s, w):
    lg.emit("/dcbus/voltage_ref", w, s["VdcRef"])


@view("Conv1_Status", "Conv2_Status")
def converter_status(lg, s, w, unit):
    lg.view_state.p[f"conv{unit}"] = s["Power"]
    lg.emit(f"/power/conv{unit}", w, s["Power"])


@view("Hotel_Status")
def hotel(lg, s, w):
    lg.view_state.p["hotel"] = s["AcLoad"]
    lg.emit("/power/hotel", w, s["AcLoad"])


@view("Chg_Status")
def charger(lg, s, w):
    lg.view_state.p["charger"] = s["ShorePower"]
    lg.emit("/power/charger", w, s["ShorePower"])


# ------------------------------------------------------------------------------------------ drives, thrusters
@view("Drv1_Status", "Drv2_Status")
def drive_status(lg, s, w, unit):
    v = lg.view_state
    lg.emit(f"/drive{unit}/speed_rpm", w, s["Speed"])
    lg.emit(f"/drive{unit}/torque", w, s["Torque"])
    lg.emit(f"/drive{unit}/id", w, s["Id"])
    lg.emit(f"/drive{unit}/iq", w, s["Iq"])
    if v.vdc is not None:
        p = s["Idc"] * v.vdc / 1e3
        v.p[f"drive{unit}"] = p
        lg.emit(f"/power/drive{unit}", w, p)


@view("Drv1_Cmd", "Drv2_Cmd")
def drive_command(lg, s, w, unit):
    lg.emit(f"/drive{unit}/id_ref", w, s["IdRef"])
    lg.emit(f"/drive{unit}/iq_ref", w, s["IqRef"])


def _both_units(lg, s, w, *pairs):
    """Emit `path` <- `signal` (templates with {i}) for units 1 and 2, pair by pair."""
    for path, signal in pairs:
        for i in (1, 2):
            lg.emit(path.format(i=i), w, s[signal.format(i=i)])


@view("Helm_Cmd")
def helm(lg, s, w):
    _both_units(lg, s, w, ("/thruster{i}/azimuth_ref", "Az{i}Ref"), ("/drive{i}/speed_ref_rpm", "Drv{i}SpeedRef"))


@view("Thr_Status")
def thrusters(lg, s, w):
    _both_units(lg, s, w, ("/thruster{i}/azimuth_act", "Az{i}Act"), ("/thruster{i}/thrust", "Thrust{i}"))


# ------------------------------------------------------------------------------------------ vessel
@view("Vessel_Status")
def vessel(lg, s, w):
    v = lg.view_state
    lg.emit("/vessel/speed", w, s["SpeedThroughWater"])
    lg.emit("/vessel/heading", w, s["Heading"])
    lg.emit("/vessel/phase", w, s["Phase"])
    if v.track_dt == math.inf:           # track disabled (track_hz <= 0)
        return
    v.track_pts.append((float(s["PosEast"]), float(s["PosNorth"])))
    t = lg.sim if not math.isnan(lg.sim) else w
    if v.track_t0 is None:
        v.track_t0 = t
    if t - v.track_t0 >= v.track_dt or t < v.track_t0:
        _track_segment(lg, w)
        v.track_t0 = t


def _track_segment(lg, w):
    """One /vessel/track segment (from the previous segment's last point) and the current /vessel/position."""
    v = lg.view_state
    if not v.track_pts:
        return
    seg = ([v.track_last] if v.track_last is not None else []) + v.track_pts
    v.track_last = v.track_pts[-1]
    v.track_pts = []
    lg.emit("/vessel/track", w, seg)
    lg.emit("/vessel/position", w, seg[-1])


def finish(lg, w):
    """The views' last samples at the end of a recording (the vessel track since its last segment)."""
    _track_segment(lg, w)


# ------------------------------------------------------------------------------------------ how they look
#: display names (with units) of the scalar entities of the views (Rerun SeriesLines, logged as static)
NAMES = {
    "/power/battery": "battery [kW]", "/power/conv1": "conv 1 [kW]", "/power/conv2": "conv 2 [kW]",
    "/power/drive1": "drive 1 [kW]", "/power/drive2": "drive 2 [kW]", "/power/hotel": "hotel [kW]",
    "/power/charger": "charger (shore) [kW]", "/power/losses": "losses [kW]",
    "/battery/soc": "SOC [%]", "/battery/voltage": "Vbatt [V]", "/battery/current": "Ibatt [A]",
    "/battery/temperature": "T batt [degC]",
    "/dcbus/voltage": "Vdc [V]", "/dcbus/voltage_ref": "Vdc ref [V]",
    "/dcbus/converters_active": "converters active",
    "/vessel/speed": "speed through water [m/s]", "/vessel/heading": "heading [deg]",
    "/vessel/phase": "phase (0 berth, 1 manoeuvring, 2 transit)",
    "/timing/exec_last_us": "step exec last [us]", "/timing/exec_max_us": "step exec max [us]",
    "/timing/overruns": "overruns", "/timing/lag_ms": "sim lag behind wall [ms]",
}
for _i in (1, 2):
    NAMES.update({
        f"/drive{_i}/speed_rpm": f"drive {_i} speed [rpm]", f"/drive{_i}/speed_ref_rpm": f"drive {_i} speed ref [rpm]",
        f"/drive{_i}/torque": f"drive {_i} torque [Nm]", f"/drive{_i}/id": f"drive {_i} id [A]",
        f"/drive{_i}/iq": f"drive {_i} iq [A]", f"/drive{_i}/id_ref": f"drive {_i} id ref [A]",
        f"/drive{_i}/iq_ref": f"drive {_i} iq ref [A]",
        f"/thruster{_i}/azimuth_ref": f"azimuth {_i} ref [deg]",
        f"/thruster{_i}/azimuth_act": f"azimuth {_i} act [deg]", f"/thruster{_i}/thrust": f"thrust {_i} [kN]",
    })
del _i


def static_archetypes():
    """(path, archetype) pairs logged once as static data: the names above and the track's styling."""
    import rerun as rr
    for path, name in NAMES.items():
        yield path, rr.SeriesLines(names=[name])
    # styling only: static *positions* would shadow the temporal ones
    yield "/vessel/track", rr.LineStrips2D.from_fields(colors=[[40, 120, 220]], radii=[-1.5])
    yield "/vessel/position", rr.Points2D.from_fields(colors=[[230, 60, 40]], radii=[-5.0])


def columns(path: str, values: list):
    """The Rerun columns of a batch of a view's samples: the track and the position as 2D geometry,
    everything else as scalars."""
    import rerun as rr
    if path == "/vessel/track":
        return rr.LineStrips2D.columns(strips=values)
    if path == "/vessel/position":
        return rr.Points2D.columns(positions=values)
    return rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64))
