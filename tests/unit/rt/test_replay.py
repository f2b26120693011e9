"""`beips replay` on small synthetic DAQ logs (frames built with cantools from dbc/klitsa_daq.dbc): what a
log's health report counts, what is refused, the logged power against an independent computation, the
phase detection, the GPS readers. The replay of a real bench recording is in
tests/integration/test_bench_sil.py."""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

import dbc
from rt.offline.replay.daqlog import DaqLogError, read_daq_log
from rt.offline.replay.gps import GpsError, read_track, write_nmea

REPO = Path(__file__).resolve().parents[3]
DB = cantools.database.load_file(str(dbc.DAQ))
T0 = 1_797_000_000.0          # epoch seconds (the bench's logs are dated)
FTLBF_NM = 1.3558179483314004  # independent of the code's constant: NIST SP 811, 1 lbf ft = 1.355818 N m


def frames(seconds=60.0, *, rpm=1200.0, trq_ftlb=1000.0, az=180.0, hotel_kw=12.0, skip=(), drop=(), mutate=None):
    """DAQ frames at 10 Hz: constant engine speed/torque, thrusters at `az`. `skip`: message names left out;
    `drop`: (t0, t1) spans without frames; `mutate(name, t, raw dict)` may change raw values."""
    out = []
    n = int(round(seconds * 10))
    for k in range(n):
        t = k * 0.1
        if any(a <= t < b for a, b in drop):
            continue
        n_t = rpm(t) if callable(rpm) else rpm
        a_t = az(t) if callable(az) else az
        sig = {
            "Eng1_Signals": {"Eng1_Speed": n_t, "Eng1_Load": 40, "Eng1_Trq": trq_ftlb, "Eng1_Throt": 50},
            "Eng2_Signals": {"Eng2_Speed": n_t, "Eng2_Load": 40, "Eng2_Trq": trq_ftlb, "Eng2_Throt": 50},
            "Thrust1_Signals": {"Thrst_Pos_Ref": a_t, "Thrst_Pos_Act": a_t, "Thrst_Per": 50, "Prop_Spd": 60, "Clutch_Ena": 1},
            "Thrust2_Signals": {"Thrst_Pos_Ref": a_t, "Thrst_Pos_Act": a_t, "Thrst_Per": 50, "Prop_Spd": 60, "Clutch_Ena": 1},
            "ElecPower_Signals": {"Elec_Pwr_Act": hotel_kw},
        }
        for name, vals in sig.items():
            if name in skip:
                continue
            m = DB.get_message_by_name(name)
            data = m.encode(vals)
            if mutate:
                raw = m.decode(data, scaling=False, decode_choices=False)
                if mutate(name, t, raw):
                    data = m.encode(raw, scaling=False, strict=False)
            out.append(can.Message(timestamp=T0 + t, arbitration_id=m.frame_id, is_extended_id=False, data=data))
    return out


def write_log(path: Path, msgs) -> Path:
    with can.Logger(str(path)) as w:
        for m in msgs:
            w.on_message_received(m)
    return path


def test_logged_power_is_engine_torque_times_speed(tmp_path):
    from rt.offline.replay.profile import build_profile
    from plant.params import load
    log = read_daq_log(write_log(tmp_path / "c.log", frames(30.0)))
    _, info = build_profile(log, None, params=load("klitsa"))
    p_kw = 1000 * FTLBF_NM * 1200 * 2 * math.pi / 60 / 1e3          # 170.4 kW
    assert np.allclose(info.grid["p_exp_kw_1"], p_kw, rtol=1e-6)
    assert info.dynamics == "1dof"


@pytest.mark.parametrize("suffix", [".log", ".blf", ".asc"])
def test_log_formats_read_alike(tmp_path, suffix):
    log = read_daq_log(write_log(tmp_path / f"d{suffix}", frames(5.0)))
    assert log.messages["Eng1_Signals"].frames == 50
    t, v = log.series["Eng1_Signals.Eng1_Speed"]
    assert len(t) == 50 and np.allclose(v, 1200.0)
    assert log.duration == pytest.approx(4.9, abs=1e-3)


def test_gaps_out_of_order_and_invalid_values_are_counted(tmp_path):
    def mutate(name, t, raw):
        if name == "Eng1_Signals" and 10.0 <= t < 11.0:
            raw["Eng1_Trq"] = 255                   # J1939-style "not available"
            return True
        if name == "ElecPower_Signals" and t < 2.0:
            raw["Elec_Pwr_Act"] = 100               # under 3.6 mA: sensor fault
            return True
        return False
    msgs = frames(30.0, drop=[(20.0, 23.0)], mutate=mutate)
    i = next(k for k, m in enumerate(msgs) if m.arbitration_id == 0x200 and m.timestamp > T0 + 5)
    msgs[i].timestamp -= 0.35                         # one Thrust1 frame stamped before its predecessors
    log = read_daq_log(write_log(tmp_path / "bad.log", msgs))
    h = {n: m.as_dict() for n, m in log.messages.items()}
    assert h["Eng1_Signals"]["gaps"] == 1 and h["Eng1_Signals"]["gap_s"] == pytest.approx(3.1, abs=0.01)
    assert h["Eng1_Signals"]["invalid_values"] == {"Eng1_Trq": 10}
    assert h["ElecPower_Signals"]["invalid_values"] == {"Elec_Pwr_Act": 20}
    assert h["Thrust1_Signals"]["out_of_order"] == 1
    t, _ = log.series["Thrust1_Signals.Thrst_Pos_Act"]
    assert np.all(np.diff(t) >= 0)
    t, _ = log.series["Eng1_Signals.Eng1_Trq"]
    assert len(t) == 300 - 30 - 10


def test_frames_of_other_layouts_and_wrong_lengths_are_counted(tmp_path):
    msgs = frames(5.0)
    msgs += [can.Message(timestamp=T0 + 1, arbitration_id=0x7FF, is_extended_id=False, data=b"\x01"),
             can.Message(timestamp=T0 + 1, arbitration_id=0x100, is_extended_id=False, data=b"\x00\x01")]
    msgs.sort(key=lambda m: m.timestamp)
    log = read_daq_log(write_log(tmp_path / "o.log", msgs))
    assert log.other_frames == 1 and log.other_ids == {0x7FF: 1}
    assert log.messages["Eng1_Signals"].wrong_dlc == 1


@pytest.mark.parametrize("case, expect", [
    ("no_thrust2", "Thrust2_Signals frames: none in the log"),
    ("other_layout", "no frame of the DAQ layout"),
    ("wrong_dlc", "had the wrong length"),
    ("empty", "the file is empty"),
])
def test_unusable_logs_are_refused_with_the_reason(tmp_path, case, expect):
    if case == "no_thrust2":
        msgs = frames(5.0, skip=("Thrust2_Signals",))
    elif case == "other_layout":
        msgs = [can.Message(timestamp=T0 + k, arbitration_id=0x42, is_extended_id=False, data=bytes(8)) for k in range(5)]
    elif case == "wrong_dlc":
        msgs = [m if m.arbitration_id != 0x101 else can.Message(timestamp=m.timestamp, arbitration_id=0x101,
                is_extended_id=False, data=bytes(8)) for m in frames(3.0)]
    else:
        msgs = []
    with pytest.raises(DaqLogError, match=expect):
        read_daq_log(write_log(tmp_path / "u.log", msgs))


def test_unreadable_files_are_refused(tmp_path):
    bad = tmp_path / "junk.blf"
    bad.write_bytes(b"this is not a BLF file at all" * 10)
    with pytest.raises(DaqLogError, match="junk.blf"):
        read_daq_log(bad)
    odd = tmp_path / "log.xyz"
    odd.write_text("x")
    with pytest.raises(DaqLogError, match="log.xyz"):
        read_daq_log(odd)


def test_phases_from_speed_and_engine_plateau():
    """A crossing built by hand: 30 s at the berth, accelerate to a 1400 rpm plateau, ramp down at t = 200 s
    to 900 rpm, manoeuvre, berth again from t = 300 s."""
    from rt.offline.replay.profile import _runs, _transit_end, detect_berths
    t = np.arange(0, 400, 0.1)
    rpm = np.where(t < 30, 650, np.where(t < 60, 650 + (t - 30) / 30 * 750, np.where(t < 200, 1400, 900)))
    rpm = np.where(t >= 300, 650, rpm)
    eng = np.vstack([rpm, rpm])
    speed = np.where((t < 30) | (t >= 300), 0.0, 3.0)
    berth = detect_berths(t, speed, eng, 650.0)
    runs = _runs(berth)
    assert [(t[a], t[b - 1]) for a, b in runs] == [(0.0, pytest.approx(29.9)), (300.0, pytest.approx(399.9))]
    a, b = _runs(~berth)[0]
    end = a + _transit_end(eng[:, a:b], 0.1)
    assert t[end] == pytest.approx(200.0)
    # without a track the berths come from idle engines (at least 45 s): the first 30 s are not a berth
    berth_idle = detect_berths(t, None, eng, 650.0)
    assert not berth_idle[:300].any() and berth_idle[3000:].all()


def test_direction_of_travel_from_thrust(tmp_path):
    """The DAQ has no heading: with a GPS speed the sign of surge is the thrust direction (azimuth 180 deg
    pushes toward +x, 0 deg toward -x, plant/thruster.py)."""
    from rt.offline.replay.profile import build_profile
    from plant.params import load
    for az, sign in ((180.0, 1.0), (0.0, -1.0)):
        log = read_daq_log(write_log(tmp_path / f"az{az:g}.log", frames(40.0, az=az)))
        csv = tmp_path / "trk.csv"
        csv.write_text("t_s,sog_knots\n0,0\n5,5\n40,5\n")
        prof, info = build_profile(log, read_track(csv), params=load("klitsa"))
        u = np.asarray(prof.columns["surge_u_m_s"])
        assert info.dynamics == "prescribed"
        assert u[-1] == pytest.approx(sign * 5 * 1852 / 3600, rel=1e-6)


def test_nmea_track_counts_bad_sentences(tmp_path):
    p = write_nmea(tmp_path / "t.nmea", [T0, T0 + 0.5, T0 + 1.0], [48.65] * 3, [-123.55] * 3, [1.0, 2.0, 3.0],
                   [90.0] * 3)
    good = p.read_bytes()
    lines = good.splitlines(keepends=True)
    broken = lines[0][:-4] + b"00\r\n"                      # wrong checksum
    body = lines[1][1:lines[1].index(b"*")].replace(b",A,", b",V,", 1)     # status V: no fix
    cks = 0
    for c in body:
        cks ^= c
    nofix = b"$" + body + f"*{cks:02X}\r\n".encode()
    p.write_bytes(good + broken + b"garbage\r\n")
    trk = read_track(p)
    assert len(trk.t) == 3 and trk.absolute
    assert np.allclose(trk.speed_m_s, [1.0, 2.0, 3.0], atol=1e-3)
    assert trk.bad.get("unparsable") == 2
    p.write_bytes(good + nofix)
    trk = read_track(p)
    assert trk.bad == {"no_fix": 1} and len(trk.t) == 3


def test_track_errors(tmp_path):
    with pytest.raises(GpsError, match="no such file"):
        read_track(tmp_path / "none.nmea")
    f = tmp_path / "t.csv"
    f.write_text("time,speed\n0,1\n")
    with pytest.raises(GpsError, match="needs a time column"):
        read_track(f)
    f = tmp_path / "t.kml"
    f.write_text("<kml/>")
    with pytest.raises(GpsError, match="unknown track format"):
        read_track(f)


def _beips(*args):
    return subprocess.run([sys.executable, "-m", "rt.cli", "replay", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.subprocess
def test_cli_bad_input_is_one_line_exit_2(tmp_path):
    log = write_log(tmp_path / "s.log", frames(3.0, skip=("Eng2_Signals",)))
    fifo = tmp_path / "fifo.log"          # a reader would block on it: refused before it is opened
    os.mkfifo(fifo)
    for args, text in ((["nope.log"], "no such file"), ([str(log), "--dt", "0"], "--dt"),
                       ([str(log), "--gps", "none.csv"], "--gps"),
                       ([str(fifo), "--gps", "none.csv"], "not a regular file"),
                       ([str(log), "--gps", str(fifo)], "not a regular file"),
                       ([str(log), "--out", str(tmp_path / "o")], "Eng2_Signals")):
        r = _beips(*args)
        assert r.returncode == 2, (args, r.stderr)
        err = [ln for ln in r.stderr.splitlines() if not ln.startswith("beips replay: reading")]
        assert len(err) == 1 and text in err[0] and "Traceback" not in r.stderr, (args, r.stderr)


@pytest.mark.subprocess
def test_cli_replays_a_short_log(tmp_path):
    """60 s at a constant 1200 rpm in the open (no track: the hull model computes the speed); the report
    names every phase it found and the logged energy is torque x speed x time."""
    log = write_log(tmp_path / "run.blf", frames(60.0))
    r = _beips(str(log), "--out", str(tmp_path / "out"), "--no-plot")
    assert r.returncode == 0, r.stderr[-2000:]
    import json
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    e = s["comparison"]["energy"]
    total = sum(v["logged_kwh"] for v in e.values())
    expect = 2 * 1000 * FTLBF_NM * 1200 * 2 * math.pi / 60 / 1e3 * 60.0 / 3600.0
    assert total == pytest.approx(expect, rel=0.01)
    assert s["replay"]["dynamics"] == "1dof"
    assert "## Log health" in (tmp_path / "out" / "report.md").read_text()


def test_a_day_of_two_crossings(tmp_path):
    """Berth 60 s, crossing one way (thrust toward +x), berth 60 s, back (toward -x), berth: two crossings,
    opposite directions, per-crossing energies adding up to the per-phase totals."""
    def rpm(t):
        return 1300.0 if (60 <= t < 160) or (220 <= t < 320) else 650.0
    def az(t):
        return 180.0 if t < 190 else 0.0
    log = write_log(tmp_path / "day.log", frames(380.0, rpm=rpm, az=az))
    trk = tmp_path / "gps.csv"
    rows = ["t_s,speed_m_s"] + [f"{t:.1f},{3.0 if (62 <= t < 158) or (222 <= t < 318) else 0.0}"
                                for t in np.arange(0, 380, 0.5)]
    trk.write_text("\n".join(rows) + "\n")
    from rt.offline.replay import run_replay
    r = run_replay(log, trk, dt=0.05, figures=False).summary
    berths = [p for p in r["phases"] if p["phase"] == "berth"]
    assert len(berths) == 3 and max(p["crossing"] for p in r["phases"]) == 2   # a berth ends its crossing
    cr = r["comparison"]["crossings"]
    for ph in ("transit", "berth"):
        total = sum(c[ph]["logged_kwh"] for c in cr if ph in c)
        assert total == pytest.approx(r["comparison"]["energy"][ph]["logged_kwh"], abs=0.01)
    from rt.offline.replay.profile import build_profile
    from rt.offline.replay.gps import read_track
    from plant.params import load
    prof, _ = build_profile(read_daq_log(log), read_track(trk), params=load("klitsa"))
    u = np.asarray(prof.columns["surge_u_m_s"])
    t = np.asarray(prof.t)
    assert u[(t > 100) & (t < 150)].min() > 2.9 and u[(t > 250) & (t < 300)].max() < -2.9


# -- timestamps, segments, the track's time base ---------------------------------------------------------
def test_a_frame_stamped_far_outside_the_log_is_dropped_and_counted(tmp_path):
    """One frame stamped +1e7 s (115 days) after a 60 s log: dropped as a stray timestamp, counted, the grid
    keeps the log's 60 s (it used to be 1e8 samples)."""
    from rt.offline.replay.profile import build_profile
    from plant.params import load
    msgs = frames(60.0)
    stray = msgs[100]
    msgs.append(can.Message(timestamp=T0 + 1e7, arbitration_id=stray.arbitration_id, is_extended_id=False,
                            data=stray.data))
    log = read_daq_log(write_log(tmp_path / "stray.blf", msgs))
    assert log.stray_frames == 1 and log.duration == pytest.approx(59.9, abs=0.01)
    name = next(n for n, m in log.messages.items() if m.stray)
    assert log.messages[name].stray == 1 and log.messages[name].out_of_order == 0
    assert any("stray" in n for n in log.notes)
    prof, info = build_profile(log, None, params=load("klitsa"))
    assert len(prof.t) == 600 and len(info.segments) == 1


def test_a_logger_off_gap_is_a_new_segment_not_a_berth(tmp_path):
    """Two 120 s pieces of sailing at 1200 rpm with the logger off for 3 h between them: two segments,
    replayed back to back (240 s, not 3 h of berth), the logged energy that of the frames alone."""
    from rt.offline.replay import run_replay
    a = frames(120.0)
    b = [can.Message(timestamp=m.timestamp + 3 * 3600.0 + 120.0, arbitration_id=m.arbitration_id,
                     is_extended_id=False, data=m.data) for m in frames(120.0)]
    log = read_daq_log(write_log(tmp_path / "gap.blf", a + b))
    assert len(log.segments) == 2 and log.segments[1][0] - log.segments[0][1] == pytest.approx(3 * 3600.0 + 0.1, abs=0.01)
    r = run_replay(tmp_path / "gap.blf", dt=0.05, figures=False, out_dir=tmp_path / "out")
    s = r.summary
    assert sum(p["end_s"] - p["start_s"] for p in s["phases"]) == pytest.approx(240.0, abs=1.0)
    assert "berth" not in s["comparison"]["energy"]
    total = sum(v["logged_kwh"] for v in s["comparison"]["energy"].values())
    assert total == pytest.approx(2 * 1000 * FTLBF_NM * 1200 * 2 * math.pi / 60 / 1e3 * 240.0 / 3600.0, rel=0.01)
    assert any("logger off for 3.00 h" in n for n in s["log"]["notes"])
    assert "Segments (the logger was off" in (tmp_path / "out" / "report.md").read_text()


def test_asc_timestamps_follow_the_date_header(tmp_path):
    """An ASC file's times are read against its header (absolute), so its frames line up with the track's UTC."""
    log = read_daq_log(write_log(tmp_path / "d.asc", frames(5.0)))
    assert log.t_first == pytest.approx(T0, abs=2e-3)
    assert log.health()["time_base"] == "epoch (UTC)"


def _day_track(tmp_path, name, t0):
    t = np.arange(0.0, 40.0, 0.5)
    return write_nmea(tmp_path / name, t0 + t, [48.65] * len(t), [-123.55] * len(t), [2.0] * len(t), [90.0] * len(t))


def test_a_track_of_another_day_is_refused_unless_shifted(tmp_path, capsys):
    from rt.offline.replay.profile import build_profile
    from plant.params import load
    log = read_daq_log(write_log(tmp_path / "l.blf", frames(40.0)))
    other = read_track(_day_track(tmp_path, "other.nmea", T0 + 86400.0))
    with pytest.raises(GpsError, match=r"covers 0 % of the log.*--gps-offset"):
        build_profile(log, other, params=load("klitsa"))
    prof, info = build_profile(log, other, params=load("klitsa"), gps_offset_s=-86400.0)
    assert info.dynamics == "prescribed" and abs(prof.columns["surge_u_m_s"][200]) == pytest.approx(2.0, abs=0.01)
    assert any("shifted by -86400 s" in n for n in info.notes)
    same = read_track(_day_track(tmp_path, "same.nmea", T0))
    build_profile(log, same, params=load("klitsa"))            # the day's own track is accepted as is
    from rt.cli import main
    assert main(["replay", str(tmp_path / "l.blf"), "--gps", str(tmp_path / "other.nmea"), "--out",
                 str(tmp_path / "o"), "--no-progress"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("beips replay: reading")]
    assert len(err) == 1 and "--gps-offset" in err[0]


def test_report_lists_every_counted_defect(tmp_path):
    """Out-of-range azimuths, not-available torques, wrong lengths, stray stamps and the GPS sentences
    skipped all appear in report.md, in words; the eq. 7-1 sample counts say which motor is which."""
    from rt.offline.replay import run_replay

    def mutate(name, t, raw):
        if name == "Thrust1_Signals" and 10.0 <= t < 12.0:
            raw["Thrst_Pos_Act"] = 3700                 # 370 deg: outside the DBC range 0..360
            return True
        if name == "Eng1_Signals" and 20.0 <= t < 21.0:
            raw["Eng1_Trq"] = 255
            return True
        return False
    msgs = frames(40.0, mutate=mutate)
    msgs.append(can.Message(timestamp=T0 + 5.0, arbitration_id=0x101, is_extended_id=False, data=b"\x00"))
    msgs.sort(key=lambda m: m.timestamp)
    log = write_log(tmp_path / "d.blf", msgs)
    trk = _day_track(tmp_path, "t.nmea", T0)
    trk.write_bytes(trk.read_bytes() + b"$GPRMC,garbage*00\r\n")
    run_replay(log, trk, dt=0.05, figures=False, out_dir=tmp_path / "out")
    md = (tmp_path / "out" / "report.md").read_text()
    row = next(ln for ln in md.splitlines() if ln.startswith("| Thrust1_Signals |"))
    assert "Thrst_Pos_Act 20" in row
    assert "Eng1_Trq 10" in next(ln for ln in md.splitlines() if ln.startswith("| Eng1_Signals |"))
    assert "| Eng2_Signals | 401 | 1 |" in md
    assert "samples used (motor 1 / motor 2)" in md and "skipped: unparsable 1" in md and "{" not in md


def test_empty_and_truncated_blf_are_refused_in_one_line(tmp_path):
    e = tmp_path / "empty.blf"
    e.write_bytes(b"")
    with pytest.raises(DaqLogError, match="the file is empty"):
        read_daq_log(e)
    t = tmp_path / "short.blf"
    t.write_bytes(b"LOGG" + bytes(20))
    with pytest.raises(DaqLogError) as ei:
        read_daq_log(t)
    assert "short.blf" in str(ei.value) and "unpack requires" not in str(ei.value)
