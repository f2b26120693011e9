"""A pytest-facing test API for the bench.

The plant runs in the test's own process (so the test can step it, stop on a condition, override the helm
and read every frame), the built-in controllers run as separate OS processes on the bus, exactly as in
`beips run`; a test may swap a built-in controller for its own controller object (run in-process on its
own bus connection) or leave a node to an external ECU.

    from rt.bench.testbench import Bench
    with Bench(profile="LP1", soc0=0.9) as bench:           # lockstep over a private Zenoh bench
        bench.run_until(60.0)                                # sim seconds
        bench.override_helm(Drv1SpeedRef=900, Drv2SpeedRef=900)
        bench.run_until(condition=lambda b: b.plant.out.ship.motor_speed_rpm[0] > 880, timeout_s=120)
        t, v = bench.signal("DcBus_Status", "Vdc")           # decoded from the frames on the bus
        assert abs(v[t > 5] - 750).max() < 15

Faults and process control (one mechanism: the plant's FaultInjector of rt/faults/, the same object
`rt.faults.for_bench(bench)` returns; kinds and fields in docs/faults.md):

        f = bench.inject("stop", message="Drv1_Cmd")         # -> Fault; FaultSpecError on a bad field
        bench.run_until(bench.t + 0.5)                       # faults act from the next step (or `start`)
        bench.faults                                         # injected, not yet cleared or expired
        bench.clear(f)                                       # one (a Fault or its id); clear() = all
        bench.kill("DRV1_CTRL")                              # SIGKILL (sig=...) a built-in controller
        bench.alive("DRV1_CTRL")                             # False
        bench.restart("DRV1_CTRL")                           # same argv; the run recovers

A deliberate kill (`kill`, or an injected `kill` fault) is not an error of `run_until` (an unexpected
death still is): in lockstep the plant waits for the node's acknowledge and ends `run_until` with
`LockstepTimeout` naming it after `ack_timeout_s`; in real time the plant reaches the command-timeout
safe state (DrvN_Status.CmdTimeout, Plant_Faults.Timeouts). After `restart` (before or after that
timeout) the plant re-sends its step burst until the new process acknowledges, as for a late controller
at start-up (`PlantNode.resend_burst`), waiting up to the plant's `join_timeout_s` for it to join; a
step interrupted by a LockstepTimeout is finished by the next `run_until`. Only processes can be killed:
a node swapped for an in-process controller or left external raises ValueError. `run_until(condition=...,
timeout_s=...)` is the way to wait for a condition (no separate wait_for).
"""
from __future__ import annotations

import signal as _signal
import threading
import time
from pathlib import Path

import numpy as np

from plant.hull import DEFAULT_DYNAMICS
from rt.config.processes import CtrlConfig
from rt.bus.urls import open_bus
from rt import faults as _faults
from rt.contract import registry
from rt.nodes.plant.node import PlantNode
from rt.config.processes import PlantNodeConfig
from rt.bench.launcher import bus_urls, controller_url
from rt.bench.supervisor import Supervisor, beips_argv, describe_exit


class Bench:
    def __init__(self, profile: str = "LP1", *, mode: str = "lockstep", bus: str | None = None,
                 external: tuple = (), controllers: dict | None = None, dt: float = 0.01, soc0: float = 1.0,
                 record_dir: str | Path | None = None, ack_timeout_s: float = 20.0, speed: float = 1.0,
                 dynamics: str = DEFAULT_DYNAMICS, damping: str = "revised"):
        self.swapped = dict(controllers or {})
        unknown = set(self.swapped) - set(registry.BY_NODE)
        if unknown:
            raise ValueError(f"cannot swap {sorted(unknown)}; controller nodes are {sorted(registry.BY_NODE)}")
        self.external = tuple(external)
        self.plant_url, self.node_url = bus_urls(bus)
        self._private_bus = bus is None
        self.cfg = PlantNodeConfig(profile=profile, dt=dt, mode=mode, speed=speed, external=self.external,
                                   dynamics=dynamics, damping=damping, soc0=soc0, ack_timeout_s=ack_timeout_s,
                                   record_dir=str(record_dir) if record_dir else None, progress=False)
        self.sup = Supervisor()
        self.frames: list[tuple[float, object]] = []
        self._threads: list[threading.Thread] = []
        self._thread_of: dict[str, threading.Thread] = {}
        self._nodes = []
        self._killed: dict[str, int] = {}      # node -> signal of a deliberate kill (not a run_until error)
        self._joining: set[str] = set()        # lockstep: restarted nodes that have not acknowledged yet
        self._ack_timeout_saved: float | None = None
        self.bus = None
        self.plant: PlantNode | None = None
        self._db = None

    # -- life cycle ----------------------------------------------------------------------------------
    def start(self) -> "Bench":
        self.bus = open_bus(self.plant_url)
        self.plant = PlantNode(self.bus, self.cfg)
        self.plant.tap = lambda t, m: self.frames.append((t, m))
        for spec in registry.builtin():
            node = spec.node
            if node in self.external:
                continue
            if node in self.swapped:
                self._start_inprocess(spec, self.swapped[node])
            else:
                url = controller_url(self.node_url, node, private_bus=self._private_bus, external=self.external,
                                     mode=self.cfg.mode, plant_dt_ms=self.cfg.dt * 1000.0)
                ctrl = CtrlConfig.for_spec(spec, bus=url, mode=self.cfg.mode, speed=self.cfg.speed, quiet=True,
                                        start_timeout=120.0)
                self.sup.start(node, beips_argv(*ctrl.to_argv()))
        return self

    def _start_inprocess(self, spec: registry.ControllerSpec, controller) -> None:
        from rt.nodes.ctrl.node import ControllerNode
        node = spec.node
        bus = open_bus(controller_url(self.node_url, node, private_bus=self._private_bus, external=self.external,
                                      mode=self.cfg.mode, plant_dt_ms=self.cfg.dt * 1000.0))
        cn = ControllerNode(spec.make_adapter(controller=controller), bus)
        self._nodes.append((cn, bus))
        th = threading.Thread(target=cn.run_lockstep, kwargs={"idle_timeout": 60.0, "start_timeout": 120.0},
                              name=f"bench-{node}", daemon=True)
        th.start()
        self._threads.append(th)
        self._thread_of[node] = th

    def stop(self) -> dict:
        """Stop everything; returns the plant summary."""
        summary = self.plant.summary() if self.plant else {}
        self.sup.stop_all()
        for cn, _ in self._nodes:
            cn.stop()
        for th in self._threads:
            th.join(5.0)
        for _, bus in self._nodes:
            bus.shutdown()
        if self.plant:
            self.plant.close()
        if self.bus:
            self.bus.shutdown()
            self.bus = None
        return summary

    def __enter__(self) -> "Bench":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- running -------------------------------------------------------------------------------------
    def run_until(self, t: float | None = None, *, condition=None, timeout_s: float | None = None) -> float:
        """Advance to sim time `t`, or until `condition(bench)` is true (checked every step), or until
        `timeout_s` of wall time. Raises if a controller process died. Returns the sim time reached."""
        t_end = t if t is not None else self.plant.profile.duration
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        if self._step_interrupted() and self.plant.k < int(t_end / self.plant.dt + 1e-9):
            self._finish_interrupted_step()
            if condition is not None and condition(self):
                return self.plant.t

        def cond():
            self._check_joined()
            if condition is not None and condition(self):
                return True
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"bench: condition not met within {timeout_s} s (sim time {self.plant.t:.2f} s)")
            self._check_deaths()
            return False
        self.plant.run(until=t_end, condition=cond)
        return self.plant.t

    def _check_deaths(self) -> None:
        for p in self.sup.poll():
            if p.name not in self._killed:
                raise RuntimeError(f"bench: controller {p.name} died ({describe_exit(p.returncode)})")

    # -- faults (rt/faults/) -------------------------------------------------------------------------
    @property
    def injector(self) -> "_faults.FaultInjector":
        """The plant's FaultInjector (the one `rt.faults.for_bench` returns), its process hook wired to
        `kill` so that an injected `kill` fault is a deliberate kill."""
        self._require_started()
        inj = self.plant.fault_injector()
        if getattr(inj.process_hook, "__self__", None) is not self:
            inj.process_hook = self._kill_hook
        return inj

    def inject(self, kind: str, **fields) -> "_faults.Fault":
        """Inject a fault of any kind (docs/faults.md: bus, signal, plant, process) with its fields
        (message, signal, node, index, value, prob, seed, bit, start, duration), validated as by
        FaultInjector.add (FaultSpecError, a ValueError, naming the field). Active from the next step
        (or `start`, sim s) for `duration` s or until cleared. `inject("kill", node=...)` kills at
        activation, as `kill(node)` does."""
        if kind == "kill" and isinstance(fields.get("node"), str) and fields["node"]:
            self._process(fields["node"])            # a clear error now, not a log line at activation
        return self.injector.add(kind, **fields)

    def clear(self, fault: "_faults.Fault | int | None" = None) -> int:
        """End one fault (a Fault from inject, or its id) or, with no argument, all; returns how many
        were ended (they stop acting at the next step). Killed processes stay dead: see restart."""
        fid = fault.id if isinstance(fault, _faults.Fault) else fault
        return self.injector.clear(fid)

    @property
    def faults(self) -> list:
        """The faults injected and neither cleared nor expired (`f.active`: applied by the plant yet)."""
        if self.plant is None or self.plant.injector is None:
            return []
        return [f for f in self.plant.injector.faults if not f.cleared]

    # -- process control -----------------------------------------------------------------------------
    def _require_started(self) -> None:
        if self.plant is None:
            raise RuntimeError("bench: not started (use `with Bench(...) as b` or Bench(...).start())")

    def _process(self, node: str):
        """The Proc of a built-in controller node, or a ValueError saying why there is none."""
        registry.by_node(node)                      # ValueError naming the controller nodes
        if node in self.swapped:
            raise ValueError(f"{node} runs in-process (swapped for a test controller by Bench(controllers=...)): "
                             f"there is no process to kill or restart")
        if node in self.external:
            raise ValueError(f"{node} is external (Bench(external=...)): the bench runs no process for it")
        self._require_started()
        return self.sup.procs[node]

    def _kill_hook(self, f) -> None:
        self.kill(f.node)

    def kill(self, node: str, sig: int = _signal.SIGKILL, *, wait_s: float = 10.0) -> int | None:
        """Send `sig` (default SIGKILL) to a built-in controller process. For SIGKILL/SIGTERM/SIGINT wait
        up to `wait_s` for it to end and return its exit status (negative: the signal), else None (e.g.
        SIGSTOP to make it hang). The death is deliberate: run_until does not raise for it."""
        p = self._process(node)
        self._killed[node] = int(sig)
        if p.popen is not None and p.popen.poll() is None:
            try:
                p.popen.send_signal(sig)
            except ProcessLookupError:
                pass
        if self.plant is not None and len(self.plant.fault_log) < 5000:
            self.plant.fault_log.append(f"t={self.plant.t:.2f} bench: {node} sent {_signal.Signals(sig).name}")
        if sig in (_signal.SIGKILL, _signal.SIGTERM, _signal.SIGINT):
            return self.sup.wait(node, wait_s)
        return None

    def restart(self, node: str) -> None:
        """Start a built-in controller again with the same argv (killing it first if it still runs, e.g.
        after SIGSTOP). In lockstep the plant re-sends its step burst until the new process acknowledges
        (up to the plant's join_timeout_s, then LockstepTimeout naming it); the ack timeout is back to
        its value once it has."""
        p = self._process(node)
        if p.popen is not None and p.popen.poll() is None:
            self._killed.setdefault(node, int(_signal.SIGKILL))
            p.popen.kill()
            p.popen.wait(10.0)
        self.sup.restart(node)
        self._killed.pop(node, None)
        if self.cfg.mode == "lockstep":
            tr = self.plant.tracker
            if not self._joining:
                self._ack_timeout_saved = tr.timeout_s
            self._joining.add(node)
            tr.timeout_s = max(tr.timeout_s, self.plant.cfg.join_timeout_s)

    def alive(self, node: str) -> bool:
        """Is the node's controller running? (a process, or the thread of a swapped-in controller)"""
        if node in self.swapped and node in self._thread_of:
            return self._thread_of[node].is_alive()
        p = self._process(node)
        return p.popen is not None and p.popen.poll() is None

    # -- lockstep recovery ---------------------------------------------------------------------------
    def _check_joined(self) -> None:
        """Restarted nodes that acknowledged a completed step have joined: restore the ack timeout."""
        if not self._joining:
            return
        tr = self.plant.tracker
        if tr.complete:
            self._joining -= set(tr.expected)
        if not self._joining and self._ack_timeout_saved is not None:
            tr.timeout_s, self._ack_timeout_saved = self._ack_timeout_saved, None

    def _step_interrupted(self) -> bool:
        """Lockstep: was the acknowledge wait of the current step interrupted (LockstepTimeout, Ctrl-C)?"""
        return self.plant.step_interrupted()

    def _finish_interrupted_step(self) -> None:
        """Finish a step whose acknowledge wait was interrupted, rather than start it again: the plant's
        `lockstep_step` resumes it (re-sends the burst until the missing nodes acknowledge)."""
        self.plant.lockstep_step()
        self._check_joined()

    def override_helm(self, **signals) -> None:
        """Override Helm_Cmd / Helm_ShoreCmd signals (e.g. Drv1SpeedRef=900, ShoreConnReq=1) from now on;
        `override_helm()` with no arguments returns to the profile."""
        if not signals:
            self.plant.helm_override.clear()
        self.plant.helm_override.update(signals)

    # -- reading -------------------------------------------------------------------------------------
    def signal(self, message: str, signal: str) -> tuple[np.ndarray, np.ndarray]:
        """(sim time, value) arrays of one signal, decoded from every frame of `message` seen so far."""
        if self._db is None:
            from rt.frames import database
            self._db = database.default_database()
        m = self._db.get_message_by_name(message)
        ts, vs = [], []
        for t, f in self.frames:
            if f.arbitration_id == m.frame_id and not f.is_extended_id:
                try:
                    d = m.decode(bytes(f.data), decode_choices=False)
                except Exception:  # noqa: BLE001 - malformed frames are the codec's business
                    continue
                ts.append(t)
                vs.append(float(d[signal]))
        return np.asarray(ts), np.asarray(vs)

    @property
    def t(self) -> float:
        return self.plant.t

    def summary(self) -> dict:
        return self.plant.summary()
