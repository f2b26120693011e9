"""The killed-plant figures of rt/bench/crashlog.py, read from a recorded CAN log, against the plant's own
accounting of the same run (integrated from the physics at every step, not from the 8-bit/16-bit status
frames): they must agree to the frames' resolution."""
from __future__ import annotations

import pytest

from rt.summary.accounting import J_PER_KWH
from rt.bench.crashlog import crash_figures
from rt.bench.inprocess import InProcessBench


def test_figures_from_the_can_log_match_the_plants_accounting(tmp_path):
    rig = InProcessBench(profile="LP1", soc0=0.8, record_dir=str(tmp_path), record_formats=("log",))
    try:
        rig.run(4.0)
        acc = rig.node.acc
        battery = sum(acc.battery_out.values()) / J_PER_KWH
        shaft = [sum(acc.motor_shaft[p][j] for p in acc.motor_shaft) / J_PER_KWH for j in (0, 1)]
        soc_end = rig.out.battery.soc
    finally:
        rig.close()
    f = crash_figures(tmp_path)
    assert f is not None and f["log"] == "can.log" and f["undecodable"] == 0
    assert f["sim_time_s"] == pytest.approx(3.99, abs=0.011)
    assert f["battery_energy_kwh"] == pytest.approx(battery, rel=0.02)
    assert f["motor_energy_kwh"] == pytest.approx(shaft, rel=0.02)
    assert f["soc_first"] == pytest.approx(0.8, abs=0.002) and f["soc_last"] == pytest.approx(soc_end, abs=0.002)


def test_no_log_no_figures(tmp_path):
    assert crash_figures(tmp_path) is None
    (tmp_path / "can.log").write_text("(0.000000) vcan0 010#zz\n")     # unreadable: counted, not raised
    f = crash_figures(tmp_path)
    assert f is None or f["battery_energy_kwh"] == 0.0
