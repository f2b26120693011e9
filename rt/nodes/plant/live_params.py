"""Live parameters: the plant parameters `beips param set` may change while a bench runs, and how each
change reaches the running plant.

Most parameters are structural - string counts, capacities, tables, the loss-curve fit, the machine
constants the flux tables are built from - and stay as the run started. The keys in `LIVE` are read by
the plant every step from one attribute of a plant object (or from the parameter section itself), so
setting that attribute changes the physics from the next step on. Each entry names the attributes it
writes (`writes`, relative to plant.klitsa.KlitsaPlant), its allowed range and why. A value is checked
as a parameter overlay is (rt/base/params.py `check_value`: a finite number, > 0 where the base value
is a positive magnitude) and then against the range; pairs that bound each other (I_cont <= I_peak,
bus_v_uv_trip < bus_v_ov_trip) against the values in force.

    live = LiveParams(plant, params)          # a PlantNode makes one: LiveParams.for_node(node)
    live.command({"op": "param", "set": {"charger.p_max": 1e6}}, t)    # checked; applied at the next step
    live.apply_pending(t)                     # the node, before the physics step

The control thread checks a change whole (`command`, `submit`: refused with the reason, nothing queued)
and queues it; the step applies the queue in one go (`apply_pending`), so a step never sees half a change.

`hotel.load_scale` is not in the parameter file: the bench's hotel demand comes from the load profile's
hotel_kw column, and this key scales it (plant/hotel.py HotelLoadIn.scale: "multiplier on the profile").

Controller parameters ([ctrl_*]) are not live: the controllers run in their own processes (or are
external ECUs), and the drive controller reads its limits from the MTPA table header.

Each change is written into the fault log (summary.json `faults.log`), the run summary's applied
parameters (summary.json `params.changed`, source "live: beips param set at t = ... s") and, with a
record directory, the CAN log's side file `can.events.jsonl` (one JSON object per line: sim time, the
CAN log's timestamp of that moment, what changed). Helm set-point changes (`beips helm`) go there too.
"""
from __future__ import annotations

import functools
import json
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rt.base.check import is_number, shown, suggest

EVENTS_FILE = "can.events.jsonl"
LIVE_SOURCE = "live: beips param set at t = {t:.2f} s"


class LiveParamError(ValueError):
    """A live change refused: unknown key, bad value, out of range; the message is one line."""


def _attr(plant, path: str):
    """(object, attribute name) of `path` ("charger.p_max") under the plant; the attribute must exist, so a
    renamed attribute in plant/ fails loudly instead of being set on the side."""
    *parts, name = path.split(".")
    obj = plant
    for p in parts:
        obj = obj[int(p)] if p.isdigit() else getattr(obj, p)
    if not hasattr(obj, name):
        raise LiveParamError(f"the running plant has no attribute {path!r} (plant/ changed): cannot apply")
    return obj, name


def _set(*paths: str) -> Callable:
    def apply(plant, v: float, values: dict) -> None:
        for path in paths:
            obj, name = _attr(plant, path)
            setattr(obj, name, float(v))
    return apply


def _converter_rating(plant, v: float, values: dict) -> None:
    # plant/dcdc.py: P_loss = P0 + k1 |P| + k2 P^2 with P0 = l0 p_rated, k2 = l2 / p_rated (the per-unit
    # loss curve l0, l1, l2 stays; its SI coefficients follow the rating)
    for c in plant.grid.convs:
        for name in ("p_rated", "P0", "k2", "l0", "l2"):
            _attr(c, name)
        c.p_rated = float(v)
        c.P0 = c.l0 * c.p_rated
        c.k2 = c.l2 / c.p_rated


def _charger_lag(plant, v: float, values: dict) -> None:
    c = plant.charger
    _attr(c, "tau_i"), _attr(c, "_dt")
    c.tau_i = float(v)
    c._dt = -1.0            # noqa: SLF001 - the cached lag factor exp(-dt/tau_i) is recomputed next step


def _current(plant, v: float, values: dict) -> None:
    # plant/hull.py: the uniform current as north/east components of current_speed toward current_dir_deg
    h = plant.ship.hull
    _attr(h, "cur_n"), _attr(h, "cur_e")
    cs, cd = values["environment.current_speed"], math.radians(values["environment.current_dir_deg"])
    h.cur_n, h.cur_e = cs * math.cos(cd), cs * math.sin(cd)


def _protection(key: str) -> Callable:
    # plant/protection.py reads these thresholds from its parameter section every step (Protection.q)
    def apply(plant, v: float, values: dict) -> None:
        q = plant.protection.q
        q._values[key] = float(v)          # noqa: SLF001 - the section is read-only to everyone else
        if hasattr(plant.protection, key):     # should plant/ ever cache it as an attribute
            setattr(plant.protection, key, float(v))
    return apply


@dataclass(frozen=True, slots=True)
class Live:
    key: str                    # dotted, as in plant/params/klitsa.toml
    lo: float
    hi: float
    why: str                    # the reason for the range
    writes: tuple[str, ...]     # what it writes in the running plant (relative to KlitsaPlant)
    apply: Callable | None      # (plant, value, values in force) -> None; None: the node applies it
    lo_open: bool = False       # lo itself excluded
    unit: str | None = None     # None: the parameter file's unit

    def range_text(self) -> str:
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"


_PROT_WHY = "up to 10C of the 1000 Ah pack (3C discharge, 7C charge maximum: thesis Table 19, ch. 5.2.4)"
LIVE: dict[str, Live] = {e.key: e for e in (
    Live("hotel.load_scale", 0.0, 5.0, "0: hotel off; 5 x the 11.6 kW mean (thesis ch. 6.2) = 58 kW, past the "
         "50 kW islanding rating (Table 16), so an overload can be provoked", ("PlantIn.hotel_ac_w",), None, unit="1"),
    Live("hotel.eta_islanding", 0.5, 1.0, "an efficiency is at most 1; the thesis assumes 93 % (ch. 5.2.5), below "
         "50 % is no DC/AC converter of the kind", ("islanding.eta",), _set("islanding.eta")),
    Live("hotel.p_islanding_rated", 0.0, 500e3, "the overload flag's threshold, up to 10 x the 50 kW rating "
         "(Table 16)", ("islanding.p_rated",), _set("islanding.p_rated"), lo_open=True),
    Live("charger.i_max", 0.0, 7000.0, "at most the pack's 7C = 7000 A charge current (ch. 5.2.4)",
         ("charger.i_max",), _set("charger.i_max"), lo_open=True),
    Live("charger.p_max", 0.0, 4.41e6, "at most 7000 A (7C) at the 630 V cut-off (Tables 19, 29): beyond it the "
         "pack's limit binds", ("charger.p_max",), _set("charger.p_max"), lo_open=True),
    Live("charger.v_max", 480.0, 640.0, "the 480..630 V pack window (Table 19) plus the 10 V protection margin "
         "([protection] batt_v_margin)", ("charger.v_max",), _set("charger.v_max")),
    Live("charger.tau_i", 0.01, 10.0, "from one 10 ms step to ten seconds (the 0.5 s default is an assumption)",
         ("charger.tau_i", "charger._dt"), _charger_lag),
    Live("converter.p_rated", 0.0, 600e3, "one converter up to both converters' 600 kW (Table 24); the per-unit "
         "loss curve follows the rating", ("grid.conv1.p_rated", "grid.conv1.P0", "grid.conv1.k2",
                                          "grid.conv2.p_rated", "grid.conv2.P0", "grid.conv2.k2"),
         _converter_rating, lo_open=True),
    Live("drive.I_cont", 0.0, 1800.0, "at most the inverter's three parallel 600 A modules per phase "
         "(FZ600R12KE4, Table 28, ch. 5.2.3.1); not above I_peak", ("drives.0.I_cont", "drives.1.I_cont"),
         _set("drives.0.I_cont", "drives.1.I_cont"), lo_open=True),
    Live("drive.I_peak", 0.0, 1800.0, "as I_cont: three parallel 600 A modules per phase; not below I_cont",
         ("drives.0.I_peak", "drives.1.I_peak"), _set("drives.0.I_peak", "drives.1.I_peak"), lo_open=True),
    Live("protection.bus_v_ov_trip", 750.0, 900.0, "above the 750 V set-point, at most the 900 V clamp the bus "
         "cannot pass ([dcbus] v_ceiling); above bus_v_uv_trip", ("protection.q.bus_v_ov_trip",),
         _protection("bus_v_ov_trip")),
    Live("protection.bus_v_uv_trip", 375.0, 750.0, "from the 375 V collapse floor ([dcbus] v_floor) up to the "
         "set-point; below bus_v_ov_trip", ("protection.q.bus_v_uv_trip",), _protection("bus_v_uv_trip")),
    Live("protection.batt_i_dis_trip", 0.0, 10000.0, _PROT_WHY, ("protection.q.batt_i_dis_trip",),
         _protection("batt_i_dis_trip"), lo_open=True),
    Live("protection.batt_i_chg_trip", 0.0, 10000.0, _PROT_WHY, ("protection.q.batt_i_chg_trip",),
         _protection("batt_i_chg_trip"), lo_open=True),
    Live("protection.chg_i_trip", 0.0, 10000.0, "up to twice the charger's 5000 A rating (Table 29)",
         ("protection.q.chg_i_trip",), _protection("chg_i_trip"), lo_open=True),
    Live("environment.current_speed", 0.0, 2.5, "still water up to ten times the 0.25 m/s summer current "
         "(ch. 6.4.1)", ("ship.hull.cur_n", "ship.hull.cur_e"), _current),
    Live("environment.current_dir_deg", 0.0, 360.0, "a direction (toward which the water flows)",
         ("ship.hull.cur_n", "ship.hull.cur_e"), _current),
)}
# pairs (lower, upper, strictly) that bound each other
ORDERED = (("drive.I_cont", "drive.I_peak", False), ("protection.bus_v_uv_trip", "protection.bus_v_ov_trip", True))
SCENARIO = {"hotel.load_scale": (1.0, "the load profile's hotel demand (hotel_kw) x 1")}


def base_value(params, key: str):
    """The value of `key` in the parameter set (SCENARIO keys: their default)."""
    if key in SCENARIO:
        return SCENARIO[key][0]
    sec, _, name = key.partition(".")
    return getattr(params, sec).get(name)


@functools.lru_cache(maxsize=1)
def _klitsa():
    from plant.params import load
    return load("klitsa")


def unit(key: str) -> str:
    """The key's unit (the parameter file's; an overlay changes values, not units)."""
    e = LIVE[key]
    if e.unit is not None:
        return e.unit
    sec, _, name = key.partition(".")
    return getattr(_klitsa(), sec).units.get(name, "")


def unknown_key(key: str) -> str:
    return f"{shown(key)} is not a live parameter{suggest(key, LIVE)} (`beips param get` lists them)"


def check(key: str, value, base=None) -> float:
    """`value` for `key`, checked (LiveParamError, one line naming the key and its range): a finite number
    like the base value (> 0 where that is a positive magnitude), within the key's range."""
    from plant.params import ParameterError
    from rt.base.params import check_value
    e = LIVE.get(key)
    if e is None:
        raise LiveParamError(unknown_key(key))
    rng = f"{e.range_text()} {unit(key)}".rstrip()
    if not is_number(value):
        raise LiveParamError(f"{key} = {shown(value)}: not a finite number; allowed {rng}")
    if base is not None and key not in SCENARIO:
        try:
            check_value(key, float(base), value)
        except ParameterError as exc:
            raise LiveParamError(f"{exc}; allowed {rng}") from None
    if not ((e.lo < value if e.lo_open else e.lo <= value) and value <= e.hi):
        raise LiveParamError(f"{key} = {value:g} outside {rng}: {e.why}")
    return float(value)


class LiveParams:
    """The live parameters of one running plant: their values in force and sources, the changes checked
    and waiting for the next step (`pending`), the change log."""

    def __init__(self, plant, params, *, log: list | None = None, events_path: Path | None = None,
                 can_time: Callable[[float], float] | None = None):
        self.plant = plant
        self.params = params
        self.log = log if log is not None else []
        self.events_path = Path(events_path) if events_path is not None else None
        self.can_time = can_time or (lambda t: time.time())
        self.values = {k: float(base_value(params, k)) for k in LIVE}
        self.base = dict(self.values)           # as the run started
        self.sources = {k: (SCENARIO[k][1] if k in SCENARIO else params.source(k)) for k in LIVE}
        self.hotel_scale = self.values["hotel.load_scale"]
        self.pending: dict[str, float] = {}
        self.event_errors = 0                   # side-file lines that could not be written
        self._lock = threading.Lock()

    @classmethod
    def for_node(cls, node) -> "LiveParams":
        """The live parameters of a PlantNode: its fault log, and the side file in its record directory
        stamped like its CAN log (epoch + sim time in lockstep, wall time in real time)."""
        rec = node.recorder
        events = Path(node.cfg.record_dir) / EVENTS_FILE if node.cfg.record_dir else None
        can_time = ((lambda t: rec.epoch + t) if rec is not None and rec.canonical else None)
        return cls(node.plant, node.params, log=node.fault_log, events_path=events, can_time=can_time)

    # -- the control op -----------------------------------------------------------------------------------
    def rows(self, keys=None) -> list[dict]:
        """key, value, unit, range, source of each live key (all, or `keys`)."""
        keys = list(LIVE) if not keys else list(keys)
        with self._lock:
            pending = dict(self.pending)
        return [{"key": k, "value": self.values[k], "unit": unit(k), "range": LIVE[k].range_text(),
                 "source": self.sources[k], **({"pending": pending[k]} if k in pending else {})} for k in keys]

    def submit(self, changes: dict, t: float | None = None) -> dict:
        """Check `changes` {key: value} all together (all or none; LiveParamError) and queue them for the next
        step; returns the checked values. In a test: `bench.plant.live.submit({"charger.p_max": 1.5e6})`."""
        if not isinstance(changes, dict) or not changes:
            raise LiveParamError("param: 'set' must be an object of key: value")
        with self._lock:
            merged = {**self.values, **self.pending}
            checked = {k: check(k, v, base_value(self.params, k)) for k, v in changes.items()}
            merged.update(checked)
            for k in checked:                   # refused now, not at the step, if plant/ renamed an attribute
                for w in LIVE[k].writes:
                    if not w.startswith("PlantIn."):
                        _attr(self.plant, w)
            for lo, hi, strict in ORDERED:
                if merged[lo] > merged[hi] or (strict and merged[lo] == merged[hi]):
                    raise LiveParamError(f"{lo} = {merged[lo]:g} must be {'below' if strict else 'at most'} "
                                         f"{hi} = {merged[hi]:g}")
            self.pending = {**self.pending, **checked}
        return checked

    def command(self, cmd: dict, t: float) -> dict:
        """{"op": "param", "set": {key: value, ...}} | {"op": "param", "get": [key, ...]}: the reply (JSON)
        holds the rows of the keys asked for; a set is refused whole with the reason. Control thread."""
        try:
            keys = cmd.get("get") or []
            for k in keys:
                if k not in LIVE:
                    raise LiveParamError(unknown_key(k))
            if "set" in cmd:
                keys = list(self.submit(cmd["set"], t))
        except LiveParamError as exc:
            return {"ok": False, "refused": True, "error": str(exc)}
        return {"ok": True, "t": t, "params": self.rows(keys)}

    # -- the step ----------------------------------------------------------------------------------------
    def apply_pending(self, t: float) -> None:
        """Apply the queued changes to the running plant (the node, before the physics step at sim time t)."""
        with self._lock:
            changes, self.pending = self.pending, {}
        if not changes:
            return
        values = {**self.values, **changes}
        for key, v in changes.items():
            e = LIVE[key]
            try:
                if e.apply is not None:
                    e.apply(self.plant, v, values)
            except LiveParamError as exc:       # checked at submit; the step goes on whatever happens
                self.log.append(f"t={t:.2f} param set {key}={v:g} not applied: {exc}")
                continue
            old, self.values[key] = self.values[key], v
            src = LIVE_SOURCE.format(t=t)
            self.sources[key] = src
            if key not in SCENARIO:             # the parameter set the run reports says so too
                sec, _, name = key.partition(".")
                section = getattr(self.params, sec)
                section._values[name] = v       # noqa: SLF001 - read-only to everyone else
                section.sources[name] = src
            base = self.params.changes.get(key, {}).get("base", self.base[key])    # an overlay's base stays
            self.params.changes[key] = {"value": v, "base": base, "source": src}
            self.log.append(f"t={t:.2f} param set {key}={v:g} (was {old:g}; control key)")
            self.event(t, {"kind": "param", "key": key, "value": v, "old": old, "unit": unit(key)})
        self.hotel_scale = self.values["hotel.load_scale"]

    def note_helm(self, cmd: dict, res: dict, t: float) -> dict:
        """A `beips helm` change into the side file (the reply `res` of CommandSupervisor.helm_command)."""
        if res.get("ok") and (cmd.get("set") or cmd.get("clear")):
            self.event(t, {"kind": "helm", "set": cmd.get("set") or {}, "clear": bool(cmd.get("clear")),
                           "override": res.get("override", {})})
        return res

    def event(self, t: float, what: dict) -> None:
        """One line of the side file (nothing without a record directory)."""
        if self.events_path is None:
            return
        line = json.dumps({"t": round(t, 4), "timestamp": round(self.can_time(t), 6), **what}, default=str)
        try:
            with open(self.events_path, "a", encoding="utf-8") as f:
                f.write(line + "\n")
        except OSError as exc:
            self.event_errors += 1
            if self.event_errors == 1:          # a full disk: said once
                self.log.append(f"t={t:.2f} {EVENTS_FILE} not written: {exc.strerror}")
