"""Frames built the way an outside ECU builds them - cantools and the DBC only, the CRC written out bit by
bit here - so tests check the bench's codec against an independent implementation, not against itself."""
from __future__ import annotations

import can
import cantools

import dbc

HIL = cantools.database.load_file(str(dbc.HIL))


def crc8_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850 bit at a time (poly 0x1D, init 0xFF, MSB first, no reflection, xorout 0xFF), as the
    DBC's network comment states."""
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_frame(name: str, signals: dict, counter: int | None = None) -> can.Message:
    """Message `name` of beips_hil.dbc with `signals`, the alive counter `counter` (when it has one) and a
    valid CRC in the byte its CRC signal occupies."""
    m = HIL.get_message_by_name(name)
    names = {s.name for s in m.signals}
    sig = dict(signals)
    if "Counter" in names:
        sig["Counter"] = 0 if counter is None else counter % 16
    if "CRC" in names:
        sig["CRC"] = 0
    data = bytearray(m.encode(sig))
    if "CRC" in names:
        b = m.get_signal_by_name("CRC").start // 8
        data[b] = crc8_j1850(bytes(data[:b]) + bytes(data[b + 1:]))
    return can.Message(arbitration_id=m.frame_id, data=bytes(data), is_extended_id=False)


def log_difference(a: bytes, b: bytes) -> str | None:
    """None if two CAN logs are the same bytes, else their first differing line and their lengths - a
    message that reads at once (pytest's own diff of two megabyte-long logs takes many minutes)."""
    if a == b:
        return None
    la, lb = a.splitlines(), b.splitlines()
    i = next((i for i, (x, y) in enumerate(zip(la, lb)) if x != y), min(len(la), len(lb)))
    first = la[i] if i < len(la) else b"<end>"
    second = lb[i] if i < len(lb) else b"<end>"
    return f"line {i + 1} of {len(la)} vs {len(lb)}: {first!r} != {second!r}"
