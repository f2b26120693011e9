"""End-to-end protection of frames: the alive counter and the CRC, as the DBC files declare them.

Convention (stated in beips_hil.dbc's network comment):

- a signal named ``Counter`` (or ``*_Counter``) is the alive counter: an unscaled unsigned signal of at
  most 8 bits, incremented by one modulo 2**length (16 for the 4-bit counters) per sent frame of that
  message;
- a signal named ``CRC`` (or ``*_CRC``) is an 8-bit, byte-aligned CRC-8/SAE-J1850 over all other
  payload bytes in byte order 0..DLC-1 (counter already in place): polynomial 0x1D, init 0xFF,
  not reflected, final XOR 0xFF; check value crc8_sae_j1850(b"123456789") == 0x4B.

Receive rules of the counter (`AliveCounters.check`), a state machine in the manner of AUTOSAR E2E: the
first frame of a sender synchronises; +1 is in sequence; the same value is *repeated*; a jump forward of
2..max_delta is *skipped* (delta - 1 frames lost); anything else is *stale* (older or reordered). Two
consecutive frames that agree on a new sequence resynchronise (the sender restarted). A repeated frame is dropped; after a jump (skipped or
stale) the stream is not trusted again at once: the next `sync` in-sequence frames are *resync* frames
(received, counted, not used) and the stream is used again from the frame after them. `sync` is the
message's ``E2ESyncCount`` attribute in the DBC (`rt.frames.database.e2e_sync_count`). An impostor that
interleaves frames with a genuine sender therefore keeps the stream out of use instead of steering it.
"""
from __future__ import annotations

from typing import Any

# CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, refin/refout false, xorout 0xFF, check 0x4B)
CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOROUT = 0xFF


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _make_table(CRC8_POLY)


def crc8_sae_j1850(data: bytes | bytearray | memoryview) -> int:
    """CRC-8/SAE-J1850 of `data` (MSB first, table driven)."""
    crc = CRC8_INIT
    table = _CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ CRC8_XOROUT


def frame_crc(data: bytes | bytearray, crc_byte: int) -> int:
    """The CRC a frame's byte `crc_byte` must hold: over every other payload byte, in order."""
    crc = CRC8_INIT
    table = _CRC8_TABLE
    for i, b in enumerate(data):
        if i != crc_byte:
            crc = table[crc ^ b]
    return crc ^ CRC8_XOROUT


def crc_byte(message: Any, signal: Any) -> int:
    """The byte a cantools CRC signal occupies; ValueError if it breaks the convention."""
    s = signal
    if (s.length != 8 or s.start % 8 or s.is_signed or s.byte_order != "little_endian"
            or s.scale != 1 or s.offset != 0):
        raise ValueError(f"{message.name}.{s.name}: a CRC signal must be an unscaled unsigned byte-aligned "
                         f"8-bit Intel signal")
    return s.start // 8


def counter_modulus(message: Any, signal: Any) -> int:
    """2**length of a cantools alive-counter signal; ValueError if it breaks the convention."""
    s = signal
    if s.is_signed or s.scale != 1 or s.offset != 0 or s.length > 8:
        raise ValueError(f"{message.name}.{s.name}: a counter must be an unscaled unsigned signal of <= 8 bits")
    return 1 << s.length


def next_counter(last: int, mod: int) -> int:
    """The counter of the next sent frame after `last` (-1 before the first)."""
    return (last + 1) % mod


class AliveCounters:
    """Receive-side counter state, per key (a message from one sender)."""

    __slots__ = ("_state",)

    def __init__(self) -> None:
        # key -> [last counter, candidate for resync or None, in-sequence frames still to wait for]
        self._state: dict[Any, list] = {}

    def check(self, key: Any, c: int, mod: int, max_delta: int, sync: int = 0) -> tuple[str, int, int] | None:
        """Feed counter `c`: None if the frame may be used, else (kind, previous counter, frames lost) with
        kind "counter_repeated", "counter_skipped", "counter_stale" (anomalies) or "counter_resync" (in
        sequence, but one of the `sync` frames after an anomaly)."""
        state = self._state.get(key)
        if state is None:                       # first frame from this sender: synchronise
            self._state[key] = [c, None, 0]
            return None
        last, candidate, wait = state
        delta = (c - last) % mod
        if delta == 1 or (candidate is not None and (c - candidate) % mod == 1):
            # in sequence, or two consecutive frames agree on a new sequence (sender restarted)
            state[0], state[1] = c, None
            if wait > 0:
                state[2] = wait - 1
                return "counter_resync", last, 0
            return None
        if delta == 0:                          # the same frame again: dropped, the sequence stays trusted
            state[1] = None
            return "counter_repeated", last, 0
        state[2] = sync                         # a jump: wait for `sync` frames in sequence
        if delta <= max_delta:
            state[0], state[1] = c, None
            return "counter_skipped", last, delta - 1
        state[1] = c
        return "counter_stale", last, 0

    def clear(self) -> None:
        self._state.clear()
