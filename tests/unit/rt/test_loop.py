"""Tests for rt.timing.loop.FixedStepLoop and rt.timing.realtime.realtime_context.

Two kinds of tests:
* with a fake clock (deterministic: the clock advances only when the loop reads it, sleeps, or the step
  function "works"), so that overrun policies can be checked exactly against a schedule worked out by hand;
* with the real clock and time.sleep() slow steps, asserting counters and recorded structure only
  (the box is a shared 2-core VM with multi-ms stalls: no tight wall-time bounds).
"""
import gc
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rt.timing.loop import FixedStepLoop, OverrunError
from rt.timing.realtime import fifo_permitted, realtime_context

MS = 1_000_000  # ns


class FakeTime:
    """Deterministic time: each clock read costs `tick` ns, sleep(s) advances by s, work(ns) by ns."""

    def __init__(self, start=10**12, tick=100):
        self.now = start
        self.tick = tick
        self.sleeps = 0

    def clock(self):
        self.now += self.tick
        return self.now

    def sleep(self, s):
        self.sleeps += 1
        self.now += int(s * 1e9)

    def work(self, ns):
        self.now += ns


def fake_loop(exec_ns, policy="continue", n=20, period_s=0.001, **kw):
    """Loop on a fake clock whose step k takes exec_ns.get(k, 100 us)."""
    ft = FakeTime()
    seen = []

    def step(k, t):
        seen.append((k, t))
        ft.work(exec_ns.get(k, 100_000))

    loop = FixedStepLoop(period_s, step, overrun_policy=policy, clock=ft.clock, sleep=ft.sleep, **kw)
    return loop, ft, seen


def overrun_set(rec):
    return set(int(k) for k in rec["k"][rec["overrun"]])


# ---------------------------------------------------------------- deterministic policy tests
def test_continue_runs_late_steps_back_to_back_on_unchanged_grid():
    # step 5 takes 3.5 ms at 1 ms period: it starts at d5 = 5 ms and ends at ~8.5 ms.
    # Steps 6 and 7 (due at 6 and 7 ms) then run back to back and each ends after the next deadline
    # (8.6 > 7, 8.7 > 8): overruns {5, 6, 7}; step 8 ends at ~8.8 < 9 ms: caught up.
    loop, ft, seen = fake_loop({5: 3_500_000}, "continue")
    loop.run(20)
    rec = loop.records()
    P = 1 * MS
    assert list(rec["k"]) == list(range(20))
    assert np.array_equal(rec["deadline_ns"], loop.t0_ns + np.arange(20) * P)   # grid unchanged
    assert overrun_set(rec) == {5, 6, 7}
    assert loop.overruns == 3 and loop.skipped == 0
    # steps 6 and 7 started late (no waiting), step 9 onwards on time again (within the spin resolution)
    late = rec["lateness_ns"]
    assert late[6] > 2 * MS and late[7] > 0.5 * MS
    assert all(late[9:] < 10_000)
    assert [t for _, t in seen] == [k * 0.001 for k in range(20)]


def test_skip_drops_missed_slots_and_stretches_sim_time():
    # same slow step 5: it ends at ~8.5 ms; slots 6, 7, 8 are dropped and step 6 runs at slot 9 (9 ms).
    loop, ft, seen = fake_loop({5: 3_500_000}, "skip")
    st = loop.run(20)
    rec = loop.records()
    P = 1 * MS
    assert loop.skipped == 3 and st.skipped == 3
    assert overrun_set(rec) == {5}
    expected_slots = [k if k <= 5 else k + 3 for k in range(20)]
    assert list(rec["slot"]) == expected_slots
    # deadlines stay on the original absolute grid, at slot (not step) index
    assert np.array_equal(rec["deadline_ns"], loop.t0_ns + np.array(expected_slots) * P)
    # sim time is tied to the step index: consecutive, never jumps -> it stretches behind wall time
    assert [k for k, _ in seen] == list(range(20))
    assert [t for _, t in seen] == [k * 0.001 for k in range(20)]
    assert math.isclose(st.sim_time_s, 0.020)
    # after the skip no step starts late
    assert all(rec["lateness_ns"][6:] < 10_000)


def test_halt_after_grace_and_max_count():
    # slow steps (1.5 ms at 1 ms period) overrun exactly once each (the next step ends in time).
    # grace 3 steps: the overrun of step 1 is tolerated; max 1: step 5 is the allowed one; step 8 halts.
    loop, ft, seen = fake_loop({1: 1_500_000, 5: 1_500_000, 8: 1_500_000}, "halt",
                               halt_grace_steps=3, halt_max_overruns=1)
    with pytest.raises(OverrunError) as ei:
        loop.run(50)
    err = ei.value
    assert err.k == 8 and err.overruns == 2
    assert err.lateness_ns > 1 * MS and err.exec_ns >= 1_500_000
    assert "step 8" in str(err) and "halt_max_overruns=1" in str(err)
    assert loop.k == 9 and loop.count == 9          # halted right after the offending step
    assert loop.overruns == 3 and loop.halt_overruns == 2
    assert loop.stop_reason == "halt" and not loop.running
    assert overrun_set(loop.records()) == {1, 5, 8}


def test_halt_tolerates_overruns_inside_grace_and_zero_max_halts_on_first():
    loop, *_ = fake_loop({0: 1_500_000, 2: 1_500_000}, "halt", halt_grace_steps=3, halt_max_overruns=0)
    st = loop.run(30)
    assert st.count == 30 and st.overruns == 2 and loop.halt_overruns == 0
    loop, *_ = fake_loop({3: 1_500_000}, "halt", halt_grace_steps=3, halt_max_overruns=0)
    with pytest.raises(OverrunError) as ei:
        loop.run(30)
    assert ei.value.k == 3


def test_hybrid_wakeup_sleeps_until_spin_margin_then_spins():
    # with a fake clock the loop must never start a step before its deadline, and the sleep must stop
    # at deadline - spin (so the remaining wait is spun): lateness is bounded by one clock tick.
    loop, ft, _ = fake_loop({}, "continue", spin_s=0.0002)
    loop.run(50)
    rec = loop.records()
    assert (rec["lateness_ns"] >= 0).all() and (rec["lateness_ns"] <= ft.tick).all()
    assert ft.sleeps >= 49


def test_as_fast_as_possible_never_sleeps():
    for speed in (0, math.inf):
        calls = []
        loop = FixedStepLoop(0.01, lambda k, t: None, speed=speed, sleep=calls.append)
        t = time.perf_counter()
        st = loop.run(1000)
        assert time.perf_counter() - t < 2.0           # 10 s of sim time, no pacing
        assert calls == [] and st.count == 1000 and st.overruns == 0
        assert st.late_max_us == 0.0 and math.isclose(st.sim_time_s, 10.0)


def test_no_gc_tracked_allocation_per_step():
    # the per-step path must not create containers: the gen-0 allocation counter stays flat
    ft = FakeTime()
    loop_p = FixedStepLoop(0.001, lambda k, t: None, clock=ft.clock, sleep=ft.sleep)
    loop_a = FixedStepLoop(0.001, lambda k, t: None, speed=0)
    was = gc.isenabled()
    gc.disable()
    try:
        for loop in (loop_p, loop_a):
            loop.run(10)                        # warm-up
            c0 = gc.get_count()[0]
            loop.run(5000)
            assert gc.get_count()[0] - c0 < 20, loop
    finally:
        if was:
            gc.enable()


# ---------------------------------------------------------------- real clock
def test_deadlines_absolute_with_slow_steps_real_clock():
    P = 2 * MS
    indep = {}

    def step(k, t):
        indep[k] = time.monotonic_ns() if k == 0 else time.perf_counter_ns()
        if k in (10, 30):
            time.sleep(0.007)                   # > 3 periods

    loop = FixedStepLoop(0.002, step)
    loop.run(60)
    rec = loop.records()
    # structural: every deadline is t0 + k*P, whatever happened before it
    assert np.array_equal(rec["deadline_ns"], loop.t0_ns + np.arange(60) * P)
    # an independent clock reading inside the step is never before the recorded deadline
    assert all(indep[k] >= rec["deadline_ns"][k] for k in range(1, 60))
    assert {10, 30} <= overrun_set(rec)
    # the slow steps were caught up by running late steps immediately (step 11 is >= 5 ms late) instead
    # of shifting the schedule; the loop cannot finish before the grid says
    assert rec["lateness_ns"][11] > 5 * MS
    assert rec["end_ns"][-1] >= loop.t0_ns + 59 * P


def test_policies_with_sleep_slow_step_real_clock():
    def mk(policy, **kw):
        def step(k, t):
            if k == 10:
                time.sleep(0.0075)
        return FixedStepLoop(0.002, step, overrun_policy=policy, **kw)

    lc = mk("continue")
    lc.run(40)
    rc = lc.records()
    assert 10 in overrun_set(rc) and lc.skipped == 0
    assert rc["lateness_ns"][11] > 5 * MS         # ran immediately, 3+ periods late

    ls = mk("skip")
    ls.run(40)
    rs = ls.records()
    assert 10 in overrun_set(rs)
    assert ls.skipped >= 3                          # 7.5 ms step at 2 ms: at least slots 11..13 dropped
    d = np.diff(rs["slot"])
    assert (d >= 1).all() and rs["slot"][0] == 0
    assert (rs["overrun"][:-1][d > 1]).all()           # slots are only dropped after an overrun
    # slots dropped after the final step (it overran) are counted in `skipped` too
    assert 39 + ls.skipped - 1 <= rs["slot"][-1] <= 39 + ls.skipped
    assert np.array_equal(rs["deadline_ns"], ls.t0_ns + rs["slot"] * 2 * MS)

    lh = mk("halt", halt_grace_steps=5, halt_max_overruns=0)
    with pytest.raises(OverrunError) as ei:
        lh.run(40)
    assert ei.value.k >= 5 and lh.k == ei.value.k + 1   # first post-grace overrun (normally step 10)


def test_speed_pacing_loose():
    # 100 steps of 10 ms sim at speed 10: wall period 1 ms; the last step cannot start before 99 ms
    loop = FixedStepLoop(0.01, lambda k, t: None, speed=10)
    t = time.perf_counter()
    st = loop.run(100)
    wall = time.perf_counter() - t
    assert 0.099 <= wall < 1.0
    assert math.isclose(st.sim_time_s, 1.0)
    rec = loop.records()
    assert np.array_equal(rec["deadline_ns"], loop.t0_ns + np.arange(100) * MS)
    # non-integer wall period (speed 3 -> 333333.33 ns): deadlines from k, not accumulated
    ft = FakeTime()
    l3 = FixedStepLoop(0.001, lambda k, t: None, speed=3, clock=ft.clock, sleep=ft.sleep)
    l3.run(3000)
    r3 = l3.records()
    assert r3["deadline_ns"][-1] - l3.t0_ns == int(2999 * 1e6 / 3)
    assert r3["deadline_ns"][2999] - r3["deadline_ns"][0] == 999_666_666


def test_stats_self_consistent():
    def step(k, t):
        if k % 97 == 50:
            time.sleep(0.003)

    loop = FixedStepLoop(0.001, step, stats_window=100000)
    st = loop.run(400)
    rec = loop.records()
    assert st.count == 400 == len(rec["k"])
    for a, b, c in ((st.exec_max_us, st.exec_p99_us, st.exec_median_us),
                    (st.late_max_us, st.late_p99_us, st.late_median_us)):
        assert a >= b >= c >= 0
    P = loop.wall_period_ns
    over = (rec["end_ns"] - rec["deadline_ns"]) > P          # completion lateness > period
    assert st.overruns == int(over.sum()) == st.window_overruns
    assert np.array_equal(over, rec["overrun"])
    assert st.overruns >= 4                                   # the 4 slow steps at least
    assert math.isclose(st.overrun_pct, 100 * st.overruns / 400)
    # percentiles and maxima against an independent computation from the records
    ex = np.sort(rec["exec_ns"]) / 1e3
    la = np.sort(rec["lateness_ns"]) / 1e3
    assert st.exec_max_us == ex[-1] and st.late_max_us == la[-1]
    assert st.exec_median_us == ex[199] and st.exec_p99_us == ex[395]   # nearest rank
    assert st.late_median_us == la[199] and st.late_p99_us == la[395]
    assert st.exec_max_all_us >= st.exec_max_us >= 3000


def test_ring_buffer_wraps_and_window():
    ft = FakeTime()
    loop = FixedStepLoop(0.001, lambda k, t: ft.work(1000 * (k % 10)), record_len=64, stats_window=50,
                         clock=ft.clock, sleep=ft.sleep)
    loop.run(200)
    rec = loop.records()
    assert list(rec["k"]) == list(range(136, 200))
    st = loop.stats()
    assert st.count == 200 and st.window == 50
    ex = np.sort(rec["exec_ns"][-50:])
    assert st.exec_max_us == ex[-1] / 1e3 and st.exec_median_us == ex[24] / 1e3
    assert loop.stats(window=10**6).window == 64


def test_stats_callable_from_step_fn_and_until_and_resume():
    seen = []
    loop = None

    def step(k, t):
        if k % 10 == 0:
            seen.append((k, loop.stats().count))

    loop = FixedStepLoop(0.001, step, speed=0)
    st = loop.run(until=lambda: loop.k >= 35)
    assert loop.stop_reason == "until" and st.count == 35
    assert seen == [(0, 0), (10, 10), (20, 20), (30, 30)]
    loop.run(5)                                 # resume continues the step index
    assert loop.stop_reason == "n_steps" and list(loop.records()["k"]) == list(range(40))


def test_stop_from_thread_and_signal_handler():
    loop = FixedStepLoop(0.001, lambda k, t: None)
    threading.Timer(0.1, loop.stop).start()
    st = loop.run()
    assert loop.stop_reason == "stop" and st.count > 10

    # a long period: stop() must interrupt the sleep (chunked), not wait 5 s for the next deadline
    loop2 = FixedStepLoop(5.0, lambda k, t: None)
    old = signal.signal(signal.SIGALRM, lambda *a: loop2.stop())
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.1)
        t = time.perf_counter()
        loop2.run()
        assert time.perf_counter() - t < 2.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert loop2.stop_reason == "stop" and loop2.count == 1


def test_validation():
    f = lambda k, t: None
    for kw in ({"overrun_policy": "drop"}, {"speed": -1}, {"speed": float("nan")}):
        with pytest.raises(ValueError):
            FixedStepLoop(0.001, f, **kw)
    with pytest.raises(ValueError):
        FixedStepLoop(0.0, f)


# ---------------------------------------------------------------- rtutil
def test_realtime_context_gc_freeze_and_idle_collection():
    assert gc.isenabled()
    thr = gc.get_threshold()
    with realtime_context(gc="freeze") as rep:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        assert "gc" in rep.applied and rep.idle is not None
        ft = FakeTime()
        loop = FixedStepLoop(0.001, lambda k, t: ft.work(100_000), idle_fn=rep.idle,
                             clock=ft.clock, sleep=ft.sleep)
        loop.run(200)
        assert rep.idle.collections[0] > 100 and rep.idle.collections[1] >= 1
    assert gc.isenabled() and gc.get_freeze_count() == 0 and gc.get_threshold() == thr
    assert "gc" in rep.restored
    with realtime_context(gc="gen0") as rep:
        assert gc.isenabled() and gc.get_threshold()[1] >= 1 << 30
    assert gc.get_threshold() == thr


def test_realtime_context_affinity_applied_refused_restored():
    before = os.sched_getaffinity(0)
    with realtime_context(cpus=[min(before)], gc=None) as rep:
        assert os.sched_getaffinity(0) == {min(before)}
        assert "affinity" in rep.applied
    assert os.sched_getaffinity(0) == before
    with realtime_context(cpus=[100000], gc=None) as rep:
        pass
    assert "affinity" in rep.refused and "EINVAL" in rep.refused["affinity"]
    assert os.sched_getaffinity(0) == before


@pytest.mark.subprocess
def test_realtime_context_sched_fifo_applied_or_refused():
    pol = os.sched_getscheduler(0)
    with realtime_context(priority=10, timer_slack_ns=1000, gc=None) as rep:
        if "sched" in rep.applied:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 10
        else:
            assert "sched" in rep.refused
        assert "timer_slack" in rep.applied
    assert os.sched_getscheduler(0) == pol
    assert ("sched" in rep.applied) != ("sched" in rep.refused)


@pytest.mark.subprocess
@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop privileges in a child")
def test_realtime_context_refusals_as_unprivileged_user():
    code = (
        "import os, resource\n"
        "resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))\n"
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
        "from rt.timing.realtime import realtime_context, _get_libc\n"
        "_get_libc()\n"
        "os.setgroups([]); os.setgid(65534); os.setuid(65534)\n"
        "with realtime_context(priority=50, lock_memory=True, gc=None) as rep:\n"
        "    assert os.sched_getscheduler(0) == os.SCHED_OTHER\n"
        "print(sorted(rep.applied), rep.refused)\n"
    )
    cwd = str(Path(__file__).resolve().parents[3])
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert "'sched': 'EPERM" in out.stdout
    assert "'mlockall': 'E" in out.stdout          # ENOMEM or EPERM depending on the kernel


# ---------------------------------------------------------------- process_priority (process-wide SCHED_FIFO)
def _policies() -> dict[int, tuple[int, int]]:
    out = {}
    for t in os.listdir("/proc/self/task"):
        try:
            out[int(t)] = (os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
        except OSError:
            pass
    return out


@pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO not permitted here")
def test_process_priority_every_thread_inherited_and_restored():
    import threading
    from rt.timing.realtime import process_priority
    stop = threading.Event()
    before_thread = threading.Thread(target=stop.wait, daemon=True)
    before_thread.start()                     # running before: like a Zenoh session's runtime threads
    base = _policies()            # (earlier tests of this process may have left threads, e.g. Zenoh's)
    assert base[threading.get_native_id()] == base[before_thread.native_id] == (os.SCHED_OTHER, 0)
    seen = {}
    try:
        with process_priority(200) as rep:    # clamped to the maximum
            hi = os.sched_get_priority_max(os.SCHED_FIFO)
            late = threading.Thread(target=lambda: (seen.update(p=(os.sched_getscheduler(0),
                                                                  os.sched_getparam(0).sched_priority)),
                                                    stop.wait()), daemon=True)
            late.start()                      # started inside: inherits the policy of its creator
            time.sleep(0.05)
            now = _policies()
            assert {threading.get_native_id(), before_thread.native_id, late.native_id} <= set(now)
            # every thread (others of this pytest process too, e.g. Zenoh's from earlier tests)
            assert all(p == (os.SCHED_FIFO, hi) for p in now.values()), now
            assert seen["p"] == (os.SCHED_FIFO, hi)
            assert rep.applied["sched"].startswith(f"SCHED_FIFO priority {hi} ")
            assert rep.sched_label() == rep.applied["sched"] and not rep.refused
        after = _policies()
        assert all(after[t] == p for t, p in base.items() if t in after), after
        assert after[late.native_id] == (os.SCHED_OTHER, 0)     # started inside: the caller's old policy
        assert "sched" in rep.restored
    finally:
        stop.set()


def test_process_priority_zero_changes_nothing():
    from rt.timing.realtime import process_priority
    base = _policies()
    with process_priority(0) as rep:
        now = _policies()             # (threads of earlier tests may end meanwhile)
        assert all(now[t] == base[t] for t in now.keys() & base.keys()) and now.keys() & base.keys()
    assert rep.sched_label() == "normal" and not rep.applied and not rep.refused


@pytest.mark.subprocess
@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop privileges in a child")
def test_process_priority_refused_as_unprivileged_user():
    code = (
        "import os, resource, threading\n"
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
        "from rt.timing.realtime import process_priority\n"
        "os.setgroups([]); os.setgid(65534); os.setuid(65534)\n"
        "done = threading.Event()\n"
        "th = threading.Thread(target=done.wait)\n"        # alive while the policies are read
        "th.start()\n"
        "with process_priority(10) as rep:\n"
        "    pols = {os.sched_getscheduler(int(t)) for t in os.listdir('/proc/self/task')}\n"
        "done.set(); th.join()\n"
        "print(pols == {os.SCHED_OTHER}, rep.sched_label())\n"
    )
    cwd = str(Path(__file__).resolve().parents[3])
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("True normal (SCHED_FIFO refused: EPERM"), out.stdout


@pytest.mark.subprocess
def test_node_clis_reject_a_bad_rt_priority():
    cwd = str(Path(__file__).resolve().parents[3])
    for argv in (["plant", "--bus", "virtual:x"], ["ctrl", "drive", "--bus", "virtual:x"],
                 ["telemetry", "--bus", "virtual:x"], ["run"]):
        out = subprocess.run([sys.executable, "-m", "rt.cli", *argv, "--rt-priority", "100"],
                             cwd=cwd, capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and "--rt-priority 100 outside 0..99" in out.stderr, (argv, out.stderr)


@pytest.mark.subprocess
def test_plant_cli_realtime_loop_knobs(tmp_path):
    """`beips plant --mode realtime --gc freeze --cpus 0 --rt-priority 10`: the loop runs with the garbage
    collector frozen and collecting in idle time, pinned, at SCHED_FIFO, and the summary says so."""
    cwd = str(Path(__file__).resolve().parents[3])
    out = subprocess.run([sys.executable, "-m", "rt.cli", "plant", "--bus", "virtual:knobs", "--mode", "realtime",
                          "--rate", "1000", "--until", "2", "--gc", "freeze", "--cpus", "0", "--rt-priority", "10",
                          "--record", str(tmp_path),
                          "--no-progress", "--no-summary"], cwd=cwd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    import json
    tm = json.loads((tmp_path / "plant_summary.json").read_text())["timing"]
    assert tm["steps"] == 2000
    kn = tm["loop_knobs"]
    assert "gc" in kn["applied"] and kn["applied"]["affinity"] == "cpus [0]", kn
    assert sum(kn["idle_gc_collections"]) > 100        # collections ran in idle time, not automatically
    assert "gc" in kn["restored"] and "affinity" in kn["restored"]
    assert tm["sched"].startswith("SCHED_FIFO") if fifo_permitted() else tm["sched"].startswith("normal")


@pytest.mark.subprocess
def test_plant_cli_loop_knobs_rejected_in_lockstep():
    cwd = str(Path(__file__).resolve().parents[3])
    out = subprocess.run([sys.executable, "-m", "rt.cli", "plant", "--bus", "virtual:x", "--mode", "lockstep",
                          "--gc", "freeze"], cwd=cwd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "apply to the real-time loop" in out.stderr
    out = subprocess.run([sys.executable, "-m", "rt.cli", "plant", "--bus", "virtual:x", "--mode", "realtime",
                          "--cpus", "a,b"], cwd=cwd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--cpus 'a,b'" in out.stderr
