"""SIL over a real SocketCAN vcan0, and can-utils interoperating with the bench (issue 9).

Skipped, not failed, where the kernel has no AF_CAN or there is no vcan0 (run them inside tools/vcan-vm:
`make test-vcan`), and the can-utils test also where candump/cansend are not installed.

Under tools/vcan-vm (TCG emulation, ~20x slower than the host) the lockstep run is kept to a few sim
seconds of a 20 s excerpt of LP1; the point here is the real stack (kernel sockets, five processes on
vcan0, can-utils), the physics and control are covered by tests/integration/test_bench_sil.py over Zenoh.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import pytest

import dbc
from rt.bus.urls import open_bus

from conftest import write_short_profile
from helpers_frames import crc8_j1850

pytestmark = pytest.mark.socketcan

REPO = Path(__file__).resolve().parents[2]
BUS = "socketcan:vcan0"
IN_VM = os.environ.get("VCAN_VM") == "1"
SIL_UNTIL_S = 3.0          # sim seconds of the lockstep run (300 lockstep steps of 10 ms)
PLANT_WAIT_S = 600 if IN_VM else 240

# one line of `candump -L`: "(1700000000.123456) vcan0 042#0102AB"; python-can's CanutilsLogWriter (rt/bus/recorder.py)
# appends the direction: "... 042#0102AB R"
CANDUMP_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#([0-9A-Fa-f]*)(?:\s+[RT])?\s*$")


def _vcan0_or_skip() -> None:
    """The approach of tests/integration/test_socketcan.py: open the bus; errno 97 (no AF_CAN) or 19 (no vcan0) skips."""
    try:
        bus = open_bus(BUS)
    except (OSError, can.CanError) as exc:
        pytest.skip(f"no usable vcan0 here: {exc}")
    bus.shutdown()


@pytest.fixture
def vcan0():
    _vcan0_or_skip()


@pytest.fixture(scope="module")
def db() -> cantools.database.Database:
    d = cantools.database.Database()
    for path in (dbc.HIL, dbc.DAQ):
        d.add_dbc_file(str(path))
    return d


def _parse_candump(text: str) -> list[tuple[float, str, int, bytes]]:
    frames = []
    for line in text.splitlines():
        if not line.strip():
            continue
        m = CANDUMP_LINE.match(line)
        assert m, f"not a candump -L line: {line!r}"
        frames.append((float(m.group(1)), m.group(2), int(m.group(3), 16), bytes.fromhex(m.group(4))))
    return frames


def _py(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rt.cli", *args], cwd=REPO, **kw)


def _stop(procs: list[subprocess.Popen], timeout: float = 30.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


# -------------------------------------------------------------------------------------------------------
def test_lockstep_sil_over_vcan0(vcan0, db, tmp_path):
    """Plant and the four controllers as five processes, lockstep over the kernel's vcan0; drive 1 is the
    example ECU of docs/ecu.md (examples/ecu_drive1.py: python-can, cantools and the DBC only) on
    socketcan:vcan0, the other three the built-in controllers."""
    prof = write_short_profile(tmp_path / "short.csv", segments=((0.0, 20.0),))
    rec = tmp_path / "rec"
    t0 = time.monotonic()
    ctrls, errs = [], []
    for i, kind in enumerate((["converter"], ["charger"], ["drive", "--drive", "2"])):
        errs.append(tmp_path / f"ctrl{i}.err")     # a file, not a pipe nobody reads until the end
        with errs[-1].open("w") as ef:
            ctrls.append(_py("ctrl", *kind, "--bus", BUS, "--mode", "lockstep", "--quiet", "--start-timeout", "120",
                             stdout=subprocess.PIPE, stderr=ef, text=True))
    ecu_err = tmp_path / "ecu.err"
    with ecu_err.open("w") as ef:
        ecu = subprocess.Popen([sys.executable, str(REPO / "examples" / "ecu_drive1.py"), "--dbc", str(dbc.DBC_DIR),
                                "--interface", "socketcan", "--channel", BUS.split(":", 1)[1]],
                               cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=ef)
    plant = _py("plant", "--bus", BUS, "--profile", str(prof), "--until", str(SIL_UNTIL_S), "--record", str(rec),
                "--no-progress", "--no-summary", "--ack-timeout", "60", "--external", "DRV1_CTRL",
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = plant.communicate(timeout=PLANT_WAIT_S)
    except subprocess.TimeoutExpired:
        plant.kill()
        out, err = plant.communicate()
        pytest.fail(f"plant did not finish in {PLANT_WAIT_S} s; stderr: {err[-3000:]}; example ECU: "
                    f"{ecu_err.read_text()[-1500:]}")
    finally:
        _stop([*ctrls, ecu])
    wall = time.monotonic() - t0
    ctrl_out = [(p.communicate()[0], e.read_text()) for p, e in zip(ctrls, errs)]
    plant_log = ""
    if (rec / "plant_summary.json").exists():
        plant_log = "\n".join(json.loads((rec / "plant_summary.json").read_text())["faults"]["log"][-20:])
    assert plant.returncode == 0, (f"plant rc={plant.returncode}: {err[-3000:]}\nplant fault log:\n{plant_log}\n"
                                   + "\n".join(f"controller {i}: rc={p.returncode} {o[-800:]} {e[-1500:]}"
                                               for i, ((o, e), p) in enumerate(zip(ctrl_out, ctrls)))
                                   + f"\nexample ECU: {ecu_err.read_text()[-1500:]}")

    s = json.loads((rec / "plant_summary.json").read_text())
    f = s["faults"]
    assert s["exit"] == "completed", (s["exit"], f["log"])
    assert s["sim_time_s"] == pytest.approx(SIL_UNTIL_S)
    assert f["command_timeouts"] == 0 and f["rejected_commands"] == 0 and f["converter_trips"] == 0, f["log"]
    assert f["crc_errors"] == 0 and f["dlc_errors"] == 0 and f["unknown_ids"] == 0, f["log"]
    steps = round(SIL_UNTIL_S / 0.01)
    # three controllers are due every 10 ms step, the charger every 10th step
    assert f["lockstep"]["acks"] >= 3 * steps + steps // 10, f["lockstep"]

    for (o, e), p in zip(ctrl_out, ctrls):
        summ = [json.loads(line) for line in o.splitlines() if line.startswith("{")]
        assert summ, f"controller printed no summary (rc={p.returncode}): {e[-2000:]}"
        c = summ[-1]["codec"]
        assert c["bad_crc"] == 0 and c["wrong_dlc"] == 0 and c["frames_lost"] == 0, summ[-1]
        assert summ[-1]["last_step"] is not None and summ[-1]["last_step"] >= steps - 10, summ[-1]

    # the recorded CAN log (candump -L format) decodes with cantools against the DBC files
    frames = _parse_candump((rec / "can.log").read_text())
    names: dict[str, int] = {}
    for _, _, fid, data in frames:
        msg = db.get_message_by_frame_id(fid)      # KeyError: a frame ID not in the databases
        msg.decode(data)                           # raises on a wrong length / undecodable payload
        names[msg.name] = names.get(msg.name, 0) + 1
        if msg.name in ("Drv1_Cmd", "Drv2_Cmd", "Conv_Cmd", "Chg_Cmd"):    # CRC in the last byte
            assert data[-1] == crc8_j1850(data[:-1]), (msg.name, data.hex())
    # >=: a step that took longer than the plant's resend period (1 s wall, possible under TCG) repeats its burst
    assert names.get("SimClock", 0) >= steps
    for name in ("Drv1_Cmd", "Drv2_Cmd", "Conv_Cmd", "Drv1Ctrl_Ack", "Drv2Ctrl_Ack", "ConvCtrl_Ack"):
        assert names.get(name, 0) >= steps - 1, (name, names)
    assert names.get("Chg_Cmd", 0) >= steps // 10 - 1 and names.get("ChgCtrl_Ack", 0) >= steps // 10 - 1, names
    assert names.get("DcBus_Status", 0) >= steps and names.get("Batt_Status", 0) >= steps // 2, names
    vdc = [db.decode_message(fid, data)["Vdc"] for _, _, fid, data in frames if fid == 0x042]
    assert all(abs(v - 750.0) <= 0.05 * 750.0 for v in vdc[10:]), vdc    # the converters hold the 750 V bus
    print(f"\nlockstep SIL over vcan0: {SIL_UNTIL_S} sim s in {wall:.1f} s wall, {len(frames)} frames")


# -------------------------------------------------------------------------------------------------------
@pytest.fixture
def can_utils():
    missing = [t for t in ("candump", "cansend") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"can-utils not installed ({' '.join(missing)} missing)")


def test_candump_cansend_with_the_plant(vcan0, can_utils, db, tmp_path):
    """candump -L captures the plant's frames (they decode as DBC messages); frames injected with cansend
    (bad-CRC Drv1_Cmd, unknown ID 0x7FF) are counted by the plant (Plant_Faults on the bus, plant_summary.json)."""
    rec = tmp_path / "rec"
    dump_path = tmp_path / "candump.log"
    dump_f = dump_path.open("w")
    line_buffered = ["stdbuf", "-oL"] if shutil.which("stdbuf") else []    # stdout is a file: flush per line
    candump = subprocess.Popen([*line_buffered, "candump", "-L", "vcan0"], stdout=dump_f, stderr=subprocess.DEVNULL)
    # real time at 100 Hz without controllers: the command timeouts drive the safe state, which is fine here
    plant_err = tmp_path / "plant.err"
    with plant_err.open("w") as ef:
        plant = _py("plant", "--bus", BUS, "--mode", "realtime", "--speed", "1", "--rate", "100", "--until", "600",
                    "--record", str(rec), "--no-progress", "--no-summary", stdout=subprocess.DEVNULL, stderr=ef)
    n_crc, n_unknown = 3, 2
    # Drv1_Cmd (0x020, 6 bytes): IdRef=IqRef=0, Counter=0, Enable=0, Mode=0, then a CRC that is wrong
    payload = bytes(5)
    bad = payload + bytes([crc8_j1850(payload) ^ 0x5A])

    def frames():
        if not dump_f.closed:
            dump_f.flush()
        return _parse_candump(dump_path.read_text().rsplit("\n", 1)[0])   # complete lines only

    def last_faults():
        fs = [data for _, _, fid, data in frames() if fid == 0x081]     # Plant_Faults
        return db.decode_message(0x081, fs[-1]) if fs else None

    def wait_for(cond, what, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if plant.poll() is not None:
                pytest.fail(f"plant exited (rc={plant.returncode}) while waiting for {what}: "
                            f"{plant_err.read_text()[-3000:]}")
            if cond():
                return
            time.sleep(0.2)
        pytest.fail(f"timed out after {timeout} s waiting for {what}")

    t0 = time.monotonic()
    try:
        wait_for(lambda: last_faults() is not None, "the plant's first Plant_Faults frame", 120 if IN_VM else 60)
        t_up = time.monotonic() - t0
        for _ in range(n_crc):
            subprocess.run(["cansend", "vcan0", f"020#{bad.hex().upper()}"], check=True, timeout=30)
        for i in range(n_unknown):
            subprocess.run(["cansend", "vcan0", f"7FF#DEAD{i:02X}"], check=True, timeout=30)
        wait_for(lambda: (lambda f: f is not None and f["CrcErrors"] == n_crc and f["UnknownIds"] == n_unknown)(
                 last_faults()), "Plant_Faults to count the injected frames", 60)
        time.sleep(0.5)
    finally:
        _stop([plant])
        time.sleep(0.3)
        _stop([candump], timeout=5)
        dump_f.close()
    wall = time.monotonic() - t0
    assert plant.returncode == 0, plant_err.read_text()[-3000:]

    s = json.loads((rec / "plant_summary.json").read_text())
    assert s["exit"] == "stopped"
    f = s["faults"]
    assert f["crc_errors"] == n_crc and f["unknown_ids"] == n_unknown, f
    assert f["dlc_errors"] == 0 and f["rejected_commands"] == 0, f
    assert any("0x7FF" in line or "0x7ff" in line for line in f["log"]), f["log"]

    got = frames()
    assert all(ch == "vcan0" for _, ch, _, _ in got)
    injected = [(fid, data) for _, _, fid, data in got if fid in (0x020, 0x7FF)]
    assert injected == [(0x020, bad)] * n_crc + [(0x7FF, bytes([0xDE, 0xAD, i])) for i in range(n_unknown)]
    names: dict[str, int] = {}
    for _, _, fid, data in got:
        if fid in (0x020, 0x7FF):
            continue
        msg = db.get_message_by_frame_id(fid)
        msg.decode(data)
        names[msg.name] = names.get(msg.name, 0) + 1
    assert {"DcBus_Status", "Batt_Status", "Plant_Faults", "SimClock", "Eng1_Signals", "Thrust1_Signals"} <= set(names)
    ts = sorted(t for t, _, fid, _ in got if fid == 0x042)
    # DcBus_Status every 10 ms on absolute deadlines at --speed 1: the kernel timestamps candump recorded are
    # never faster than real time on average (slower where the plant cannot keep up: ~90 ms under TCG)
    assert len(ts) > 20
    mean_dt = (ts[-1] - ts[0]) / (len(ts) - 1)
    assert mean_dt >= 0.0095, mean_dt
    vdc = db.decode_message(0x042, [d for _, _, fid, d in got if fid == 0x042][0])["Vdc"]
    assert 700.0 <= vdc <= 800.0
    tm = s["timing"]
    print(f"\ncandump/cansend: plant up after {t_up:.1f} s, {len(got)} frames captured in {wall:.1f} s, "
          f"DcBus_Status every {mean_dt * 1e3:.1f} ms; plant {tm['steps']} steps, exec max {tm['exec_max_us']:.0f} us, "
          f"overruns {tm['overruns']}, loop exec median {tm.get('loop', {}).get('exec_median_us')} us")
