"""Process faults: the hooks that carry out a `kill` fault - under `beips run` (`launcher_killer`: the plant
asks the launcher, which signals its own child) and on the test bench of rt/bench/testbench.py
(`bench_killer`, `for_bench`).

Under `beips run` the launcher makes a socket pair before it starts the plant and hands one end to the
plant process alone (inherited descriptor, its number in the environment variable KILL_FD_ENV). The
plant sends `kill NODE` on it; the launcher signals the process it started as NODE through its own
handle (subprocess.Popen: never a PID read from a file, never a process that has already ended and whose
PID may be someone else's now) and answers `ok` or why not (`serve_kills`). Nothing else can reach that
channel: it has no name, no port, no path.
"""
from __future__ import annotations

import logging
import os
import signal as _signal
import socket
from typing import Callable

from rt.faults.injector import FaultInjector
from rt.faults.spec import Fault, FaultSpecError

KILL_FD_ENV = "BEIPS_KILL_FD"        # the plant's end of the launcher's kill channel
REPLY_TIMEOUT_S = 5.0
MAX_MESSAGE = 256

log = logging.getLogger("rt.faults")


def kill_channel() -> tuple[socket.socket, socket.socket]:
    """(the launcher's end, the plant's end) of a new kill channel (a SOCK_SEQPACKET socket pair)."""
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)


def launcher_killer(fd: int) -> Callable[[Fault], None]:
    """Process hook for a plant run by `beips run`: ask the launcher, over the inherited channel `fd`, to
    SIGKILL the node named by the fault (the launcher then reports it and, with --restart, restarts it).
    FaultSpecError with the launcher's reason if it did not."""
    sock = socket.socket(fileno=fd)
    sock.settimeout(REPLY_TIMEOUT_S)

    def kill(f: Fault) -> None:
        try:
            sock.send(f"kill {f.node}".encode())
            reply = sock.recv(MAX_MESSAGE).decode(errors="replace")
        except OSError as exc:
            raise FaultSpecError(f"kill {f.node}: the launcher did not answer ({exc.strerror or exc})") from None
        if reply != "ok":
            raise FaultSpecError(f"kill {f.node}: {reply or 'the launcher has gone'}")
    return kill


def killer_from_env() -> Callable[[Fault], None] | None:
    """The launcher's kill hook if this process was given a kill channel (KILL_FD_ENV), else None."""
    fd = os.environ.get(KILL_FD_ENV, "")
    if not fd.isdigit():
        return None
    try:
        os.fstat(int(fd))
    except OSError:
        return None
    return launcher_killer(int(fd))


def serve_kills(sock: socket.socket, procs: Callable[[], dict], sig: int = _signal.SIGKILL) -> None:
    """The launcher's side: answer the kill requests on `sock` until the plant closes its end (run it on a
    thread). `procs()`: name -> the supervisor's Proc of every process the launcher started."""
    while True:
        try:
            msg = sock.recv(MAX_MESSAGE).decode(errors="replace")
        except OSError:
            return
        if not msg:
            return
        verb, _, name = msg.partition(" ")
        running = {n: p for n, p in procs().items() if p.popen is not None and p.popen.poll() is None}
        if verb != "kill":
            reply = f"unknown request {msg[:40]!r}"
        elif name not in running:
            reply = f"the launcher runs no process {name[:40]!r} now (running: {', '.join(sorted(running))})"
        else:
            running[name].popen.send_signal(sig)       # Popen: only while it has not been reaped
            log.info("killed %s on the plant's request (kill fault)", name)
            reply = "ok"
        try:
            sock.send(reply.encode()[:MAX_MESSAGE])
        except OSError:
            return


def bench_killer(bench, sig: int | None = None) -> Callable[[Fault], None]:
    """Process hook for rt/bench/testbench.py: kill a controller process of the Bench (`bench.sup`)."""

    def kill(f: Fault) -> None:
        p = bench.sup.procs.get(f.node)
        if p is None or p.popen is None:
            raise FaultSpecError(f"kill: the bench runs no process {f.node!r} ({', '.join(bench.sup.procs)})")
        p.popen.send_signal(sig or _signal.SIGKILL)
    return kill


def for_bench(bench) -> FaultInjector:
    """The fault injector of a started Bench's plant, with the process hook wired to its supervisor:
    `inj = faults.for_bench(bench); inj.add("stop", message="Drv1_Cmd", duration=1); inj.add("kill",
    node="DRV1_CTRL")`."""
    if hasattr(bench, "injector"):        # rt.run.testbench.Bench: its kill hook marks the kill as deliberate
        return bench.injector
    inj = bench.plant.fault_injector()
    inj.process_hook = bench_killer(bench)
    return inj
