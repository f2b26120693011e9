"""The wire format of the `zenoh` interface: one CAN frame as bytes, several frames in one Zenoh sample.

Version 1, little-endian: a 28-byte header `HEADER` followed by the data bytes (layout and flags in
docs/zenoh.md, "Wire format"). Pure: python-can's `Message`, no Zenoh, no I/O; every bad payload raises
`MalformedFrame`, which the bus counts.
"""
from __future__ import annotations

import struct
import time

from can import Message

WIRE_VERSION = 1
# version | flags | dlc | len(data) | sender id | sequence | arbitration id | sender timestamp
HEADER = struct.Struct("<BBBBQIId")

F_EXT, F_RTR, F_ERR, F_FD, F_BRS, F_ESI = 1, 2, 4, 8, 16, 32
KNOWN_FLAGS = F_EXT | F_RTR | F_ERR | F_FD | F_BRS | F_ESI
# a one-byte payload that is never a wire version: a receive-timeout wake-up, carrying no frame
WAKE_MAGIC = b"\xfe"


class SourcedMessage(Message):
    """A received frame with the source tag of the bus that sent it (`source`; None: an untagged sender,
    the plant's log stream or a lane, where the transport does not say who sent it)."""

    __slots__ = ("source",)

    def __init__(self, *args, source: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.source = source

    @classmethod
    def received(cls, ts: float, aid: int, flags: int, dlc: int, data: bytes) -> "SourcedMessage":
        """A frame decoded from the wire, built without Message's argument checks (the wire format was
        checked): the receive path's hot loop."""
        m = cls.__new__(cls)
        m.timestamp = ts
        m.arbitration_id = aid
        m.is_extended_id = bool(flags & F_EXT)
        m.is_remote_frame = bool(flags & F_RTR)
        m.is_error_frame = bool(flags & F_ERR)
        m.is_fd = bool(flags & F_FD)
        m.bitrate_switch = bool(flags & F_BRS)
        m.error_state_indicator = bool(flags & F_ESI)
        m.dlc = dlc
        m.data = bytearray(data)
        m.channel = None
        m.is_rx = True
        m.source = None
        return m


class MalformedFrame(ValueError):
    """A Zenoh payload that is not a version-1 CAN frame."""


def encode_frame(msg: Message, sender: int, seq: int, timestamp: float | None = None) -> bytes:
    """Encode a python-can Message into the version-1 wire format."""
    data = bytes(msg.data or b"")
    if len(data) > 64:
        raise ValueError(f"CAN frame data too long: {len(data)} bytes (max 64)")
    aid = int(msg.arbitration_id)
    limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
    if not 0 <= aid <= limit:
        raise ValueError(f"arbitration id 0x{aid:X} out of range for "
                         f"{'extended' if msg.is_extended_id else 'standard'} frame")
    flags = ((F_EXT if msg.is_extended_id else 0) | (F_RTR if msg.is_remote_frame else 0)
             | (F_ERR if msg.is_error_frame else 0) | (F_FD if msg.is_fd else 0)
             | (F_BRS if msg.bitrate_switch else 0) | (F_ESI if msg.error_state_indicator else 0))
    dlc = int(msg.dlc) if msg.dlc is not None else len(data)
    if not 0 <= dlc <= 64:
        raise ValueError(f"bad dlc {dlc}")
    ts = time.time() if timestamp is None else float(timestamp)
    return HEADER.pack(WIRE_VERSION, flags, dlc, len(data), sender & 0xFFFFFFFFFFFFFFFF,
                       seq & 0xFFFFFFFF, aid, ts) + data


def split_frames(payload: bytes) -> list[bytes]:
    """Split a payload carrying one or more concatenated frames (`ZenohBus.send_many`) into single-frame
    payloads. Raises MalformedFrame if the lengths do not add up."""
    out = []
    off, total = 0, len(payload)
    while off < total:
        if total - off < HEADER.size:
            raise MalformedFrame(f"truncated frame header at byte {off}")
        n = payload[off + 3]
        end = off + HEADER.size + n
        if end > total:
            raise MalformedFrame(f"frame at byte {off} runs past the payload ({end} > {total})")
        out.append(payload[off:end])
        off = end
    if not out:
        raise MalformedFrame("empty payload")
    return out


def sample_frames(payload: bytes) -> list[bytes] | tuple[bytes, ...]:
    """The single-frame payloads of one Zenoh sample: () for a wake-up, the payload itself when it holds
    one frame, else `split_frames`. Raises MalformedFrame."""
    if payload[:1] == WAKE_MAGIC:
        return ()
    if len(payload) > HEADER.size and len(payload) != HEADER.size + payload[3]:
        return split_frames(payload)      # several frames in one sample (send_many)
    return (payload,)


def decode_frame(payload: bytes) -> tuple[int, int, float, Message]:
    """Decode a wire payload -> (sender, seq, sender_timestamp, Message). Raises MalformedFrame."""
    if len(payload) < HEADER.size:
        raise MalformedFrame(f"payload too short ({len(payload)} bytes)")
    version, flags, dlc, n, sender, seq, aid, ts = HEADER.unpack_from(payload)
    if version != WIRE_VERSION:
        raise MalformedFrame(f"unknown wire version {version}")
    if flags & ~KNOWN_FLAGS:
        raise MalformedFrame(f"unknown flags 0x{flags:02X}")
    if len(payload) != HEADER.size + n or n > 64 or dlc > 64:
        raise MalformedFrame(f"length mismatch: header says {n} data bytes, got {len(payload) - HEADER.size}")
    if aid > (0x1FFFFFFF if flags & F_EXT else 0x7FF):
        raise MalformedFrame(f"arbitration id 0x{aid:X} out of range")
    if ts != ts:  # NaN
        raise MalformedFrame("NaN timestamp")
    return sender, seq, ts, SourcedMessage.received(ts, aid, flags, dlc, payload[HEADER.size:])
