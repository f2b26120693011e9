"""The plant process: the Klitsa plant behind the bus. `PlantNode` drives the loop; its collaborators
in rt/nodes/ do the rest:
  commands.py        command supervision (freshness, safe states, rejected frames, built-in HELM);
  status.py          the signals of every message the plant sends (status, DAQ rest-bus, helm);
  monitors.py        protection trips and a stuck azimuth servo;
  live_params.py     the parameters `beips param` changes while it runs (applied before a step);
  sinks.py           the frame sinks (CAN recorder, log stream, test tap), fed from one fan-out;
  plant_lockstep.py  the acknowledge wait of a lockstep step (re-sends, start-up) and the lanes;
  plant_report.py    the step timing, the faults and the run summary.

Every step the node
  * drains the bus: each frame goes to the sinks, is decoded by the codec (counter/CRC/DLC/range checks,
    counted) and, if it is a command, handed to the command supervisor (an acknowledge to the tracker);
  * applies the latest fresh commands (or the safe states) to the plant inputs;
  * advances the physics one fixed step, then runs the monitors;
  * sends every plant message of both DBC files due at this step, plus SimClock last, as one burst.

Fault injection (rt/faults): an optional FaultInjector (`fault_injector()`, cfg.faults scenario
file, the control plane's key beips/control/<channel> answered on zenoh buses) is consulted every
step: update() in drain(), rx() on every received frame, signals()/tx() in the send burst, apply_plant()
after the commands.

Lockstep (rt/timing/lockstep.py): status frames due at step k, then SimClock(k); wait for the acknowledges
of the controllers due at k; apply the commands; advance the physics to t_{k+1}. Real time: the same step
body on a FixedStepLoop (rt/timing/loop.py) with absolute deadlines; controllers run on their own clocks.
"""
from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import can

from plant.klitsa import KlitsaPlant, PlantIn
from rt.base.params import resolve
from rt.base.progress import progress
from plant.profiles import load_profile
from rt.bus.recorder import CanRecorder
from rt.bus.transmit import send_all
from rt.frames.codec import Codec
from rt.nodes.plant import report as plant_report
from rt.summary.accounting import PhaseAccumulator, accumulate
from controllers.charge import MODE_NAMES as CHARGE_MODE_NAMES
from rt.nodes.plant.commands import CommandSupervisor
from rt.contract.wiring import fits_can
from rt.nodes.identity import SenderCheck
from rt.nodes.plant.live_params import LiveParams
from rt.nodes.plant.monitors import FAULT_LOG_MAX, PlantMonitors
from rt.config.processes import PlantNodeConfig
from rt.nodes.plant.lockstep import AckWait, Join, Lanes, Stopped
from rt.nodes.plant.fanout import FrameFanout, LogStream, Tap
from rt.nodes.plant.status import STATUS
from rt.timing import lockstep
from rt.timing.meter import Meter, TimingReporter
from rt.timing.realtime import realtime_context

log = logging.getLogger("plant")    # diagnostics; the CLI prints results (rt/cli/__init__.py)
CODEC_LOG_MAX = 1000        # codec events beyond this many fault-log entries are only counted


class PlantNode:
    """The plant behind `bus`, configured by `cfg`. `run()` steps it to the end, in lockstep or real time;
    the parts of a step (`drain`, `apply_commands`, `physics_step`, `send_due`) serve the in-process
    bench too. State: step `k`, sim time `t`, `plant` (KlitsaPlant) and its inputs `inp`; collaborators
    `commands`, `monitors`, `frames` (the frame sinks), `acks` and `lanes`; counters `faults`, `fault_log`."""

    _steps_per_s = 1            # real time: steps between two clock lines of the side file (set by run())
    control_token_path = None       # the file of the run's control token, once `enable_control` wrote it

    def __init__(self, bus: can.BusABC, cfg: PlantNodeConfig, *, echo=print):
        self.bus = bus
        self.cfg = cfg
        self.echo = echo
        self._physics(cfg)
        self.codec = Codec(on_event=self._on_codec_event)
        self.faults: dict[str, int] = {"timeouts": 0, "rejected_commands": 0, "conv_trips": 0, "spoofed": 0,
                                       "send_failed": 0, "acks_resent": 0}
        self.fault_log: list[str] = []
        self.external = tuple(cfg.external)
        helm_internal = "HELM" not in self.external
        self.senders = ("PLANT", *lockstep.daq_senders(), *(("HELM",) if helm_internal else ()))
        self.controllers = tuple(lockstep.CONTROLLER_NODES)     # built-in or external: all take part
        # sender identity (rt/nodes/identity.py); a plant publishing under a source tag (the launcher's private
        # bus) takes other nodes' frames only from tagged senders: there every node publishes under its name
        self.sender_check = SenderCheck(self.codec.db, self.senders,
                                        tags_required=getattr(bus, "tag", None) is not None)
        self.commands = CommandSupervisor(cfg, helm_internal=helm_internal, faults=self.faults,
                                          log=self.fault_log)
        self.cmds = self.commands.cmds                   # CommandState per command message
        self.helm_override = self.commands.helm_override
        self.monitors = PlantMonitors(cfg, faults=self.faults, log=self.fault_log)
        self.frames = FrameFanout(lambda: self.t)
        self.recorder, self.logstream = self._open_sinks(cfg.mode == "lockstep")
        self.live = LiveParams.for_node(self)   # `beips param` (rt/nodes/plant/live_params.py)
        self._tap: Tap | None = None
        self.loop = None
        self.rt_report = None                   # real-time mode: what realtime_context applied/refused
        self.stopped = False
        self._lockstep(bus, cfg)
        self.injector = None
        self.control = None
        if cfg.faults:
            self.fault_injector().load(cfg.faults)
        if cfg.control or (cfg.control is None and hasattr(bus, "_shared")):
            self.enable_control()

    def _physics(self, cfg: PlantNodeConfig) -> None:
        """The plant of `cfg` at the profile's start, its inputs, step, accounting and step timing."""
        self.params = resolve(cfg.params)
        fits_can(self.params)                  # ValueError: the design does not fit the CAN database
        self.profile = load_profile(cfg.profile)
        self.plant = KlitsaPlant(self.params, dynamics=cfg.dynamics, damping=cfg.damping, soc0=cfg.soc0)
        s0 = self.profile.sample(0.0)
        self.plant.reset_ship(motor_speed_rpm=s0.speed_ref_rpm, azimuth_deg=s0.azimuth_ref_deg,
                              clutch=s0.clutch, u=s0.surge_u_m_s)
        self.dt = cfg.dt
        self.dt_ms = cfg.dt * 1000.0
        self.plant.prepare(self.dt)             # no matrix exponential on the step path
        self.k = 0
        self.t = 0.0
        self.sample = s0
        self.inp = PlantIn()
        self.acc = PhaseAccumulator()
        self.exec_time = plant_report.StepTiming()
        self.meter = Meter()                    # where the time goes (rt/timing/meter.py)
        self.timing_out = TimingReporter(self.bus, "PLANT", self.meter)     # ... streamed to the telemetry
        self._n_active = None                   # converters active at the previous step (switch count)
        self._charge_mode_last = None

    def _lockstep(self, bus, cfg: PlantNodeConfig) -> None:
        """The plant's side of the lockstep protocol: the acknowledge tracker and wait, the join, the lanes."""
        self._ack_ids = frozenset(self.codec.frame_id(m) for m in lockstep.ACK_NODE)
        self._last_ack: dict[int, bytes] = {}
        self.tracker = lockstep.AckTracker(timeout_s=cfg.ack_timeout_s)
        self.ctrl_fault_acks: dict[str, int] = {}
        self._first_step = 0
        self._burst: list = []
        self.join = Join(self.controllers, self.codec, self._transmit)
        self.acks = AckWait(bus, self.tracker, cfg, handle=self.handle, resend=self.resend_burst,
                            join_state=self.join, say=self._say, stopped=lambda: self.stopped, meter=self.meter)
        self.lanes = (Lanes.open(bus, self.controllers, self.dt_ms, self._note) if cfg.mode == "lockstep"
                      else Lanes(bus, (), self.dt_ms, self._note))

    def _open_sinks(self, lock: bool):
        """The listeners of `frames`: the CAN recorder (one time base for every frame: epoch + sim time in
        lockstep, the wall clock of each frame's moment in real time), the log stream on buses that have one
        (zenoh: its `stream="log"` readers). The tap is set later. StorageError if the log cannot be made."""
        rec = log = None
        if self.cfg.record_dir:
            epoch = self.cfg.log_epoch if self.cfg.log_epoch is not None else float(int(time.time()))
            frames = self.frames
            rec = frames.add(CanRecorder(self.cfg.record_dir, canonical=lock,
                                         clock=frames.sim_time if lock else (lambda: frames.wall),
                                         formats=self.cfg.record_formats, epoch=epoch if lock else 0.0))
        publish = getattr(self.bus, "publish_log", None)
        if publish is not None:
            log = self.frames.add(LogStream(self.frames, publish,
                                            on_error=lambda exc: self._note(f"log stream publish failed: {exc}")))
        return rec, log

    @property
    def tap(self):
        """Optional callable(t_sim, can.Message) for every frame sent or received (a listener of `frames`)."""
        return self._tap.fn if self._tap is not None else None

    @tap.setter
    def tap(self, fn) -> None:
        if self._tap is not None:
            self.frames.remove(self._tap)
            self._tap = None
        if fn is not None:
            self._tap = self.frames.add(Tap(self.frames, fn), first=True)

    def enable_control(self):
        """Answer `beips fault`, `beips helm`, `beips param` on the control plane (rt/control, the key
        beips/control/<channel>; Zenoh buses only): the fault ops, the helm's and the live parameters',
        each request carrying the run's token (rt/control/token.py: written 0600 into the record
        directory, or a private temporary directory without one)."""
        if self.control is not None or not hasattr(self.bus, "_shared"):
            return self.control
        from rt.control.server import ControlServer
        from rt.control.token import write_token
        token, self.control_token_path = write_token(self.cfg.record_dir)
        private = None if self.cfg.record_dir else self.control_token_path.parent
        if private is not None:
            log.info("control token: %s (beips fault/helm/param --token-file)", self.control_token_path)
        self.control = server = ControlServer(self.bus, token=token, private_dir=private)
        for op, (handler, fields) in self.control_handlers().items():
            server.register(op, handler, fields)
        return server

    def control_handlers(self) -> dict:
        """op -> (handler, the fields it takes or None) of the control plane (`enable_control`)."""
        from rt import faults
        helm = self.commands.helm_command
        out = {op: (self.fault_injector().submit, faults.OP_FIELDS[op]) for op in faults.OPS}
        out["helm"] = (lambda cmd: self.live.note_helm(cmd, helm(cmd, self.codec, self.t), self.t),
                       {"set": dict, "clear": bool})
        out["param"] = (lambda cmd: self.live.command(cmd, self.t), {"get": list, "set": dict})
        return out

    def fault_injector(self):
        """The node's FaultInjector (created on first use). Under `beips run` its process hook asks the
        launcher to kill a process it started (rt/faults/processes.py: the launcher's kill channel)."""
        if self.injector is None:
            from rt.faults import FaultInjector, killer_from_env
            self.injector = FaultInjector(strings=lambda: self.plant.battery.np)   # string_lost leaves one
            self.injector.process_hook = killer_from_env()
        return self.injector

    def _note(self, text: str) -> None:
        self.fault_log.append(f"t={self.t:.2f} {text}")

    # -- receive -----------------------------------------------------------------------------------
    def _on_codec_event(self, ev) -> None:
        if ev.kind == "clamped":
            return      # counted in codec.stats.clamped
        if len(self.fault_log) < CODEC_LOG_MAX:
            self._note(f"{ev.kind} {ev.message or hex(ev.frame_id or 0)}: {ev.detail}")

    def handle(self, msg: can.Message) -> None:
        if self.injector is not None:
            for m in self.injector.rx(self.t, msg):
                self._handle(m)
            return
        self._handle(msg)

    def _say(self, text: str) -> None:
        log.info("%s", text)          # the CLI shows these on stderr ("plant: ..."); rt/cli/__init__.py

    def _handle(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if fid in self._ack_ids and not msg.is_extended_id and self._last_ack.get(fid) == bytes(msg.data):
            # the acknowledge used last, sent again byte for byte (Plant_Sync.AckMissing) after it had
            # arrived: no news, not recorded (the log stays canonical)
            self.faults["acks_resent"] += 1
            return
        if not msg.is_extended_id and (why := self.sender_check.why(msg)) is not None:
            self.faults["spoofed"] += 1
            if self.faults["spoofed"] <= 20:
                self._note(f"spoofed frame 0x{msg.arbitration_id:03X} dropped: it {why}")
            self.frames.received(msg)  # in the record, as received; never used
            return
        if msg.arbitration_id in self.join.ids and not msg.is_extended_id:
            node = self.join.hello(msg)    # join frames: answered, not recorded (the log is the simulation's)
            if node is not None:           # a (new) process of that node: its acknowledges' counter
                self.tracker.restart(node)     # sequence starts again
                self._last_ack.pop(self.codec.frame_id(lockstep.ACK_MESSAGE[node]), None)
            return
        self.frames.received(msg)
        d = self.codec.decode(msg)
        if d is None:
            return
        if d.name not in lockstep.ACK_NODE:
            self.commands.receive(d, self.t)
        elif self.cfg.mode == "lockstep":
            # acknowledges only matter in lockstep (in real time the tracker never expects a step, and
            # feeding it would keep every acknowledge as 'early' - unbounded memory); one out of counter
            # sequence is counted and never used (AckTracker), a byte-identical copy of a used one is a
            # re-send (above)
            bad = self.tracker.stats["bad_counter"]
            self.tracker.on_decoded(d)
            if self.tracker.stats["bad_counter"] == bad:
                self._last_ack[fid] = bytes(msg.data)
        elif d.ok and d.signals.get("Fault"):
            # real time: count the acknowledges that report a fault (input timeout or implausible
            # input, rt/nodes/ctrl/node.py), as the lockstep path does from the tracker
            node = lockstep.ACK_NODE[d.name]
            self.ctrl_fault_acks[node] = self.ctrl_fault_acks.get(node, 0) + 1

    def drain(self) -> None:
        if self.injector is not None:
            self.injector.update(self.t, self.plant)
            for m in self.injector.rx_due(self.t):
                self._handle(m)
        recv, to = self.bus.recv, self.meter.to
        while True:
            to("receive")
            m = recv(0.0)
            if m is None:
                to("other")
                return
            to("decode")
            self.handle(m)

    # -- commands -> plant inputs --------------------------------------------------------------------
    def apply_commands(self) -> None:
        """The supervised commands, the profile's scenario inputs and the injected plant faults into
        the plant inputs."""
        inp, s = self.inp, self.sample
        self.live.apply_pending(self.t)
        self.commands.apply(inp, self.t, s, self.plant.out.battery)
        mode = self.commands.chg_mode
        if mode != self._charge_mode_last:
            self.acc.charge_modes.append((round(self.t, 2), CHARGE_MODE_NAMES.get(mode, "?")))
            self._charge_mode_last = mode
        inp.hotel_ac_w = s.hotel_kw * 1e3 * self.live.hotel_scale
        inp.prescribed_speed = s.surge_u_m_s
        inp.berth = s.berth
        if self.injector is not None:
            self.injector.reset_plant_inputs(inp)
            self.injector.apply_plant(self.t, inp, self.plant)

    # -- send ------------------------------------------------------------------------------------------
    def _signals(self, name: str) -> dict:
        """The signals of plant message `name` now (rt/nodes/plant/status.py)."""
        return STATUS[name](self)

    def send_due(self, k: int) -> None:
        """Every message due at step k, then SimClock(k) last - as one burst (one Zenoh sample on the
        zenoh interface, `send_many`; frame by frame on other buses)."""
        burst = []
        inj = self.injector
        to = self.meter.to
        to("encode")
        for name in lockstep.messages_due(k, self.dt_ms, self.senders):
            sig = self._signals(name)
            if inj is not None:
                sig = inj.signals(self.t, name, sig, self.codec)
            try:
                burst.append(self.codec.encode(name, sig, clamp=True, timestamp=self.t))
            except ValueError as exc:        # NaN from the physics or a signal fault: skip the frame, count it
                self.faults["encode_errors"] = self.faults.get("encode_errors", 0) + 1
                if len(self.fault_log) < FAULT_LOG_MAX:
                    self._note(f"{name} not sent: {exc}")
        if inj is not None:
            burst = inj.tx(self.t, burst) + inj.tx_due(self.t)
        burst.append(self.codec.encode(lockstep.CLOCK_MESSAGE, lockstep.clock_signals(k, self.dt_ms),
                                       timestamp=self.t))
        self._burst = burst
        to("send")
        self._transmit(burst)
        self.lanes.flush(k)
        to("record")
        self.frames.sent(burst)
        to("other")

    def _transmit(self, msgs: list) -> None:
        for m, why in send_all(self.bus, msgs):        # in order; a full transmit queue waited out
            self.faults["send_failed"] = self.faults.get("send_failed", 0) + 1
            if self.faults["send_failed"] <= 20:
                self._note(f"send of 0x{m.arbitration_id:03X} failed: {why}")

    def resend_burst(self) -> None:
        """Send the step's frames again, byte for byte (same alive counters), and not to the sinks:
        the log then does not depend on when a late controller joined."""
        self._transmit(self._burst)
        self.lanes.flush(self.k)

    # -- the step --------------------------------------------------------------------------------------
    def physics_step(self) -> None:
        t0 = time.perf_counter()
        ocv0 = self.plant.out.battery.energy_ocv_J
        o = self.plant.step(self.dt, self.inp)
        accumulate(self.acc, self.sample.phase, self.dt, o, ocv0, self.sample.crossing)
        n = o.grid.n_active
        if n and self._n_active and n != self._n_active:    # a cut-in or cut-out of a converter
            self.acc.switches += 1
        self._n_active = n
        if self.k % 10 == 0:
            self.acc.v_bus.append(o.grid.v_bus)
        self.k += 1
        self.t = self.k * self.dt
        self.sample = self.profile.sample(self.t)
        self.monitors.check(self.t, o, self.inp.azimuth_ref_deg)
        self.exec_time.record((time.perf_counter() - t0) * 1e6)

    def azimuth_stuck_flags(self) -> tuple[bool, bool]:
        return self.monitors.azimuth_stuck_flags()

    def step_interrupted(self) -> bool:
        """Lockstep: did the acknowledge wait of the current step end in an exception (LockstepTimeout,
        Ctrl-C)? Then the next `lockstep_step` resumes that step instead of starting it again."""
        return self.cfg.mode == "lockstep" and self.acks.interrupted(self.k)

    def lockstep_step(self) -> None:
        k = self.k
        if self.step_interrupted():
            self.acks.resume()
        else:
            self.drain()
            self.tracker.expect(k, lockstep.nodes_due(k, self.dt_ms, self.controllers))
            self.send_due(k)
            if k == self._first_step:
                self.acks.startup()
        # the previous step's recording and log-stream batch, now that the controllers have this step's
        # frames (off the critical path: between the last acknowledge and the next burst)
        to = self.meter.to
        to("record")
        if self.recorder:
            self.recorder.write_deferred()
        if self.logstream is not None:
            self.logstream.publish()
        self.acks.wait()
        to("record")
        if self.recorder:
            self.recorder.end_step(defer=True)      # written during the next step's wait
        to("compute")
        for node, f in self.tracker.faults.items():
            if f:
                self.ctrl_fault_acks[node] = self.ctrl_fault_acks.get(node, 0) + 1
        self.apply_commands()
        self.physics_step()
        to("other")
        self.meter.step()
        self.timing_out.tick(self.t)

    def realtime_step(self, k: int, t_sim: float) -> None:
        t0 = time.perf_counter()
        self.drain()
        self.meter.to("compute")
        self.apply_commands()
        self.physics_step()
        if self.k % self._steps_per_s == 0:
            self.live.event(self.t, {"kind": "clock"})   # real time: the side file pairs sim and wall time
        self.send_due(self.k)
        self.meter.step()
        self.timing_out.tick(self.t)
        if self.logstream is not None:
            self.logstream.publish()
        self.exec_time.record((time.perf_counter() - t0) * 1e6)
        if self.loop is not None and self.k % 1000 == 0:
            self.exec_time.overruns = self.loop.stats().overruns

    # -- run -------------------------------------------------------------------------------------------
    def run(self, until: float | None = None, condition=None) -> None:
        """Run to `until` (sim s; default: cfg.until or the profile end) or until `condition()` is true."""
        t_end = until if until is not None else (self.cfg.until if self.cfg.until is not None
                                                 else self.profile.duration)
        n_end = int(math.floor(t_end / self.dt + 1e-9))
        bar = progress(t_end, initial=self.t, desc=f"plant {self.profile.name} {self.cfg.mode}",
                       enabled=self.cfg.progress, mininterval=1.0)
        with bar:
            if self.k == self._first_step:
                self._wait_log_reader()
            if self.cfg.mode == "lockstep":
                while self.k < n_end and not self.stopped:
                    try:
                        self.lockstep_step()
                    except Stopped:
                        break
                    if self.k % 100 == 0:
                        bar.to(self.t)
                    if condition is not None and condition():
                        break
            else:
                from rt.timing.loop import FixedStepLoop
                self._steps_per_s = max(1, round(1.0 / self.dt))
                if self.k == self._first_step:
                    self.live.event(self.t, {"kind": "clock"})
                self.send_due(self.k)

                def until_fn():
                    if self.k % 100 == 0:
                        bar.to(self.t)
                    return self.stopped or self.k >= n_end or (condition is not None and condition())
                cfg = self.cfg
                with realtime_context(cpus=cfg.cpus, lock_memory=cfg.lock_memory, gc=cfg.gc) as rep:
                    self.rt_report = rep
                    self.loop = FixedStepLoop(self.dt, self.realtime_step, speed=cfg.speed,
                                              overrun_policy=cfg.overrun_policy, idle_fn=rep.idle)
                    self.loop.run(until=until_fn)
                self.exec_time.overruns = self.loop.stats().overruns
            bar.to(self.t)
        self.timing_out.final(self.t)

    def _wait_log_reader(self) -> None:
        wait = getattr(self.bus, "wait_log_subscriber", None)
        if self.cfg.wait_log_s <= 0 or wait is None:
            return
        if not wait(self.cfg.wait_log_s):
            self.fault_log.append(f"no log-stream reader after {self.cfg.wait_log_s:g} s: started without it")
            log.warning("no log-stream reader (telemetry) after %g s: starting without it", self.cfg.wait_log_s)

    def stop(self) -> None:
        self.stopped = True
        if self.loop is not None:
            self.loop.stop()

    def close(self) -> None:
        if self.control is not None:
            self.control.close()
            self.control = None
        self.frames.stop()          # the log stream's last batch, the recorder's files

    # -- results ---------------------------------------------------------------------------------------
    def timing(self) -> dict:
        return plant_report.timing(self)

    def fault_summary(self) -> dict:
        return plant_report.fault_summary(self)

    def summary(self) -> dict:
        return plant_report.summary(self)


def write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, default=str) + "\n")
