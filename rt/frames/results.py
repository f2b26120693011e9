"""What the codec reports: `Decoded` frames, `CodecEvent`s (one per problem, kinds in `EVENT_KINDS`,
meanings in rt/frames/codec.py) and `CodecStats` (counts of everything, per message and per sender)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

EVENT_KINDS = (
    "error_frame", "remote_frame", "fd_frame", "extended_id", "unknown_id", "wrong_dlc", "bad_crc",
    "decode_error", "counter_repeated", "counter_skipped", "counter_stale", "counter_resync", "out_of_range", "nan",
    "timeout", "clamped",
)
_STALE_KINDS = frozenset({"counter_repeated", "counter_stale", "counter_resync"})


@dataclass(slots=True)
class CodecEvent:
    kind: str                     # one of EVENT_KINDS
    message: str | None           # message name (None for unknown IDs / bad frame types)
    frame_id: int | None
    detail: str
    channel: Any = None
    timestamp: float | None = None
    signal: str | None = None
    value: float | None = None


@dataclass(slots=True)
class Decoded:
    name: str
    frame_id: int
    signals: dict[str, float | int]   # physical values (ints where scale is 1 and offset 0)
    timestamp: float
    channel: Any = None
    sender: str | None = None         # DBC sender node
    counter: int | None = None        # alive counter value if the message has one
    events: tuple[str, ...] = ()      # kinds of the events this frame raised

    @property
    def ok(self) -> bool:
        return not self.events

    @property
    def fresh(self) -> bool:
        """False when the alive counter says this is not new data (repeated or older counter) or the
        stream is resynchronising after such an anomaly."""
        return not (_STALE_KINDS & set(self.events))

    def __getitem__(self, key: str) -> float | int:
        return self.signals[key]


def zero_counts() -> dict[str, int]:
    return {"rx": 0, "tx": 0, **{k: 0 for k in EVENT_KINDS}, "frames_lost": 0}


@dataclass
class CodecStats:
    """Counters of everything the codec saw. Totals as attributes, plus per message and per sender."""
    rx_frames: int = 0        # frames given to decode()
    rx_decoded: int = 0       # frames for which decode() returned a Decoded
    rx_ok: int = 0            # ... and raised no event
    tx_frames: int = 0
    error_frame: int = 0
    remote_frame: int = 0
    fd_frame: int = 0
    extended_id: int = 0
    unknown_id: int = 0
    wrong_dlc: int = 0
    bad_crc: int = 0
    decode_error: int = 0
    counter_repeated: int = 0
    counter_skipped: int = 0
    counter_stale: int = 0
    counter_resync: int = 0   # in-sequence frames not used yet after a counter anomaly (E2ESyncCount)
    frames_lost: int = 0      # sum over skipped-counter gaps
    out_of_range: int = 0
    nan: int = 0
    timeout: int = 0
    clamped: int = 0          # encode(clamp=True) clamped a value
    callback_error: int = 0   # the on_event callback raised (logged, swallowed)
    by_message: dict[str, dict[str, int]] = field(default_factory=dict)
    by_sender: dict[str, dict[str, int]] = field(default_factory=dict)
    unknown_ids: dict[int, int] = field(default_factory=dict)

    @property
    def counter_errors(self) -> int:
        return self.counter_repeated + self.counter_skipped + self.counter_stale

    @property
    def frame_type_errors(self) -> int:
        return self.error_frame + self.remote_frame + self.fd_frame + self.extended_id

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__
             if k not in ("by_message", "by_sender", "unknown_ids")}
        d["counter_errors"] = self.counter_errors
        d["by_message"] = {k: dict(v) for k, v in self.by_message.items()}
        d["by_sender"] = {k: dict(v) for k, v in self.by_sender.items()}
        d["unknown_ids"] = {f"0x{k:X}": v for k, v in self.unknown_ids.items()}
        return d
