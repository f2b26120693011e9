"""The join and recovery frames of the lockstep protocol, revision 2 (docs/lockstep.md).

    hello = join.hello_signals(sw=(1, 0))                 # a controller's <Node>_Hello, until joined
    sync = join.sync_signals(joined={"CONV_CTRL"}, missing={"DRV1_CTRL"})   # the plant's Plant_Sync
    join.nodes(sync["Joined"])                            # {"CONV_CTRL"}
    join.check_hello(signals)                             # None, or why the plant refuses the node

Each controller node sends its `HELLO_MESSAGE[node]` when it starts and every `HELLO_PERIOD_S` until a
`Plant_Sync` lists it in `Joined` (or its first SimClock arrives). The plant answers every Hello and,
while it waits at step 0, once a second; it refuses a node whose `DbcHash` or `Protocol` differ from its
own (`Refused`), and in every step it has to repeat it names the acknowledges it still waits for
(`AckMissing`). Bit n of a mask is `CONTROLLER_NODES[n]` (acknowledge-identifier order). The DBC hash is
CRC-32 (zlib.crc32) of beips_hil.dbc with line endings normalised to LF, so any ECU can compute it.
Pure helpers: the sockets and timers are the nodes' (rt/nodes/ctrl/node.py, rt/nodes/plant/lockstep.py).
"""
from __future__ import annotations

import functools
import zlib
from collections.abc import Iterable

import dbc
from rt.frames import database
from rt.timing.lockstep import CONTROLLER_NODES, HELLO_SUFFIX

PROTOCOL = 2
SYNC_MESSAGE = "Plant_Sync"
HELLO_PERIOD_S = 0.5                  # a controller repeats its Hello this often until joined
SYNC_PERIOD_S = 1.0                   # the plant repeats Plant_Sync this often while it waits at step 0


def _hello_table(db) -> dict[str, str]:
    out = {}
    for m in db.messages:
        if m.name.endswith(HELLO_SUFFIX):
            for s in m.senders:
                out[s] = m.name
    missing = [n for n in CONTROLLER_NODES if n not in out]
    if missing:
        raise ValueError(f"the DBC has no *{HELLO_SUFFIX} message for {', '.join(missing)}")
    return {n: out[n] for n in CONTROLLER_NODES}


#: controller node -> its join message, e.g. {"DRV1_CTRL": "Drv1Ctrl_Hello", ...}
HELLO_MESSAGE: dict[str, str] = _hello_table(database.default_database())
#: join message -> node
HELLO_NODE: dict[str, str] = {v: k for k, v in HELLO_MESSAGE.items()}


@functools.cache
def software_version() -> tuple[int, int]:
    """(major, minor) of the installed beips-hil package, (0, 0) when it is not installed."""
    from importlib import metadata
    try:
        parts = metadata.version("beips-hil").split(".")
        return int(parts[0]), int(parts[1]) if len(parts) > 1 else 0
    except (metadata.PackageNotFoundError, ValueError):
        return 0, 0


@functools.cache
def dbc_hash() -> int:
    """CRC-32 of beips_hil.dbc as this process loads it (line endings normalised to LF)."""
    return zlib.crc32(dbc.HIL.read_bytes().replace(b"\r\n", b"\n")) & 0xFFFFFFFF


def mask(nodes: Iterable[str]) -> int:
    """The bit mask of controller nodes (bit n = CONTROLLER_NODES[n]); unknown names are ignored."""
    return sum(1 << i for i, n in enumerate(CONTROLLER_NODES) if n in set(nodes))


def nodes(bits: int) -> tuple[str, ...]:
    """The controller nodes of a bit mask, in CONTROLLER_NODES order."""
    return tuple(n for i, n in enumerate(CONTROLLER_NODES) if int(bits) >> i & 1)


def hello_signals(sw: tuple[int, int] = (0, 0), dbc_crc: int | None = None) -> dict[str, int]:
    return {"Protocol": PROTOCOL, "SwMajor": int(sw[0]) & 0xFF, "SwMinor": int(sw[1]) & 0xFF,
            "DbcHash": dbc_hash() if dbc_crc is None else int(dbc_crc)}


def sync_signals(joined: Iterable[str] = (), refused: Iterable[str] = (), missing: Iterable[str] = ()) -> dict:
    return {"Protocol": PROTOCOL, "Joined": mask(joined), "Refused": mask(refused), "AckMissing": mask(missing),
            "DbcHash": dbc_hash()}


def check_hello(signals: dict) -> str | None:
    """Why a node announcing itself with these Hello signals cannot join this plant, or None."""
    theirs = int(signals.get("DbcHash", 0))
    if int(signals.get("Protocol", 0)) != PROTOCOL:
        return f"lockstep protocol {int(signals.get('Protocol', 0))}, the plant speaks {PROTOCOL}"
    if theirs != dbc_hash():
        return (f"its beips_hil.dbc hash 0x{theirs:08X} differs from the plant's 0x{dbc_hash():08X} "
                f"(give both the same DBC files)")
    return None


def check_sync(signals: dict) -> str | None:
    """Why a controller must not run with the plant that sent this Plant_Sync, or None."""
    theirs = int(signals.get("DbcHash", 0))
    if int(signals.get("Protocol", 0)) != PROTOCOL:
        return f"the plant speaks lockstep protocol {int(signals.get('Protocol', 0))}, this node {PROTOCOL}"
    if theirs != dbc_hash():
        return (f"the plant's beips_hil.dbc hash 0x{theirs:08X} differs from this node's 0x{dbc_hash():08X} "
                f"(give both the same DBC files)")
    return None
