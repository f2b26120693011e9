"""rt.bench.supervisor.Supervisor: per-process stop timeouts (the telemetry node compacts its recording at exit)."""
from __future__ import annotations

import signal
import sys
import time

from rt.bench.supervisor import Supervisor

# exits 0 one second after SIGTERM (as a node that finishes a file at exit), prints when it got it
SLOW_EXIT = ("import signal, sys, time\n"
             "def h(*a):\n"
             "    print('term', flush=True); time.sleep(1.0); sys.exit(0)\n"
             "signal.signal(signal.SIGTERM, h)\n"
             "print('ready', flush=True)\n"
             "while True: time.sleep(0.05)\n")


def _start(sup, name, tmp_path, **kw):
    log = tmp_path / f"{name}.log"
    p = sup.start(name, [sys.executable, "-c", SLOW_EXIT], log_path=str(log), **kw)
    deadline = time.monotonic() + 10
    while "ready" not in log.read_text() and time.monotonic() < deadline:
        time.sleep(0.02)
    return p


def test_a_process_gets_its_own_stop_timeout(tmp_path):
    said = []
    sup = Supervisor(stop_timeout_s=0.2, echo=said.append)
    hurried = _start(sup, "HURRIED", tmp_path)                        # the supervisor's 0.2 s
    patient = _start(sup, "PATIENT", tmp_path, stop_timeout_s=5.0)
    asked = []
    estimated = _start(sup, "ESTIMATED", tmp_path, stop_timeout_s=lambda: asked.append(1) or 5.0)
    assert asked == []                                                # not at start
    sup.stop_all()
    assert patient.returncode == 0 and estimated.returncode == 0      # finished their exit work
    assert asked == [1]                                               # asked at stop time, once
    assert hurried.returncode == -signal.SIGKILL
    assert said == ["[launcher] HURRIED did not stop within 0.2 s: killing it"]


def test_a_broken_estimate_falls_back_to_the_supervisor_timeout(tmp_path):
    said = []
    sup = Supervisor(stop_timeout_s=0.2, echo=said.append)
    p = _start(sup, "BROKEN", tmp_path, stop_timeout_s=lambda: 1 / 0)
    sup.stop_all()
    assert p.returncode == -signal.SIGKILL and said and "BROKEN" in said[0]


def test_nice_is_added_to_the_child_only(tmp_path):
    import os
    sup = Supervisor(stop_timeout_s=5.0, echo=lambda *a: None)
    log = tmp_path / "n.log"
    base = os.nice(0)
    sup.start("OBSERVER", [sys.executable, "-c", "import os; print(os.nice(0))"], log_path=str(log), nice=7)
    assert sup.wait("OBSERVER", timeout=20) == 0
    sup.stop_all()
    assert int(log.read_text().split()[-1]) == min(base + 7, 19)
    assert os.nice(0) == base


def test_a_signal_while_the_launcher_stops_its_nodes_is_forwarded(tmp_path):
    """`beips run`: the first Ctrl-C/SIGTERM only asks the launcher to stop; one arriving while it waits
    for the nodes to finish (the telemetry node compacting its recording) is passed on as SIGTERM, so
    they stop at once."""
    from rt.bench.launcher import Launcher
    from rt.config.processes import RunConfig
    la = Launcher(RunConfig(record=str(tmp_path / "rec")), echo=lambda *a: None)
    node = _start(la.sup, "SLOW", tmp_path)
    log = tmp_path / "SLOW.log"
    la._on_signal(signal.SIGINT, None)          # running: only flags the stop
    time.sleep(0.3)
    assert la._stop and "term" not in log.read_text()
    la._stopping = True                         # as supervise() does before stop_all()
    la._on_signal(signal.SIGINT, None)
    assert la.sup.wait("SLOW", timeout=10) == 0 and "term" in log.read_text()
    assert node.returncode == 0


def test_a_child_of_a_sched_fifo_parent_starts_at_normal_priority(tmp_path):
    """A bench or test process at SCHED_FIFO starts its nodes at normal priority: each raises its own
    (`--rt-priority`), an observer (the telemetry node) none."""
    import os

    import pytest

    from rt.timing.realtime import fifo_permitted, process_priority
    if not fifo_permitted():
        pytest.skip("SCHED_FIFO not permitted here")
    sup = Supervisor(stop_timeout_s=5.0, echo=lambda *a: None)
    log = tmp_path / "p.log"
    with process_priority(10):
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        sup.start("NODE", [sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"], log_path=str(log))
        assert sup.wait("NODE", timeout=20) == 0
    sup.stop_all()
    assert int(log.read_text().split()[-1]) == os.SCHED_OTHER
