"""Fault specifications: the kinds, `Fault`, their validation against the DBC files (`validate`,
`make_fault`) and scenario files with timed events (`load_scenario`). Kinds, fields and the scenario
file format for users: docs/faults.md.

Malformed specifications raise `FaultSpecError` with one line naming the file, the line and the field.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rt.base.check import is_number, shown, suggest

BUS_KINDS = ("drop", "delay", "duplicate", "corrupt", "bad_crc", "stop", "bus_off")
SIGNAL_KINDS = ("stuck", "offset", "noise", "frozen_counter")
PLANT_KINDS = ("conv_fail", "shore_lost", "string_lost", "drive_phase", "azimuth_stuck")
PROCESS_KINDS = ("kill",)
KINDS = BUS_KINDS + SIGNAL_KINDS + PLANT_KINDS + PROCESS_KINDS
FIELDS = ("kind", "message", "signal", "node", "index", "value", "prob", "seed", "bit", "start", "duration")
NEVER_DROPPED = ("SimClock",)    # bench infrastructure: bus_off never drops it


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
    _applied: int = field(default=0, repr=False)      # string_lost: strings actually disconnected
    refused: str | None = field(default=None, repr=False)   # why it was not applied (its effect impossible)

    def describe(self) -> str:
        parts = [self.kind] + [f"{k}={getattr(self, k)}" for k in ("message", "signal", "node", "index", "value")
                               if getattr(self, k) is not None]
        if self.prob != 1.0:
            parts.append(f"prob={self.prob}")
        return " ".join(parts)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in FIELDS + ("id",)}
        d.update(active=self.active, t_on=self.t_on, t_off=self.t_off, hits=self.hits)
        if self.refused:
            d["refused"] = self.refused
        return d


def default_db():
    """The bench's DBC database (both DBC files)."""
    from rt.frames import database
    return database.default_database()


def validate(f: Fault, db=None, where: str = "") -> Fault:
    """Check a fault against the kinds and the DBC; raises FaultSpecError naming `where` and the field.
    The types come first (a string `value`, a null `prob`), so the checks after them compare numbers."""
    pre = f"{where}: " if where else ""

    def err(fld: str, text: str):
        raise FaultSpecError(f"{pre}field '{fld}': {text}")
    if f.kind not in KINDS:
        err("kind", f"unknown fault kind {shown(f.kind)}{suggest(f.kind, KINDS)}; kinds: {', '.join(KINDS)}")
    _check_types(f, err)
    db = db or default_db()
    if f.kind in BUS_KINDS + SIGNAL_KINDS and f.kind != "bus_off":
        _check_message(f, db, err)
    if f.kind in ("bus_off", "kill"):
        nodes = sorted(n.name for n in db.nodes)
        if not f.node:
            err("node", f"{f.kind} needs a node")
        if f.node not in nodes:
            err("node", f"unknown node {shown(f.node)}{suggest(f.node, nodes)}; nodes: {', '.join(nodes)}")
    if f.kind in ("conv_fail", "drive_phase", "azimuth_stuck") and f.index not in (1, 2):
        err("index", f"{f.kind} needs index 1 or 2, got {shown(f.index)}")
    if f.kind == "string_lost" and f.value is not None and not (1 <= f.value <= 19 and float(f.value).is_integer()):
        err("value", f"strings lost must be an integer 1..19, got {f.value:g}")
    if not 0.0 <= f.prob <= 1.0:
        err("prob", f"probability {f.prob:g} outside 0..1")
    if f.duration is not None and f.duration <= 0:
        err("duration", "must be > 0 (omit it for 'until cleared')")
    if f.start is not None and f.start < 0:
        err("start", "must be >= 0")
    return f


def _span(f: Fault, now: float) -> tuple[float, float]:
    start = now if f.start is None else float(f.start)
    return start, (math.inf if f.duration is None else start + float(f.duration))


def check_strings_lost(f: Fault, others, n_strings: int, now: float = 0.0, where: str = "") -> None:
    """FaultSpecError unless string fault `f`, together with the string faults `others` in force at any moment
    of its span, leaves at least one of the pack's `n_strings` parallel strings connected (the plant has no
    battery without one)."""
    if f.kind != "string_lost":
        return
    lo, hi = _span(f, now)
    spans = [(*_span(g, now), int(g.value or 1)) for g in others
             if g is not f and g.kind == "string_lost" and not g.cleared and not g.refused]
    n = int(f.value or 1)
    for t in [lo] + [a for a, _, _ in spans if lo < a < hi]:
        busy = sum(v for a, b, v in spans if a <= t < b)
        if busy + n >= n_strings:
            pre = f"{where}: " if where else ""
            also = f", with {busy} lost then already," if busy else ""
            raise FaultSpecError(f"{pre}field 'value': {n} string(s) lost at t = {t:g} s{also} would leave none "
                                 f"of the pack's {n_strings} parallel strings: at least one must stay connected")


def check_scenario_strings(faults: list, n_strings: int, where: str = "") -> None:
    """check_strings_lost for every string fault of a scenario against the ones before it."""
    for i, f in enumerate(faults):
        check_strings_lost(f, faults[:i], n_strings, 0.0, f"{where}: event {i + 1}" if where else "")


def _check_types(f: Fault, err) -> None:
    """The numeric fields are finite numbers (`prob` always one), the whole-number ones integers, the
    names strings: the checks after this compare numbers and look names up."""
    for fld in ("value", "prob", "start", "duration"):
        v = getattr(f, fld)
        if (v is not None or fld == "prob") and not is_number(v):
            err(fld, f"must be a finite number, got {shown(v)}")
    for fld in ("index", "seed", "bit"):
        v = getattr(f, fld)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool)):
            err(fld, f"must be an integer, got {shown(v)}")
    for fld in ("kind", "message", "signal", "node"):
        v = getattr(f, fld)
        if v is not None and not isinstance(v, str):
            err(fld, f"must be a string, got {shown(v)}")


def _check_message(f: Fault, db, err) -> None:
    """The message (and its signal, value, bit) of a bus or signal fault, against the DBC."""
    names = {m.name: m for m in db.messages}
    if not f.message:
        err("message", f"{f.kind} needs a message (e.g. Drv1_Cmd)")
    if f.message not in names:
        err("message", f"unknown message {shown(f.message)}{suggest(f.message, names)}")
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
            err("signal", f"{f.message} has no signal {shown(f.signal)}; signals: {', '.join(sigs)}")
        if f.value is None:
            err("value", f"{f.kind} needs a value")
        sig = m.get_signal_by_name(f.signal)
        lo, hi = sig.minimum, sig.maximum
        unit = f" {sig.unit}" if sig.unit else ""
        if lo is not None and hi is not None:
            if f.kind == "stuck" and not lo <= f.value <= hi:
                err("value", f"stuck value {f.value:g} outside {f.message}.{f.signal}'s DBC range "
                             f"{lo:g}..{hi:g}{unit}: on the bus it would be clamped, not the fault asked for")
            if f.kind in ("offset", "noise") and abs(f.value) > hi - lo:
                err("value", f"{f.kind} {f.value:g} larger than {f.message}.{f.signal}'s whole DBC range "
                             f"{lo:g}..{hi:g}{unit}")
    if f.kind == "corrupt" and f.bit is not None and not 0 <= f.bit < 8 * m.length:
        err("bit", f"bit {f.bit} outside 0..{8 * m.length - 1} of {f.message}")
    if f.kind == "delay" and (f.value is None or not f.value > 0):
        err("value", "delay needs value = the delay in seconds (> 0)")


def make_fault(spec: dict, where: str = "", db=None) -> Fault:
    """A validated Fault from a dict (scenario event, control message). `t` is accepted for `start`; a
    null field is as if omitted, but for `prob` (a JSON `null` there is a mistake, not 'always')."""
    if not isinstance(spec, dict):
        raise FaultSpecError(f"{where}: expected a table/object, got {type(spec).__name__}")
    d = dict(spec)
    if "t" in d:
        if "start" in d:
            raise FaultSpecError(f"{where}: give either 't' or 'start', not both")
        d["start"] = d.pop("t")
    unknown = sorted(set(map(str, d)) - set(FIELDS))
    if unknown:
        raise FaultSpecError(f"{where}: field {shown(unknown[0])}: unknown field{suggest(unknown[0], FIELDS)}; "
                             f"fields: t, {', '.join(FIELDS)}")
    if "kind" not in d:
        raise FaultSpecError(f"{where}: field 'kind': missing")
    if "prob" in d and d["prob"] is None:
        raise FaultSpecError(f"{where}: field 'prob': must be a finite number, got None (omit it for 1)")
    return validate(Fault(**{k: v for k, v in d.items() if v is not None or k == "kind"}), db, where)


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
    from rt.base.files import load_toml, parse_json, read_text
    p = Path(path)
    if p.suffix.lower() not in (".toml", ".json"):
        raise FaultSpecError(f"{p}: unknown scenario format {p.suffix!r} (use .json or .toml)")
    text = read_text(p, f"{p}: scenario", error=FaultSpecError)
    if p.suffix.lower() == ".toml":
        data = load_toml(p, f"{p}: scenario", FaultSpecError)
        events = data.get("event", data.get("events"))
        lines = [i + 1 for i, ln in enumerate(text.splitlines()) if re.match(r"\s*\[\[\s*events?\s*\]\]", ln)]
        key = "[[event]]"
    elif p.suffix.lower() == ".json":
        data = parse_json(text, f"{p}: scenario", FaultSpecError)
        if not isinstance(data, dict):
            raise FaultSpecError(f"{p}: line 1: expected an object with an \"events\" array")
        events = data.get("events")
        lines = _json_event_lines(text)
        key = '"events"'
    if not isinstance(events, list):
        raise FaultSpecError(f"{p}: no {key} list of fault events")
    unknown_top = set(data) - {"event", "events", "name", "description", "seed"}
    if unknown_top:
        raise FaultSpecError(f"{p}: unknown top-level key '{sorted(unknown_top)[0]}'")
    db = db or default_db()
    out = []
    for n, ev in enumerate(events):
        line = f"line {lines[n]}" if n < len(lines) else f"event {n + 1}"
        f = make_fault(ev, f"{p}: {line} (event {n + 1})", db)
        if f.start is None:
            raise FaultSpecError(f"{p}: {line} (event {n + 1}): field 't': missing (sim time of the event)")
        out.append(f)
    return out
