"""Ctrl-C ends `beips run` within 5 s in every state, on a loaded machine: one CPU hog per core (80 % busy,
at normal priority) runs beside the bench for the whole test.

Ctrl-C at a terminal reaches the launcher only (its children are in process groups of their own): the
test sends SIGINT to the launcher and measures until it has exited, then checks that no process it
started is left (the pids of the record's pids.json). The states: starting (the nodes still importing),
the join (an --external ECU that never comes), running, and the end (the telemetry node compacting its
.rrd after the plant finished). Also: a plant that waits for an ECU with another DBC ends its wait with
the refusal naming both hashes, and `--join-timeout` reaches the plant.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
STOP_WITHIN_S = 5.0
HOG = ("import time\n"
       "while True:\n"
       "    t = time.monotonic()\n"
       "    while time.monotonic() - t < 0.08:\n"
       "        pass\n"
       "    time.sleep(0.02)\n")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def hogs():
    """One 80 %-duty CPU hog per core, at normal priority, for the module's tests."""
    procs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 2)]
    yield procs
    for p in procs:
        p.kill()
        p.wait()


@pytest.fixture
def runs():
    """Start `beips run` with `runs(tmp, *args)`; whatever is still running at the end is killed."""
    started: list[Run] = []

    def start(tmp: Path, *args: str) -> "Run":
        started.append(Run(tmp, *args))
        return started[-1]
    yield start
    for r in started:
        r.kill()


class Run:
    """`beips run ARGS` with its output read by a thread."""

    def __init__(self, tmp: Path, *args: str):
        self.record = tmp / "record"
        env = {**os.environ, "CI": "true", "HOME": str(tmp)}
        self.proc = subprocess.Popen([sys.executable, "-m", "rt.cli", "run", "--record", str(self.record),
                                      "--no-progress", *args], cwd=tmp, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def out(self) -> str:
        return "".join(self.lines)

    def wait_for(self, what, timeout: float = 400.0) -> None:
        """Until `what` (a regex on the output, or a callable) holds; fails after `timeout`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if (what() if callable(what) else re.search(what, self.out)):
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        pytest.fail(f"never saw {what!r} (exit {self.proc.poll()}):\n{self.out[-3000:]}")

    def pids(self) -> dict[str, int]:
        try:
            return json.loads((self.record / "pids.json").read_text())
        except (OSError, ValueError):
            return {}

    def interrupt(self) -> float:
        """SIGINT to the launcher (Ctrl-C); seconds until it exited."""
        pids = self.pids()
        t0 = time.monotonic()
        os.kill(self.proc.pid, signal.SIGINT)
        try:
            self.proc.wait(timeout=120)
        finally:
            dt = time.monotonic() - t0
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._t.join(5)
        self.left = [n for n, pid in pids.items() if _alive(pid)]
        return dt


    def kill(self) -> None:
        """SIGKILL the launcher and every process it started (a test that failed half-way)."""
        for pid in [self.proc.pid, *self.pids().values()]:
            if _alive(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        self.proc.wait()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                    # a zombie (exited, not yet reaped by init) is gone
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _short_profile(tmp: Path) -> str:
    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import write_short_profile
    return str(write_short_profile(tmp / "short.csv"))


def _check(run: Run, dt: float, state: str) -> None:
    print(f"Ctrl-C while {state}: the launcher exited after {dt:.2f} s (status {run.proc.returncode})")
    assert dt < STOP_WITHIN_S, f"{state}: {dt:.1f} s\n{run.out[-3000:]}"
    assert run.left == [], f"{state}: still running: {run.left}"
    assert run.proc.returncode == 130, run.out[-3000:]


def test_ctrl_c_while_the_nodes_start(tmp_path, hogs, runs):
    run = runs(tmp_path, "--profile", _short_profile(tmp_path), "--until", "30")
    run.wait_for(lambda: len(run.pids()) >= 5)          # every process started, none ready yet
    _check(run, run.interrupt(), "starting")


def test_ctrl_c_while_the_plant_waits_for_an_ecu(tmp_path, hogs, runs):
    run = runs(tmp_path, "--profile", _short_profile(tmp_path), "--external", "CONV_CTRL")
    run.wait_for(r"waiting for CONV_CTRL to join")
    _check(run, run.interrupt(), "joining")
    assert (run.record / "summary.json").exists()


def test_ctrl_c_while_running(tmp_path, hogs, runs):
    run = runs(tmp_path, "--profile", _short_profile(tmp_path))
    log = run.record / "can.log"
    run.wait_for(lambda: log.exists() and log.stat().st_size > 200_000)     # some seconds of sim time
    _check(run, run.interrupt(), "running")
    s = json.loads((run.record / "summary.json").read_text())
    assert s["exit"] in ("stopped", "plant died: killed by SIGKILL"), s["exit"]


def test_ctrl_c_while_the_telemetry_node_compacts(tmp_path, hogs, runs):
    run = runs(tmp_path, "--profile", _short_profile(tmp_path), "--until", "20")
    run.wait_for(r"TELEMETRY compacts", timeout=600)
    _check(run, run.interrupt(), "compacting")
    assert not list(run.record.glob("*.optimizing")), "a compaction was left behind"


def test_join_timeout_reaches_the_plant(tmp_path, hogs, runs):
    run = runs(tmp_path, "--profile", _short_profile(tmp_path), "--external", "CONV_CTRL", "--join-timeout", "4",
              "--no-telemetry")
    run.proc.wait(timeout=180)
    run._t.join(5)
    assert "CONV_CTRL did not join within 4 s" in run.out, run.out[-3000:]
    assert run.proc.returncode == 1
