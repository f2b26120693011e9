"""The benchmark harness (tools/bench.py) works: run in its reduced --smoke form (every duration ~1 s, no
VM), it writes JSON with every expected key and prints the markdown table. No timing assertions."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "bench.py"

# phase -> keys its result must hold (when the phase did not report 'na')
EXPECTED = {
    "bus_load": ["total_percent", "budget_percent", "bitrate"],
    "step_cost": ["dt_1ms", "dt_10ms", "baseline"],
    "offline": ["LP1", "day"],
    "day_fast": ["ref", "fast", "crossings", "worst_energy_rel_error", "worst_soc_min_rel_error", "criterion_rel"],
    "rt_loop": ["naive", "fixed_step_loop", "work_us", "rate_hz"],
    "plant_rt": ["alone", "with_controllers", "with_controllers_telemetry", "plant_sched"],
    "lockstep_zenoh": ["wall_s", "sim_s", "real_time_factor", "where_time_goes", "startup_s", "plant_sched"],
    "lockstep_zenoh_fifo": ["wall_s", "sim_s", "real_time_factor", "where_time_goes", "plant_sched"],
    "lockstep_zenoh_telemetry": ["wall_s", "sim_s", "real_time_factor", "where_time_goes", "plant_sched"],
    "lockstep_zenoh_nofast": ["wall_s", "sim_s", "real_time_factor", "plant_sched"],
    "make_run": [],
    "lockstep_virtual": ["wall_s", "sim_s", "real_time_factor", "where_time_goes"],
    "lockstep_zenoh_multihost": [],
    "rtt": ["ours_zenoh_interface", "raw_zenoh"],
    "vcan_rtt": [],
    "telemetry": [],
}
LOOP_KEYS = ["exec_median_us", "exec_p99_us", "exec_max_us", "late_p50_us", "late_p99_us", "late_max_us",
             "overruns", "overrun_pct", "drift_ms"]
PLANT_RT_KEYS = ["exec_median_us", "exec_p99_us", "exec_max_us", "late_p50_us", "late_p99_us", "late_max_us",
                 "overruns", "overrun_pct", "steps"]
SUBSYSTEMS = ["battery", "charger", "grid", "islanding", "drive1", "drive2", "ship", "plant_total",
              "electrical_plus_drives"]
ROW_PREFIXES = ["step cost 1 ms", "step cost 10 ms", "offline LP1", "offline day", "day_fast: ", "1 kHz loop",
                "plant realtime 1 kHz", "lockstep LP1", "lockstep RTF: normal priority vs SCHED_FIFO",
                "lockstep + telemetry: plant wall per step", "make run on a fresh clone", "frame round trip",
                "frame round trip vcan",
                "telemetry", "bus load"]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    p = subprocess.run([sys.executable, str(TOOL), "--smoke", "--json", str(out)], cwd=str(ROOT),
                       capture_output=True, text=True, timeout=150)
    assert p.returncode == 0, p.stderr[-2000:]
    assert out.exists(), "no JSON written"
    return json.loads(out.read_text()), p.stdout


def test_machine_info(smoke):
    doc, _ = smoke
    assert doc["mode"] == "smoke"
    m = doc["machine"]
    for k in ("cpu_model", "cores", "python", "loadavg_start", "loadavg_end", "date_utc"):
        assert k in m, k
    assert len(m["loadavg_start"]) == 3 and len(m["loadavg_end"]) == 3
    assert m["python"] == sys.version.split()[0]


@pytest.mark.parametrize("phase", sorted(EXPECTED))
def test_phase_keys(smoke, phase):
    doc, _ = smoke
    res = doc["results"][phase]
    assert "error" not in res, res.get("error")
    if phase == "vcan_rtt":
        assert "na" in res or "socketcan_vcan0" in res            # --smoke skips the VM
        return
    if phase == "telemetry":
        assert "na" in res or {"frames_per_s", "expected_frames_per_s", "dropped"} <= set(res)
        return
    if phase == "make_run":                                 # a fresh clone's `make run`: full runs only
        assert "na" in res or {"install", "run", "total_wall_s"} <= set(res), res
        return
    if phase == "lockstep_zenoh_multihost":                 # 'na' without openssl
        assert "na" in res or {"one_host", "two_routers", "extra_us_per_step"} <= set(res), res
        for side in () if "na" in res else ("one_host", "two_routers"):
            assert res[side]["steps"] > 0 and res[side]["wall_us_per_step"] > 0, side
            assert res[side]["faults"]["command_timeouts"] == 0, side
        return
    for k in EXPECTED[phase]:
        assert k in res, f"{phase}: missing {k}"
    if phase == "day_fast":        # the macro step takes fewer plant steps than the 10 ms reference
        assert 0 < res["fast"]["plant_steps"] < res["ref"]["plant_steps"], (res["fast"], res["ref"])
    if phase == "step_cost":
        for dt in ("dt_1ms", "dt_10ms"):
            for s in SUBSYSTEMS:
                assert {"median_us", "p99_us"} <= set(res[dt][s]), (dt, s)
                assert res[dt][s]["n"] == res[dt]["steps"]
    if phase == "rt_loop":
        for side in ("naive", "fixed_step_loop"):
            for k in LOOP_KEYS:
                assert k in res[side], (side, k)
    if phase == "plant_rt":
        for side in ("alone", "with_controllers"):
            for k in PLANT_RT_KEYS:
                assert k in res[side], (side, k)
        t = res["with_controllers_telemetry"]
        assert "na" in t or all(k in t for k in PLANT_RT_KEYS)
    if phase == "offline":
        for k in ("wall_s", "real_time_factor", "sim_s", "cpu_s"):
            assert k in res["LP1"]
        assert "skipped" in res["day"] or "wall_s" in res["day"]
    if phase == "rtt":
        for side in ("ours_zenoh_interface", "raw_zenoh"):
            assert {"p50_us", "p99_us"} <= set(res[side])
    if phase in ("lockstep_zenoh", "lockstep_zenoh_telemetry", "lockstep_zenoh_nofast"):   # lockstep's default
        assert res["plant_sched"] == "normal", res["plant_sched"]
    if phase in ("lockstep_zenoh_fifo", "plant_rt"):       # SCHED_FIFO 10 where permitted, else said so
        assert res["plant_sched"].startswith("SCHED_FIFO priority 10") or res["plant_sched"].startswith("normal (")
    if phase.startswith("lockstep"):
        assert res["sim_s"] > 0 and res["steps"] > 0
        assert res["faults"]["command_timeouts"] == 0


def test_table_printed(smoke):
    doc, stdout = smoke
    assert "| figure | ours | baseline | ratio |" in stdout
    assert doc["table_markdown"] in stdout
    figures = [r["figure"] for r in doc["table"]]
    for prefix in ROW_PREFIXES:
        assert any(f.startswith(prefix) for f in figures), f"no table row for {prefix!r}"
    for r in doc["table"]:
        assert set(r) == {"figure", "ours", "baseline", "ratio"}
        assert r["ours"] != "" and r["baseline"] != ""
    # every numeric ours column parses (no 'nan' leaking into the table)
    for r in doc["table"]:
        assert "nan" not in r["ours"].lower(), r
        for tok in r["ours"].replace("x", " ").replace("/", " ").replace("(", " ").replace(")", " ").split():
            if tok[:1].isdigit():
                assert math.isfinite(float(tok.rstrip("%"))), r
