"""Storage faults under `beips run` (issue 29, item 2): a full disk (a small tmpfs, tests/helpers_storage.py -
never the real disk), a file-size limit (`ulimit -f`, RLIMIT_FSIZE of the launcher and its children) and the
record directory deleted mid-run each end the run with one line naming the file and the error - no traceback
in any process - keep what was written readable by python-can to its end, and leave a summary.json that says
what happened. A SIGKILLed telemetry node leaves an .rrd that passes `rerun rrd verify` (the launcher
compacts it), and --max-record-mb stops the run with a summary that says so."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest

from helpers_proc import wait_for_log
from helpers_storage import file_size_limit, small_disk

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _launch(tmp_path, profile, record, *extra, preexec=None):
    """`beips run` at normal priority (what is tested does not depend on it, and at SCHED_FIFO a loaded shared
    machine can starve the nodes for minutes), its output into a file."""
    out = tmp_path / "launcher.out"
    with open(out, "w") as f:
        p = subprocess.Popen([sys.executable, "-m", "rt.cli", "run", "--profile", str(profile), "--record", str(record),
                              "--no-progress", "--rt-priority", "0", *extra], cwd=REPO, stdout=f, stderr=subprocess.STDOUT, text=True,
                             env={**os.environ, "CI": "true"}, preexec_fn=preexec)
    return p, out


def _finish(p, out, timeout=600) -> str:
    try:
        p.wait(timeout)
    finally:
        if p.poll() is None:
            p.kill()
    return out.read_text()


def _check_the_record(rec: Path, text: str, rc: int, words: str) -> dict:
    """One line from the plant naming the file and the error, no traceback anywhere (the launcher's output,
    every node's log), summary.json saying what happened, and CAN logs python-can reads to their end."""
    assert rc == 1, text[-3000:]
    logs = text + "".join(p.read_text(errors="replace") for p in rec.glob("*.log") if p.name != "can.log")
    assert "Traceback" not in logs, logs[-3000:]
    said = [ln for ln in text.splitlines() if ln.startswith("beips plant: storage error")]
    assert len(said) == 1 and words in said[0], text[-3000:]
    s = json.loads((rec / "summary.json").read_text())
    assert s["exit"] == "storage error" and words in s["exit_detail"], s.get("exit")
    assert s["processes"]["PLANT"]["exit"].startswith("exit status 4")
    log = list(can.LogReader(str(rec / "can.log")))
    blf = list(can.BLFReader(str(rec / "can.blf")))
    assert len(log) > 1000 and len(blf) > 1000
    assert log[0].timestamp == pytest.approx(blf[0].timestamp, abs=1e-3)      # one time base, the epoch
    assert 0 < s["sim_time_s"] < 120
    return s


def test_a_full_disk_ends_the_run_in_one_line_and_keeps_the_record(tmp_path, short_profile):
    with small_disk(tmp_path / "disk", kb=1024) as disk:
        rec = disk / "rec"
        p, out = _launch(tmp_path, short_profile, rec, "--until", "120", "--no-telemetry")
        text = _finish(p, out)
        s = _check_the_record(rec, text, p.returncode, "No space left on device (errno 28)")
        assert s["record"]["dir"] == str(rec) and "plant_summary.json" in s["record"]["files"]


def test_a_file_size_limit_ends_the_run_in_one_line_and_keeps_the_record(tmp_path, short_profile):
    rec = tmp_path / "rec"
    p, out = _launch(tmp_path, short_profile, rec, "--until", "120", "--no-telemetry",
                     preexec=file_size_limit(400_000))
    text = _finish(p, out)
    _check_the_record(rec, text, p.returncode, "File too large (errno 27)")
    assert (rec / "can.log").stat().st_size <= 400_000


def test_a_deleted_record_directory_is_put_back_and_said(tmp_path, short_profile):
    rec = tmp_path / "rec"
    p, out = _launch(tmp_path, short_profile, rec, "--until", "120", "--no-telemetry")
    try:
        assert wait_for_log(rec / "can.log", p, min_bytes=200_000)
        shutil.rmtree(rec)
    finally:
        text = _finish(p, out)
    s = _check_the_record(rec, text, p.returncode, "deleted while the run wrote it")
    assert (rec / "can.log").stat().st_size > 200_000                      # what was written, put back
    assert (rec / "conv_ctrl.log").read_text().startswith("{")             # a node's log, put back too
    assert "energy_kwh" in s                                                # the plant's own summary


def test_a_killed_telemetry_node_leaves_an_rrd_that_verifies_and_the_size_cap_stops_the_run(tmp_path, short_profile):
    rec = tmp_path / "rec"
    p, out = _launch(tmp_path, short_profile, rec, "--until", "300", "--max-record-mb", "3")
    try:
        assert wait_for_log(rec / "telemetry.rrd", p, min_bytes=100_000)
        os.kill(json.loads((rec / "pids.json").read_text())["TELEMETRY"], signal.SIGKILL)
    finally:
        text = _finish(p, out)
    assert p.returncode == 1 and "Traceback" not in text, text[-3000:]
    assert "TELEMETRY ended with killed by SIGKILL: compacting" in text
    s = json.loads((rec / "summary.json").read_text())
    assert s["exit"] == "stopped" and "--max-record-mb 3" in s["exit_detail"], (s["exit"], s.get("exit_detail"))
    assert 0 < s["sim_time_s"] < 300
    assert "stopping the run: the record is" in text
    rerun = Path(sys.executable).with_name("rerun")
    r = subprocess.run([str(rerun), "rrd", "verify", str(rec / "telemetry.rrd")], capture_output=True, text=True,
                       timeout=300, env={**os.environ, "CI": "true"})
    assert r.returncode == 0, r.stdout + r.stderr
    assert not list(rec.glob("*.optimiz*"))
