"""Control of a running plant's fault injector from outside: the Zenoh control key
`beips/control/<channel>/faults` (ControlServer on the plant, send_control for `beips fault`) and the
process hooks that carry out `kill` faults (pidfile_killer under `beips run`, bench_killer / for_bench on
the test bench of rt/run/testbench.py).
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from rt.nodes.faults.injector import FaultInjector
from rt.nodes.faults.spec import Fault, FaultSpecError

CONTROL_KEY = "beips/control/{channel}/faults"


# ---------------------------------------------------------------------------------------------- process faults
def pidfile_killer(path: Path, sig: int | None = None) -> Callable[[Fault], None]:
    """Process hook for a plant run by `beips run`: SIGKILL the node named by the fault, its pid taken from
    the launcher's pids.json (the launcher then reports it and, with --restart, restarts it)."""
    import os
    import signal as _signal

    def kill(f: Fault) -> None:
        pids = json.loads(Path(path).read_text())
        if f.node not in pids:
            raise FaultSpecError(f"kill: no process {f.node!r} in {path} ({', '.join(sorted(pids))})")
        os.kill(int(pids[f.node]), sig or _signal.SIGKILL)
    return kill


def bench_killer(bench, sig: int | None = None) -> Callable[[Fault], None]:
    """Process hook for rt/run/testbench.py: kill a controller process of the Bench (`bench.sup`)."""
    import signal as _signal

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


# ---------------------------------------------------------------------------------------------- Zenoh control
def control_key(channel: str) -> str:
    return CONTROL_KEY.format(channel=channel)


class ControlServer:
    """Answers control commands on `beips/control/<channel>/faults` (a Zenoh queryable on the session of a
    ZenohBus, so it is reachable on exactly the endpoints the bus is). The query payload is a JSON
    command: the fault ops go to FaultInjector.submit, an op in `handlers` (e.g. "helm": the plant's helm
    set-points) to its handler; the reply is the JSON result."""

    def __init__(self, bus, injector: FaultInjector, handlers: dict | None = None):
        self.injector = injector
        self.handlers = dict(handlers or {})
        self.key = control_key(bus.channel)
        sess = bus._shared.session      # noqa: SLF001 - same session as the bus
        self._q = sess.declare_queryable(self.key, self._on_query)
        self.commands = 0

    def _on_query(self, query) -> None:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b"{}"
            cmd = json.loads(raw.decode("utf-8"))
            handler = self.handlers.get(cmd.get("op")) if isinstance(cmd, dict) else None
            res = handler(cmd) if handler is not None else self.injector.submit(cmd)
        except (ValueError, UnicodeDecodeError) as exc:
            res = {"ok": False, "error": f"bad control payload: {exc}"}
        self.commands += 1
        try:
            query.reply(query.key_expr, json.dumps(res, default=str).encode())
        except Exception:  # noqa: BLE001 - the requester went away
            pass

    def close(self) -> None:
        try:
            self._q.undeclare()
        except Exception:  # noqa: BLE001
            pass


def zenoh_client_config(endpoint: str):
    """Zenoh config of a control client: connect to one explicit endpoint, no scouting, no listening."""
    import zenoh
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("client"))
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def send_control(endpoint: str, channel: str, command: dict, timeout_s: float = 5.0, wait_s: float = 0.0) -> dict:
    """Send one control command to the plant listening on `endpoint` (e.g. tcp/127.0.0.1:7447); returns
    its reply, or {"ok": False, "error": ...} if nobody answered. Until `wait_s` has passed, an endpoint
    that is not reachable yet, or a plant that does not answer yet, is tried again every half second
    (a bench prints its endpoint while it is still starting)."""
    import zenoh
    deadline = time.monotonic() + max(0.0, wait_s)
    waited = f" (tried for {wait_s:g} s)" if wait_s > 0 else ""
    while True:
        try:
            sess = zenoh.open(zenoh_client_config(endpoint))
        except Exception as exc:  # noqa: BLE001 - zenoh's message names Rust sources: give the reason
            if time.monotonic() < deadline:
                time.sleep(0.5)
                continue
            why = str(exc).splitlines()[0].split(" at ")[0] if str(exc) else type(exc).__name__
            return {"ok": False, "error": f"cannot connect to {endpoint}{waited}: nothing answers there - is the "
                                          f"bench running, and is this the endpoint it printed? ({why})"}
        try:
            replies = sess.get(control_key(channel), payload=json.dumps(command).encode(), timeout=timeout_s)
            for r in replies:
                if r.ok is not None:
                    return json.loads(r.ok.payload.to_bytes().decode())
                return {"ok": False, "error": f"error reply: {r.err.payload.to_bytes().decode(errors='replace')}"}
        finally:
            sess.close()
        if time.monotonic() >= deadline:
            return {"ok": False, "error": f"no plant answered on {control_key(channel)} via {endpoint} within "
                                          f"{timeout_s:g} s{waited}"}
        time.sleep(0.5)
