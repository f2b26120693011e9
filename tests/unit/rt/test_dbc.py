"""The CAN databases: thesis Appendix A layout, the HIL extension, cross-checks with canmatrix and cantools.

The DAQ expectations below are written from the thesis (Appendix A, Tables 2, 3, 5, 6, 7, 9 and
PARAMETERS.md section 9), not read back from the DBC.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbc
from helpers_frames import crc8_j1850
from rt.frames import database
from rt.frames.codec import Codec

# ------------------------------------------------------------------------------------------------
# Thesis Appendix A, written out by hand.
# message -> (frame id, DLC (Table 9), sender node, [(signal, start bit, length bits, factor, offset, unit)])
KMH = 1 / 3.6
DAQ_THESIS = {
    # Table 3: J1587 PID 190 speed 2 bytes 0.25 rpm/bit at bit 0; PID 92 load 1 byte 0.5 %/bit at 16;
    # PID 93 torque 1 byte 20 ft-lb/bit at 24; PID 91 throttle 1 byte 0.4 %/bit at 32.
    "Eng1_Signals": (0x100, 5, "MABX_ENG_GW", [
        ("Eng1_Speed", 0, 16, 0.25, 0.0, "rpm"), ("Eng1_Load", 16, 8, 0.5, 0.0, "%"),
        ("Eng1_Trq", 24, 8, 20.0, 0.0, "ft-lb"), ("Eng1_Throt", 32, 8, 0.4, 0.0, "%")]),
    "Eng2_Signals": (0x101, 5, "MABX_ENG_GW", [
        ("Eng2_Speed", 0, 16, 0.25, 0.0, "rpm"), ("Eng2_Load", 16, 8, 0.5, 0.0, "%"),
        ("Eng2_Trq", 24, 8, 20.0, 0.0, "ft-lb"), ("Eng2_Throt", 32, 8, 0.4, 0.0, "%")]),
    # Table 5 with the start bits implied by the 7-byte DLC of Table 9 (0, 16, 32, 40, 48).
    "Thrust1_Signals": (0x200, 7, "ARD_THR1", [
        ("Thrst_Pos_Ref", 0, 16, 0.1, 0.0, "deg"), ("Thrst_Pos_Act", 16, 16, 0.1, 0.0, "deg"),
        ("Thrst_Per", 32, 8, 1.0, 0.0, "%"), ("Prop_Spd", 40, 8, 1.0, 0.0, "%"),
        ("Clutch_Ena", 48, 1, 1.0, 0.0, "")]),
    "Thrust2_Signals": (0x201, 7, "ARD_THR2", [
        ("Thrst_Pos_Ref", 0, 16, 0.1, 0.0, "deg"), ("Thrst_Pos_Act", 16, 16, 0.1, 0.0, "deg"),
        ("Thrst_Per", 32, 8, 1.0, 0.0, "%"), ("Prop_Spd", 40, 8, 1.0, 0.0, "%"),
        ("Clutch_Ena", 48, 1, 1.0, 0.0, "")]),
    # Table 6: 10-bit ADC, 132 W/bit, kW = 27.025 x Vin - 27.025.
    "ElecPower_Signals": (0x300, 2, "ARD_PWR", [("Elec_Pwr_Act", 0, 10, 0.132, -27.025, "kW")]),
    # Table 7: 10-bit lengths (OCR "19"); 0.068 m/s per bit, offset -50 km/h; 0.44 deg/bit, offset -90 deg.
    "Wind_Signals": (0x400, 3, "ARD_WIND", [
        ("Wind_Spd_Act", 0, 10, 0.068, -50 * KMH, "m/s"), ("Wind_Dir_Act", 10, 10, 0.44, -90.0, "deg")]),
}
DAQ_NODES = {"MABX_ENG_GW", "ARD_THR1", "ARD_THR2", "ARD_PWR", "ARD_WIND", "C5_LOGGER"}
HIL_NODES = {"PLANT", "CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL", "HELM", "TELEMETRY"}
CONTROLLERS = ("DRV1_CTRL", "DRV2_CTRL", "CONV_CTRL", "CHG_CTRL")
JOIN_FRAMES = {"Plant_Sync", "Drv1Ctrl_Hello", "Drv2Ctrl_Hello", "ConvCtrl_Hello", "ChgCtrl_Hello"}   # docs/lockstep.md


def _load(path):
    return cantools.database.load_file(str(path), strict=True)


DAQ_DB = _load(dbc.DAQ)
HIL_DB = _load(dbc.HIL)
ALL_NAMES = [m.name for m in DAQ_DB.messages] + [m.name for m in HIL_DB.messages]


@pytest.fixture(scope="module")
def db():
    return database.load_database()


def _worst_case_bits(dlc: int) -> int:
    # independent restatement of the brief's formula for 11-bit frames
    stuffable = 34 + 8 * dlc
    return 47 + 8 * dlc + (stuffable - 1) // 4


# ------------------------------------------------------------------------------------------------ DAQ
def test_daq_messages_match_thesis_appendix_a():
    names = {m.name for m in DAQ_DB.messages}
    assert names == set(DAQ_THESIS)
    for name, (fid, dlc, sender, sigs) in DAQ_THESIS.items():
        m = DAQ_DB.get_message_by_name(name)
        assert m.frame_id == fid and not m.is_extended_frame
        assert m.length == dlc, name
        assert m.cycle_time == 100, name            # Table 9: 10 Hz
        assert m.senders == [sender]
        assert [s.name for s in m.signals] == [s[0] for s in sigs]
        for sname, start, length, factor, offset, unit in sigs:
            s = m.get_signal_by_name(sname)
            assert s.start == start, (name, sname)
            assert s.length == length, (name, sname)
            assert s.byte_order == "little_endian", (name, sname)
            assert s.scale == pytest.approx(factor, rel=1e-9), (name, sname)
            assert s.offset == pytest.approx(offset, abs=1e-3), (name, sname)
            assert (s.unit or "") == unit, (name, sname)
            assert s.receivers == ["C5_LOGGER"]


def test_daq_scalings_reproduce_the_sensor_equations():
    """Factors are the exact 10-bit ADC resolutions (5 V / 1024 counts) of Appendix A's sensor
    equations, rounded as the thesis rounds them; offsets are the equations' intercepts."""
    lsb = 5 / 1024                                          # V per count
    cases = [("ElecPower_Signals", "Elec_Pwr_Act", 27.025 * lsb, -27.025, 5e-4),   # kW = 27.025 Vin - 27.025
             ("Wind_Signals", "Wind_Spd_Act", 50 * lsb / 3.6, -50 / 3.6, 5e-4),  # km/h = 50 Vin - 50
             ("Wind_Signals", "Wind_Dir_Act", 90 * lsb, -90.0, 1e-3)]            # deg = 90 Vin - 90
    for msg, sig, exact, intercept, rounding in cases:
        s = DAQ_DB.get_message_by_name(msg).get_signal_by_name(sig)
        assert abs(s.scale - exact) < rounding, sig
        assert s.offset == pytest.approx(intercept, abs=1e-3), sig
        # 4 mA (1 V, 204.8 counts) is the zero of every 4-20 mA sensor
        assert 204.8 * exact + intercept == pytest.approx(0.0, abs=1e-9)


def test_daq_network_attributes_and_nodes():
    assert {n.name for n in DAQ_DB.nodes} == DAQ_NODES
    assert int(DAQ_DB.dbc.attributes["Baudrate"].value) == 500_000
    assert int(HIL_DB.dbc.attributes["Baudrate"].value) == 500_000
    text = dbc.DAQ.read_text()
    assert "Intel" in text and "little-endian" in text   # byte order stated in a CM_
    # both OCR inconsistencies explained in comments
    assert "0, 16, 24, 32, 40" in text and "0, 16, 32, 40, 48" in text
    assert "19" in DAQ_DB.get_message_by_name("Wind_Signals").comment


# ------------------------------------------------------------------------------------------------ HIL
def test_hil_nodes_and_required_messages():
    assert {n.name for n in HIL_DB.nodes} == HIL_NODES
    required = {"SimClock", "Drv1_Cmd", "Drv2_Cmd", "Conv_Cmd", "Chg_Cmd", "Helm_Cmd", "Helm_ShoreCmd",
                "Drv1_Status", "Drv2_Status", "DcBus_Status", "Conv1_Status", "Conv2_Status", "Batt_Status",
                "Batt_Limits", "Chg_Status", "Vessel_Status", "Hotel_Status", "Plant_Timing", "Plant_Faults",
                "Drv1Ctrl_Ack", "Drv2Ctrl_Ack", "ConvCtrl_Ack", "ChgCtrl_Ack"}
    assert required <= {m.name for m in HIL_DB.messages}
    cycles = {"SimClock": 10, "Drv1_Cmd": 10, "Drv2_Cmd": 10, "Conv_Cmd": 10, "Chg_Cmd": 100,
              "Helm_Cmd": 100, "Drv1_Status": 10, "Drv2_Status": 10, "DcBus_Status": 10,
              "Conv1_Status": 100, "Batt_Status": 20, "Batt_Limits": 100, "Chg_Status": 100,
              "Vessel_Status": 100, "Hotel_Status": 100, "Plant_Timing": 100, "Plant_Faults": 100}
    for name, ms in cycles.items():
        assert HIL_DB.get_message_by_name(name).cycle_time == ms, name
    # one acknowledge per controller, sent by it, carrying a step index as wide as the sim-clock's
    width = HIL_DB.get_message_by_name("SimClock").get_signal_by_name("StepIndex").length
    for node in CONTROLLERS:
        acks = [m for m in HIL_DB.messages if m.name.endswith("_Ack") and m.senders == [node]]
        assert len(acks) == 1, node
        assert acks[0].get_signal_by_name("StepIndex").length == width
        # a controller acknowledges the steps on which it is due: at the period of its command message
        cmd = [m for m in HIL_DB.messages if m.name.endswith("_Cmd") and m.senders == [node]]
        assert acks[0].cycle_time == min(m.cycle_time for m in cmd), node
    assert HIL_DB.get_message_by_name("SimClock").senders == ["PLANT"]


def _rng(msg, sig):
    s = HIL_DB.get_message_by_name(msg).get_signal_by_name(sig)
    return s.minimum, s.maximum, s.scale


@pytest.mark.parametrize("msg,sig,lo,hi,res", [
    ("Chg_Cmd", "IRef", 0, 5000, 1.0),            # 5C rapid charge (Table 29)
    ("Batt_Status", "Ibatt", -5000, 3000, 1.0),   # charge 5C .. discharge 3C (Table 19)
    ("Batt_Limits", "IChgMax", 0, 5000, 1.0),
    ("Drv1_Status", "Torque", -3500, 3500, 5.0),  # peak torque (Table 27)
    ("Drv2_Status", "Torque", -3500, 3500, 5.0),
    ("Drv1_Status", "Speed", -100, 2400, 1.0),    # 0..2250 rpm with slight negative / over-speed
    ("Helm_Cmd", "Drv1SpeedRef", -100, 2400, 1.0),
    ("Helm_Cmd", "Drv2SpeedRef", -100, 2400, 1.0),
    ("Helm_Cmd", "Az1Ref", -180, 180, 0.1),
    ("Helm_Cmd", "Az2Ref", -180, 180, 0.1),
    ("DcBus_Status", "Vdc", 0, 800, 0.1),
    ("Batt_Status", "Vbatt", 0, 800, 0.1),
    ("Chg_Cmd", "VLim", 0, 800, 0.1),
    ("Conv_Cmd", "VdcRef", 0, 800, 0.1),
    ("DcBus_Status", "ConvPower", -1000, 1000, 0.1),
    ("Batt_Status", "SOC", 0, 1, 0.001),
    ("Vessel_Status", "PosNorth", -10000, 10000, 1.0),
    ("Vessel_Status", "PosEast", -10000, 10000, 1.0),
    ("Vessel_Status", "Heading", 0, 359.9, 0.1),
])
def test_hil_resolutions_cover_physical_ranges(msg, sig, lo, hi, res):
    mn, mx, scale = _rng(msg, sig)
    assert mn <= lo and mx >= hi
    assert abs(scale) <= res
    c = Codec()
    assert c.signal_range(msg, sig)[0] <= lo and c.signal_range(msg, sig)[1] >= hi


def test_hil_value_tables():
    def labels(msg, sig):
        return {str(v) for v in HIL_DB.get_message_by_name(msg).get_signal_by_name(sig).choices.values()}
    conv = {"OFF", "BOOST", "BUCK", "FAULT"}
    chg = {"OFF", "CC", "CV", "COMPLETE", "FAULT"}
    assert labels("Conv1_Status", "Mode") == conv == labels("Conv2_Status", "Mode")
    assert labels("DcBus_Status", "Conv1Mode") == conv == labels("DcBus_Status", "Conv2Mode")
    assert labels("Chg_Cmd", "Mode") == chg == labels("Chg_Status", "Mode")
    assert {"TRANSIT", "MANOEUVRING", "BERTH"} <= labels("Vessel_Status", "Phase")
    assert {"OFF", "CURRENT"} <= labels("Drv1_Cmd", "Mode")
    assert {"RAPID", "FULL"} <= labels("Helm_ShoreCmd", "ChargeModeReq")


def test_every_command_has_counter_and_crc():
    text = dbc.HIL.read_text()
    assert "0x1D" in text and "0xFF" in text and "SAE-J1850" in text
    cmds = [m for m in HIL_DB.messages if m.name.endswith(("Cmd", "_Ack"))]
    assert {m.name for m in cmds} == {"Drv1_Cmd", "Drv2_Cmd", "Conv_Cmd", "Chg_Cmd", "Helm_Cmd", "Helm_ShoreCmd",
                                      "Drv1Ctrl_Ack", "Drv2Ctrl_Ack", "ConvCtrl_Ack", "ChgCtrl_Ack"}
    for m in cmds:
        cnt = [s for s in m.signals if database.is_counter_signal(s.name)]
        crc = [s for s in m.signals if database.is_crc_signal(s.name)]
        assert len(cnt) == 1 and cnt[0].length == 4 and not cnt[0].is_signed, m.name
        assert len(crc) == 1 and crc[0].length == 8 and crc[0].start % 8 == 0, m.name
    # every message sent by HELM or a controller is a command, an ack or its lockstep join announcement
    for m in HIL_DB.messages:
        if m.senders[0] != "PLANT":
            assert m in cmds or m.name in JOIN_FRAMES, m.name


def test_priorities():
    hil = {m.name: m.frame_id for m in HIL_DB.messages}
    assert min(hil, key=hil.get) == "SimClock"
    ten_ms_cmds = [m.frame_id for m in HIL_DB.messages if m.name.endswith("_Cmd") and m.cycle_time == 10]
    ten_ms_status = [m.frame_id for m in HIL_DB.messages if m.senders == ["PLANT"] and m.cycle_time
                     and m.name != "SimClock"]
    assert hil["Plant_Sync"] == hil["SimClock"] + 1                 # the protocol frames come first
    assert max(ten_ms_cmds) < min(ten_ms_status)
    # a node's commands outrank its own acknowledge (no overtaking in multi-mailbox controllers)
    for node in CONTROLLERS:
        sent = [m for m in HIL_DB.messages if m.senders == [node]]
        ack = [m.frame_id for m in sent if m.name.endswith("_Ack")][0]
        assert all(m.frame_id < ack for m in sent if m.name.endswith("_Cmd")), node


# ------------------------------------------------------------------------------------------------ both
def test_no_id_collisions_and_standard_ids():
    ids = [m.frame_id for m in DAQ_DB.messages] + [m.frame_id for m in HIL_DB.messages]
    assert len(ids) == len(set(ids))
    assert all(0 <= i <= 0x7FF for i in ids)
    assert {m.frame_id for m in DAQ_DB.messages} == {0x100, 0x101, 0x200, 0x201, 0x300, 0x400}


def test_merged_database_rejects_collisions(tmp_path):
    clash = tmp_path / "clash.dbc"
    clash.write_text(dbc.HIL.read_text().replace("BO_ 16 SimClock", "BO_ 256 SimClock"))
    with pytest.raises(ValueError, match="collides"):
        database.load_database([dbc.DAQ, clash])


def test_every_message_has_sender_cycle_time_and_intel_signals(db):
    assert len(db.messages) == len(ALL_NAMES)
    assert {n.name for n in db.nodes} == DAQ_NODES | HIL_NODES
    for m in db.messages:
        assert m.senders and m.senders[0] in DAQ_NODES | HIL_NODES, m.name
        if m.name in JOIN_FRAMES:                 # event frames of the lockstep join: no cycle time
            assert not m.cycle_time, m.name
            continue
        assert m.cycle_time and m.cycle_time > 0, m.name
        assert database.cycle_time_s(m) == m.cycle_time / 1000
        assert not m.is_extended_frame and not m.is_fd
        for s in m.signals:
            assert s.byte_order == "little_endian", (m.name, s.name)
            assert s.receivers, (m.name, s.name)


def test_min_max_are_representable():
    for m in DAQ_DB.messages + HIL_DB.messages:
        for s in m.signals:
            lo_raw = -(2 ** (s.length - 1)) if s.is_signed else 0
            hi_raw = 2 ** (s.length - 1) - 1 if s.is_signed else 2 ** s.length - 1
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)
            assert s.minimum < s.maximum
            assert lo_raw * s.scale + s.offset <= s.minimum + 1e-9, (m.name, s.name)
            assert hi_raw * s.scale + s.offset >= s.maximum - 1e-9, (m.name, s.name)


def test_node_helpers(db):
    sent = {m.name for m in database.messages_sent_by("PLANT", db)}
    assert "SimClock" in sent and "Drv1_Cmd" not in sent
    assert {m.name for m in database.messages_sent_by("DRV1_CTRL", db)} == {"Drv1_Cmd", "Drv1Ctrl_Ack", "Drv1Ctrl_Hello"}
    rec = {m.name for m in database.messages_received_by("PLANT", db)}
    assert {"Drv1_Cmd", "Conv_Cmd", "Chg_Cmd", "Helm_Cmd", "ChgCtrl_Ack"} <= rec
    assert "SimClock" not in rec
    assert {m.name for m in database.messages_received_by("C5_LOGGER", db)} == set(DAQ_THESIS)
    for m in db.messages:
        assert set(database.senders(m)).isdisjoint(database.receivers(m)), m.name


# ------------------------------------------------------------------------------------------------ load
def test_bus_load_below_40_percent_computed_independently(db):
    import canmatrix.formats
    bits_per_s = 0.0
    for path in dbc.paths():
        for matrix in canmatrix.formats.loadp(str(path)).values():
            for f in matrix.frames:
                assert not f.arbitration_id.extended
                if f.name in JOIN_FRAMES:         # sent only before the first step: no load in a run
                    continue
                bits_per_s += _worst_case_bits(f.size) * 1000.0 / float(f.cycle_time)
    load = bits_per_s / 500_000
    assert load < 0.40
    ours = database.bus_load(db)
    assert ours.total == pytest.approx(load, rel=1e-12)
    assert ours.bitrate == 500_000
    # formula spot checks (standard frames): DLC 0 -> 55 bits, DLC 8 -> 135 bits
    assert database.frame_bits_worst_case(0) == 55 == _worst_case_bits(0)
    assert database.frame_bits_worst_case(8) == 135 == _worst_case_bits(8)
    assert sum(m.load for m in ours.messages) == pytest.approx(ours.total)


# ------------------------------------------------------------------------------------------------ cross-checks
@pytest.mark.parametrize("path", dbc.paths(), ids=lambda p: p.name)
def test_canmatrix_agrees_with_cantools(path):
    import canmatrix.formats
    matrices = canmatrix.formats.loadp(str(path))
    assert len(matrices) == 1
    cm = next(iter(matrices.values()))
    ct = _load(path)
    assert {f.name for f in cm.frames} == {m.name for m in ct.messages}
    assert {e.name for e in cm.ecus} == {n.name for n in ct.nodes}
    assert int(cm.attributes["Baudrate"]) == 500_000
    for f in cm.frames:
        m = ct.get_message_by_name(f.name)
        assert f.arbitration_id.id == m.frame_id
        assert f.size == m.length
        assert int(f.cycle_time) == (m.cycle_time or 0)
        assert list(f.transmitters) == m.senders
        assert {s.name for s in f.signals} == {s.name for s in m.signals}
        for cs in f.signals:
            s = m.get_signal_by_name(cs.name)
            assert cs.start_bit == s.start, (f.name, cs.name)
            assert cs.size == s.length, (f.name, cs.name)
            assert cs.is_little_endian == (s.byte_order == "little_endian")
            assert cs.is_signed == s.is_signed, (f.name, cs.name)
            assert float(cs.factor) == pytest.approx(s.scale, rel=1e-12), (f.name, cs.name)
            assert float(cs.offset) == pytest.approx(s.offset, rel=1e-12, abs=1e-12), (f.name, cs.name)
            assert float(cs.min) == pytest.approx(s.minimum) and float(cs.max) == pytest.approx(s.maximum)
            assert (cs.unit or "") == (s.unit or "")
            assert sorted(cs.receivers) == sorted(s.receivers)
            if s.choices:
                assert {int(k): str(v) for k, v in cs.values.items()} == \
                    {int(k): str(v) for k, v in s.choices.items()}


@pytest.mark.subprocess
@pytest.mark.parametrize("path", dbc.paths(), ids=lambda p: p.name)
def test_cantools_dump_runs(path):
    r = subprocess.run([sys.executable, "-m", "cantools", "dump", str(path)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    ct = _load(path)
    for m in ct.messages:
        assert m.name in r.stdout


# ------------------------------------------------------------------------------------------------ round trips
def _raw_bounds(s):
    """Raw integer range of a signal from its DBC min/max (computed here, not by the codec)."""
    a, b = sorted(((s.minimum - s.offset) / s.scale, (s.maximum - s.offset) / s.scale))
    lo = math.ceil(a - 1e-9)
    hi = math.floor(b + 1e-9)
    bit_lo = -(2 ** (s.length - 1)) if s.is_signed else 0
    bit_hi = 2 ** (s.length - 1) - 1 if s.is_signed else 2 ** s.length - 1
    return max(lo, bit_lo), min(hi, bit_hi)


def _extract_raw(data: bytes, s) -> int:
    """Intel (little-endian) bit extraction, written independently of cantools."""
    word = int.from_bytes(data, "little")
    raw = (word >> s.start) & ((1 << s.length) - 1)
    if s.is_signed and raw >> (s.length - 1):
        raw -= 1 << s.length
    return raw


def _message(name):
    try:
        return HIL_DB.get_message_by_name(name)
    except KeyError:
        return DAQ_DB.get_message_by_name(name)


@pytest.mark.parametrize("name", ALL_NAMES)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_round_trip_every_message(name, data):
    m = _message(name)
    codec = Codec()
    raws, values = {}, {}
    for s in m.signals:
        if database.is_counter_signal(s.name) or database.is_crc_signal(s.name):
            continue
        lo, hi = _raw_bounds(s)
        r = data.draw(st.integers(lo, hi), label=s.name)
        raws[s.name] = r
        values[s.name] = r * s.scale + s.offset
    frame = codec.encode(name, values)
    assert frame.arbitration_id == m.frame_id and not frame.is_extended_id
    assert frame.dlc == m.length == len(frame.data)
    for sname, r in raws.items():
        assert _extract_raw(bytes(frame.data), m.get_signal_by_name(sname)) == r, sname
    crc = [s for s in m.signals if database.is_crc_signal(s.name)]
    if crc:
        b = crc[0].start // 8
        payload = bytes(frame.data[:b]) + bytes(frame.data[b + 1:])
        assert frame.data[b] == crc8_j1850(payload)
    dec = codec.decode(frame)
    assert dec is not None and dec.ok, dec
    assert dec.name == name
    for sname, v in values.items():
        s = m.get_signal_by_name(sname)
        assert dec.signals[sname] == pytest.approx(v, abs=abs(s.scale) * 1e-6), sname
    assert codec.stats.rx_ok == 1 and codec.stats.tx_frames == 1


@pytest.mark.parametrize("name", ALL_NAMES)
def test_round_trip_extremes(name):
    m = _message(name)
    codec = Codec()
    for pick in (0, 1):
        values = {}
        for s in m.signals:
            if database.is_counter_signal(s.name) or database.is_crc_signal(s.name):
                continue
            values[s.name] = (s.minimum, s.maximum)[pick]
        dec = codec.decode(codec.encode(name, values))
        assert dec is not None and dec.ok, (name, pick, dec)
        for k, v in values.items():
            # min/max need not lie on the raw grid: the nearest in-range raw value is within one step
            assert dec.signals[k] == pytest.approx(v, abs=abs(m.get_signal_by_name(k).scale) + 1e-9)


# ------------------------------------------------------------------------------------------------ CLI
def test_cli_summary_and_bus_load(capsys):
    from rt.cli import main
    assert main(["dbc", "--summary"]) == 0
    out = capsys.readouterr().out
    for name in ALL_NAMES:
        assert name in out
    assert "0x010" in out and "0x400" in out
    assert main(["dbc"]) == 0
    assert capsys.readouterr().out == out     # --summary is the default
    assert main(["dbc", "--bus-load", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["bitrate"] == 500_000
    assert 0 < d["total_percent"] < 40
    assert len(d["messages"]) == len(ALL_NAMES)
    assert d["total_percent"] == pytest.approx(sum(r["percent"] for r in d["messages"]))
    assert main(["dbc", "--bus-load"]) == 0
    assert "TOTAL" in capsys.readouterr().out
    assert main(["dbc", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["messages"]
    assert {r["name"] for r in rows} == set(ALL_NAMES)
