"""Bad input: hypothesis fuzzing of every decode path - plant command decoding (PlantNode.handle),
controller status decoding (ControllerNode.handle / on_clock), telemetry decoding (TelemetryLogger.ingest)
and the Zenoh frame format (split_frames / decode_frame). No exception escapes, and every frame is
counted somewhere (nothing silently lost). Bounded example counts keep this fast."""
from __future__ import annotations

import math

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rt.frames import database
from rt.frames.codec import Codec

DB = database.default_database()
IDS = sorted(m.frame_id for m in DB.messages)
FD_LENGTHS = (12, 16, 20, 24, 32, 48, 64)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                            HealthCheck.too_slow])


@st.composite
def frames(draw):
    """Random frames: known IDs (so the payload checks are reached) or any 11/29-bit ID, DLC 0..8 with
    data of that length or a mismatching one, CAN FD lengths, error/remote frames."""
    kind = draw(st.sampled_from(["known", "known", "known", "any", "ext", "fd", "err", "rtr"]))
    if kind == "ext":
        aid, ext = draw(st.integers(0, 0x1FFFFFFF)), True
    elif kind == "any":
        aid, ext = draw(st.integers(0, 0x7FF)), False
    else:
        aid, ext = draw(st.sampled_from(IDS)), False
    if kind == "fd":
        n = draw(st.sampled_from(FD_LENGTHS))
        data = draw(st.binary(min_size=n, max_size=n))
        return can.Message(arbitration_id=aid, is_extended_id=ext, is_fd=True, data=data, dlc=n, check=False)
    n = draw(st.integers(0, 8))
    data = draw(st.binary(min_size=n, max_size=n))
    dlc = draw(st.one_of(st.just(n), st.integers(0, 8)))
    return can.Message(arbitration_id=aid, is_extended_id=ext, data=data, dlc=dlc, is_error_frame=kind == "err",
                       is_remote_frame=kind == "rtr", timestamp=draw(st.floats(allow_nan=True, allow_infinity=True)),
                       check=False)


def codec_accounts_for_every_frame(c: Codec) -> None:
    s = c.stats
    refused = (s.error_frame + s.remote_frame + s.fd_frame + s.extended_id + s.unknown_id + s.wrong_dlc
               + s.bad_crc + s.decode_error)
    assert s.rx_frames == refused + s.rx_decoded, s


@pytest.fixture(scope="module")
def plant_node():
    from rt.nodes.plant.node import PlantNode
    from rt.config.processes import PlantNodeConfig
    bus = can.Bus(interface="virtual", channel="fuzz-plant")
    node = PlantNode(bus, PlantNodeConfig(mode="realtime", progress=False, control=False))
    yield node
    bus.shutdown()


@SETTINGS
@given(st.lists(frames(), min_size=1, max_size=40))
def test_plant_command_decoding(plant_node, fs):
    n = plant_node
    seen = []
    n.tap = lambda t, m: seen.append(m)
    before = n.codec.stats.rx_frames
    resent0, spoofed0 = n.faults["acks_resent"], n.faults["spoofed"]
    for f in fs:
        n.handle(f)
    n.apply_commands()               # the decoded values must be usable
    n.tap = None
    resent = n.faults["acks_resent"] - resent0      # an acknowledge identical to the previous one: dropped
    spoofed = n.faults["spoofed"] - spoofed0        # the plant's own identifiers: recorded, never decoded
    assert n.codec.stats.rx_frames - before == len(fs) - resent - spoofed
    join_frames = [f for f in fs if f.arbitration_id in n.join.ids and not f.is_extended_id]
    assert len(seen) == len(fs) - len(join_frames) - resent   # every frame reached the tap, but the join's
    codec_accounts_for_every_frame(n.codec)


@SETTINGS
@given(st.data())
def test_plant_valid_crc_random_values(plant_node, data):
    """Frames with a correct CRC (so range and counter checks run) and random raw payload bits."""
    from rt.frames.e2e import crc8_sae_j1850
    n = plant_node
    name = data.draw(st.sampled_from(["Drv1_Cmd", "Drv2_Cmd", "Conv_Cmd", "Chg_Cmd", "Helm_Cmd", "ConvCtrl_Ack"]))
    m = DB.get_message_by_name(name)
    payload = bytearray(data.draw(st.binary(min_size=m.length, max_size=m.length)))
    crc = next(s for s in m.signals if s.name == "CRC")
    b = crc.start // 8
    payload[b] = crc8_sae_j1850(bytes(payload[:b]) + bytes(payload[b + 1:]))
    before = n.codec.stats.bad_crc
    n.handle(can.Message(arbitration_id=m.frame_id, is_extended_id=False, data=bytes(payload), check=False))
    assert n.codec.stats.bad_crc == before
    n.apply_commands()
    n.physics_step()
    o = n.plant.out
    assert math.isfinite(o.grid.v_bus) and math.isfinite(o.battery.soc)
    codec_accounts_for_every_frame(n.codec)


@pytest.fixture(scope="module")
def ctrl_nodes():
    from rt.contract import registry
    from rt.nodes.ctrl.node import ControllerNode
    return [ControllerNode(registry.by_node(n).make_adapter()) for n in ("CONV_CTRL", "CHG_CTRL", "DRV1_CTRL")]


@SETTINGS
@given(st.lists(frames(), min_size=1, max_size=40))
def test_controller_status_decoding(ctrl_nodes, fs):
    from rt.timing import lockstep
    c = Codec()
    for cn in ctrl_nodes:
        s0 = cn.stats.as_dict()
        for f in fs:
            cn.handle(f)
        k = 0 if cn.last_clock is None else cn.last_clock + 1      # the plant's next step
        out = cn.handle(c.encode(lockstep.CLOCK_MESSAGE, lockstep.clock_signals(k, 10.0)))
        for m in out:
            assert c.decode(m) is not None, "controller sent an invalid frame"
        s1 = cn.stats.as_dict()
        taken = s1["rx_frames"] - s0["rx_frames"]
        ignored = s1["ignored"] - s0["ignored"]
        own = s1["own_id_frames"] - s0["own_id_frames"]
        clocks = sum(1 for f in fs if f.arbitration_id == cn._clock_id and not f.is_extended_id
                     and not f.is_error_frame and not f.is_remote_frame)
        syncs = s1["syncs"] - s0["syncs"]
        assert taken + ignored + own + clocks + syncs == len(fs)
        assert cn.last_clock == k and not cn.pending      # the next step applied every buffered frame


@pytest.fixture(scope="module")
def telemetry():
    import rerun as rr  # noqa: F401
    from rt.telemetry.logger import TelemetryLogger
    from rt.telemetry.sinks import new_recording
    rec = new_recording("beips_fuzz")
    rec.memory_recording()
    return TelemetryLogger(rec)


def _finite_ts(m):
    if not math.isfinite(m.timestamp):
        m.timestamp = 0.0
    return m


@SETTINGS
@given(st.lists(frames().map(_finite_ts), min_size=1, max_size=40))
def test_telemetry_decoding(telemetry, fs):
    t = telemetry
    s0 = (t.stats.frames, t.stats.decoded, t.stats.undecodable)
    for f in fs:
        t.ingest(f)
    t.flush()
    d = (t.stats.frames - s0[0], t.stats.decoded - s0[1], t.stats.undecodable - s0[2])
    assert d[0] == len(fs) and d[1] + d[2] == len(fs)


@SETTINGS
@given(st.binary(max_size=200))
def test_zenoh_split_random_bytes(payload):
    from rt.bus.zenoh.wire import MalformedFrame, decode_frame, split_frames
    try:
        parts = split_frames(payload)
    except MalformedFrame:
        return
    assert b"".join(parts) == payload
    for p in parts:
        try:
            decode_frame(p)
        except MalformedFrame:
            pass


@SETTINGS
@given(frames(), st.integers(0, 2**64 - 1), st.integers(0, 2**32 - 1),
       st.floats(allow_nan=True, allow_infinity=True), st.integers(0, 255), st.integers(0, 255))
def test_zenoh_frame_format(msg, sender, seq, ts, flip_at, flip):
    """Round trip of valid frames; NaN timestamps and header corruption raise MalformedFrame only."""
    from rt.bus.zenoh.wire import HEADER, MalformedFrame, decode_frame, encode_frame, split_frames
    try:
        wire = encode_frame(msg, sender, seq, ts)
    except ValueError:
        return
    if math.isnan(ts):
        with pytest.raises(MalformedFrame):
            decode_frame(wire)
        return
    s, q, t, m = decode_frame(wire)
    assert (s, q, m.arbitration_id, bytes(m.data), m.is_fd) == (sender, seq, msg.arbitration_id, bytes(msg.data), msg.is_fd)
    assert split_frames(wire + wire) == [wire, wire]
    bad = bytearray(wire)
    bad[flip_at % len(bad)] ^= flip or 1
    try:
        for p in split_frames(bytes(bad)):
            decode_frame(p)
    except MalformedFrame:
        pass
    with pytest.raises(MalformedFrame):
        decode_frame(wire[:HEADER.size - 1])


def test_plant_skips_nan_signals_without_stopping(plant_node):
    """NaN from the physics (or a fault) never stops the send loop: the frame is skipped and counted."""
    n = plant_node
    orig = n._signals
    n._signals = lambda name: ({**orig(name), "Vdc": float("nan")} if name == "DcBus_Status" else orig(name))
    try:
        e0 = n.faults.get("encode_errors", 0)
        n.send_due(0)
        assert n.faults["encode_errors"] == e0 + 1
        assert "DcBus_Status not sent" in n.fault_log[-1]
    finally:
        n._signals = orig


@pytest.mark.subprocess
def test_bad_cli_options_and_files(tmp_path):
    """Malformed profile / parameter files and bad CLI options: a clear message naming the file/option."""
    import subprocess
    import sys
    from pathlib import Path

    from plant.params import ParameterError, load
    repo = Path(__file__).resolve().parents[3]
    bad = tmp_path / "bad.toml"
    bad.write_text('[battery]\nR0 = 0.1\n')
    with pytest.raises(ParameterError, match=r"bad.toml.*\[battery\] R0"):
        load(bad)
    prof = tmp_path / "prof.csv"
    prof.write_text("t_s,phase\n0,transit\nabc,transit\n")
    r = subprocess.run([sys.executable, "-m", "rt.cli", "plant", "--bus", "virtual:x", "--profile", str(prof),
                        "--no-progress"], capture_output=True, text=True, timeout=60, cwd=repo)
    assert r.returncode == 2 and "prof.csv" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "rt.cli", "plant", "--rate", "fast"], capture_output=True, text=True,
                       timeout=60, cwd=repo)
    assert r.returncode == 2 and "--rate" in r.stderr
    r = subprocess.run([sys.executable, "-m", "rt.cli", "plant", "--bus", "nosuchbus:x", "--no-progress"],
                       capture_output=True, text=True, timeout=60, cwd=repo)
    assert r.returncode == 2 and "nosuchbus" in r.stderr


def test_telemetry_inf_timestamp_loses_nothing(telemetry):
    import warnings
    c = Codec()
    m = c.encode("Batt_Status", {"Vbatt": 600, "Ibatt": 0, "SOC": 0.5, "Temp": 20})
    m.timestamp = float("inf")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        telemetry.ingest(m)
        telemetry.flush()
    assert not [x for x in w if "malformed chunk" in str(x.message)]
