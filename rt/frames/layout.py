"""Per-message layouts of the codec, precomputed from cantools' parse of the DBC files.

`build_message(m)` turns a cantools Message into a `MessageLayout`: each signal's valid physical and raw
range (`SignalLayout`), which signals are the alive counter and the CRC (`rt.frames.e2e`), and - when
every signal is an unmultiplexed integer Intel signal, as in the whole DBC set - the bit fields that let
the codec pack and unpack a frame as one little-endian integer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rt.frames import database, e2e


@dataclass(slots=True)
class SignalLayout:
    """One signal: its scaling and its valid physical and raw ranges."""
    name: str
    scale: float
    offset: float
    is_float: bool
    lo: float            # valid physical range: DBC [min, max] intersected with what the bits can hold
    hi: float
    raw_lo: int | float  # raw values whose physical value lies in [lo, hi]
    raw_hi: int | float
    integral: bool       # scale 1, offset 0: decoded values stay ints
    choices: dict[str, int]
    unit: str
    tol: float = 0.0     # encode range tolerance (float rounding of values at the limits)


@dataclass(slots=True)
class MessageLayout:
    """One message: its signals, its counter and CRC, and the integer bit fields of the fast path."""
    name: str
    frame_id: int
    length: int
    extended: bool
    sender: str | None
    cycle_s: float | None
    sigs: dict[str, SignalLayout]
    user: tuple[str, ...]        # signals the caller supplies (all but counter and CRC)
    counter: str | None
    counter_mod: int
    crc: str | None
    crc_byte: int | None
    cmsg: Any                    # the cantools Message
    # (signal, start bit, mask, sign bit or 0) of every signal when all are unmultiplexed integer Intel
    # (little-endian) signals - the whole DBC set - so a frame packs/unpacks as one little-endian integer;
    # None: use cantools' encode/decode (the layout itself always comes from cantools' parse of the DBC)
    fields: tuple[tuple[str, int, int, int], ...] | None = None
    # the same layout with each signal's SignalLayout, for the one-pass encode/decode (None when `fields`
    # is): (signal, start bit, mask, sign bit or 0, SignalLayout)
    user_fields: tuple[tuple[str, int, int, int, SignalLayout], ...] | None = None  # encode: all but counter/CRC
    all_fields: tuple[tuple[str, int, int, int, SignalLayout], ...] | None = None   # decode: every signal
    user_set: frozenset = frozenset()
    counter_field: tuple[int, int] | None = None   # (start bit, mask) of the counter
    e2e_sync: int = 0            # in-sequence frames to wait for after a counter anomaly (E2ESyncCount)


def _build_signal(s) -> SignalLayout:
    if s.is_float:
        lo = -math.inf if s.minimum is None else float(s.minimum)
        hi = math.inf if s.maximum is None else float(s.maximum)
        tol = 1e-9 * max(1.0, abs(lo), abs(hi)) if math.isfinite(lo) and math.isfinite(hi) else 0.0
        return SignalLayout(s.name, 1.0, 0.0, True, lo, hi, lo, hi, False, {}, s.unit or "", tol)
    if s.is_signed:
        bit_lo, bit_hi = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
    else:
        bit_lo, bit_hi = 0, (1 << s.length) - 1
    scale, offset = s.scale, s.offset
    if scale == 0:
        raise ValueError(f"signal {s.name}: scale 0")
    rep = sorted((bit_lo * scale + offset, bit_hi * scale + offset))
    lo = rep[0] if s.minimum is None else max(float(s.minimum), rep[0])
    hi = rep[1] if s.maximum is None else min(float(s.maximum), rep[1])
    if lo > hi:
        raise ValueError(f"signal {s.name}: empty range [{s.minimum}, {s.maximum}] for its bits")
    r_a, r_b = sorted(((lo - offset) / scale, (hi - offset) / scale))
    eps = 1e-9 * max(1.0, abs(r_a), abs(r_b))
    raw_lo, raw_hi = max(bit_lo, math.ceil(r_a - eps)), min(bit_hi, math.floor(r_b + eps))
    choices = {str(v): k for k, v in (s.choices or {}).items()}
    integral = scale == 1 and offset == 0
    return SignalLayout(s.name, scale, offset, False, lo, hi, raw_lo, raw_hi, integral, choices, s.unit or "",
                        1e-9 * max(1.0, abs(lo), abs(hi)))


def _int_layout(m) -> tuple[tuple[str, int, int, int], ...] | None:
    """Bit layout for the integer fast path, or None if a signal needs cantools (float, big-endian,
    multiplexed). Intel signals: `start` is the LSB's bit number, bits counted LSB-first from byte 0."""
    if m.is_multiplexed():
        return None
    out = []
    for s in m.signals:
        if s.is_float or s.byte_order != "little_endian" or s.start + s.length > 8 * m.length:
            return None
        out.append((s.name, s.start, (1 << s.length) - 1, (1 << (s.length - 1)) if s.is_signed else 0))
    return tuple(out)


def build_message(m, e2e_sync: int = 0) -> MessageLayout:
    """The layout of a cantools Message; ValueError if its counter or CRC breaks the e2e convention.
    `e2e_sync`: the message's E2ESyncCount (rt.frames.database.e2e_sync_count)."""
    sigs = {s.name: _build_signal(s) for s in m.signals}
    cnt = database.counter_signal(m)
    crc = database.crc_signal(m)
    crc_byte = None if crc is None else e2e.crc_byte(m, crc)
    counter_mod = 1 if cnt is None else e2e.counter_modulus(m, cnt)
    special = {x.name for x in (cnt, crc) if x is not None}
    fields = _int_layout(m)
    user_fields = all_fields = counter_field = None
    if fields is not None:
        all_fields = tuple((n, start, mask, sign, sigs[n]) for n, start, mask, sign in fields)
        user_fields = tuple(f for f in all_fields if f[0] not in special)
        counter_field = next(((start, mask) for n, start, mask, _ in fields if cnt is not None and n == cnt.name),
                             None)
    return MessageLayout(
        name=m.name, frame_id=m.frame_id, length=m.length, extended=m.is_extended_frame,
        sender=m.senders[0] if m.senders else None, cycle_s=database.cycle_time_s(m), sigs=sigs,
        user=tuple(s.name for s in m.signals if s.name not in special),
        counter=None if cnt is None else cnt.name, counter_mod=counter_mod,
        crc=None if crc is None else crc.name, crc_byte=crc_byte, cmsg=m, fields=fields,
        user_fields=user_fields, all_fields=all_fields, counter_field=counter_field,
        user_set=frozenset(s.name for s in m.signals if s.name not in special), e2e_sync=int(e2e_sync),
    )
