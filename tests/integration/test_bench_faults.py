"""Bench convenience methods for faults and process control (rt/bench/testbench.py: inject/clear/faults,
kill/restart/alive), against real controller processes on the Bench's private Zenoh bus."""
from __future__ import annotations

import signal
import threading

import numpy as np
import pytest

from rt.timing import lockstep
from rt.bench.testbench import Bench
from rt.faults import FaultSpecError
from rt.timing.lockstep import LockstepTimeout


def _after(t, v, t0):
    return v[t > t0 + 1e-9]


def test_process_control_errors_name_the_nodes():
    """No bench needs to run: the node checks come from the configuration."""
    b = Bench(external=("DRV2_CTRL",), controllers={"CHG_CTRL": object()})
    with pytest.raises(ValueError, match=r"unknown node 'DRV3_CTRL'.*CHG_CTRL, CONV_CTRL, DRV1_CTRL, DRV2_CTRL"):
        b.kill("DRV3_CTRL")
    with pytest.raises(ValueError, match="CHG_CTRL runs in-process"):
        b.kill("CHG_CTRL")
    with pytest.raises(ValueError, match="CHG_CTRL runs in-process"):
        b.restart("CHG_CTRL")
    with pytest.raises(ValueError, match="DRV2_CTRL is external"):
        b.kill("DRV2_CTRL")
    with pytest.raises(ValueError, match="DRV2_CTRL is external"):
        b.alive("DRV2_CTRL")
    with pytest.raises(RuntimeError, match="not started"):
        b.kill("DRV1_CTRL")


def test_inject_stop_on_drive_command_timeout_and_recovery(bench, short_profile):
    b = bench(profile=str(short_profile), soc0=0.8)
    n = b.plant
    b.run_until(1.5)
    assert not n.cmds["Drv1_Cmd"].timed_out and n.inp.drive_enable[0]
    # the same validation and errors as FaultInjector.add; a kill of a non-process node is refused now
    with pytest.raises(FaultSpecError, match="field 'message'"):
        b.inject("stop", message="NoSuchMsg")
    with pytest.raises(ValueError, match="unknown node 'PLANT'"):
        b.inject("kill", node="PLANT")
    assert b.faults == [] and len(b.injector.faults) == 0

    f = b.inject("stop", message="Drv1_Cmd")
    assert b.faults == [f] and b.injector is n.fault_injector()          # one injector, the plant's
    t_on = b.t
    b.run_until(t_on + 0.5)
    st = n.cmds["Drv1_Cmd"]
    assert f.active and f.hits >= 45                                  # every Drv1_Cmd frame dropped (10 ms)
    assert st.timed_out and st.timeouts == 1
    assert not n.inp.drive_enable[0] and n.inp.iq_ref[0] == 0.0       # safe state: torque ramped to zero
    assert not n.cmds["Drv2_Cmd"].timed_out and n.inp.drive_enable[1]  # the other drive is untouched
    tf, flag = b.signal("Drv1_Status", "CmdTimeout")
    t_flag = tf[flag == 1][0]
    assert t_on < t_flag <= t_on + n.commands.timeout["Drv1_Cmd"] + 3 * n.dt    # 3 cycles of 10 ms (+ steps)
    tc, cnt = b.signal("Plant_Faults", "Timeouts")
    assert cnt[tc <= t_on].max() == 0 and cnt[-1] == 1

    assert b.clear(f) == 1 and b.faults == []
    t_clr = b.t
    b.run_until(t_clr + 1.0)
    assert not st.timed_out and n.inp.drive_enable[0]
    tf, flag = b.signal("Drv1_Status", "CmdTimeout")
    after = _after(tf, flag, t_clr + 0.05)
    assert len(after) > 50 and after.max() == 0                        # flag clears with valid traffic
    assert n.faults["timeouts"] == 1
    # clear() with no argument ends all
    b.inject("offset", message="Batt_Status", signal="Vbatt", value=5.0)
    b.inject("duplicate", message="Drv2_Cmd")
    assert len(b.faults) == 2 and b.clear() == 2 and b.faults == []


def test_lockstep_kill_timeout_names_it_then_restart_recovers(bench, short_profile):
    b = bench(profile=str(short_profile), soc0=0.8, ack_timeout_s=2.0)
    n = b.plant
    b.run_until(2.0)
    assert b.alive("DRV1_CTRL")
    assert b.kill("DRV1_CTRL") == -signal.SIGKILL
    assert not b.alive("DRV1_CTRL") and b.alive("DRV2_CTRL")
    t_kill = b.t
    with pytest.raises(LockstepTimeout) as ei:                         # not "controller died": deliberate
        b.run_until(4.0)
    assert ei.value.missing == ["DRV1_CTRL"] and "DRV1_CTRL" in str(ei.value)
    assert b.t == pytest.approx(t_kill)                                # the plant waited, did not advance
    assert not n.cmds["Drv1_Cmd"].timed_out                            # sim time stood still

    b.restart("DRV1_CTRL")
    assert b.alive("DRV1_CTRL")
    b.override_helm(Drv1SpeedRef=800)
    b.run_until(t_kill + 8.0, timeout_s=90)
    assert b.t == pytest.approx(t_kill + 8.0)
    assert n.tracker.timeout_s == 2.0                                  # back to the short ack timeout
    assert n.faults["timeouts"] == 0 and not n.cmds["Drv1_Cmd"].timed_out
    ts, spd = b.signal("Drv1_Status", "Speed")
    assert abs(spd[(ts > t_kill - 1.0) & (ts < t_kill)].mean() - 650.0) < 15.0  # followed 650 rpm before
    late = spd[ts > t_kill + 6.0]
    assert len(late) > 100 and np.abs(late - 800.0).max() < 15.0       # follows the new reference after
    tc, _ = b.signal("Drv1_Cmd", "IqRef")
    assert (tc > t_kill + 6.0).sum() >= 190                            # the new process commands every step


def test_inject_kill_then_restart_lockstep(bench, short_profile):
    """An injected `kill` fault is a deliberate kill too; a restart before the timeout just continues."""
    b = bench(profile=str(short_profile), soc0=0.8, ack_timeout_s=2.0)
    b.run_until(1.0)
    f = b.inject("kill", node="DRV2_CTRL")
    b.plant.drain()                                                    # the injector acts at a step start
    assert f.active and f.hits == 1 and not b.alive("DRV2_CTRL")
    b.restart("DRV2_CTRL")
    new = b.sup.procs["DRV2_CTRL"].popen
    new.send_signal(signal.SIGSTOP)                    # a slow start: the new process joins only after 3 s,
    threading.Timer(3.0, new.send_signal, (signal.SIGCONT,)).start()     # longer than the 2 s ack timeout
    b.run_until(3.0, timeout_s=90)                                     # joins while the plant re-sends
    assert b.t == pytest.approx(3.0) and b.plant.faults["timeouts"] == 0
    assert b.plant.tracker.timeout_s == 2.0


def test_realtime_kill_flags_timeout_restart_clears(bench, short_profile):
    b = bench(profile=str(short_profile), soc0=0.8, mode="realtime")
    n = b.plant
    b.run_until(60.0, condition=lambda b: b.t > 1.5 and all(not st.timed_out and st.signals is not None
                                                            for st in b.plant.cmds.values()), timeout_s=60)
    b.kill("DRV1_CTRL")
    t_kill = b.t
    b.run_until(t_kill + 0.5)                                          # no "controller died" error
    st = n.cmds["Drv1_Cmd"]
    assert st.timed_out and not n.inp.drive_enable[0]
    tf, flag = b.signal("Drv1_Status", "CmdTimeout")
    # (before the kill the flag is not asserted: 30 ms windows on a loaded 2-core box can slip)
    assert _after(tf, flag, t_kill + 0.2).min() == 1                   # set and held while it is dead
    b.restart("DRV1_CTRL")
    t_rs = b.t
    b.run_until(t_rs + 60.0, condition=lambda b: not st.timed_out and n.inp.drive_enable[0], timeout_s=40)
    assert not st.timed_out and n.inp.drive_enable[0]
    t_ok = b.t
    b.run_until(t_ok + 1.0)
    tf, flag = b.signal("Drv1_Status", "CmdTimeout")
    after = _after(tf, flag, t_ok)
    assert len(after) > 50 and (after == 0).mean() > 0.9                # cleared (rare slips tolerated)
    # an unexpected death (not through bench.kill) is still an error of run_until
    b.sup.procs["DRV2_CTRL"].popen.send_signal(signal.SIGKILL)
    b.sup.procs["DRV2_CTRL"].popen.wait(10)
    with pytest.raises(RuntimeError, match="DRV2_CTRL died"):
        b.run_until(b.t + 5.0)


def test_lockstep_charger_on_its_lane_killed_and_restarted(bench, short_profile):
    """The charger reads the plant's lane (one batch per 100 ms step it acts on, rt/bus/zenoh/bus.py lanes):
    killed, the plant stops at the charger's next due step naming it; restarted, the new process joins
    through the lane (the plant re-flushes it with the re-sent burst) and commands every 100 ms again."""
    b = bench(profile=str(short_profile), soc0=0.8, ack_timeout_s=2.0)
    n = b.plant
    period_s = lockstep.controller_period_ms("CHG_CTRL") / 1000.0     # Chg_Cmd's DBC cycle (100 ms)
    per_s = round(1.0 / period_s)
    argv = b.sup.procs["CHG_CTRL"].argv
    assert f"lane={round(period_s * 1000)}" in argv[argv.index("--bus") + 1]   # the launcher gives it the lane
    assert n.lanes.periods == (round(period_s * 1000),)
    b.run_until(2.0)
    t0 = b.t
    tc, _ = b.signal("Chg_Cmd", "IRef")
    assert ((tc >= 1.0 - 1e-9) & (tc < 2.0 - 1e-9)).sum() == per_s  # one command per period from the lane
    b.kill("CHG_CTRL")
    with pytest.raises(LockstepTimeout) as ei:
        b.run_until(4.0)
    assert ei.value.missing == ["CHG_CTRL"]
    assert b.t <= t0 + period_s + 1e-9                              # stopped at its next due step
    t_kill = b.t
    b.restart("CHG_CTRL")
    b.run_until(t_kill + 3.0, timeout_s=90)
    assert b.t == pytest.approx(t_kill + 3.0)
    assert n.faults["timeouts"] == 0
    tc, _ = b.signal("Chg_Cmd", "IRef")
    assert ((tc >= t_kill + 1.0 - 1e-9) & (tc < t_kill + 3.0 - 1e-9)).sum() == 2 * per_s   # every period again
