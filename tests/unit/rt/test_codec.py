"""The frame codec: CRC-8/SAE-J1850, alive counters, and receive-side checks that count, not raise."""
from __future__ import annotations

import math

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers_frames import crc8_j1850
from rt.frames.codec import Codec
from rt.frames.e2e import crc8_sae_j1850
from rt.frames.results import EVENT_KINDS

DRV = {"IdRef": -78.0, "IqRef": 300.0, "Enable": 1, "Mode": "CURRENT"}
BATT = {"Vbatt": 552.0, "Ibatt": 498.2, "SOC": 0.5, "Temp": 40.0}


class Recorder:
    def __init__(self):
        self.events = []

    def __call__(self, ev):
        self.events.append(ev)

    def kinds(self):
        return [e.kind for e in self.events]


@pytest.fixture
def rec():
    return Recorder()


@pytest.fixture
def codec(rec):
    return Codec(on_event=rec)


# ------------------------------------------------------------------------------------------------ CRC
def test_crc_check_value():
    assert crc8_sae_j1850(b"123456789") == 0x4B           # catalogued check value of CRC-8/SAE-J1850
    assert crc8_sae_j1850(b"") == 0x00                     # init 0xFF xor out 0xFF


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=8))
def test_crc_table_matches_bitwise(data):
    assert crc8_sae_j1850(data) == crc8_j1850(data)


def test_crc_matches_crccheck():
    crc = pytest.importorskip("crccheck.crc")
    for data in (b"123456789", bytes(range(7)), b"\xff" * 7, b"\x00"):
        assert crc8_sae_j1850(data) == crc.Crc8SaeJ1850.calc(data)


# ------------------------------------------------------------------------------------------------ encode
def test_frame_basics(codec):
    f = codec.encode("Drv1_Cmd", DRV)
    assert isinstance(f, can.Message)
    assert not f.is_extended_id and not f.is_fd and not f.is_remote_frame
    db = cantools.database.load_file(__import__("dbc").HIL)
    m = db.get_message_by_name("Drv1_Cmd")
    assert f.arbitration_id == m.frame_id and f.dlc == m.length
    # CRC is the CRC of the other bytes
    crc = m.get_signal_by_name("CRC").start // 8
    assert f.data[crc] == crc8_j1850(bytes(f.data[:crc]) + bytes(f.data[crc + 1:]))
    # labels and numbers encode the same
    assert codec.decode(f).signals["Mode"] == 2 == m.get_signal_by_name("Mode").choice_to_number("CURRENT")


def test_counter_increments_mod_16_per_message(codec):
    seen = [codec.decode(codec.encode("Drv1_Cmd", DRV)).counter for _ in range(40)]
    assert seen == [i % 16 for i in range(40)]
    # another message has its own sequence
    assert codec.decode(codec.encode("Drv2_Cmd", DRV)).counter == 0
    assert codec.decode(codec.encode("Drv1_Cmd", DRV)).counter == 40 % 16
    assert codec.stats.counter_errors == 0 and codec.stats.bad_crc == 0
    assert codec.stats.by_message["Drv1_Cmd"]["tx"] == 41


def test_messages_without_counter(codec):
    d = codec.decode(codec.encode("Batt_Status", BATT))
    assert d.ok and d.counter is None
    assert d["SOC"] == pytest.approx(0.5) and d["Ibatt"] == pytest.approx(498.2, abs=0.05)
    assert not codec.has_counter("Batt_Status") and codec.has_crc("Conv_Cmd")


def test_encode_out_of_range_raises_clearly(codec):
    with pytest.raises(ValueError, match=r"Chg_Cmd\.IRef.*7000.*outside"):
        codec.encode("Chg_Cmd", {"IRef": 7000, "VLim": 630, "ContactorReq": 1, "ChargeComplete": 0,
                                 "Mode": "CC"})
    with pytest.raises(ValueError, match="NaN"):
        codec.encode("Batt_Status", {**BATT, "SOC": math.nan})
    with pytest.raises(ValueError, match="missing"):
        codec.encode("Batt_Status", {"Vbatt": 600})
    with pytest.raises(ValueError, match="unknown signal"):
        codec.encode("Batt_Status", {**BATT, "Bogus": 1})
    with pytest.raises(ValueError, match="unknown message"):
        codec.encode("NoSuchMessage", {})
    with pytest.raises(ValueError, match="not one of"):
        codec.encode("Drv1_Cmd", {**DRV, "Mode": "WARP"})
    assert codec.stats.tx_frames == 0


def test_encode_clamp_counts(codec, rec):
    f = codec.encode("Batt_Status", {**BATT, "SOC": 1.7, "Ibatt": -1e9}, clamp=True)
    d = codec.decode(f)
    assert d.ok
    assert d["SOC"] == pytest.approx(1.0) and d["Ibatt"] == pytest.approx(-6000.0)
    assert codec.stats.clamped == 2 and rec.kinds().count("clamped") == 2
    assert Codec(clamp=True).encode("Batt_Status", {**BATT, "SOC": -3}).data  # constructor default
    with pytest.raises(ValueError):
        codec.encode("Batt_Status", {**BATT, "SOC": math.nan}, clamp=True)


# ------------------------------------------------------------------------------------------------ receive
def test_crc_detects_every_single_bit_flip(codec, rec):
    f = codec.encode("Conv_Cmd", {"VdcRef": 750, "IBattChgLim": 3000, "IBattDisLim": 3000,
                                  "Conv1Enable": 1, "Conv2Enable": 0})
    n = 0
    for bit in range(8 * f.dlc):
        bad = bytearray(f.data)
        bad[bit // 8] ^= 1 << (bit % 8)
        g = can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, data=bytes(bad))
        assert codec.decode(g) is None
        n += 1
    assert codec.stats.bad_crc == n == 64
    assert codec.stats.by_message["Conv_Cmd"]["bad_crc"] == 64
    assert codec.stats.by_sender["CONV_CTRL"]["bad_crc"] == 64
    assert rec.kinds() == ["bad_crc"] * 64
    assert rec.events[0].message == "Conv_Cmd" and rec.events[0].frame_id == f.arbitration_id
    # the good frame still decodes: a bad frame does not disturb the counter state
    assert codec.decode(f).ok


def test_repeated_counter(codec, rec):
    f = codec.encode("Drv1_Cmd", DRV)
    assert codec.decode(f).ok
    d = codec.decode(f)
    assert d is not None and not d.ok and not d.fresh and d.events == ("counter_repeated",)
    assert codec.stats.counter_repeated == 1 and rec.kinds() == ["counter_repeated"]


def test_skipped_counter_counts_lost_frames(codec):
    frames = [codec.encode("Drv1_Cmd", DRV) for _ in range(7)]
    codec.decode(frames[0])
    d = codec.decode(frames[2])               # 1 lost
    assert d.events == ("counter_skipped",) and d.fresh
    assert codec.stats.counter_skipped == 1 and codec.stats.frames_lost == 1
    d = codec.decode(frames[6])               # 3, 4, 5 lost
    assert d.events == ("counter_skipped",)
    assert codec.stats.counter_skipped == 2 and codec.stats.frames_lost == 4
    assert codec.stats.by_message["Drv1_Cmd"]["frames_lost"] == 4


def test_stale_counter_and_resync(codec):
    frames = [codec.encode("Drv1_Cmd", DRV) for _ in range(4)]
    codec.decode(frames[2])
    codec.decode(frames[3])
    d = codec.decode(frames[1])               # an older frame arrives late
    assert d.events == ("counter_stale",) and not d.fresh
    assert codec.stats.counter_stale == 1
    # sender restarts at 0: one stale frame, then the new sequence is followed; it is used again after
    # E2ESyncCount frames in sequence
    restarted = Codec()
    n_sync = _sync_count("Drv1_Cmd")
    new = [restarted.encode("Drv1_Cmd", DRV) for _ in range(n_sync + 3)]
    for _ in range(6):
        codec.decode(codec.encode("Drv1_Cmd", DRV))
    before = codec.stats.counter_errors
    codec.decode(new[0])
    kinds = [codec.decode(f).events for f in new[1:]]
    assert kinds == [("counter_resync",)] * n_sync + [()] * 2
    assert codec.stats.counter_errors - before <= 1


def _sync_count(message: str) -> int:
    """E2ESyncCount of a message read from the DBC text with cantools (the message's own attribute, else
    the attribute's default)."""
    import cantools

    import dbc
    db = cantools.database.load_file(str(dbc.HIL))
    attrs = db.get_message_by_name(message).dbc.attributes
    if "E2ESyncCount" in attrs:
        return int(attrs["E2ESyncCount"].value)
    return int(db.dbc.attribute_definitions["E2ESyncCount"].default_value)


def test_after_a_counter_jump_the_stream_is_used_only_after_n_good_counters(codec):
    """AUTOSAR-E2E-like: a jump (an impostor's frame with a valid CRC, or lost frames) is followed by
    E2ESyncCount in-sequence frames that are counted and not used."""
    n_sync = _sync_count("Conv_Cmd")
    assert n_sync >= 1
    sender = Codec()
    cmd = {"VdcRef": 745.0, "IBattChgLim": 1000.0, "IBattDisLim": 1000.0, "Conv1Enable": 1, "Conv2Enable": 0}
    genuine = [sender.encode("Conv_Cmd", cmd) for _ in range(6 + n_sync)]
    for f in genuine[:3]:
        assert codec.decode(f).ok
    impostor = Codec()
    for _ in range(9):                              # its counter is at 8: a jump of 6 from the genuine 2
        bad = impostor.encode("Conv_Cmd", {**cmd, "VdcRef": 0.0})
    d = codec.decode(bad)
    assert not d.ok and d.events == ("counter_skipped",)
    used = [codec.decode(f).ok for f in genuine[3:]]   # 3 is stale after the impostor's 8 ...
    assert used == [False] * (1 + n_sync) + [True] * 2
    assert codec.stats.counter_resync == n_sync


def test_e2e_sync_can_be_set_by_the_node(codec):
    c = Codec(e2e_sync=0)
    sender = Codec()
    frames = [sender.encode("Drv1_Cmd", DRV) for _ in range(4)]
    c.decode(frames[0])
    assert c.decode(frames[2]).events == ("counter_skipped",)
    assert c.decode(frames[3]).ok


def test_counters_are_tracked_per_sender_channel(codec):
    a, b = Codec(), Codec()
    for _ in range(3):
        fa, fb = a.encode("Drv1_Cmd", DRV, channel="busA"), b.encode("Drv1_Cmd", DRV, channel="busB")
        assert codec.decode(fa).ok and codec.decode(fb).ok   # same counters, different senders
    assert codec.stats.counter_errors == 0


def test_unknown_id(codec, rec):
    assert codec.decode(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x00")) is None
    assert codec.decode(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x01")) is None
    assert codec.stats.unknown_id == 2 and codec.stats.unknown_ids == {0x7FF: 2}
    assert rec.kinds() == ["unknown_id", "unknown_id"] and rec.events[0].message is None


def test_wrong_dlc(codec, rec):
    f = codec.encode("Batt_Status", BATT)
    short = can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, data=bytes(f.data[:-1]))
    long_ = can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, data=bytes(f.data) + b"\0")
    assert codec.decode(short) is None and codec.decode(long_) is None
    assert codec.stats.wrong_dlc == 2 and codec.stats.by_message["Batt_Status"]["wrong_dlc"] == 2
    assert rec.kinds() == ["wrong_dlc"] * 2


def test_bad_frame_types(codec, rec):
    f = codec.encode("Batt_Status", BATT)
    ext = can.Message(arbitration_id=f.arbitration_id, is_extended_id=True, data=f.data)
    fd = can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, is_fd=True, data=f.data)
    rtr = can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, is_remote_frame=True, dlc=f.dlc)
    err = can.Message(arbitration_id=0, is_error_frame=True)
    assert all(codec.decode(x) is None for x in (ext, fd, rtr, err))
    assert rec.kinds() == ["extended_id", "fd_frame", "remote_frame", "error_frame"]
    s = codec.stats
    assert (s.extended_id, s.fd_frame, s.remote_frame, s.error_frame) == (1, 1, 1, 1)
    assert s.frame_type_errors == 4 and s.rx_frames == 4 and s.rx_decoded == 0


def _set_raw(data: bytes, start: int, length: int, raw: int) -> bytes:
    word = int.from_bytes(data, "little")
    mask = ((1 << length) - 1) << start
    word = (word & ~mask) | ((raw & ((1 << length) - 1)) << start)
    return word.to_bytes(len(data), "little")


def test_out_of_range_on_receive(codec, rec):
    db = cantools.database.load_file(__import__("dbc").HIL)
    m = db.get_message_by_name("Batt_Status")
    soc = m.get_signal_by_name("SOC")
    f = codec.encode("Batt_Status", BATT)
    data = _set_raw(bytes(f.data), soc.start, soc.length, (1 << soc.length) - 1)   # 1.6383 > max 1
    d = codec.decode(can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, data=data))
    assert d is not None and d.events == ("out_of_range",)
    assert d["SOC"] == pytest.approx(((1 << soc.length) - 1) * soc.scale)
    assert codec.stats.out_of_range == 1 and rec.events[-1].signal == "SOC"
    # an enum value with no meaning (Drv1_Cmd.Mode = 7, max 3) on a frame with a valid CRC
    sender = Codec()
    g = sender.encode("Drv1_Cmd", DRV)
    mode = db.get_message_by_name("Drv1_Cmd").get_signal_by_name("Mode")
    data = bytearray(_set_raw(bytes(g.data), mode.start, mode.length, 7))
    data[5] = crc8_sae_j1850(bytes(data[:5]))
    d = codec.decode(can.Message(arbitration_id=g.arbitration_id, is_extended_id=False, data=bytes(data)))
    assert d.events == ("out_of_range",) and d["Mode"] == 7
    assert codec.stats.out_of_range == 2


FLOAT_DBC = """VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 1 Flt: 4 A
 SG_ X : 0|32@1- (1,0) [-1000|1000] "" B
SIG_VALTYPE_ 1 X : 1;
"""


def test_nan_and_float_range_reported():
    db = cantools.database.Database()
    db.add_dbc_string(FLOAT_DBC)
    rec = Recorder()
    c = Codec(db, on_event=rec)
    import struct
    for x, kind in ((math.nan, "nan"), (5e3, "out_of_range"), (12.5, None)):
        d = c.decode(can.Message(arbitration_id=1, is_extended_id=False, data=struct.pack("<f", x)))
        assert d is not None
        assert d.events == ((kind,) if kind else ())
    assert c.stats.nan == 1 and c.stats.out_of_range == 1 and c.stats.rx_ok == 1
    assert c.decode(c.encode("Flt", {"X": -2.5}))["X"] == -2.5


def test_callback_exceptions_are_swallowed():
    def boom(ev):
        raise RuntimeError("callback bug")
    c = Codec(on_event=boom)
    assert c.decode(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"")) is None
    assert c.stats.unknown_id == 1 and c.stats.callback_error == 1


def test_timeouts():
    rec = Recorder()
    c = Codec(on_event=rec)
    f = c.encode("Drv1_Cmd", DRV, timestamp=1.000)
    c.decode(f)
    assert c.check_timeouts(1.025) == []                     # 2.5 cycles of 10 ms
    assert c.check_timeouts(1.035) == ["Drv1_Cmd"]           # > 3 cycles
    assert c.check_timeouts(1.500) == []                     # reported once per outage
    g = c.encode("Drv1_Cmd", DRV, timestamp=1.6)
    c.decode(g)
    assert c.check_timeouts(1.7) == ["Drv1_Cmd"]
    assert c.stats.timeout == 2 and rec.kinds().count("timeout") == 2


@settings(max_examples=300, deadline=None)
@given(fid=st.integers(0, 0x7FF), data=st.binary(max_size=8), ext=st.booleans(), fd=st.booleans(),
       rtr=st.booleans(), err=st.booleans())
def test_decode_never_raises(fid, data, ext, fd, rtr, err):
    c = Codec()
    msg = can.Message(arbitration_id=fid, is_extended_id=ext, is_fd=fd, is_remote_frame=rtr and not fd,
                      is_error_frame=err, data=data, check=False)
    c.decode(msg)
    c.decode(object())                                        # not even a frame: counted, not raised
    s = c.stats
    assert s.decode_error >= 1
    assert sum(getattr(s, k) for k in EVENT_KINDS) >= 1 or s.rx_decoded == 1


def test_stats_dict():
    c = Codec()
    c.decode(c.encode("SimClock", {"StepIndex": 12, "SimTime": 0.12}))
    d = c.stats.as_dict()
    assert d["rx_ok"] == 1 and d["tx_frames"] == 1 and d["by_message"]["SimClock"]["rx"] == 1
    assert d["by_sender"]["PLANT"]["tx"] == 1
    c.reset(stats=True)
    assert c.stats.rx_frames == 0


# ---------------------------------------------------------------------------------------------------
# the integer fast path (one little-endian int per frame) against cantools' own encode/decode
def _raw_strategy(m):
    parts = {}
    for s in m.signals:
        lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
        parts[s.name] = st.integers(lo, hi)
    return st.fixed_dictionaries(parts)


_DB = Codec().db
_MSGS = [m for m in _DB.messages]


def test_every_dbc_message_uses_the_fast_path():
    """The layout check accepts the whole DBC set (all integer Intel signals, no multiplexing): otherwise
    the cantools fallback runs - still right, but the lockstep budget assumes the fast path."""
    c = Codec()
    slow = [m.name for m in _DB.messages if c._info(m.name).fields is None]  # noqa: SLF001
    assert not slow


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_fast_pack_and_unpack_match_cantools(data):
    m = data.draw(st.sampled_from(_MSGS))
    raw = data.draw(_raw_strategy(m))
    want = m.encode(raw, scaling=False, padding=False, strict=False)
    info = Codec()._info(m.name)  # noqa: SLF001
    x = 0
    for name, start, mask, _ in info.fields:
        x |= (raw[name] & mask) << start
    assert x.to_bytes(m.length, "little") == want
    # decode through the codec (raw values come back scaled; compare against cantools' scaled decode)
    c = Codec()
    frame = bytearray(want)
    if info.crc is not None:     # a right CRC so that the codec decodes the frame
        frame[info.crc_byte] = crc8_sae_j1850(bytes(frame[:info.crc_byte]) + bytes(frame[info.crc_byte + 1:]))
    msg = can.Message(arbitration_id=m.frame_id, is_extended_id=m.is_extended_frame, data=bytes(frame),
                      dlc=m.length)
    d = c._decode(msg)  # noqa: SLF001
    assert d is not None
    ref = m.decode(bytes(frame), decode_choices=False, scaling=True)
    assert set(ref) == set(d.signals)
    for k, v in ref.items():
        assert d.signals[k] == pytest.approx(v, rel=1e-12, abs=1e-12), (m.name, k)


def _phys_strategy(m, special):
    """Physical values of every signal but Counter/CRC: raw integers inside the DBC [min, max], scaled."""
    parts = {}
    for s in m.signals:
        if s.name in special:
            continue
        lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
        a = (s.minimum - s.offset) / s.scale if s.minimum is not None else lo
        b = (s.maximum - s.offset) / s.scale if s.maximum is not None else hi
        a, b = sorted((a, b))
        parts[s.name] = st.integers(max(lo, math.ceil(a - 1e-9)), min(hi, math.floor(b + 1e-9))).map(
            lambda r, s=s: r * s.scale + s.offset if (s.scale, s.offset) != (1, 0) else r)
    return st.fixed_dictionaries(parts)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_encode_matches_cantools_and_its_own_checked_path(data):
    """Codec.encode of physical values (the one-pass path taken when exactly the user signals are given)
    gives cantools' frame for the same values, with counter 0 and the CRC filled in; and the checked path
    (taken when Counter is supplied explicitly) gives the same bytes."""
    m = data.draw(st.sampled_from(_MSGS))
    c = Codec()
    info = c._info(m.name)  # noqa: SLF001
    special = {n for n in (info.counter, info.crc) if n is not None}
    phys = data.draw(_phys_strategy(m, special))
    got = c.encode(m.name, phys)
    raw = {s.name: (0 if s.name in special else round((phys[s.name] - s.offset) / s.scale)) for s in m.signals}
    want = bytearray(m.encode(raw, scaling=False, padding=False, strict=False))
    if info.crc is not None:
        want[info.crc_byte] = crc8_j1850(bytes(want[:info.crc_byte]) + bytes(want[info.crc_byte + 1:]))
    assert bytes(got.data) == bytes(want), m.name
    assert (got.arbitration_id, got.dlc, got.is_extended_id) == (m.frame_id, m.length, False)
    if info.counter is not None:
        again = Codec().encode(m.name, {**phys, info.counter: 0})
        assert bytes(again.data) == bytes(want)


def test_encode_fast_path_keeps_labels_clamping_and_errors(codec, rec):
    """Values the one-pass encode does not handle itself still behave as documented: VAL_ labels and
    bools (same frame as their numbers), clamping (counted), NaN and out-of-range errors."""
    db = cantools.database.load_file(__import__("dbc").HIL)
    mode = {str(v): k for k, v in db.get_message_by_name("Drv1_Cmd").get_signal_by_name("Mode").choices.items()}
    by_label = Codec().encode("Drv1_Cmd", {**DRV, "Enable": True})
    by_number = Codec().encode("Drv1_Cmd", {**DRV, "Mode": mode["CURRENT"], "Enable": 1})
    assert bytes(by_label.data) == bytes(by_number.data)
    assert db.decode_message("Drv1_Cmd", bytes(by_label.data), decode_choices=False)["Mode"] == mode["CURRENT"]
    codec.encode("Drv1_Cmd", {**DRV, "IqRef": 1e9}, clamp=True)
    assert rec.kinds() == ["clamped"] and codec.stats.clamped == 1
    with pytest.raises(ValueError, match="NaN"):
        codec.encode("Drv1_Cmd", {**DRV, "IqRef": float("nan")})
    with pytest.raises(ValueError, match="outside"):
        codec.encode("Drv1_Cmd", {**DRV, "IqRef": 1e9})


def test_the_compiled_pack_and_unpack_give_the_general_paths_bits_and_values():
    """rt/frames/compiled.py: for every message of both DBC files, random in-range signal values packed by the
    compiled function and by the general loop give the same frame, and the compiled unpacker the same values
    as the loop (the expressions of the layout, written out)."""
    import random
    from rt.frames import compiled
    rng = random.Random(7)
    a, b = Codec(), Codec()
    for info in a._by_name.values():                       # noqa: SLF001 - the codec's layouts
        if info.user_fields is None:
            continue
        for _ in range(20):
            sig = {}
            for name, _, _, _, s in info.user_fields:
                r = rng.randint(int(s.raw_lo), int(s.raw_hi))
                sig[name] = r if s.integral else r * s.scale + s.offset
            fa = a._encode_compiled(info, sig, False, 0.0, None)    # noqa: SLF001
            fb = b._encode_fast(info, sig, False, 0.0, None)        # noqa: SLF001
            assert bytes(fa.data) == bytes(fb.data), info.name
            x = int.from_bytes(bytes(fa.data), "little")
            values, ok = compiled.unpacker(info)(x)
            loop = {}
            for name, start, mask, sign, s in info.all_fields:
                r = (x >> start) & mask
                if sign and r & sign:
                    r -= mask + 1
                loop[name] = r if s.integral else r * s.scale + s.offset
            assert ok and values == loop, info.name
