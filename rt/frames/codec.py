"""Frame codec on cantools: encode/decode by message name, alive counter and CRC, receive checks.

Everything comes from the DBC files (`rt.frames.database.load_database()`): frame IDs, lengths, scaling,
min/max, which messages carry a counter and a CRC. The per-message layouts are precomputed
(`rt.frames.layout`); the counter and CRC follow the end-to-end convention of `rt.frames.e2e`: the codec
fills both on encode and checks both on decode.

Encode raises ValueError on anything wrong (unknown message, missing/unknown signal, NaN, value outside
the DBC [min, max] - or clamps it and counts it if ``clamp=True``). Decode never raises: every problem is
counted in ``codec.stats`` and reported to the optional ``on_event`` callback as a ``CodecEvent``:

    kind            returned    meaning
    error_frame     None        python-can error frame
    remote_frame    None        remote (RTR) frame
    fd_frame        None        CAN FD frame (the databases are classic CAN)
    extended_id     None        29-bit identifier (the databases use 11-bit identifiers only)
    unknown_id      None        identifier not in the databases
    wrong_dlc       None        DLC / data length differs from the DBC length
    bad_crc         None        CRC mismatch (frame dropped; counter state untouched)
    decode_error    None        cantools could not decode (should not happen after the checks above)
    counter_repeated Decoded    same counter as the previous frame (stale data / frozen sender)
    counter_skipped  Decoded    counter jumped forward by 2..max_delta (frames lost; stats.frames_lost)
    counter_stale    Decoded    counter went backwards (old or reordered frame)
    counter_resync   Decoded    counter in sequence, but within E2ESyncCount frames after a skipped or
                                stale one: the stream is not trusted yet (rt/frames/e2e.py)
    out_of_range     Decoded    a raw value outside the DBC [min, max] (one event per signal)
    nan              Decoded    a float signal decoded to NaN
    timeout          -          from check_timeouts(): no frame for timeout_factor x cycle time
    clamped          -          encode(clamp=True) clamped a value to the DBC [min, max]

``Decoded.ok`` is True when a frame raised no event - only such a frame may be used as a command;
``Decoded.fresh`` is False for repeated, stale and resync counters. Counter sequences are tracked per message and per sender (the frame's ``channel``, so the
same message arriving over two buses is tracked separately). One codec instance per thread.
"""
from __future__ import annotations

import logging
import math
from typing import Any, Callable

import can

from rt.frames import compiled, database, e2e
from rt.frames.layout import MessageLayout, SignalLayout, build_message
from rt.frames.results import CodecEvent, CodecStats, Decoded, zero_counts

__all__ = ["Codec", "CodecEvent", "CodecStats", "Decoded"]     # Codec and what it returns

LOG = logging.getLogger(__name__)


class Codec:
    """Encode/decode frames of the BEIPS databases.

    db:          a cantools Database (default: both DBC files via rt.frames.database.load_database()).
    on_event:    optional callable(CodecEvent), called for every event (exceptions are swallowed and
                 counted in stats.callback_error).
    clamp:       default for encode(): clamp out-of-range values instead of raising.
    max_delta:   largest forward counter jump still counted as "skipped" (lost frames); bigger jumps
                 (i.e. the counter moved backwards) are "stale".
    e2e_sync:    in-sequence frames a receiver waits for after a counter anomaly; None: each message's
                 E2ESyncCount from the DBC (rt.frames.database.e2e_sync_count).
    """

    def __init__(self, db=None, *, on_event: Callable[[CodecEvent], Any] | None = None,
                 clamp: bool = False, max_delta: int = 7, e2e_sync: int | None = None):
        self.db = database.default_database() if db is None else db
        self.on_event = on_event
        self.clamp = clamp
        self.max_delta = max_delta
        self.stats = CodecStats()
        self._by_name: dict[str, MessageLayout] = {}
        self._by_id: dict[tuple[int, bool], MessageLayout] = {}
        for m in self.db.messages:
            info = build_message(m, database.e2e_sync_count(self.db, m) if e2e_sync is None else e2e_sync)
            self._by_name[m.name] = info
            self._by_id[(m.frame_id, m.is_extended_frame)] = info
        self._packs: dict[str, Any] = {}             # name -> compiled pack (rt/frames/compiled.py), on first use
        self._unpacks: dict[str, Any] = {}
        self._tx_counter: dict[str, int] = {}
        self._rx_counter = e2e.AliveCounters()            # per (frame_id, channel)
        self._last_rx: dict[tuple[int, Any], float] = {}
        self._timed_out: set[tuple[int, Any]] = set()

    # ------------------------------------------------------------------ helpers

    def has_counter(self, name: str) -> bool:
        return self._info(name).counter is not None

    def has_crc(self, name: str) -> bool:
        return self._info(name).crc is not None

    def signal_range(self, name: str, signal: str) -> tuple[float, float]:
        """Valid physical range of a signal: DBC [min, max] within what its bits can represent."""
        s = self._info(name).sigs[signal]
        return s.lo, s.hi

    def choice_name(self, name: str, signal: str, value) -> str | None:
        """VAL_ label of a value (None if the signal has no such entry)."""
        for label, number in self._info(name).sigs[signal].choices.items():
            if number == value:
                return label
        return None

    def frame_id(self, name: str) -> int:
        return self._info(name).frame_id

    def _info(self, name: str) -> MessageLayout:
        try:
            return self._by_name[name]
        except KeyError:
            raise ValueError(f"unknown message {name!r}; known: {', '.join(sorted(self._by_name))}") from None

    def _msg_stats(self, name: str) -> dict[str, int]:
        d = self.stats.by_message.get(name)
        if d is None:
            d = self.stats.by_message[name] = zero_counts()
        return d

    def _sender_stats(self, sender: str | None) -> dict[str, int]:
        key = sender or "?"
        d = self.stats.by_sender.get(key)
        if d is None:
            d = self.stats.by_sender[key] = zero_counts()
        return d

    def _event(self, kind: str, info: MessageLayout | None, frame_id: int | None, detail: str, channel=None,
               timestamp=None, signal=None, value=None, n: int = 1) -> None:
        setattr(self.stats, kind, getattr(self.stats, kind) + n)
        if info is not None:
            self._msg_stats(info.name)[kind] += n
            self._sender_stats(info.sender)[kind] += n
        if self.on_event is not None:
            try:
                self.on_event(CodecEvent(kind, None if info is None else info.name, frame_id, detail,
                                         channel, timestamp, signal, value))
            except Exception:  # the callback must not break the receive loop
                self.stats.callback_error += 1
                LOG.exception("codec on_event callback failed")

    # ------------------------------------------------------------------ encode
    def encode(self, name: str, signals: dict[str, Any], *, clamp: bool | None = None,
               timestamp: float = 0.0, channel: Any = None) -> can.Message:
        """Build a classic 11-bit CAN frame for message `name` from physical values.

        `signals` maps every signal of the message (except Counter and CRC, which are filled in) to a
        number, a bool or a VAL_ label. Supplying Counter or CRC explicitly overrides them (fault
        injection); a supplied Counter also sets the sequence the next frames continue from.
        """
        info = self._info(name)
        clamp = self.clamp if clamp is None else clamp
        if info.user_fields is not None and signals.keys() == info.user_set:
            return self._encode_compiled(info, signals, clamp, timestamp, channel)
        unknown = set(signals) - set(info.sigs)
        if unknown:
            raise ValueError(f"{name}: unknown signal(s) {sorted(unknown)}; signals are {list(info.sigs)}")
        missing = [s for s in info.user if s not in signals]
        if missing:
            raise ValueError(f"{name}: missing signal(s) {missing}")
        raw: dict[str, int | float] = {}
        sigs = info.sigs
        for sname in info.user:
            raw[sname] = self._to_raw(info, sigs[sname], signals[sname], clamp)
        if info.counter is not None:
            if info.counter in signals:
                c = int(signals[info.counter])
                if not 0 <= c < info.counter_mod:
                    raise ValueError(f"{name}.{info.counter}: {c} outside 0..{info.counter_mod - 1}")
            else:
                c = e2e.next_counter(self._tx_counter.get(name, -1), info.counter_mod)
            self._tx_counter[name] = c
            raw[info.counter] = c
        if info.crc is not None:
            raw[info.crc] = 0
        fields = info.fields
        if fields is not None:
            x = 0
            for sname, start, mask, _ in fields:
                x |= (raw[sname] & mask) << start     # & mask: two's complement of signed values
            data = bytearray(x.to_bytes(info.length, "little"))
        else:
            data = bytearray(info.cmsg.encode(raw, scaling=False, padding=False, strict=False))
        if info.crc is not None:
            if info.crc in signals:
                data[info.crc_byte] = int(signals[info.crc]) & 0xFF
            else:
                data[info.crc_byte] = e2e.frame_crc(data, info.crc_byte)
        self.stats.tx_frames += 1
        self._msg_stats(name)["tx"] += 1
        self._sender_stats(info.sender)["tx"] += 1
        return can.Message(arbitration_id=info.frame_id, is_extended_id=info.extended, data=bytes(data),
                           dlc=len(data), timestamp=timestamp, channel=channel)

    def _encode_compiled(self, info: MessageLayout, signals: dict[str, Any], clamp: bool, timestamp: float,
                         channel: Any) -> can.Message:
        """encode() through the message's compiled packer (rt/frames/compiled.py); anything it does not take
        goes through _encode_fast, which gives the same frame and its events."""
        name = info.name
        pack = self._packs.get(name)
        if pack is None:
            pack = self._packs[name] = compiled.packer(info)
        c = e2e.next_counter(self._tx_counter.get(name, -1), info.counter_mod) if info.counter is not None else 0
        try:
            data = pack(signals, c)
        except compiled.Slow:
            return self._encode_fast(info, signals, clamp, timestamp, channel)
        if info.counter is not None:
            self._tx_counter[name] = c
        if info.crc is not None:
            b = info.crc_byte
            data = data[:b] + bytes((e2e.frame_crc(data, b),)) + data[b + 1:]
        self.stats.tx_frames += 1
        self._msg_stats(name)["tx"] += 1
        self._sender_stats(info.sender)["tx"] += 1
        return frame(info.frame_id, info.extended, data, info.length, timestamp, channel)

    def _encode_fast(self, info: MessageLayout, signals: dict[str, Any], clamp: bool, timestamp: float,
                     channel: Any) -> can.Message:
        """encode() of an integer-layout message given exactly its user signals (the usual call): the
        same frame in one pass - raw value, range check and bit packing per signal; anything but an
        in-range number (a label, NaN, a value to clamp or reject) goes through _to_raw."""
        x = 0
        for sname, start, mask, _, s in info.user_fields:
            v = signals[sname]
            t = type(v)
            if (t is float or t is int) and s.lo - s.tol <= v <= s.hi + s.tol:   # False for NaN
                r = round((v - s.offset) / s.scale)
                r = s.raw_lo if r < s.raw_lo else s.raw_hi if r > s.raw_hi else r
            else:
                r = self._to_raw(info, s, v, clamp)
            x |= (r & mask) << start          # & mask: two's complement of signed values
        if info.counter is not None:
            c = e2e.next_counter(self._tx_counter.get(info.name, -1), info.counter_mod)
            self._tx_counter[info.name] = c
            start, mask = info.counter_field
            x |= (c & mask) << start
        data = bytearray(x.to_bytes(info.length, "little"))
        if info.crc is not None:
            data[info.crc_byte] = e2e.frame_crc(data, info.crc_byte)
        self.stats.tx_frames += 1
        self._msg_stats(info.name)["tx"] += 1
        self._sender_stats(info.sender)["tx"] += 1
        return can.Message(arbitration_id=info.frame_id, is_extended_id=info.extended, data=bytes(data),
                           dlc=info.length, timestamp=timestamp, channel=channel)

    def _to_raw(self, info: MessageLayout, s: SignalLayout, value: Any, clamp: bool) -> int | float:
        t = type(value)
        if t is float or t is int:              # the common case first
            v = float(value)
        else:
            if isinstance(value, str):
                if value not in s.choices:
                    raise ValueError(f"{info.name}.{s.name}: {value!r} is not one of {list(s.choices)}")
                value = s.choices[value]
            elif hasattr(value, "value") and not isinstance(value, (int, float)):  # NamedSignalValue
                value = value.value
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{info.name}.{s.name}: {value!r} is not a number") from None
        if v != v:
            raise ValueError(f"{info.name}.{s.name}: NaN")
        tol = s.tol
        if v < s.lo - tol or v > s.hi + tol:
            if not clamp:
                unit = f" {s.unit}" if s.unit else ""
                raise ValueError(f"{info.name}.{s.name}: {v:g}{unit} outside [{s.lo:g}, {s.hi:g}]")
            v = min(max(v, s.lo), s.hi)
            self._event("clamped", info, info.frame_id, f"{s.name} clamped to {v:g}", signal=s.name, value=v)
        if s.is_float:
            return v
        r = round((v - s.offset) / s.scale)
        return min(max(r, s.raw_lo), s.raw_hi)  # rounding at the edges

    # ------------------------------------------------------------------ decode
    def decode(self, msg: can.Message) -> Decoded | None:
        """Decode a received frame; never raises. None if the frame must not be used."""
        try:
            return self._decode(msg)
        except Exception as exc:  # last line of defence: report, never propagate
            fid = getattr(msg, "arbitration_id", None)
            self._event("decode_error", None, fid, f"{type(exc).__name__}: {exc}",
                        getattr(msg, "channel", None), getattr(msg, "timestamp", None))
            return None

    def _decode(self, msg: can.Message) -> Decoded | None:
        """decode(): the frame's checks (`_layout_of`: kind, identifier, DLC, CRC), its counter, then its
        values (the compiled unpacker; the general loops where a value is out of range or the layout is not
        an integer one)."""
        self.stats.rx_frames += 1
        info = self._layout_of(msg)
        if info is None:
            return None
        fid, ch, ts, data = msg.arbitration_id, msg.channel, msg.timestamp, msg.data
        fast = info.all_fields
        if fast is not None:           # integer layout (every DBC message): the frame is one little-endian int
            x, raw = int.from_bytes(data, "little"), None
        else:
            try:
                x, raw = 0, info.cmsg.decode(bytes(data), decode_choices=False, scaling=False)
            except Exception as exc:
                self._event("decode_error", info, fid, f"{info.name}: {exc}", ch, ts)
                return None
        events: list[str] = []
        key = (fid, ch)
        self._last_rx[key] = ts
        self._timed_out.discard(key)
        counter = None
        if info.counter is not None:
            if fast is not None:
                start, mask = info.counter_field
                counter = (x >> start) & mask
            else:
                counter = int(raw[info.counter])
            self._check_counter(info, key, counter, events, ch, ts)
        ok = False
        if fast is not None:           # the compiled unpacker (rt/frames/compiled.py): every value in range?
            unpack = self._unpacks.get(info.name)
            if unpack is None:
                unpack = self._unpacks[info.name] = compiled.unpacker(info)
            values, ok = unpack(x)
        if not ok:
            values = (self._values_int(info, x, events, ch, ts) if fast is not None
                      else self._values_raw(info, raw, events, ch, ts))
        st = self.stats
        st.rx_decoded += 1
        if not events:
            st.rx_ok += 1
        return Decoded(info.name, fid, values, ts, ch, info.sender, counter, tuple(events))

    def _layout_of(self, msg: can.Message) -> MessageLayout | None:
        """The layout of a frame that passes the checks before its values (a data frame of classic CAN, a
        known identifier, the DBC length, the right CRC), else None with the event counted."""
        fid, ch, ts = msg.arbitration_id, msg.channel, msg.timestamp
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            kind = "error_frame" if msg.is_error_frame else "remote_frame" if msg.is_remote_frame else "fd_frame"
            text = {"error_frame": "error frame", "remote_frame": f"remote frame 0x{fid:X}",
                    "fd_frame": f"CAN FD frame 0x{fid:X}"}[kind]
            self._event(kind, None, fid, text, ch, ts)
            return None
        info = self._by_id.get((fid, bool(msg.is_extended_id)))
        if info is None:
            st = self.stats
            if msg.is_extended_id:
                self._event("extended_id", None, fid, f"29-bit identifier 0x{fid:08X}", ch, ts)
            else:
                if fid in st.unknown_ids or len(st.unknown_ids) < 4096:
                    st.unknown_ids[fid] = st.unknown_ids.get(fid, 0) + 1
                self._event("unknown_id", None, fid, f"unknown identifier 0x{fid:03X}", ch, ts)
            return None
        self._msg_stats(info.name)["rx"] += 1
        self._sender_stats(info.sender)["rx"] += 1
        data = msg.data
        if msg.dlc != info.length or len(data) != info.length:
            self._event("wrong_dlc", info, fid, f"{info.name}: DLC {msg.dlc} / {len(data)} data bytes, "
                        f"expected {info.length}", ch, ts)
            return None
        if info.crc is not None:
            want = e2e.frame_crc(data, info.crc_byte)
            got = data[info.crc_byte]
            if got != want:
                self._event("bad_crc", info, fid, f"{info.name}: CRC 0x{got:02X}, computed 0x{want:02X}",
                            ch, ts, info.crc, got)
                return None
        return info

    def _values_int(self, info: MessageLayout, x: int, events: list[str], ch, ts) -> dict:
        """Unpack, scale and range-check each signal of an integer layout: the values and their events."""
        values = {}
        for sname, start, mask, sign, s in info.all_fields:
            r = (x >> start) & mask
            if sign and r & sign:
                r -= mask + 1
            v = r if s.integral else r * s.scale + s.offset
            if r < s.raw_lo or r > s.raw_hi:
                self._out_of_range(info, s, v, events, ch, ts)
            values[sname] = v
        return values

    def _values_raw(self, info: MessageLayout, raw: dict, events: list[str], ch, ts) -> dict:
        """cantools' raw values (float, big-endian or multiplexed signals): scaled and range-checked."""
        values = {}
        for sname, r in raw.items():
            s = info.sigs[sname]
            if s.is_float:
                v = float(r)
                if math.isnan(v):
                    events.append("nan")
                    self._event("nan", info, info.frame_id, f"{info.name}.{sname} is NaN", ch, ts, sname, v)
                elif v < s.lo or v > s.hi:
                    self._out_of_range(info, s, v, events, ch, ts, unit=False)
                values[sname] = v
                continue
            v = r if s.integral else r * s.scale + s.offset
            if r < s.raw_lo or r > s.raw_hi:
                self._out_of_range(info, s, v, events, ch, ts)
            values[sname] = v
        return values

    def _out_of_range(self, info: MessageLayout, s: SignalLayout, v, events: list[str], ch, ts,
                      unit: bool = True) -> None:
        events.append("out_of_range")
        value = f"{v:g} {s.unit}" if unit else f"{v:g}"
        self._event("out_of_range", info, info.frame_id, f"{info.name}.{s.name} = {value} outside "
                    f"[{s.lo:g}, {s.hi:g}]", ch, ts, s.name, v)

    def _check_counter(self, info: MessageLayout, key, c: int, events: list[str], ch, ts) -> None:
        verdict = self._rx_counter.check(key, c, info.counter_mod, self.max_delta, info.e2e_sync)
        if verdict is None:
            return
        kind, last, lost = verdict
        if kind == "counter_repeated":
            detail = f"{info.name}: counter {c} repeated"
        elif kind == "counter_skipped":
            detail = f"{info.name}: counter {last} -> {c}, {lost} frame(s) lost"
            self.stats.frames_lost += lost
            self._msg_stats(info.name)["frames_lost"] += lost
            self._sender_stats(info.sender)["frames_lost"] += lost
        elif kind == "counter_resync":
            detail = f"{info.name}: counter {c} in sequence, not used yet (resynchronising after an anomaly)"
        else:
            detail = f"{info.name}: counter {last} -> {c} (older or reordered frame)"
        events.append(kind)
        self._event(kind, info, info.frame_id, detail, ch, ts, info.counter, c)

    # ------------------------------------------------------------------ timeouts, reset
    def check_timeouts(self, now: float, factor: float = 3.0) -> list[str]:
        """Report (once per outage) every message/sender seen before but silent for more than
        `factor` x its GenMsgCycleTime at time `now` (same clock as the frames' timestamps).
        Returns the names of the messages that timed out in this call."""
        out = []
        for key, last in self._last_rx.items():
            if key in self._timed_out:
                continue
            info = self._by_id.get((key[0], False)) or self._by_id.get((key[0], True))
            if info is None or not info.cycle_s:
                continue
            if now - last > factor * info.cycle_s:
                self._timed_out.add(key)
                out.append(info.name)
                self._event("timeout", info, info.frame_id, f"{info.name}: no frame for {now - last:.3f} s "
                            f"(cycle {info.cycle_s * 1000:g} ms)", key[1], now)
        return out

    def reset(self, stats: bool = False) -> None:
        """Forget counter sequences and timing (e.g. after a restart); optionally zero the stats."""
        self._tx_counter.clear()
        self._rx_counter.clear()
        self._last_rx.clear()
        self._timed_out.clear()
        if stats:
            self.stats = CodecStats()


_new_message = can.Message.__new__


def frame(aid: int, extended: bool, data: bytes, dlc: int, timestamp: float, channel: Any) -> can.Message:
    """A classic data frame the codec built (checked: its layout), without Message's argument checks."""
    m = _new_message(can.Message)
    m.timestamp = timestamp
    m.arbitration_id = aid
    m.is_extended_id = extended
    m.is_remote_frame = m.is_error_frame = m.is_fd = m.bitrate_switch = m.error_state_indicator = False
    m.dlc = dlc
    m.data = bytearray(data)
    m.channel = channel
    m.is_rx = True
    return m
