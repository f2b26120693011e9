"""End-to-end SIL: every node in its own process (the plant in the test process for the bench API, the four
controllers as `beips ctrl` processes), lockstep over Zenoh on loopback, through the short LP1 excerpt of
tests/conftest.py (transit ramp-up with the second converter cutting in and out, end of manoeuvring, the
berth rapid charge to the 630 V cut-off: 360 s of sim time), next to the offline runner on the same
excerpt. The whole crossing over the process bench is what `make run` and tools/bench.py run."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

import dbc
from rt.timing.realtime import fifo_permitted
from rt.offline.runner import OfflineSim

REPO = Path(__file__).resolve().parents[2]
SOC0 = 0.8     # so the berth rapid charge runs a few minutes in CC before the 630 V cut-off


@pytest.fixture(scope="module")
def sil_run(tmp_path_factory, short_profile):
    from rt.bench.testbench import Bench
    rec = tmp_path_factory.mktemp("sil")
    b = Bench(profile=str(short_profile), soc0=SOC0, record_dir=rec).start()
    try:
        b.run_until()
        summary = b.summary()
        data = {name: b.signal(*name.split(".")) for name in (
            "DcBus_Status.Vdc", "DcBus_Status.ConvActive", "DcBus_Status.LoadPower", "Batt_Status.Vbatt",
            "Chg_Status.Mode", "Chg_Status.ContactorClosed", "Drv1_Status.CmdTimeout", "Drv2_Status.CmdTimeout")}
        t_end = b.t
    finally:
        b.stop()
    b.frames.clear()          # ~400 000 frames: free them for the rest of the session
    return summary, data, rec, t_end


@pytest.fixture(scope="module")
def offline_run(short_profile):
    """The same profile through the offline runner (no bus, controllers called in-process)."""
    return OfflineSim(str(short_profile), dt=0.01, soc0=SOC0).run(progress=False).summary


def test_the_whole_profile_ran(sil_run, short_profile):
    from plant.profiles import load_profile
    s, _, _, t_end = sil_run
    assert t_end == pytest.approx(load_profile(str(short_profile)).duration, abs=0.011)
    assert all(s["energy_kwh"][ph] > 0 for ph in ("transit", "manoeuvring", "berth")), s["energy_kwh"]


def test_bus_voltage_held(sil_run):
    _, d, _, _ = sil_run
    t, v = d["DcBus_Status.Vdc"]
    assert len(v) > 1000
    inside = np.abs(v - 750.0) <= 0.02 * 750.0
    assert inside.mean() > 0.99, f"bus outside 750 V +-2 % for {100 * (1 - inside.mean()):.2f} % of samples"


def test_converter_hysteresis(sil_run, offline_run):
    """The second converter cuts in only above 270 kW and out only below 250 kW (Tables 23-24), as often
    as in the offline run of the same profile (seen on the bus, and in the run summary)."""
    s, d, _, _ = sil_run
    assert abs(s["converter_switches"] - offline_run["converter_switches"]) <= 1, s["converter_switches"]
    t, n = d["DcBus_Status.ConvActive"]
    _, p = d["DcBus_Status.LoadPower"]
    ups = np.where((n[1:] == 2) & (n[:-1] == 1))[0]
    downs = np.where((n[1:] == 1) & (n[:-1] == 2))[0]
    assert len(ups) >= 1 and len(downs) >= 1, "the ramp-up should cut the second converter in and out"
    for i in ups:      # the load the controller saw one step before the switch
        assert p[i] > 270.0 - 5.0, f"cut-in at {p[i]:.1f} kW"
    for i in downs:
        assert p[i] < 250.0 + 5.0, f"cut-out at {p[i]:.1f} kW"
    assert abs(len(ups) + len(downs) - offline_run["converter_switches"]) <= 1, (
        len(ups), len(downs), offline_run["converter_switches"])


def test_charge_cuts_off_at_630V(sil_run):
    _, d, _, _ = sil_run
    t, mode = d["Chg_Status.Mode"]
    _, vb = d["Batt_Status.Vbatt"]
    tv, _ = d["Batt_Status.Vbatt"]
    cc = np.where(mode == 1)[0]
    assert len(cc) > 0, "the berth charge never entered CC"
    t_end_cc = t[cc[-1]]
    v_at = vb[np.searchsorted(tv, t_end_cc) - 1]
    assert 620.0 <= v_at <= 631.0, f"CC ended at {v_at:.1f} V, not at the 630 V limit"
    assert vb.max() <= 631.5


def test_no_fault_flags(sil_run):
    s, d, _, _ = sil_run
    assert d["Drv1_Status.CmdTimeout"][1].max() == 0
    assert d["Drv2_Status.CmdTimeout"][1].max() == 0
    f = s["faults"]
    assert f["command_timeouts"] == 0 and f["crc_errors"] == 0 and f["counter_errors"] == 0, f


def test_energies_match_offline_runner(sil_run, offline_run):
    s, _, _, _ = sil_run
    off = offline_run
    for ph in ("transit", "manoeuvring", "berth"):
        a, b = s["energy_kwh"][ph], off["energy_kwh"][ph]
        assert b > 0
        assert abs(a - b) / b < 0.10, f"{ph}: bench {a:.3f} kWh vs offline {b:.3f} kWh"


def test_berth_charge_matches_offline_runner(sil_run, offline_run):
    """The charge runs CC to 630 V and then CV to the end of the excerpt on both paths: the same shore
    energy within 3 % (Chg_Cmd every 100 ms on the bus vs in-process), and no charger FAULT - a CV-held
    terminal voltage is not a stuck sensor (rt/nodes/ctrl/plausibility.toml)."""
    s, _, _, _ = sil_run
    off = offline_run
    modes = [m for _, m in s["charge_mode_transitions"]]
    assert "FAULT" not in modes and modes[-1] == "CV", s["charge_mode_transitions"]
    assert s["charge_energy_kwh"] == pytest.approx(off["charge_energy_kwh"], rel=0.03)


def test_can_log_readable(sil_run):
    _, _, rec, _ = sil_run
    for name in ("can.blf", "can.log"):       # the first 20000 frames (reading all takes a while)
        ids = set()
        for i, m in enumerate(can.LogReader(str(rec / name))):
            ids.add(m.arbitration_id)
            if i >= 20000:
                break
        assert i >= 20000
        assert ids >= {0x010, 0x020, 0x042}   # SimClock, Drv1_Cmd, DcBus_Status


def _beips(*args, **kw):
    return subprocess.run([sys.executable, "-m", "rt.cli", *args], cwd=REPO, capture_output=True, text=True, **kw)


def test_lockstep_runs_are_identical(short_profile, tmp_path):
    logs = []
    for i in range(2):
        rec = tmp_path / f"run{i}"
        r = _beips("run", "--profile", str(short_profile), "--until", "15", "--record", str(rec),
                   "--no-telemetry", "--no-progress", "--log-epoch", "1766102400", timeout=300)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        logs.append((rec / "can.log").read_text().splitlines())
    assert len(logs[0]) > 5000
    assert logs[0] == logs[1]


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_external_ecu_plays_drive1(short_profile, tmp_path, mode):
    """The example ECU of docs/ecu.md (python-can, cantools, the DBC; no beips import) as DRV1_CTRL: in
    lockstep it joins and answers every step; in real time it steps on the plant's SimClock frames."""
    from rt.bench.launcher import free_port
    port = free_port()
    plant = subprocess.Popen([sys.executable, "-m", "rt.cli", "plant", "--bus",
                              f"zenoh:ext?listen=tcp/127.0.0.1:{port}", "--profile", str(short_profile),
                              "--until", "30", "--external", "DRV1_CTRL", "--record", str(tmp_path),
                              "--no-progress", "--no-summary", "--ack-timeout", "20", "--mode", mode], cwd=REPO)
    conn = f"zenoh:ext?connect=tcp/127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH="")
    procs = [subprocess.Popen([sys.executable, str(REPO / "examples/ecu_drive1.py"), "--dbc", str(dbc.DBC_DIR),
                               "--interface", "zenoh", "--channel", "ext", "--connect", f"tcp/127.0.0.1:{port}"],
                              cwd=tmp_path, env=env)]
    for a in (["converter"], ["charger"], ["drive", "--drive", "2"]):
        procs.append(subprocess.Popen([sys.executable, "-m", "rt.cli", "ctrl", *a, "--bus", conn,
                                       "--mode", mode, "--quiet"], cwd=REPO))
    try:
        assert plant.wait(240) == 0
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(20)
    s = json.loads((tmp_path / "plant_summary.json").read_text())
    assert s["exit"] == "completed" and s["sim_time_s"] >= 29.9
    assert sum(e[0] for e in s["energy_kwh_per_drive"].values()) > 0.1   # the ECU's drive turned propeller 1
    if mode == "lockstep":
        assert s["faults"]["command_timeouts"] == 0
        assert s["faults"]["lockstep"]["acks"] > 3 * 3000
        assert s["join"]["joined"]["DRV1_CTRL"] == "hello" and s["join"]["nodes"]["DRV1_CTRL"]["software"] == "1.0"
    # in real time the processes start while the plant already runs, and on a loaded machine every node's
    # commands time out now and then: the drive energy above says the ECU's commands drove propeller 1


def test_realtime_smoke(tmp_path):
    """30 s at 1 kHz in real time: completes and publishes self-consistent timing statistics."""
    r = _beips("run", "--mode", "realtime", "--rate", "1000", "--until", "30", "--record", str(tmp_path),
               "--no-telemetry", "--no-progress", timeout=240)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    tm = s["timing"]
    assert tm["mode"] == "realtime" and tm["steps"] >= 29990
    loop = tm["loop"]
    assert loop["count"] == tm["steps"] or loop["count"] >= 29990
    assert loop["exec_max_us"] >= loop["exec_p99_us"] >= loop["exec_median_us"] >= 0
    msgs = [m for m in can.LogReader(str(tmp_path / "can.log")) if m.arbitration_id == 0x080]   # Plant_Timing
    assert len(msgs) > 250
    assert tm["sched"].startswith("SCHED_FIFO priority 10 (every thread of the process") if fifo_permitted() else \
        tm["sched"].startswith("normal (SCHED_FIFO refused: ")


def _thread_policies(pid: int) -> set[int]:
    pols = set()
    for t in Path(f"/proc/{pid}/task").iterdir():
        try:
            pols.add(os.sched_getscheduler(int(t.name)))
        except OSError:             # the thread ended meanwhile
            pass
    assert pols, f"no threads of {pid}"
    return pols


def test_sigterm_leaves_no_process(tmp_path):
    rec = tmp_path / "rec"
    # the whole LP1 crossing: the run is still going when the test looks at its threads and stops it,
    # however slow or fast the machine (a short profile could end first and take its /proc entries along)
    p = subprocess.Popen([sys.executable, "-m", "rt.cli", "run", "--profile", "LP1", "--record",
                          str(rec), "--no-telemetry", "--no-progress"], cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not ((rec / "can.log").exists() and (rec / "can.log").stat().st_size > 10000):
        time.sleep(0.5)
    time.sleep(2)
    # lockstep runs every thread of the plant and the controllers at normal priority (`--rt-priority` 0 is
    # its default: it needs no real-time priority, and the machine stays usable)
    pids = json.loads((rec / "pids.json").read_text())
    want = os.SCHED_OTHER
    for node in ("PLANT", "CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL"):
        assert _thread_policies(pids[node]) == {want}, node
    p.send_signal(signal.SIGTERM)
    p.wait(60)
    time.sleep(1)
    left = subprocess.run(["pgrep", "-f", str(rec)], capture_output=True, text=True).stdout.split()
    assert left == [], f"processes left behind: {left}"
    assert len(list(can.LogReader(str(rec / "can.log")))) > 100


def test_replay_of_the_bench_log_reproduces_its_energies(sil_run, tmp_path):
    """`beips replay` of the bench's own DAQ frames with its vessel speed written as the GPS track (NMEA):
    the plant's accounting of the run (motor shaft energy per phase, phase times, minimum SOC) is what the
    replay must find again - from the logged engine speeds, thruster positions and the track alone. The
    logged energy (DAQ engine torque x speed, 20 ft-lb and 0.25 rpm steps) is an independent integration of
    the same quantity."""
    from rt.offline.replay import run_replay
    from rt.offline.replay.gps import bench_track
    s, _, rec, _ = sil_run
    track = bench_track(rec / "can.log", tmp_path / "track.nmea")
    # the test bench's log has bare sim time, so the track's NMEA times are 1970-01-01 + sim time:
    # an offset of 0 says they are the log's own (a UTC track beside a relative log is refused without one)
    res = run_replay(rec / "can.blf", track, out_dir=tmp_path / "replay", soc0=SOC0, dt=0.05, gps_offset_s=0.0)
    r = res.summary
    assert r["log"]["other_layout_frames"] > 0 and r["log"]["messages"]["Eng1_Signals"]["frames"] > 3000
    assert all(h["gaps"] == 0 and h["wrong_dlc"] == 0 for h in r["log"]["messages"].values())
    detected = {}
    for p in r["phases"]:
        detected[p["phase"]] = detected.get(p["phase"], 0.0) + p["end_s"] - p["start_s"] + 0.1
    for ph in ("transit", "manoeuvring", "berth"):
        assert detected[ph] == pytest.approx(s["phase_time_s"][ph], abs=2.0), (ph, detected, s["phase_time_s"])
        e = r["comparison"]["energy"][ph]
        known = s["energy_kwh"][ph]
        assert e["predicted_kwh"] == pytest.approx(known, rel=0.03), (ph, e, known)
        assert e["logged_kwh"] == pytest.approx(known, rel=0.03), (ph, e, known)
    assert r["comparison"]["instantaneous"]["transit"][0]["mean"] < 0.05
    assert r["battery_electric"]["soc"]["min"] == pytest.approx(s["soc"]["min"], abs=0.003)
    assert {p.name for p in res.files} >= {"summary.json", "report.md", "replay_power.png"}
