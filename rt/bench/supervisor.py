"""Process supervision for the bench: start nodes as separate OS processes, watch them, forward
Ctrl-C/SIGTERM for a clean shutdown, and report which process died with which exit status.

Children get PR_SET_PDEATHSIG(SIGTERM) so a SIGKILLed launcher leaves no orphans behind, and start at normal
scheduling priority even when the parent runs SCHED_FIFO.
"""
from __future__ import annotations

import ctypes
import functools
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

from rt.timing.realtime import SINGLE_THREAD_MATH

_PR_SET_PDEATHSIG = 1


def _child_setup(nice: int = 0) -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except Exception:  # noqa: BLE001 - best effort (non-Linux)
        pass
    os.setpgrp()  # own process group: Ctrl-C at the terminal reaches the launcher only
    # normal scheduling, whatever the parent runs at (a SCHED_FIFO test or bench process): a node raises
    # its own priority (`--rt-priority`), an observer does not inherit one
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    if nice:
        os.nice(nice)


@dataclass
class Proc:
    name: str
    argv: list[str]
    popen: subprocess.Popen | None = None
    returncode: int | None = None
    restarts: int = 0
    essential: bool = True
    log_path: str | None = None
    env: dict | None = None
    # seconds stop_all() waits for this process after SIGTERM before SIGKILL: a number, a callable asked
    # at stop time (e.g. from the size of a file the process finishes at exit), or None for the
    # supervisor's default
    stop_timeout_s: float | Callable[[], float] | None = None
    # added to the child's nice value (an observer yields the CPU to the loop); a negative one needs
    # CAP_SYS_NICE, without it starting the process fails
    nice: int = 0
    # file descriptors the child keeps open (a channel the launcher made for it)
    pass_fds: tuple[int, ...] = ()
    _log_file: object = field(default=None, repr=False)


def beips_argv(*args: str) -> list[str]:
    """argv that runs `beips ARGS...` with this interpreter (works without the console script)."""
    return [sys.executable, "-m", "rt.cli", *args]


class Supervisor:
    """Start, watch and stop a set of node processes."""

    def __init__(self, *, stop_timeout_s: float = 5.0, echo=print):
        self.procs: dict[str, Proc] = {}
        self.stop_timeout_s = stop_timeout_s
        self.echo = echo
        self.failures: list[tuple[str, int]] = []

    def start(self, name: str, argv: list[str], *, essential: bool = True, log_path: str | None = None,
              env: dict | None = None, stop_timeout_s: float | Callable[[], float] | None = None,
              nice: int = 0, pass_fds: tuple[int, ...] = ()) -> Proc:
        p = Proc(name=name, argv=argv, essential=essential, log_path=log_path, env=env,
                 stop_timeout_s=stop_timeout_s, nice=nice, pass_fds=tuple(pass_fds))
        self.procs[name] = p
        self._spawn(p)
        return p

    def _spawn(self, p: Proc) -> None:
        out = None
        if p.log_path:
            p._log_file = open(p.log_path, "ab")  # noqa: SIM115
            out = p._log_file
        env = {**os.environ, **SINGLE_THREAD_MATH}       # the nodes' numpy: no thread pool (rt/timing/realtime.py)
        if p.env:
            env.update(p.env)
        p.popen = subprocess.Popen(p.argv, stdout=out, stderr=subprocess.STDOUT if out else None,
                                   preexec_fn=functools.partial(_child_setup, p.nice), env=env,
                                   pass_fds=p.pass_fds)
        p.returncode = None

    def restart(self, name: str) -> None:
        p = self.procs[name]
        p.restarts += 1
        self._spawn(p)

    def poll(self) -> list[Proc]:
        """Processes that ended since the last poll."""
        ended = []
        for p in self.procs.values():
            if p.popen is not None and p.returncode is None:
                rc = p.popen.poll()
                if rc is not None:
                    p.returncode = rc
                    ended.append(p)
        return ended

    def alive(self, name: str) -> bool:
        p = self.procs[name]
        return p.popen is not None and p.popen.poll() is None

    def wait(self, name: str, timeout: float | None = None) -> int | None:
        p = self.procs[name]
        try:
            p.returncode = p.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
        return p.returncode

    def signal_all(self, sig: int) -> None:
        for p in self.procs.values():
            if p.popen is not None and p.popen.poll() is None:
                try:
                    p.popen.send_signal(sig)
                except ProcessLookupError:
                    pass

    def stop_all(self, order: list[str] | None = None, *, within_s: float | None = None,
                 hurry: tuple[str, ...] = ()) -> None:
        """SIGTERM everything (in `order` first), wait, then SIGKILL what is left. `within_s`: wait at
        most that long for any process (a user's Ctrl-C), whatever its own stop timeout; `hurry`: those
        processes get SIGINT too, their "stop at once" (the telemetry node then skips its compaction)."""
        names = list(order or []) + [n for n in self.procs if n not in (order or [])]
        for n in names:
            p = self.procs.get(n)
            if p and p.popen is not None and p.popen.poll() is None:
                for sig in (signal.SIGTERM, signal.SIGINT) if n in hurry else (signal.SIGTERM,):
                    try:
                        p.popen.send_signal(sig)
                    except ProcessLookupError:
                        pass
        t0 = time.monotonic()
        for p in self.procs.values():
            if p.popen is None:
                continue
            limit = self._stop_timeout(p) if within_s is None else min(within_s, self._stop_timeout(p))
            try:
                p.returncode = p.popen.wait(max(0.0, t0 + limit - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.echo(f"[launcher] {p.name} did not stop within {limit:g} s: killing it")
                p.popen.kill()
                p.returncode = p.popen.wait()
        for p in self.procs.values():
            if p._log_file:
                self._close_log(p)

    def _close_log(self, p: Proc) -> None:
        """Close a node's log; one whose directory was deleted during the run is put back first."""
        from rt.base.storage import restore_vanished
        f, p._log_file = p._log_file, None
        try:
            f.flush()
            if restore_vanished(f.fileno(), p.log_path):
                self.echo(f"[launcher] {p.log_path} was deleted during the run: put back")
            f.close()
        except OSError as exc:               # a full disk: what it could not take is lost, said once
            self.echo(f"[launcher] {p.log_path}: {exc.strerror or exc}")

    def _stop_timeout(self, p: Proc) -> float:
        t = p.stop_timeout_s
        if callable(t):
            try:
                t = float(t())
            except Exception:  # noqa: BLE001 - a broken estimate must not keep a process alive forever
                t = None
        return self.stop_timeout_s if t is None else t


def describe_exit(rc: int) -> str:
    from rt.base.storage import EXIT_STORAGE
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit status {rc}" + (" (its record could not be written)" if rc == EXIT_STORAGE else "")
