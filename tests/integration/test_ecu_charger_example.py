"""examples/ecu_charger.py plays CHG_CTRL on `beips run --external CHG_CTRL` through a berth charge.

Two processes only, as an ECU author would run them: the bench (`beips run`) and the example ECU, on the
launcher's private Zenoh bus on loopback. The scenario is a 30 s berth: shore connection and a FULL
charge request from 3 s to 25 s, SOC 0.9 so that the 5C CC phase reaches the 630 V cut-off within a few
seconds and the charge turns to CV (docs/validation.md "Charging"; `beips sim --help`, --charge full).

The assertions are what the docs promise, checked where possible against an independent computation:
the CAN log (decoded here with cantools from the DBC), the charger rating of thesis Table 29 (2.76 MW)
and the protocol's own arithmetic (acknowledges per step).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import can
import cantools
import pytest

ROOT = Path(__file__).resolve().parents[2]
BEIPS = Path(sys.executable).with_name("beips")
DBC = ROOT / "dbc" / "beips_hil.dbc"

T_END = 30          # s of sim time
SHORE_ON, SHORE_OFF = 3, 25
P_CHARGER_MAX = 2.76e6  # W, the shore charger rating (thesis Table 29; docs/validation.md)
V_CUTOFF = 630.0    # V, top of the pack window (Table 19)

PROFILE_COLUMNS = ("t_s,phase,speed_ref_rpm_1,speed_ref_rpm_2,azimuth_ref_deg_1,azimuth_ref_deg_2,"
                   "ship_speed_m_s,surge_u_m_s,route_s_m,hotel_kw,clutch_1,clutch_2,berth_restraint,"
                   "shore_connected,charge_request,crossing")


def write_berth_profile(path: Path) -> None:
    """A ship at berth, drives idle; shore and a FULL charge request (2) from SHORE_ON to SHORE_OFF."""
    rows = [PROFILE_COLUMNS]
    for t in range(T_END + 1):
        shore = int(SHORE_ON <= t < SHORE_OFF)
        rows.append(f"{t},berth,0,0,0,0,0,0,0,11.6,0,0,1,{shore},{2 * shore},1")
    path.write_text("\n".join(rows) + "\n")


@pytest.fixture(scope="module")
def charger_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ecu_charger")
    profile, record = tmp / "berth.csv", tmp / "record"
    write_berth_profile(profile)
    env = {**os.environ, "CI": "true", "HOME": str(tmp)}
    bench = subprocess.Popen(
        [str(BEIPS), "run", "--profile", str(profile), "--soc0", "0.9", "--external", "CHG_CTRL",
         "--until", str(T_END), "--record", str(record), "--no-telemetry", "--no-progress",
         "--ack-timeout", "60"],
        cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ecu = None
    lines: list[str] = []
    try:
        endpoint = None
        for line in bench.stdout:  # "[launcher] CHG_CTRL left to your ECU: connect it to ... at tcp/..."
            lines.append(line)
            m = re.search(r"CHG_CTRL left to your ECU: .* at (tcp/127\.0\.0\.1:\d+)", line)
            if m:
                endpoint = m.group(1)
                break
        assert endpoint, "".join(lines)
        ecu = subprocess.Popen(
            [sys.executable, str(ROOT / "examples" / "ecu_charger.py"), "--channel", "bench",
             "--connect", endpoint, "--tag", "CHG_CTRL", "--idle-timeout", "10"],
            cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        out, _ = bench.communicate(timeout=110)
        lines.append(out)
        ecu_out, _ = ecu.communicate(timeout=30)
    finally:
        for p in (bench, ecu):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    summary = json.loads((record / "summary.json").read_text())
    return {"bench_rc": bench.returncode, "bench_out": "".join(lines), "ecu_rc": ecu.returncode,
            "ecu_out": ecu_out, "summary": summary, "record": record}


def decode_log(record: Path, name: str) -> tuple[list[float], list[dict]]:
    """Every frame of one message in the record's candump log, decoded with the DBC."""
    db = cantools.database.load_file(DBC)
    msg = db.get_message_by_name(name)
    t, rows, t0 = [], [], None
    for frame in can.LogReader(str(record / "can.log")):
        t0 = frame.timestamp if t0 is None else t0
        if frame.arbitration_id == msg.frame_id:
            t.append(frame.timestamp - t0)
            rows.append(msg.decode(frame.data, decode_choices=False))
    return t, rows


def test_bench_completes_with_the_example_charger(charger_run):
    s = charger_run["summary"]
    assert charger_run["bench_rc"] == 0, charger_run["bench_out"]
    assert charger_run["ecu_rc"] == 0, charger_run["ecu_out"]
    assert s["exit"] == "completed" and s["sim_time_s"] == pytest.approx(T_END)
    assert s["join"]["joined"]["CHG_CTRL"] == "hello"          # joined with its Hello: DBC checked
    assert s["join"]["nodes"]["CHG_CTRL"]["software"] == "1.0"  # the example's SwMajor.SwMinor


def test_no_command_timeouts_or_rejected_frames(charger_run):
    f = charger_run["summary"]["faults"]
    for key in ("command_timeouts", "rejected_commands", "crc_errors", "counter_errors", "dlc_errors",
                "spoofed_frames", "out_of_range"):
        assert f[key] == 0, (key, f[key])
    assert "CHG_CTRL" not in f["controller_fault_acks"]
    lk = f["lockstep"]
    assert lk["late"] == lk["duplicate"] == lk["unexpected"] == 0
    # three 10 ms controllers acknowledge every step, the 100 ms charger every tenth (docs/lockstep.md)
    assert lk["acks"] == 3 * lk["steps"] + lk["steps"] // 10


def test_berth_charge_goes_cc_then_cv_then_off(charger_run):
    s, record = charger_run["summary"], charger_run["record"]
    modes = [m for _, m in s["charge_mode_transitions"]]
    assert modes == ["OFF", "CC", "CV", "OFF"], s["charge_mode_transitions"]
    t_cc, t_cv, t_off = (t for t, _ in s["charge_mode_transitions"][1:])
    assert SHORE_ON <= t_cc <= SHORE_ON + 0.5     # the first 100 ms steps after the request
    assert t_cc < t_cv < SHORE_OFF <= t_off <= SHORE_OFF + 0.5
    # independent of the summary: the charger's own status in the CAN log
    _, chg = decode_log(record, "Chg_Status")
    v_cc = [r["VOut"] for r in chg if r["Mode"] == 1 and r["ContactorClosed"]]
    v_cv = [r["VOut"] for r in chg if r["Mode"] == 2]
    assert v_cc and max(v_cc) < V_CUTOFF + 0.5   # CC below the cut-off ...
    assert v_cv and min(v_cv) > V_CUTOFF - 2.0   # ... CV at it
    assert max(v_cv) <= V_CUTOFF + 0.5
    i_cv = [r["IOut"] for r in chg if r["Mode"] == 2]
    assert i_cv[-1] < i_cv[0]                     # the CV current tapers


def test_shore_energy_within_the_charger_rating(charger_run):
    s, record = charger_run["summary"], charger_run["record"]
    e_kwh = s["charge_energy_kwh"]
    t_cc, _, t_off = (t for t, _ in s["charge_mode_transitions"][1:])
    assert 0 < e_kwh <= P_CHARGER_MAX * (t_off - t_cc) / 3.6e6
    # the Chg_Status.ShorePower frames (100 ms) integrated from the CAN log
    _, chg = decode_log(record, "Chg_Status")
    e_log = sum(r["ShorePower"] for r in chg) * 0.1 / 3600.0
    assert e_kwh == pytest.approx(e_log, rel=0.02)
    assert s["soc"]["end"] > s["soc"]["start"] == pytest.approx(0.9)
