"""Lockstep as `beips run` runs it by default - normal priority, the local fast path between the plant and the
built-in controllers - gives the same CAN log as the Zenoh path and as a rerun, and never stalls: beside CPU
hogs at real-time priority it completes or ends with a named timeout within its own timeouts."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from helpers_frames import log_difference

ROOT = Path(__file__).resolve().parents[2]


def _run(record: Path, *extra: str, until: float = 5.0, timeout: float = 600.0) -> subprocess.CompletedProcess:
    env = {**os.environ, "CI": "true"}
    return subprocess.run([sys.executable, "-m", "rt.cli", "run", "--profile", "LP1", "--until", f"{until:g}",
                           "--no-telemetry", "--no-progress", "--log-epoch", "0", "--record", str(record), *extra],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def _blf_frames(path: Path) -> list[tuple]:
    with can.BLFReader(str(path)) as r:
        return [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in r]


def test_the_fast_path_gives_the_zenoh_paths_log_and_a_rerun_the_same(tmp_path):
    """The local socket carries the same frames as Zenoh: the lockstep CAN logs of the two transport paths,
    and of two runs on the fast path, are byte-identical (candump) and frame-identical (BLF: its header holds
    the writer's clock)."""
    runs = {}
    for name, extra in (("fast", ()), ("again", ()), ("zenoh", ("--no-fast-path",))):
        p = _run(tmp_path / name, *extra)
        assert p.returncode == 0, p.stderr[-2000:]
        runs[name] = tmp_path / name
    logs = {n: (d / "can.log").read_bytes() for n, d in runs.items()}
    assert len(logs["fast"].splitlines()) > 2000                # 5 s: every frame of 500 steps
    for other in ("again", "zenoh"):
        diff = log_difference(logs["fast"], logs[other])
        assert diff is None, f"fast path vs {other}: {diff}"
    blf = {n: _blf_frames(d / "can.blf") for n, d in runs.items()}
    assert blf["fast"] == blf["again"] == blf["zenoh"]
    s = json.loads((runs["fast"] / "summary.json").read_text())
    assert s["timing"]["sched"] == "normal"                      # lockstep: no real-time priority by default
    assert set(s["timing"]["nodes"]) == {"PLANT", "CONV_CTRL", "CHG_CTRL", "DRV1_CTRL", "DRV2_CTRL"}
    for node, use in s["timing"]["nodes"].items():              # where the time goes: every kind, summed
        kinds = use["kinds"]
        assert abs(sum(k["share"] for k in kinds.values()) - 1.0) < 0.01, node
        assert use["cpu_s_per_sim_min"] > 0


HOG = ("import time\n"
       "while True:\n"
       "    t = time.perf_counter() + 0.08\n"
       "    while time.perf_counter() < t:\n"
       "        pass\n"
       "    time.sleep(0.02)\n")


@pytest.mark.skipif(shutil.which("chrt") is None, reason="needs chrt (util-linux)")
def test_beside_real_time_hogs_the_bench_completes_or_names_who_it_waits_for(tmp_path):
    """Two busy loops at SCHED_FIFO priority 10 (80 % duty cycle each, one per core: the machine stays
    usable) beside a lockstep bench at normal priority: it advances at the CPU they leave - it completes,
    or ends with a LockstepTimeout naming a node - and never stalls past its own timeouts."""
    hogs = []
    try:
        for _ in range(2):
            hogs.append(subprocess.Popen(["chrt", "-f", "10", sys.executable, "-c", HOG]))
        time.sleep(0.5)
        if any(h.poll() is not None for h in hogs):
            pytest.skip("SCHED_FIFO is not permitted here (chrt refused)")
        t0 = time.monotonic()
        p = _run(tmp_path / "rec", "--ack-timeout", "60", until=2.0, timeout=900.0)
        wall = time.monotonic() - t0
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    if p.returncode != 0:
        assert "LockstepTimeout" in p.stderr or "did not" in p.stderr or "timeout" in p.stderr.lower(), \
            p.stderr[-2000:]
    else:
        s = json.loads((tmp_path / "rec" / "summary.json").read_text())
        assert s["exit"] == "completed" and s["timing"]["steps"] == 200
    assert wall < 900.0


def _pids(record: Path, proc: subprocess.Popen, timeout: float = 300.0) -> dict:
    """The run's pids.json (written once every process started), waiting for it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            pids = json.loads((record / "pids.json").read_text())
            if "CONV_CTRL" in pids:
                return pids
        except (OSError, ValueError):
            pass
        assert proc.poll() is None, "the run ended before its processes were listed"
        time.sleep(0.1)
    raise AssertionError("no pids.json")


@pytest.mark.parametrize("path", ["fast path", "zenoh"])
def test_a_controller_stopped_and_continued_leaves_the_log_of_the_undisturbed_run(tmp_path, path):
    """SIGSTOP the converter controller for 10 s in the middle of a lockstep run, then SIGCONT: the plant waits
    for its acknowledge (resending what it missed), and the CAN log is byte-identical to an undisturbed run's."""
    import signal
    extra = ("--no-fast-path",) if path == "zenoh" else ()
    ref = _run(tmp_path / "ref", *extra, until=20.0)
    assert ref.returncode == 0, ref.stderr[-2000:]
    rec = tmp_path / "stopped"
    env = {**os.environ, "CI": "true"}
    proc = subprocess.Popen([sys.executable, "-m", "rt.cli", "run", "--profile", "LP1", "--until", "20",
                             "--no-telemetry", "--no-progress", "--log-epoch", "0", "--record", str(rec), *extra],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        conv = _pids(rec, proc)["CONV_CTRL"]
        log = rec / "can.log"
        deadline = time.monotonic() + 300
        while (log.stat().st_size if log.exists() else 0) < 50_000:     # mid-run: a few sim seconds logged
            assert proc.poll() is None and time.monotonic() < deadline, "the run did not get going"
            time.sleep(0.05)
        os.kill(conv, signal.SIGSTOP)
        time.sleep(1.0)
        size_stopped = log.stat().st_size
        time.sleep(9.0)
        waited = log.stat().st_size == size_stopped           # the plant waited for the stopped controller
        still_running = proc.poll() is None
        os.kill(conv, signal.SIGCONT)
        out, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert still_running and waited, "the plant did not wait for the stopped controller"
    assert proc.returncode == 0, err[-2000:]
    diff = log_difference((tmp_path / "ref" / "can.log").read_bytes(), (rec / "can.log").read_bytes())
    events = json.loads((rec / "summary.json").read_text())["faults"].get("log")
    assert diff is None, f"undisturbed vs stopped: {diff}; the plant's events: {events}"
    s = json.loads((rec / "summary.json").read_text())
    assert s["exit"] == "completed"
    assert s["faults"]["command_timeouts"] == 0
