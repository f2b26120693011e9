"""Shared helpers for the two CAN databases (`dbc/klitsa_daq.dbc`, `dbc/beips_hil.dbc`).

The DBC files are the single source of truth: no frame identifier, length, scale factor or cycle time
is written in Python. Everything here reads them from the loaded cantools database.

    db = load_database()                  # both files, strict, one cantools Database
    cycle_time_s(db.get_message_by_name("SimClock"))        # GenMsgCycleTime in seconds
    messages_sent_by("PLANT"); messages_received_by("HELM")
    bus_load(db).total                     # fraction of 500 kbit/s (worst-case bit stuffing)

Alive counter / CRC convention (documented in beips_hil.dbc's network comment): a signal named
`Counter` (or ending in `_Counter`) is the 4-bit alive counter, a signal named `CRC` (or ending in
`_CRC`) is the 8-bit byte-aligned CRC-8/SAE-J1850 over every other payload byte.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

if TYPE_CHECKING:  # pragma: no cover
    import cantools.database as _cdb

DEFAULT_BITRATE = 500_000


def is_counter_signal(name: str) -> bool:
    """Naming convention for the 4-bit alive counter signal."""
    return name == "Counter" or name.endswith("_Counter")


def is_crc_signal(name: str) -> bool:
    """Naming convention for the 8-bit CRC signal."""
    return name == "CRC" or name.endswith("_CRC")


def dbc_paths() -> list[Path]:
    import dbc
    return dbc.paths()


def load_database(paths: Iterable[str | Path] | None = None, *, strict: bool = True):
    """Load the DBC files (default: DAQ then HIL) into ONE cantools Database.

    Each file is parsed strictly on its own (signal overlap, signals inside the frame), then merged.
    Raises ValueError on a frame-ID, message-name or node-name collision between the files (cantools'
    own `add_dbc_file` would silently overwrite, and replaces the node list).
    """
    import cantools

    paths = list(paths) if paths is not None else dbc_paths()
    parts = [cantools.database.load_file(str(p), database_format="dbc", strict=strict) for p in paths]
    messages, nodes, buses = [], [], []
    seen_ids: dict[tuple[int, bool], str] = {}
    seen_names: set[str] = set()
    seen_nodes: set[str] = set()
    for path, part in zip(paths, parts):
        for m in part.messages:
            key = (m.frame_id, m.is_extended_frame)
            if key in seen_ids:
                raise ValueError(f"{Path(path).name}: frame ID 0x{m.frame_id:X} of {m.name} collides "
                                 f"with {seen_ids[key]}")
            if m.name in seen_names:
                raise ValueError(f"{Path(path).name}: message name {m.name} defined twice")
            seen_ids[key] = m.name
            seen_names.add(m.name)
            messages.append(m)
        for n in part.nodes:
            if n.name in seen_nodes:
                raise ValueError(f"{Path(path).name}: node {n.name} defined in two files")
            seen_nodes.add(n.name)
            nodes.append(n)
        buses.extend(part.buses)
    db = cantools.database.Database(messages=messages, nodes=nodes, buses=buses,
                                    dbc_specifics=_merged_specifics(parts), strict=strict)
    db.refresh()
    return db


def _merged_specifics(parts):
    """The first file's network attributes with every file's attribute definitions (so a message
    attribute defined in one file, e.g. E2ESyncCount, keeps its default in the merged database)."""
    if not parts or parts[0].dbc is None:
        return None
    import collections

    from cantools.database.can.formats.dbc import DbcSpecifics
    first = parts[0].dbc
    defs = collections.OrderedDict()
    for part in parts:
        if part.dbc is not None:
            for name, d in part.dbc.attribute_definitions.items():
                defs.setdefault(name, d)
    return DbcSpecifics(attributes=first.attributes, attribute_definitions=defs,
                        environment_variables=first.environment_variables, value_tables=first.value_tables,
                        relation_attributes=first.relation_attributes,
                        relation_attribute_definitions=first.relation_attribute_definitions)


def e2e_sync_count(db, msg) -> int:
    """E2ESyncCount of a message: after a counter anomaly, how many further in-sequence frames a receiver
    waits for before it uses the message again (rt/frames/e2e.py). The message's attribute, else the
    attribute's default in the database, else 0 (a database without the attribute)."""
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    if "E2ESyncCount" in attrs:
        return int(attrs["E2ESyncCount"].value)
    d = db.dbc.attribute_definitions.get("E2ESyncCount") if db is not None and db.dbc is not None else None
    return int(d.default_value) if d is not None and d.default_value is not None else 0


@functools.lru_cache(maxsize=1)
def default_database():
    """The default (both files) database, loaded once per process. Treat it as read-only."""
    return load_database()


def _db(db):
    return default_database() if db is None else db


def cycle_time_s(msg) -> float | None:
    """GenMsgCycleTime of a cantools Message in seconds (None if the message has none)."""
    ct = msg.cycle_time
    return None if not ct else ct / 1000.0


def senders(msg) -> list[str]:
    """Sending node(s) of a message, from its BO_ line."""
    return list(msg.senders)


def receivers(msg) -> list[str]:
    """Receiving nodes of a message: the union of its signals' receivers, sorted."""
    out: set[str] = set()
    for s in msg.signals:
        out.update(s.receivers)
    return sorted(out)


def messages_sent_by(node: str, db=None) -> list:
    """Messages whose sender is `node`, in frame-ID order."""
    return sorted((m for m in _db(db).messages if node in m.senders), key=lambda m: m.frame_id)


def messages_received_by(node: str, db=None) -> list:
    """Messages with at least one signal received by `node`, in frame-ID order."""
    return sorted((m for m in _db(db).messages if node in receivers(m)), key=lambda m: m.frame_id)


def counter_signal(msg):
    """The alive-counter signal of a message, or None."""
    for s in msg.signals:
        if is_counter_signal(s.name):
            return s
    return None


def crc_signal(msg):
    """The CRC signal of a message, or None."""
    for s in msg.signals:
        if is_crc_signal(s.name):
            return s
    return None


def frame_bits_worst_case(dlc: int, extended: bool = False) -> int:
    """Worst-case length in bits of a classic CAN data frame, bit stuffing included.

    Standard 11-bit frame: 47 + 8*DLC + floor((34 + 8*DLC - 1) / 4)
    (47 fixed bits incl. 3-bit interframe space; 34 + 8*DLC bits are subject to stuffing, worst
    case one stuff bit per 4 after the first). Extended 29-bit frame: 67 + 8*DLC + floor((54 + 8*DLC - 1)/4).
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    if extended:
        return 67 + 8 * dlc + (54 + 8 * dlc - 1) // 4
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True, slots=True)
class MessageLoad:
    name: str
    frame_id: int
    dlc: int
    cycle_s: float | None
    bits: int           # worst-case stuffed frame length
    bits_per_s: float
    load: float         # fraction of the bitrate (0..1)


@dataclass(frozen=True, slots=True)
class BusLoad:
    bitrate: int
    messages: list[MessageLoad] = field(default_factory=list)

    @property
    def total(self) -> float:
        """Total load as a fraction of the bitrate (0..1)."""
        return sum(m.load for m in self.messages)

    @property
    def bits_per_s(self) -> float:
        return sum(m.bits_per_s for m in self.messages)

    def as_dict(self) -> dict:
        return {
            "bitrate": self.bitrate,
            "total_percent": 100.0 * self.total,
            "bits_per_s": self.bits_per_s,
            "messages": [
                {"name": m.name, "frame_id": m.frame_id, "dlc": m.dlc,
                 "cycle_ms": None if m.cycle_s is None else m.cycle_s * 1000.0,
                 "bits": m.bits, "bits_per_s": m.bits_per_s, "percent": 100.0 * m.load}
                for m in self.messages
            ],
        }


def bus_load(db=None, bitrate: int = DEFAULT_BITRATE) -> BusLoad:
    """Per-message and total bus load from the DBC cycle times and worst-case frame lengths.

    Messages without a cycle time contribute 0 (listed with cycle_s None).
    """
    rows = []
    for m in sorted(_db(db).messages, key=lambda m: m.frame_id):
        bits = frame_bits_worst_case(m.length, m.is_extended_frame)
        ct = cycle_time_s(m)
        bps = bits / ct if ct else 0.0
        rows.append(MessageLoad(m.name, m.frame_id, m.length, ct, bits, bps, bps / bitrate))
    return BusLoad(bitrate, rows)


def database_bitrate(db=None) -> int | None:
    """The BA_ "Baudrate" network attribute (bit/s), if present."""
    spec = _db(db).dbc
    try:
        return int(spec.attributes["Baudrate"].value)
    except (AttributeError, KeyError, TypeError):
        return None
