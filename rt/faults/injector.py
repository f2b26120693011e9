"""The fault injector: holds faults and applies them where the plant node (rt/nodes/plant/node.py) asks, every
step:

    where (PlantNode)           hook                              kinds
    drain() (step start)        update(t)                         activates/ends timed faults, applies the
                                                                  commands received on the control key
    handle() (every rx frame)   rx(t, msg) -> [msgs]; rx_due(t)   bus faults on frames the plant receives
    send_due() (every burst)    signals(t, name, sig, codec)      signal faults, at encode time
                                tx(t, msgs) -> msgs; tx_due(t)    bus faults on frames the plant sends
    apply_commands()            apply_plant(t, inp, plant)        plant faults
    Bench.kill / launcher       process_hook(fault)               process faults (rt/control/server.py)

Every fault has `start` (sim s; None = the next step) and `duration` (s; None = until cleared). Kinds, and
what detects each one: docs/faults.md.
"""
from __future__ import annotations

import itertools
import math
import random
import threading
from collections import deque
from pathlib import Path
from typing import Callable

import can

from rt.faults.spec import (BUS_KINDS, NEVER_DROPPED, PLANT_KINDS, SIGNAL_KINDS, Fault, FaultSpecError,
                            check_scenario_strings, check_strings_lost, default_db, load_scenario, make_fault, validate)


MAX_HELD = 256         # faults held at once (waiting or active): a step looks at each of them
MAX_ENDED = 256        # ended faults kept for the summary and `list` (the oldest are only counted)


class FaultInjector:
    """Holds faults and applies them (see the module docstring). Thread-safe for `submit` (control key).
    At most MAX_HELD faults wait or act at once - one more is refused until some have ended (a fault
    ends at its start + duration or when cleared); of the ended ones the last MAX_ENDED are kept."""

    def __init__(self, db=None, *, seed: int = 0, strings: Callable[[], int] | None = None):
        self.db = db or default_db()
        self.seed = seed
        # the battery strings connected now (the plant's): a string_lost that would leave none is refused
        self.strings = strings
        self.faults: list[Fault] = []             # held: waiting for their start, or active
        self.ended: deque[Fault] = deque(maxlen=MAX_ENDED)
        self.n_ended = 0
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
            held = len(self.faults)
            if held >= MAX_HELD:
                raise FaultSpecError(f"fault: {held} faults held already (at most {MAX_HELD} wait or act at "
                                     "once): clear some (`beips fault clear --all`) or let them end")
            if self.strings is not None:
                check_strings_lost(f, self.faults, self._pack_strings(), self.t, "fault")
            f.id = next(self._ids)
            self.faults.append(f)
        return f

    def _pack_strings(self) -> int:
        """The pack's parallel strings with none lost: those connected now plus those string faults took."""
        return int(self.strings()) + sum(g._applied for g in self.faults if g.active)

    inject = add

    def load(self, path: str | Path) -> list[Fault]:
        faults = load_scenario(path, self.db)
        if self.strings is not None:
            check_scenario_strings(faults, self._pack_strings(), str(path))
        return [self.add(f) for f in faults]

    def clear(self, fault_id: int | None = None) -> int:
        """End one fault (by id) or all (None); returns how many were ended."""
        n = 0
        with self._lock:
            for f in self.faults:
                if not f.cleared and (fault_id is None or f.id == fault_id):
                    f.cleared = True
                    n += 1
            self._retire_locked()          # those not active yet end now; the active ones at the next step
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
                    return {"ok": True, "t": self.t, "faults": [f.as_dict() for f in self.all()],
                            "ended_not_listed": self.n_ended - len(self.ended)}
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
            self._retire()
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

    def _retire(self) -> None:
        with self._lock:
            self._retire_locked()

    def _retire_locked(self) -> None:
        """Move the ended faults (cleared and not active) out of the held list (the caller holds the lock)."""
        done = [f for f in self.faults if f.cleared and not f.active]
        if done:
            self.faults = [f for f in self.faults if not (f.cleared and not f.active)]
            self.ended.extend(done)
            self.n_ended += len(done)

    def all(self) -> list[Fault]:
        """The ended faults kept and the held ones, in the order they were added."""
        return sorted([*self.ended, *self.faults], key=lambda f: f.id)

    def _on_activate(self, f: Fault, plant) -> None:
        if f.kind == "string_lost" and plant is not None:
            n, left = int(f.value or 1), int(plant.battery.np)
            if n >= left:               # refused when added where the injector knows the pack; never a crash
                f.refused = f"{n} string(s) lost would leave none of the {left} connected"
                f.cleared, f.active = True, False
                self.log.append((round(self.t, 4), f"#{f.id} string_lost refused: {f.refused}"))
                return
            plant.lose_battery_strings(n)
            f._applied = n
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
        if f.kind == "string_lost" and plant is not None and f._applied:
            plant.lose_battery_strings(-f._applied)          # the strings are reconnected
            f._applied = 0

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
        out = {"injected": [f.as_dict() for f in self.all()], "log": [f"t={t:.2f} {s}" for t, s in self.log[-100:]]}
        if self.n_ended > len(self.ended):
            out["ended_not_listed"] = self.n_ended - len(self.ended)
        return out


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
