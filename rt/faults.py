"""Fault injection: one mechanism for the in-process API, the test API (rt/bench.py), scenario files with
timed events and the CLI (`beips fault ...`, carried over a Zenoh control key).

A `FaultInjector` holds fault specifications (`Fault`); the plant node (rt/plant_node.py) consults it every
step:

    where (PlantNode)           hook                              kinds
    drain() (step start)        update(t)                         activates/ends timed faults, applies the
                                                                  commands received on the control key
    handle() (every rx frame)   rx(t, msg) -> [msgs]; rx_due(t)   bus faults on frames the plant receives
    send_due() (every burst)    signals(t, name, sig, codec)      signal faults, at encode time
                                tx(t, msgs) -> msgs; tx_due(t)    bus faults on frames the plant sends
    apply_commands()            apply_plant(t, inp, plant)        plant faults
    Bench.kill / launcher       process_hook(fault)               process faults

Kinds and their fields (`message`/`signal` are DBC names, `node` a DBC node, `index` 1 or 2):

    bus faults     drop (message, prob=1, seed)   delay (message, value = s)   duplicate (message)
                   corrupt (message, bit = payload bit or random (seeded))   bad_crc (message with a CRC)
                   stop (message: every frame dropped)   bus_off (node: every frame it sends dropped;
                   SimClock is bench infrastructure and never dropped)
    signal faults  stuck (message, signal, value)   offset (message, signal, value)
                   noise (message, signal, value = standard deviation, seed)
                   frozen_counter (message with an alive counter)
    plant faults   conv_fail (index)   shore_lost   string_lost (value = strings lost, default 1)
                   drive_phase (index)   azimuth_stuck (index)
    process        kill (node)

Every fault has `start` (sim s; None = now) and `duration` (s; None = until cleared). Scenario files
(JSON `{"events": [{...}, ...]}` or TOML `[[event]] ...`) list faults with `t` (= start); malformed ones
raise `FaultSpecError` naming the file, the line and the field.

Detection (what the tests and tools/soak.py check):

    kind                             detected by (plant side unless stated)                safe state
    drop/stop/bus_off on a command   Plant_Faults.Timeouts, DrvN_Status.CmdTimeout          component safe state
    drop (prob < 1) / delay          codec counter_skipped / counter_stale / repeated      -
    duplicate                        codec counter_repeated                                 frame rejected
    corrupt / bad_crc (CRC message)  Plant_Faults.CrcErrors                                 frame dropped
    bus faults on status frames      controller input timeouts: Fault in its acknowledge   controller safe output
    stuck / offset / noise on a      controller plausibility (rt/plausibility.py, nodes     controller safe output,
      supervised status signal       built with plausibility=True): stats.implausible        recovers 0.5 s after the
      (DrvN_Status.Speed, Batt_Status  [message][rule] - rate (noise, offset onset), pair     last violation
      Vbatt/Ibatt/SOC)               with the DAQ EngN_Speed / Chg VOut (offset, noise,
                                     stuck once it moves), stuck; Fault in the ack
    stuck / offset / noise elsewhere only their effect (tests/test_faults.py)               -
    frozen_counter                   receiver's codec counter_repeated (-> Fault in ack)    frame rejected
    conv_fail                        ConvNMode = FAULT; load sharing runs on the other      limp home
    shore_lost                       Chg_Status.ShoreConnected = 0, contactors open         charger off
    string_lost                      Batt_Limits IChgMax/IDisMax drop (n-1)/n               derated
    drive_phase                      DrvN_Status.Fault                                      inverter off
    azimuth_stuck                    plant monitor faults['azimuth_stuck'] (fault log)      -
    kill                             lockstep: LockstepTimeout naming the node; realtime:
                                     command timeout flags; launcher: "<node> died: ..."
"""
from __future__ import annotations

import itertools
import json
import math
import random
import re
import threading
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import can

BUS_KINDS = ("drop", "delay", "duplicate", "corrupt", "bad_crc", "stop", "bus_off")
SIGNAL_KINDS = ("stuck", "offset", "noise", "frozen_counter")
PLANT_KINDS = ("conv_fail", "shore_lost", "string_lost", "drive_phase", "azimuth_stuck")
PROCESS_KINDS = ("kill",)
KINDS = BUS_KINDS + SIGNAL_KINDS + PLANT_KINDS + PROCESS_KINDS
FIELDS = ("kind", "message", "signal", "node", "index", "value", "prob", "seed", "bit", "start", "duration")
CONTROL_KEY = "beips/control/{channel}/faults"
NEVER_DROPPED = ("SimClock",)


class FaultSpecError(ValueError):
    """A malformed fault specification; the message names the file, line and field where known."""


@dataclass
class Fault:
    kind: str
    message: str | None = None
    signal: str | None = None
    node: str | None = None
    index: int | None = None
    value: float | None = None
    prob: float = 1.0
    seed: int = 0
    bit: int | None = None
    start: float | None = None
    duration: float | None = None
    id: int = 0
    # run-time state
    active: bool = field(default=False, repr=False)
    t_on: float | None = field(default=None, repr=False)
    t_off: float | None = field(default=None, repr=False)
    hits: int = field(default=0, repr=False)          # frames/signals/steps affected
    cleared: bool = field(default=False, repr=False)
    _rng: Any = field(default=None, repr=False)
    _frozen: int | None = field(default=None, repr=False)
    _fid: int | None = field(default=None, repr=False)

    def describe(self) -> str:
        parts = [self.kind] + [f"{k}={getattr(self, k)}" for k in ("message", "signal", "node", "index", "value")
                               if getattr(self, k) is not None]
        if self.prob != 1.0:
            parts.append(f"prob={self.prob}")
        return " ".join(parts)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in FIELDS + ("id",)}
        d.update(active=self.active, t_on=self.t_on, t_off=self.t_off, hits=self.hits)
        return d


def _db():
    from rt import dbcutil
    return dbcutil.default_database()


def validate(f: Fault, db=None, where: str = "") -> Fault:
    """Check a fault against the kinds and the DBC; raises FaultSpecError naming `where` and the field."""
    pre = f"{where}: " if where else ""

    def err(fld: str, text: str):
        raise FaultSpecError(f"{pre}field '{fld}': {text}")
    if f.kind not in KINDS:
        err("kind", f"unknown fault kind {f.kind!r}; kinds: {', '.join(KINDS)}")
    db = db or _db()
    names = {m.name: m for m in db.messages}
    needs_msg = f.kind in BUS_KINDS + SIGNAL_KINDS and f.kind != "bus_off"
    if needs_msg:
        if not f.message:
            err("message", f"{f.kind} needs a message (e.g. Drv1_Cmd)")
        if f.message not in names:
            err("message", f"unknown message {f.message!r}")
        m = names[f.message]
        sigs = [s.name for s in m.signals]
        if f.kind == "bad_crc" and "CRC" not in sigs:
            err("message", f"{f.message} has no CRC signal")
        if f.kind == "frozen_counter" and "Counter" not in sigs:
            err("message", f"{f.message} has no alive counter")
        if f.kind in ("stuck", "offset", "noise"):
            if not f.signal:
                err("signal", f"{f.kind} needs a signal of {f.message}")
            if f.signal not in sigs or f.signal in ("Counter", "CRC"):
                err("signal", f"{f.message} has no signal {f.signal!r}; signals: {', '.join(sigs)}")
            if f.value is None:
                err("value", f"{f.kind} needs a value")
        if f.kind == "corrupt" and f.bit is not None and not 0 <= int(f.bit) < 8 * m.length:
            err("bit", f"bit {f.bit} outside 0..{8 * m.length - 1} of {f.message}")
        if f.kind == "delay" and (f.value is None or not f.value > 0):
            err("value", "delay needs value = the delay in seconds (> 0)")
    if f.kind in ("bus_off", "kill"):
        nodes = {n.name for n in db.nodes}
        if not f.node:
            err("node", f"{f.kind} needs a node")
        if f.node not in nodes:
            err("node", f"unknown node {f.node!r}; nodes: {', '.join(sorted(nodes))}")
    if f.kind in ("conv_fail", "drive_phase", "azimuth_stuck"):
        if f.index not in (1, 2):
            err("index", f"{f.kind} needs index 1 or 2, got {f.index!r}")
    if f.kind == "string_lost" and f.value is not None and not (1 <= f.value <= 19 and float(f.value).is_integer()):
        err("value", f"strings lost must be an integer 1..19, got {f.value!r}")
    for fld in ("value", "prob", "start", "duration"):
        v = getattr(f, fld)
        if v is not None and (not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v)):
            err(fld, f"must be a finite number, got {v!r}")
    if not 0.0 <= f.prob <= 1.0:
        err("prob", f"probability {f.prob} outside 0..1")
    if f.duration is not None and f.duration <= 0:
        err("duration", "must be > 0 (omit it for 'until cleared')")
    if f.start is not None and f.start < 0:
        err("start", "must be >= 0")
    return f


def make_fault(spec: dict, where: str = "", db=None) -> Fault:
    """A validated Fault from a dict (scenario event, control message). `t` is accepted for `start`."""
    if not isinstance(spec, dict):
        raise FaultSpecError(f"{where}: expected a table/object, got {type(spec).__name__}")
    d = dict(spec)
    if "t" in d:
        if "start" in d:
            raise FaultSpecError(f"{where}: give either 't' or 'start', not both")
        d["start"] = d.pop("t")
    unknown = set(d) - set(FIELDS)
    if unknown:
        raise FaultSpecError(f"{where}: field '{sorted(unknown)[0]}': unknown field; fields: t, {', '.join(FIELDS)}")
    if "kind" not in d:
        raise FaultSpecError(f"{where}: field 'kind': missing")
    for fld in ("index", "seed", "bit"):
        if fld in d and d[fld] is not None and (not isinstance(d[fld], int) or isinstance(d[fld], bool)):
            raise FaultSpecError(f"{where}: field '{fld}': must be an integer, got {d[fld]!r}")
    for fld in ("kind", "message", "signal", "node"):
        if fld in d and d[fld] is not None and not isinstance(d[fld], str):
            raise FaultSpecError(f"{where}: field '{fld}': must be a string, got {d[fld]!r}")
    try:
        f = Fault(**d)
    except TypeError as exc:
        raise FaultSpecError(f"{where}: {exc}") from None
    return validate(f, db, where)


# ---------------------------------------------------------------------------------------------- scenarios
def _json_event_lines(text: str) -> list[int]:
    """Line numbers of the elements of the top-level "events" array (for error messages)."""
    m = re.search(r'"events"\s*:\s*\[', text)
    if not m:
        return []
    dec = json.JSONDecoder()
    i, out = m.end(), []
    while i < len(text):
        while i < len(text) and text[i] in " \t\r\n,":
            i += 1
        if i >= len(text) or text[i] == "]":
            break
        out.append(text.count("\n", 0, i) + 1)
        try:
            _, i = dec.raw_decode(text, i)
        except json.JSONDecodeError:
            break
    return out


def load_scenario(path: str | Path, db=None) -> list[Fault]:
    """Faults of a scenario file (.json or .toml). Raises FaultSpecError naming file, line and field."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise FaultSpecError(f"{p}: cannot read scenario: {exc.strerror or exc}") from None
    if p.suffix.lower() == ".toml":
        import tomllib
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise FaultSpecError(f"{p}: TOML syntax error: {exc}") from None
        events = data.get("event", data.get("events"))
        lines = [i + 1 for i, ln in enumerate(text.splitlines()) if re.match(r"\s*\[\[\s*events?\s*\]\]", ln)]
        key = "[[event]]"
    elif p.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FaultSpecError(f"{p}: line {exc.lineno} column {exc.colno}: JSON syntax error: {exc.msg}") from None
        if not isinstance(data, dict):
            raise FaultSpecError(f"{p}: line 1: expected an object with an \"events\" array")
        events = data.get("events")
        lines = _json_event_lines(text)
        key = '"events"'
    else:
        raise FaultSpecError(f"{p}: unknown scenario format {p.suffix!r} (use .json or .toml)")
    if not isinstance(events, list):
        raise FaultSpecError(f"{p}: no {key} list of fault events")
    unknown_top = set(data) - {"event", "events", "name", "description", "seed"}
    if unknown_top:
        raise FaultSpecError(f"{p}: unknown top-level key '{sorted(unknown_top)[0]}'")
    db = db or _db()
    out = []
    for n, ev in enumerate(events):
        line = f"line {lines[n]}" if n < len(lines) else f"event {n + 1}"
        f = make_fault(ev, f"{p}: {line} (event {n + 1})", db)
        if f.start is None:
            raise FaultSpecError(f"{p}: {line} (event {n + 1}): field 't': missing (sim time of the event)")
        out.append(f)
    return out


# ---------------------------------------------------------------------------------------------- injector
class FaultInjector:
    """Holds faults and applies them (see the module docstring). Thread-safe for `submit` (control key)."""

    def __init__(self, db=None, *, seed: int = 0):
        self.db = db or _db()
        self.seed = seed
        self.faults: list[Fault] = []
        self.log: list[tuple[float, str]] = []
        self.process_hook: Callable[[Fault], None] | None = None
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._inbox: deque = deque()
        self._rx_delayed: list[tuple[float, can.Message]] = []
        self._tx_delayed: list[tuple[float, can.Message]] = []
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._sender = {m.frame_id: (m.senders[0] if m.senders else None) for m in self.db.messages}
        self._active_bus: list[Fault] = []
        self._active_sig: dict[str, list[Fault]] = {}
        self._active_plant: list[Fault] = []
        self.t = 0.0

    # -- adding / clearing -----------------------------------------------------------------------------
    def add(self, fault: Fault | str | None = None, **kw) -> Fault:
        """Add a fault (a Fault, or a kind plus fields); returns it (with its id). Active at `start`
        (default: the next step)."""
        if isinstance(fault, dict):
            f = make_fault({**fault, **kw}, "fault", self.db)
        else:
            f = fault if isinstance(fault, Fault) else make_fault({"kind": fault, **kw} if fault else kw, "fault", self.db)
        if isinstance(fault, Fault):
            validate(f, self.db, "fault")
        with self._lock:
            f.id = next(self._ids)
            self.faults.append(f)
        return f

    inject = add

    def load(self, path: str | Path) -> list[Fault]:
        return [self.add(f) for f in load_scenario(path, self.db)]

    def clear(self, fault_id: int | None = None) -> int:
        """End one fault (by id) or all (None); returns how many were ended."""
        n = 0
        with self._lock:
            for f in self.faults:
                if not f.cleared and (fault_id is None or f.id == fault_id):
                    f.cleared = True
                    n += 1
        return n

    def submit(self, command: dict) -> dict:
        """A control command (from the Zenoh control key or elsewhere; any thread):
        {"op": "inject", "kind": ..., ...} | {"op": "clear", "id": N | null} | {"op": "list"}."""
        try:
            op = command.get("op", "inject") if isinstance(command, dict) else None
            if op == "inject":
                spec = {k: v for k, v in command.items() if k != "op"}
                f = self.add(make_fault(spec, "control", self.db))
                return {"ok": True, "id": f.id, "fault": f.describe()}
            if op == "clear":
                return {"ok": True, "cleared": self.clear(command.get("id"))}
            if op == "list":
                with self._lock:
                    return {"ok": True, "t": self.t, "faults": [f.to_dict() for f in self.faults]}
            return {"ok": False, "error": f"unknown op {op!r} (inject, clear, list)"}
        except FaultSpecError as exc:
            return {"ok": False, "error": str(exc)}

    # -- per step --------------------------------------------------------------------------------------
    def update(self, t: float, plant=None) -> None:
        """Activate/end faults for sim time t (call once per step, before the other hooks)."""
        self.t = t
        with self._lock:
            faults = list(self.faults)
        changed = False
        for f in faults:
            if f.start is None:
                f.start = t
            end = f.start + f.duration if f.duration is not None else math.inf
            want = not f.cleared and f.start <= t + 1e-9 and t < end - 1e-9
            if want and not f.active:
                f.active, f.t_on, changed = True, t, True
                f._rng = random.Random(f.seed if f.seed else (self.seed * 1_000_003 + f.id))
                if f.message:
                    f._fid = self.db.get_message_by_name(f.message).frame_id
                self.log.append((round(t, 4), f"inject #{f.id} {f.describe()}"))
                self._on_activate(f, plant)
            elif not want and f.active:
                f.active, f.t_off, changed = False, t, True
                if t >= end - 1e-9:
                    f.cleared = True
                self.log.append((round(t, 4), f"clear #{f.id} {f.describe()}"))
                self._on_deactivate(f, plant)
        if changed:
            act = [f for f in faults if f.active]
            self._active_bus = [f for f in act if f.kind in BUS_KINDS]
            sig: dict[str, list[Fault]] = {}
            for f in act:
                if f.kind in SIGNAL_KINDS:
                    sig.setdefault(f.message, []).append(f)
            self._active_sig = sig
            self._active_plant = [f for f in act if f.kind in PLANT_KINDS]
        if len(self.log) > 2000:
            del self.log[:1000]

    def _on_activate(self, f: Fault, plant) -> None:
        if f.kind == "string_lost" and plant is not None:
            plant.lose_battery_strings(int(f.value or 1))
        elif f.kind == "kill":
            if self.process_hook is None:
                self.log.append((round(self.t, 4), f"#{f.id} kill {f.node}: no process hook here (ignored)"))
            else:
                try:
                    self.process_hook(f)
                    self.log.append((round(self.t, 4), f"#{f.id} killed {f.node}"))
                except Exception as exc:  # noqa: BLE001 - a failed kill must not stop the plant
                    self.log.append((round(self.t, 4), f"#{f.id} kill {f.node} failed: {exc}"))
            f.hits += 1

    def _on_deactivate(self, f: Fault, plant) -> None:
        if f.kind == "string_lost" and plant is not None:
            plant.lose_battery_strings(-int(f.value or 1))     # the strings are reconnected

    @property
    def active(self) -> list[Fault]:
        return [f for f in self.faults if f.active]

    # -- bus faults ------------------------------------------------------------------------------------
    def _matches(self, f: Fault, fid: int) -> bool:
        if f.kind == "bus_off":
            m = self._by_id.get(fid)
            return m is not None and m.name not in NEVER_DROPPED and self._sender.get(fid) == f.node
        return f._fid == fid

    def _apply_bus(self, t: float, msg: can.Message, delayed: list) -> list[can.Message]:
        if msg.is_extended_id:
            return [msg]
        out = [msg]
        fid = msg.arbitration_id
        for f in self._active_bus:
            if not self._matches(f, fid):
                continue
            k = f.kind
            if k in ("stop", "bus_off"):
                f.hits += 1
                return []
            if k == "drop":
                if f.prob >= 1.0 or f._rng.random() < f.prob:
                    f.hits += 1
                    return []
            elif k == "delay":
                if f.prob >= 1.0 or f._rng.random() < f.prob:
                    f.hits += 1
                    delayed.extend((t + float(f.value), m) for m in out)
                    return []
            elif k == "duplicate":
                if f.prob >= 1.0 or f._rng.random() < f.prob:
                    f.hits += 1
                    out = out + [_copy(m) for m in out]
            elif k in ("corrupt", "bad_crc"):
                if f.prob >= 1.0 or f._rng.random() < f.prob:
                    f.hits += 1
                    out = [self._corrupt(f, m) for m in out]
        return out

    def _corrupt(self, f: Fault, m: can.Message) -> can.Message:
        data = bytearray(m.data)
        if not data:
            return m
        if f.kind == "bad_crc":
            mm = self._by_id[m.arbitration_id]
            crc = next(s for s in mm.signals if s.name == "CRC")
            data[crc.start // 8] ^= 0x5A
        else:
            bit = int(f.bit) if f.bit is not None else f._rng.randrange(8 * len(data))
            data[bit // 8] ^= 1 << (bit % 8)
        return _copy(m, bytes(data))

    def rx(self, t: float, msg: can.Message) -> list[can.Message]:
        """Bus faults on a frame the plant receives: the frames to process now (maybe none)."""
        if not self._active_bus:
            return [msg]
        return self._apply_bus(t, msg, self._rx_delayed)

    def rx_due(self, t: float) -> list[can.Message]:
        return _take_due(self._rx_delayed, t)

    def tx(self, t: float, msgs: list[can.Message]) -> list[can.Message]:
        """Bus faults on the frames the plant sends (one burst)."""
        if not self._active_bus:
            return msgs
        out = []
        for m in msgs:
            out.extend(self._apply_bus(t, m, self._tx_delayed))
        return out

    def tx_due(self, t: float) -> list[can.Message]:
        return _take_due(self._tx_delayed, t)

    # -- signal faults ---------------------------------------------------------------------------------
    def signals(self, t: float, name: str, sig: dict, codec=None) -> dict:
        """Signal faults on a plant-sent message, before encoding."""
        fl = self._active_sig.get(name)
        if not fl:
            return sig
        sig = dict(sig)
        for f in fl:
            f.hits += 1
            if f.kind == "stuck":
                sig[f.signal] = float(f.value)
            elif f.kind == "offset":
                sig[f.signal] = float(sig[f.signal]) + float(f.value)
            elif f.kind == "noise":
                sig[f.signal] = float(sig[f.signal]) + f._rng.gauss(0.0, float(f.value))
            elif f.kind == "frozen_counter":
                if f._frozen is None:
                    last = getattr(codec, "_tx_counter", {}).get(name, 0) if codec is not None else 0
                    f._frozen = int(last)
                sig["Counter"] = f._frozen
        return sig

    # -- plant faults ----------------------------------------------------------------------------------
    def apply_plant(self, t: float, inp, plant=None) -> None:
        """Plant faults onto the plant inputs of this step (PlantIn)."""
        if not self._active_plant:
            return
        for f in self._active_plant:
            f.hits += 1
            k = f.kind
            j = (f.index or 1) - 1
            if k == "conv_fail":
                cf = list(inp.conv_fault)
                cf[j] = True
                inp.conv_fault = tuple(cf)
            elif k == "shore_lost":
                inp.shore_connected = False
            elif k == "drive_phase":
                pf = list(inp.drive_phase_fault)
                pf[j] = True
                inp.drive_phase_fault = tuple(pf)
            elif k == "azimuth_stuck":
                az = list(inp.azimuth_stuck)
                az[j] = True
                inp.azimuth_stuck = tuple(az)

    def reset_plant_inputs(self, inp) -> None:
        """Undo the per-step plant-fault inputs (those not recomputed by the plant node every step)."""
        inp.drive_phase_fault = (False, False)
        inp.azimuth_stuck = (False, False)

    def summary(self) -> dict:
        return {"injected": [f.to_dict() for f in self.faults], "log": [f"t={t:.2f} {s}" for t, s in self.log[-100:]]}


def _copy(m: can.Message, data: bytes | None = None) -> can.Message:
    return can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id,
                       is_remote_frame=m.is_remote_frame, is_error_frame=m.is_error_frame, dlc=m.dlc,
                       data=bytes(m.data) if data is None else data, is_fd=m.is_fd, channel=m.channel, check=False)


def _take_due(delayed: list, t: float) -> list[can.Message]:
    if not delayed:
        return []
    due = [m for tt, m in delayed if tt <= t + 1e-9]
    if due:
        delayed[:] = [(tt, m) for tt, m in delayed if tt > t + 1e-9]
    return due


# ---------------------------------------------------------------------------------------------- process faults
def pidfile_killer(path: Path, sig: int | None = None) -> Callable[[Fault], None]:
    """Process hook for a plant run by `beips run`: SIGKILL the node named by the fault, its pid taken from
    the launcher's pids.json (the launcher then reports it and, with --restart, restarts it)."""
    import os
    import signal as _signal

    def kill(f: Fault) -> None:
        pids = json.loads(Path(path).read_text())
        if f.node not in pids:
            raise FaultSpecError(f"kill: no process {f.node!r} in {path} ({', '.join(sorted(pids))})")
        os.kill(int(pids[f.node]), sig or _signal.SIGKILL)
    return kill


def bench_killer(bench, sig: int | None = None) -> Callable[[Fault], None]:
    """Process hook for rt/bench.py: kill a controller process of the Bench (`bench.sup`)."""
    import signal as _signal

    def kill(f: Fault) -> None:
        p = bench.sup.procs.get(f.node)
        if p is None or p.popen is None:
            raise FaultSpecError(f"kill: the bench runs no process {f.node!r} ({', '.join(bench.sup.procs)})")
        p.popen.send_signal(sig or _signal.SIGKILL)
    return kill


def for_bench(bench) -> FaultInjector:
    """The fault injector of a started Bench's plant, with the process hook wired to its supervisor:
    `inj = faults.for_bench(bench); inj.add("stop", message="Drv1_Cmd", duration=1); inj.add("kill",
    node="DRV1_CTRL")`."""
    if hasattr(bench, "injector"):        # rt.bench.Bench: its kill hook marks the kill as deliberate
        return bench.injector
    inj = bench.plant.fault_injector()
    inj.process_hook = bench_killer(bench)
    return inj


# ---------------------------------------------------------------------------------------------- Zenoh control
def control_key(channel: str) -> str:
    return CONTROL_KEY.format(channel=channel)


class ControlServer:
    """Answers fault commands on `beips/control/<channel>/faults` (a Zenoh queryable on the session of a
    ZenohBus, so it is reachable on exactly the endpoints the bus is). The query payload is a JSON
    command (FaultInjector.submit); the reply is the JSON result."""

    def __init__(self, bus, injector: FaultInjector):
        self.injector = injector
        self.key = control_key(bus.channel)
        sess = bus._shared.session      # noqa: SLF001 - same session as the bus
        self._q = sess.declare_queryable(self.key, self._on_query)
        self.commands = 0

    def _on_query(self, query) -> None:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b"{}"
            cmd = json.loads(raw.decode("utf-8"))
            res = self.injector.submit(cmd)
        except (ValueError, UnicodeDecodeError) as exc:
            res = {"ok": False, "error": f"bad control payload: {exc}"}
        self.commands += 1
        try:
            query.reply(query.key_expr, json.dumps(res, default=str).encode())
        except Exception:  # noqa: BLE001 - the requester went away
            pass

    def close(self) -> None:
        try:
            self._q.undeclare()
        except Exception:  # noqa: BLE001
            pass


def zenoh_client_config(endpoint: str):
    """Zenoh config of a control client: connect to one explicit endpoint, no scouting, no listening."""
    import zenoh
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("client"))
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def send_control(endpoint: str, channel: str, command: dict, timeout_s: float = 5.0) -> dict:
    """Send one control command to the plant listening on `endpoint` (e.g. tcp/127.0.0.1:7447);
    returns its reply, or {"ok": False, "error": ...} if nobody answered."""
    import zenoh
    try:
        sess = zenoh.open(zenoh_client_config(endpoint))
    except Exception as exc:  # noqa: BLE001
        return {"ok": False, "error": f"cannot connect to {endpoint}: {exc}"}
    try:
        replies = sess.get(control_key(channel), payload=json.dumps(command).encode(), timeout=timeout_s)
        for r in replies:
            if r.ok is not None:
                return json.loads(r.ok.payload.to_bytes().decode())
            return {"ok": False, "error": f"error reply: {r.err.payload.to_bytes().decode(errors='replace')}"}
        return {"ok": False, "error": f"no plant answered on {control_key(channel)} via {endpoint} within {timeout_s} s"}
    finally:
        sess.close()
