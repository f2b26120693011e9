"""Crash handling: a controller process killed mid-run (lockstep: the plant waits, names it on timeout,
and a restarted controller picks up from the next SimClock; real time: the plant reaches the safe state
within the command timeout and flags it); `beips run --restart` over Zenoh; SIGKILL of the launcher and
of the plant leave a readable CAN log and Rerun recording (flush policy: rt/bus/recorder.py, rt/telemetry/node.py)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from helpers_proc import control_endpoint, wait_for_log
from rt import faults
from rt.timing.lockstep import LockstepTimeout

REPO = Path(__file__).resolve().parents[2]


def _wait_dead(bench, node, timeout=10.0):
    p = bench.sup.procs[node].popen
    p.wait(timeout)
    return p.returncode


def test_lockstep_kill_restart_then_timeout_naming_it(bench, short_profile):
    b = bench(profile=str(short_profile), soc0=0.8, ack_timeout_s=20.0)
    b.run_until(2.0)
    inj = faults.for_bench(b)
    inj.add("kill", node="DRV1_CTRL")
    b.plant.drain()                                   # the injector acts at the start of a step
    assert _wait_dead(b, "DRV1_CTRL") == -signal.SIGKILL
    b.sup.poll()
    b.sup.restart("DRV1_CTRL")                        # as `beips run --restart` does
    resent0 = b.plant.tracker.stats["steps"]
    b.run_until(4.0, timeout_s=90)                    # the plant re-sends its burst until the new one acks
    assert b.t == pytest.approx(4.0)
    assert b.plant.tracker.stats["steps"] - resent0 >= 190
    assert not b.plant.cmds["Drv1_Cmd"].timed_out and b.plant.faults["timeouts"] == 0
    # now kill one for good: the plant ends with a clear error naming it
    b.plant.tracker.timeout_s = 2.0
    b.sup.procs["DRV2_CTRL"].popen.send_signal(signal.SIGKILL)
    _wait_dead(b, "DRV2_CTRL")
    with pytest.raises((LockstepTimeout, RuntimeError), match="DRV2_CTRL"):
        b.run_until(6.0)


def test_realtime_kill_safe_state_and_restart(bench, short_profile):
    b = bench(profile=str(short_profile), soc0=0.8, mode="realtime")
    n = b.plant
    b.run_until(60.0, condition=lambda b: b.t > 1.5 and all(not st.timed_out and st.signals is not None
                                                            for st in b.plant.cmds.values()), timeout_s=60)
    t_kill = n.t
    b.sup.procs["DRV1_CTRL"].popen.send_signal(signal.SIGKILL)
    _wait_dead(b, "DRV1_CTRL")
    n.run(until=n.t + 0.5)                            # plant.run directly: Bench.run_until raises on a death
    st = n.cmds["Drv1_Cmd"]
    assert st.timed_out          # (Drv2_Cmd is not asserted: 30 ms windows on a loaded 2-core box can slip)
    assert st.t_valid + n.commands.timeout["Drv1_Cmd"] <= t_kill + 0.2        # detected within the timeout
    tf, flag = b.signal("Drv1_Status", "CmdTimeout")
    t_flag = tf[flag == 1][0]
    assert t_flag - st.t_valid <= n.commands.timeout["Drv1_Cmd"] + 2 * n.dt + 1e-6
    assert not n.inp.drive_enable[0] and n.inp.iq_ref[0] == 0.0            # safe state reached
    b.sup.poll()
    b.sup.restart("DRV1_CTRL")
    n.run(until=n.t + 30.0, condition=lambda: not n.cmds["Drv1_Cmd"].timed_out and n.inp.drive_enable[0])
    assert not n.cmds["Drv1_Cmd"].timed_out and n.inp.drive_enable[0]


def _children(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
                if ppid == pid:
                    out.append((int(d.name), (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()))
            except (OSError, ValueError, IndexError):
                pass
    return out


def _launch(tmp_path, profile, *extra):
    rec = tmp_path / "rec"
    cmd = [sys.executable, "-m", "rt.cli", "run", "--profile", str(profile), "--record", str(rec), *extra]
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env={**os.environ, "CI": "true"})
    return p, rec


def test_launcher_restart_kill_via_fault_cli(tmp_path, short_profile):
    """`beips run --restart`: a controller killed with `beips fault inject kill` (the plant asks the launcher
    over its kill channel) is reported with its exit status, restarted, and the run completes."""
    # 60 sim s: still running when the fault arrives, however loaded the machine; at normal priority, so
    # that `beips fault` (a normal process) gets the CPU to connect on a machine the SCHED_FIFO bench fills
    p, rec = _launch(tmp_path, short_profile, "--restart", "--until", "60", "--no-telemetry", "--ack-timeout", "20",
                     "--no-progress", "--rt-priority", "0")
    try:
        lines = []
        ep = control_endpoint(p, lines)
        assert ep, "".join(lines)
        assert wait_for_log(rec / "can.log", p)
        r = subprocess.run([sys.executable, "-m", "rt.cli", "fault", "--bus-control", ep, "--token-file",
                            str(rec / "control.token"), "inject", "kill", "--node", "DRV1_CTRL"],
                           capture_output=True, text=True, timeout=60, cwd=REPO)
        assert r.returncode == 0, r.stderr
        out, _ = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            p.kill()
    text = "".join(lines) + out
    assert "DRV1_CTRL died: killed by SIGKILL" in text, text[-3000:]
    assert "restarting DRV1_CTRL" in text
    assert p.returncode == 0, text[-3000:]
    s = json.loads((rec / "summary.json").read_text())
    assert s["processes"]["DRV1_CTRL"]["restarts"] == 1
    assert s["sim_time_s"] == pytest.approx(60.0)
    assert s["faults"]["processes_died"] == ["DRV1_CTRL: killed by SIGKILL"]


@pytest.mark.parametrize("victim", ["launcher", "plant", "everything"])
def test_sigkill_leaves_readable_logs(tmp_path, short_profile, victim):
    """SIGKILL of the launcher (children get SIGTERM by PDEATHSIG and close their files; the plant completes
    the launcher's summary.json), of the plant itself (no clean-up at all: the launcher cuts a torn tail and
    writes the summary from the CAN log) or of every process at once (nothing can clean up: summary.json
    still says the run did not finish): can.log and can.blf read back with python-can to their end, with one
    time base (the BLF keeps its epoch), the MDF4 log is whole or absent, and the Rerun recording verifies."""
    p, rec = _launch(tmp_path, short_profile, "--no-progress", "--rt-priority", "0", "--formats", "blf,log,mf4")
    try:
        # a log long enough that the frames of one flush interval (0.5 s wall, the BLF's loss at a kill)
        # stay a small part of it however fast the lockstep bench runs
        assert wait_for_log(rec / "can.log", p, min_bytes=1000000)
        time.sleep(1.0)
        if victim == "launcher":
            p.send_signal(signal.SIGKILL)
        elif victim == "plant":
            plant = [pid for pid, cmd in _children(p.pid) if " plant " in cmd]
            assert plant
            os.kill(plant[0], signal.SIGKILL)
        else:
            kids = [pid for pid, _ in _children(p.pid)]
            p.send_signal(signal.SIGKILL)
            for pid in kids:
                os.kill(pid, signal.SIGKILL)
        p.wait(60)
        time.sleep(2.0)                 # PDEATHSIG'd children finish writing
        _wait_gone(rec)
    finally:
        if p.poll() is None:
            p.kill()
    log = list(can.LogReader(str(rec / "can.log")))
    blf = list(can.BLFReader(str(rec / "can.blf")))
    assert len(log) > 1000 and len(blf) > 1000
    assert blf[0].timestamp == pytest.approx(log[0].timestamp, abs=1e-3) and log[0].timestamp > 1.7e9
    s = json.loads((rec / "summary.json").read_text())
    if victim == "plant":               # the launcher survived: its record says what happened
        assert s["exit"] == "plant died: killed by SIGKILL" and s["launcher_exit_status"] == 1, s
        f = s["from_can_log"]             # how far it got, from the CAN log (rt/bench/crashlog.py)
        assert f["sim_time_s"] > 1.0 and f["frames"] == len(log) and f["battery_energy_kwh"] > 0, f
    elif victim == "launcher":          # the plant outlived it and said so in the launcher's summary
        assert s["exit"] == "launcher died" and s["plant_exit"] == "stopped", s.get("exit")
        assert s["sim_time_s"] > 1.0 and "energy_kwh" in s
    else:                               # nobody left to write it: the summary written at the start says so
        assert s["exit"] == "incomplete" and "launcher was killed" in s["exit_detail"]
    assert abs(len(log) - len(blf)) < 0.2 * len(log)
    if victim == "everything":          # MDF4 appears only when complete: none rather than half a file
        assert not (rec / "can.mf4").exists()
    else:                               # closed by the plant, or made from can.log by the launcher
        assert len(list(can.LogReader(str(rec / "can.mf4")))) == len(log)
    rrd = rec / "telemetry.rrd"
    if rrd.exists():
        rerun = Path(sys.executable).with_name("rerun")
        args = [] if victim != "everything" else ["--check-footers", "false"]   # killed before its footer
        r = subprocess.run([str(rerun), "rrd", "verify", *args, str(rrd)], capture_output=True, text=True,
                           timeout=120, env={**os.environ, "RERUN_ANALYTICS": "0"})
        assert r.returncode == 0, r.stdout + r.stderr


def _wait_gone(rec: Path, timeout: float = 300.0) -> None:
    """Until no process of the run is left (the telemetry node may still be compacting its recording)."""
    try:
        pids = json.loads((rec / "pids.json").read_text()).values()
    except (OSError, ValueError):
        return
    deadline = time.monotonic() + timeout
    for pid in pids:
        while time.monotonic() < deadline:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.2)


def test_launcher_stops_the_run_when_a_controller_dies(tmp_path, short_profile):
    """Without --restart a dead controller ends the run at once (the launcher stops the plant), instead of
    the plant waiting out its acknowledge timeout; the record names the dead process."""
    p, rec = _launch(tmp_path, short_profile, "--until", "300", "--no-telemetry", "--ack-timeout", "600",
                     "--no-progress")
    try:
        assert wait_for_log(rec / "can.log", p)
        pids = json.loads((rec / "pids.json").read_text())
        t0 = time.monotonic()
        os.kill(pids["DRV2_CTRL"], signal.SIGKILL)
        out, _ = p.communicate(timeout=240)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, out[-3000:]
    assert took < 300, took                          # far less than the 600 s acknowledge timeout
    assert "stopping the run: DRV2_CTRL is gone" in out, out[-3000:]
    s = json.loads((rec / "summary.json").read_text())
    assert s["faults"]["processes_died"] == ["DRV2_CTRL: killed by SIGKILL"]
    assert s["exit"] == "stopped" and s["sim_time_s"] < 300
