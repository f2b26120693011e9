"""examples/ecu_converter.py, written from docs/ecu.md and the DBC alone, plays CONV_CTRL on `beips run
--external CONV_CTRL`, and its frames are the built-in controller's, byte for byte.

Two processes as an ECU author runs them: the bench (`beips run`, which writes the --connect-file the ECU
reads) and the example ECU, on the launcher's private Zenoh bus. The check is independent of both: the
record's CAN log (every frame the plant received, in the canonical lockstep order) is replayed here into a
built-in converter node (rt/nodes/ctrl), and at every SimClock the Conv_Cmd and ConvCtrl_Ack it would send
must equal, byte for byte, the ones the ECU sent after that SimClock. The default suite runs the short
profile of tests/conftest.py from SOC 0.8 (the second converter's cut-in and cut-out, then the berth's
rapid charge); `--run-long` the whole LP1 crossing and its berth charge.

Also here: an ECU with another DBC is refused by the plant with both hashes, at once.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

ROOT = Path(__file__).resolve().parents[2]
ECU = ROOT / "examples" / "ecu_converter.py"

pytestmark = pytest.mark.slow        # two processes for minutes of sim time; the whole LP1 crossing: long


def run_with_example(tmp: Path, profile: str, soc0: float, *, timeout: float, dbc_dir: Path | None = None,
                     extra=()) -> dict:
    record, connect = tmp / "record", tmp / "connect.json"
    env = {**os.environ, "CI": "true", "HOME": str(tmp)}
    bench = subprocess.Popen(
        [sys.executable, "-m", "rt.cli", "run", "--profile", profile, "--soc0", str(soc0), "--external", "CONV_CTRL",
         "--connect-file", str(connect), "--record", str(record), "--no-telemetry", "--no-progress",
         "--ack-timeout", "120", "--log-epoch", "0", *extra],
        cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ecu = None
    try:
        end = time.monotonic() + 300
        while not connect.exists():                     # the bench says how to connect when it waits for us
            assert bench.poll() is None and time.monotonic() < end, bench.stdout.read()
            time.sleep(0.1)
        t_ecu = time.monotonic()
        ecu = subprocess.Popen([sys.executable, str(ECU), "--connect-file", str(connect), "--idle-timeout", "20",
                                *(["--dbc", str(dbc_dir)] if dbc_dir else [])],
                               cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        out, _ = bench.communicate(timeout=timeout)
        t_end = time.monotonic()
        ecu_out, _ = ecu.communicate(timeout=60)
    finally:
        for p in (bench, ecu):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    summary = record / "summary.json"
    return {"rc": bench.returncode, "out": out, "ecu_rc": ecu.returncode, "ecu_out": ecu_out, "record": record,
            "connect": json.loads(connect.read_text()), "after_ecu_start_s": t_end - t_ecu,
            "summary": json.loads(summary.read_text()) if summary.exists() else None}


def replay_against_builtin(log: Path) -> dict:
    """Feed the CAN log to a built-in CONV_CTRL node in the order the plant sent it; compare what the node
    sends at each SimClock with the Conv_Cmd and ConvCtrl_Ack the ECU sent after that SimClock.

    The lockstep log is canonical (docs/lockstep.md): every frame is stamped with its step's sim time and
    ordered by identifier within it, so a step's group holds its status burst, its SimClock (the lowest
    identifier) and the commands and acknowledges answering it. The plant sent the burst first, SimClock
    last: the node gets them in that order."""
    from rt.contract import registry
    from rt.frames.codec import Codec
    from rt.nodes.ctrl.node import ControllerNode
    codec = Codec()
    clock = codec.frame_id("SimClock")
    answers = (codec.frame_id("Conv_Cmd"), codec.frame_id("ConvCtrl_Ack"))
    node = ControllerNode(registry.by_node("CONV_CTRL").make_adapter())
    res = {"steps": 0, "same": 0, "first_diff": None}

    def step(group):
        plant = [m for m in group if m.arbitration_id not in (clock, *answers)]
        clocks = [m for m in group if m.arbitration_id == clock]
        sent = {m.arbitration_id: bytes(m.data) for m in group if m.arbitration_id in answers}
        for m in plant + clocks:
            out = node.handle(m)
            if m.arbitration_id == clock and out:
                res["steps"] += 1
                for f in out:
                    if sent.get(f.arbitration_id) == bytes(f.data):
                        res["same"] += 1
                    elif res["first_diff"] is None:
                        res["first_diff"] = (m.timestamp, hex(f.arbitration_id), bytes(f.data).hex(),
                                             (sent.get(f.arbitration_id) or b"").hex())
    group, t = [], None
    for msg in can.LogReader(str(log)):
        if t is not None and msg.timestamp != t:
            step(group)
            group = []
        t = msg.timestamp
        group.append(msg)
    step(group)
    res["node"] = node.summary()
    return res


def _check_byte_identical(r, min_steps: int) -> dict:
    assert r["rc"] == 0, r["out"][-3000:]
    assert r["ecu_rc"] == 0, r["ecu_out"][-3000:]
    s = r["summary"]
    assert s["exit"] == "completed" and s["join"]["joined"]["CONV_CTRL"] == "hello"
    f = s["faults"]
    assert f["lockstep"]["bad_counter"] == 0 and "CONV_CTRL" not in f["controller_fault_acks"]
    for key in ("command_timeouts", "rejected_commands", "crc_errors", "counter_errors", "out_of_range"):
        assert f[key] == 0, (key, f[key])
    cmp = replay_against_builtin(r["record"] / "can.log")
    assert cmp["steps"] >= min_steps
    assert cmp["first_diff"] is None and cmp["same"] == 2 * cmp["steps"], cmp
    return cmp


def test_example_converter_frames_are_the_builtin_ones(tmp_path, short_profile):
    """The short profile: cut-in, cut-out, the berth's CC charge (IBattChgLim/IBattDisLim shifted by IOut)."""
    r = run_with_example(tmp_path, str(short_profile), 0.8, timeout=900)
    cmp = _check_byte_identical(r, min_steps=36_000)
    s = r["summary"]
    assert s["converter_switches"] >= 2                     # one cut-in and one cut-out at least
    assert s["charge_energy_kwh"] > 0                        # the charge happened
    node = r["connect"]["nodes"]["CONV_CTRL"]
    assert node["tag"] == "CONV_CTRL" and node["accept_from"] == ["PLANT"]
    assert node["can_bus"]["connect"] == [re.search(r"connect=([^&]+)", node["bus"]).group(1)]
    print(f"short profile: {cmp['steps']} steps, every Conv_Cmd and ConvCtrl_Ack byte-identical")


@pytest.mark.long
def test_example_converter_frames_are_the_builtin_ones_over_lp1(tmp_path):
    """The whole LP1 crossing and its berth charge (250,100 steps)."""
    r = run_with_example(tmp_path, "LP1", 1.0, timeout=7200)
    cmp = _check_byte_identical(r, min_steps=250_000)
    s = r["summary"]
    assert s["converter_switches"] == 2 and s["charge_energy_kwh"] > 100
    print(f"LP1: {cmp['steps']} steps, every Conv_Cmd and ConvCtrl_Ack byte-identical; "
          f"energies {s['energy_kwh']}, charge {s['charge_energy_kwh']} kWh")


def test_an_ecu_with_another_dbc_is_refused_with_both_hashes(tmp_path, short_profile):
    """docs/ecu.md section 3: the ECU sees the plant's other hash, says Hello once more and stops; the plant
    ends its join wait at once with the line naming both hashes (not after the join timeout)."""
    import zlib
    mine = tmp_path / "ecu_dbc"           # (not "dbc": the bench, started in tmp_path, would import it)
    mine.mkdir()
    f = mine / "beips_hil.dbc"
    shutil.copy(ROOT / "dbc" / "beips_hil.dbc", f)
    f.write_text(f.read_text() + "\nCM_ \"edited by an ECU author\";\n")
    theirs = zlib.crc32(f.read_bytes()) & 0xFFFFFFFF
    ours = zlib.crc32((ROOT / "dbc" / "beips_hil.dbc").read_bytes().replace(b"\r\n", b"\n")) & 0xFFFFFFFF
    r = run_with_example(tmp_path, str(short_profile), 0.8, timeout=120, dbc_dir=mine)
    assert r["ecu_rc"] == 3, r["ecu_out"]
    line = (f"lockstep: CONV_CTRL refused: its beips_hil.dbc hash 0x{theirs:08X} differs from the plant's "
            f"0x{ours:08X} (give both the same DBC files)")
    assert line in r["out"], r["out"][-3000:]
    assert r["rc"] != 0 and r["summary"]["exit"] == "join refused"
    print(f"refused {r['after_ecu_start_s']:.1f} s after the ECU started")
    assert r["after_ecu_start_s"] < 30          # the ECU's start (imports) and one Plant_Sync: never the join timeout
