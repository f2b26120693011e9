"""Controller processes: a pure controller behind the CAN bus, as an ECU (`beips ctrl ...`).

A `ControllerNode` wraps one adapter (rt/contract/adapters.py), which wraps one pure controller object of
`controllers/`; rt/contract/registry.py builds the built-in ones:

    adapter  = registry.lookup("converter").make_adapter()   # or "charger", ("drive", 1|2); by_node("CHG_CTRL")
    node     = ControllerNode(adapter, bus)          # bus: any python-can bus (rt.bus.urls.open_bus)
    node.run_lockstep(idle_timeout=10.0)             # deterministic SIL (see rt/timing/lockstep.py)
    node.run_realtime(speed=1.0)                     # own FixedStepLoop at the command period

The adapter maps the latest decoded status signals to the controller's input dataclass and the
controller's outputs to command signals. Message and signal names only: frame IDs, scaling, cycle times
and value tables come from the DBC (rt.frames.codec / rt.timing.lockstep). The node steps at the DBC cycle time of its
command message (Conv_Cmd 10 ms, Chg_Cmd 100 ms, Drv1_Cmd / Drv2_Cmd 10 ms).

Input supervision: every required input message is held at its latest accepted value. A frame is
accepted when the codec decodes it (CRC and DLC right) with fresh alive-counter data and no NaN or
out-of-range signal. An input never accepted, or not accepted for more than `timeout_factor` (3) x its
DBC cycle time, makes the step *invalid*: the adapter's safe output is sent instead of the controller's
(drive: Enable 0, zero currents; converter: hold the last valid command; charger: contactor request
off, zero current) and the Fault bit of the node's acknowledge is set. Codec events (CRC, counter,
timeouts via `Codec.check_timeouts`) are counted in `node.codec.stats`; the node's own counters are in
`node.stats`.

Plausibility (rt/nodes/ctrl/plausibility.py, rules in rt/nodes/ctrl/plausibility.toml; on by default, `plausibility=False`
or `beips ctrl --no-plausibility` turns it off): every accepted input sample is also checked against physical rate limits,
analytical redundancy with a second message and stuck detection. A message with a violation within the
last `recover_s` (0.5 s) counts as an invalid input (safe output, Fault in the ack, counted in
`stats.invalid_inputs` per step and `stats.implausible[message][rule]` per violation). Redundant partner
messages that are not required inputs (e.g. the DAQ rest-bus Eng1_Signals for Drv1_Status.Speed) are
received too but never time the node out; without them those rules do not run.

Threads: in lockstep one thread receives and processes frames strictly in arrival order (no Notifier),
so a run is deterministic. Status frames are buffered and applied, stamped with the sim time t_k, when
SimClock(k) arrives. In real-time mode a receive thread stamps frames with the node's clock (wall time
x speed, i.e. sim seconds) and appends them to a deque (never blocks); the FixedStepLoop thread drains
and decodes them at each step, so the codec is used by one thread only.
"""
from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any

import can

from rt.bus.transmit import send_all
from rt.frames.codec import Codec
from rt.contract.adapters import Adapter
from rt.nodes.ctrl.stats import NodeStats
from rt.nodes.identity import SenderCheck
from rt.timing import join, lockstep
from rt.timing.meter import Meter, TimingReporter

_TIME_EPS = 1e-7          # s: "more than 3 cycles" must not flip on float rounding
_REJECT_EVENTS = frozenset({"nan", "out_of_range", "counter_repeated", "counter_skipped", "counter_stale",
                            "counter_resync"})


class ControllerNode:
    """One controller on a bus. See the module docstring.

    adapter          an `Adapter` (rt/contract/adapters.py; registry.lookup(...).make_adapter())
    bus              a python-can bus (may be None for unit use of `handle` / `on_clock` / `step`)
    codec            an `rt.frames.codec.Codec` (default: a new one on the default database)
    timeout_factor   input timeout in DBC cycle times (3)
    plausibility     True (default: rules of rt/nodes/ctrl/plausibility.toml for this node's inputs), False (off), a
                     path to a rule file, or an rt.nodes.ctrl.plausibility.PlausibilityMonitor
    """

    def __init__(self, adapter: Adapter, bus: can.BusABC | None = None, *, codec: Codec | None = None,
                 timeout_factor: float = 3.0, ack_in_realtime: bool = True, plausibility=True):
        self.adapter = adapter
        self.node = adapter.node
        self.bus = bus
        self.codec = Codec() if codec is None else codec
        self.timeout_factor = float(timeout_factor)
        self.ack_in_realtime = ack_in_realtime
        self.period_ms = lockstep.controller_period_ms(self.node)
        self.dt = self.period_ms / 1000.0
        self.ack_message = lockstep.ACK_MESSAGE[self.node]
        db = self.codec.db
        self.inputs = tuple(adapter.inputs)
        self._cycle_s = {n: db.get_message_by_name(n).cycle_time / 1000.0 for n in self.inputs}
        self._id_input = {self.codec.frame_id(n): n for n in self.inputs}
        self._plausibility(plausibility)
        self._clock_id = self.codec.frame_id(lockstep.CLOCK_MESSAGE)
        self._sync_id = self.codec.frame_id(join.SYNC_MESSAGE)
        self.hello_message = join.HELLO_MESSAGE[self.node]
        # sender identity (rt/nodes/identity.py): where the bus names senders, the plant process or the DBC's
        # sender (an external HELM) may send what this node reads; a frame with one of this node's own
        # identifiers is someone else's (no bus echoes a node's own frames to it)
        self.sender_check = SenderCheck(db, (self.node,), also=(lockstep.CLOCK_SENDER,))
        self._own_ids = self.sender_check.own_ids
        if bus is not None:
            # receive only SimClock, Plant_Sync, the input messages and the own identifiers (kernel filters
            # on SocketCAN, callback-level filtering on the zenoh interface)
            bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False}
                             for i in sorted({self._clock_id, self._sync_id, *self._id_input, *self._own_ids})])
        self.latest: dict[str, dict[str, float]] = {}     # message -> signals of the last accepted frame
        self.last_ok: dict[str, float] = {}               # message -> its time (node clock, s)
        self.pending: list[can.Message] = []               # lockstep: frames waiting for the next SimClock
        self._rxq: collections.deque = collections.deque()  # real-time: frames from the receive thread
        self.stats = NodeStats()
        self.meter = Meter()                  # where the time goes (rt/timing/meter.py)
        self.timing_out = TimingReporter(bus, self.node, self.meter)      # ... streamed to the telemetry
        self.sim_t = 0.0                      # lockstep: the sim time of the last SimClock
        if self.plausibility is not None:
            self.stats.implausible = self.plausibility.counts   # the monitor's dict: message -> rule -> n
        self.last_step: int | None = None
        self.last_clock: int | None = None
        self._clock_candidate: int | None = None   # a SimClock index off the sequence, not stepped
        self._resync_asked = False          # a Plant_Sync named this node's acknowledge missing since then
        self.last_fault = False
        self.last_invalid: list[str] = []
        self.last_commands: dict[str, dict[str, Any]] = {}
        self.joined = False                 # a Plant_Sync listed this node in Joined
        self.refused: str | None = None     # why this node must not run with the plant (then it stops)
        self._last_ack: can.Message | None = None  # the last acknowledge sent (sent again, byte for byte, on request)
        self._syncq: collections.deque = collections.deque()  # real-time: Plant_Sync frames
        self._stop = threading.Event()
        self._loop = None
        self._t0 = 0
        self._speed = 1.0

    def _plausibility(self, plausibility) -> None:
        """The plausibility monitor of the inputs (module docstring) and the redundant partner messages it
        reads besides them."""
        self.plausibility = None
        self._optional: frozenset[str] = frozenset()
        if plausibility is False or plausibility is None:
            return
        from rt.nodes.ctrl.plausibility import PlausibilityMonitor
        mon = plausibility if isinstance(plausibility, PlausibilityMonitor) else PlausibilityMonitor.for_inputs(
            self.inputs, path=None if plausibility is True else plausibility)
        self.plausibility = mon
        self._optional = frozenset(m for m in mon.extra_messages if m not in self._cycle_s)
        self._id_input.update({self.codec.frame_id(n): n for n in self._optional})

    # ------------------------------------------------------------------ input handling

    def apply(self, frames, now: float | None = None) -> None:
        """Decode frames in order and hold the accepted values. `now` overrides their timestamps."""
        codec = self.codec
        st = self.stats
        mon = self.plausibility
        for msg in frames:
            if now is not None:
                msg.timestamp = now
            d = codec.decode(msg)
            if d is None:
                st.dropped += 1
                continue
            name = d.name
            if name not in self._cycle_s:
                if name in self._optional and not (d.events and _REJECT_EVENTS.intersection(d.events)):
                    st.redundant_frames += 1
                    mon.observe(name, d.signals, msg.timestamp)      # redundant partner: never required
                else:
                    st.ignored += 1
                continue
            if d.events and _REJECT_EVENTS.intersection(d.events):
                st.rejected += 1
                continue
            self.latest[name] = d.signals
            self.last_ok[name] = msg.timestamp
            if mon is not None:
                mon.observe(name, d.signals, msg.timestamp)

    def invalid_inputs(self, now: float) -> list[str]:
        """Required inputs never accepted or older than timeout_factor x cycle at `now`, then those the
        plausibility monitor flags at `now`."""
        out = []
        f = self.timeout_factor
        for n in self.inputs:
            t = self.last_ok.get(n)
            if t is None or now - t > f * self._cycle_s[n] + _TIME_EPS:
                out.append(n)
        if self.plausibility is not None:
            for n in self.plausibility.implausible(now):
                if n not in out:
                    out.append(n)
        return out

    # ------------------------------------------------------------------ one controller step
    def step(self, now: float, step_index: int, *, overrun: bool = False, ack: bool = True) -> list[can.Message]:
        """Step the controller at node time `now` (s); return the frames to send (commands, then ack)."""
        st = self.stats
        self.codec.check_timeouts(now - _TIME_EPS, self.timeout_factor)   # counted in codec.stats.timeout
        invalid = self.invalid_inputs(now)
        st.steps += 1
        cmds = None
        to = self.meter.to
        if not invalid:
            try:
                to("compute")
                cmds = self.adapter.compute(self.dt, self.latest)
                to("encode")
                frames = [self.codec.encode(name, sig, clamp=True) for name, sig in cmds.items()]
                st.valid_steps += 1
            except Exception:      # an ECU never stops: count it, fall back to the safe output
                st.compute_errors += 1
                invalid = ["<compute>"]
                cmds = None
        if cmds is None:
            for n in invalid:
                st.invalid_inputs[n] = st.invalid_inputs.get(n, 0) + 1
            st.fault_steps += 1
            to("compute")
            cmds = self.adapter.safe(self.dt, self.latest, invalid)
            to("encode")
            frames = [self.codec.encode(name, sig, clamp=True) for name, sig in cmds.items()]
        st.cmd_frames += len(frames)
        fault = bool(invalid)
        if ack:
            self._last_ack = self.codec.encode(self.ack_message, {
                "StepIndex": int(step_index) & 0xFFFFFFFF, "Fault": int(fault),        # 1 FAULT, 0 OK
                "Overrun": int(bool(overrun))})
            frames.append(self._last_ack)
            st.acks += 1
        self.last_step = step_index
        self.last_fault = fault
        self.last_invalid = invalid
        self.last_commands = cmds
        to("other")
        self.meter.step()
        self.timing_out.tick(self.sim_t)
        return frames

    # ------------------------------------------------------------------ lockstep
    def on_clock(self, step_index: int, sim_time: float) -> list[can.Message]:
        """SimClock(k, t_k) arrived: apply the buffered frames (stamped t_k); if due, step and return
        the command frame(s) followed by the acknowledge, else []."""
        st = self.stats
        k = int(step_index)
        if self.last_clock is not None and k != self.last_clock + 1:
            if k == self.last_clock:
                st.clock_repeats += 1          # a re-sent burst: this step is done
                return []
            if not self._clock_follows(k):
                st.clock_gaps += 1             # off the sequence (a spoofed clock, or lost steps): no step
                return []
            st.clock_resyncs += 1
        self._clock_candidate, self._resync_asked = None, False
        self.last_clock = k
        st.clock_frames += 1
        t = round(float(sim_time), 4)     # SimTime resolution 0.1 ms
        self.sim_t = t
        frames, self.pending = self.pending, []
        self.apply(frames, t)
        if not lockstep.due_at(t, self.period_ms):
            return []
        return self.step(t, k)

    def _clock_follows(self, k: int) -> bool:
        """Follow a SimClock index off the sequence only when the plant confirms it: the same index again
        after a Plant_Sync named this node's acknowledge missing (a restarted plant joining again, or a step
        this node never saw, re-sent). A foreign clock frame, or a replayed run of them, never makes the
        node step."""
        if self._clock_candidate == k and self._resync_asked:
            return True
        self._clock_candidate, self._resync_asked = k, False
        return False

    # ------------------------------------------------------------------ join (protocol 2, rt/timing/join.py)
    def hello(self) -> can.Message:
        """This node's join announcement (<Node>_Hello: protocol, software version, DBC hash)."""
        self.stats.hellos += 1
        return self.codec.encode(self.hello_message, join.hello_signals(join.software_version()))

    def on_sync(self, signals: dict) -> list[can.Message]:
        """Plant_Sync arrived: note whether this node joined; stop if the plant refused it or speaks another
        protocol/DBC; send the last acknowledge again if the plant names it missing. Returns frames to send."""
        why = join.check_sync(signals)
        if why is not None:                 # another DBC or protocol: the Hello once more, then stop - a
            self.refused = why              # plant that missed the first Hello then names both hashes
            self.stop()
            return [self.hello()]
        if self.node in join.nodes(signals.get("Refused", 0)):
            self.refused = "the plant refused this node (the plant's output says why)"
            self.stop()
            return []
        if self.node in join.nodes(signals.get("Joined", 0)):
            self.joined = True
        missing = self.node in join.nodes(signals.get("AckMissing", 0))
        if missing and self._clock_candidate is not None:
            self._resync_asked = True
        if (missing and self._last_ack is not None
                and self.last_step is not None and self.last_step == self.last_clock):
            self.stats.re_acks += 1
            m = self._last_ack          # the same bytes (same counter): the plant drops it if it had it
            return [can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_extended_id=False)]
        return []

    def handle(self, msg: can.Message) -> list[can.Message]:
        """Lockstep: process one received frame in arrival order; returns the frames to send."""
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            self.stats.ignored += 1
            return []
        fid = msg.arbitration_id
        if self._spoofed(msg):
            return []
        if fid == self._clock_id:
            d = self.codec.decode(msg)
            if d is None:
                return []
            return self.on_clock(int(d.signals["StepIndex"]), float(d.signals["SimTime"]))
        if fid == self._sync_id:
            self.stats.syncs += 1
            d = self.codec.decode(msg)
            return [] if d is None or not d.ok else self.on_sync(d.signals)
        if fid in self._id_input:
            self.stats.rx_frames += 1
            self.pending.append(msg)
        else:
            self.stats.ignored += 1
        return []

    def _spoofed(self, msg: can.Message) -> bool:
        """Count and say True for a frame that cannot be from whom it claims (rt/nodes/identity.py)."""
        if self.sender_check.why(msg) is None:
            return False
        self.stats.spoofed += 1
        if msg.arbitration_id in self._own_ids:
            self.stats.own_id_frames += 1
        return True

    def _send(self, frames) -> None:
        # command(s) + ack in order (one Zenoh sample on the zenoh interface); a full queue waited out
        self.stats.tx_errors += len(send_all(self.bus, frames))

    def run_lockstep(self, idle_timeout: float = lockstep.DEFAULT_IDLE_TIMEOUT_S,
                     start_timeout: float | None = None, poll_s: float = 0.1) -> str:
        """Serve SimClock frames until none arrived for `idle_timeout` s (wall time; before the first one:
        `start_timeout`, default = idle_timeout), or `stop()`; announce the node (Hello) every
        join.HELLO_PERIOD_S until the plant lists it as joined or its first SimClock arrives. Returns
        "idle", "stop" or "refused" (the plant refused the node or speaks another protocol/DBC: `refused`)."""
        bus = self.bus
        self.meter.restart()                  # this thread's time from here on
        to = self.meter.to
        start_timeout = idle_timeout if start_timeout is None else start_timeout
        last = time.monotonic()
        next_hello = last
        while not self._stop.is_set():
            if not self.joined and self.last_clock is None and time.monotonic() >= next_hello:
                self._send([self.hello()])
                next_hello = time.monotonic() + join.HELLO_PERIOD_S
                poll = min(poll_s, join.HELLO_PERIOD_S)
            else:
                poll = poll_s
            to("receive")
            msg = bus.recv(timeout=poll)
            to("decode")
            now = time.monotonic()
            if msg is None:
                limit = idle_timeout if self.last_clock is not None else start_timeout
                if now - last > limit:
                    self.timing_out.final(self.sim_t)
                    return "idle"
                continue
            if msg.arbitration_id == self._clock_id:
                last = now
            out = self.handle(msg)
            if out:
                to("send")
                self._send(out)
        self.timing_out.final(self.sim_t)
        return "refused" if self.refused else "stop"

    # ------------------------------------------------------------------ real time
    def now(self) -> float:
        """Node clock in sim seconds (real-time mode): wall time since start x speed."""
        return (time.perf_counter_ns() - self._t0) * 1e-9 * self._speed

    def _recv_thread(self) -> None:
        bus, q, stop = self.bus, self._rxq, self._stop
        ids = self._id_input
        while not stop.is_set():
            try:
                msg = bus.recv(timeout=0.05)
            except can.CanError:
                if stop.is_set():
                    return
                time.sleep(0.05)
                continue
            if msg is None or msg.is_extended_id:
                continue
            if self._spoofed(msg):
                continue
            if msg.arbitration_id in ids:
                msg.timestamp = self.now()
                q.append(msg)
            elif msg.arbitration_id == self._sync_id:
                self._syncq.append(msg)

    def _rt_step(self, k: int, t_sim: float) -> None:
        self.sim_t = self.now()
        while self._syncq:                 # the readiness report: Hello until the plant lists this node
            self.stats.syncs += 1
            d = self.codec.decode(self._syncq.popleft())
            if d is not None and d.ok:
                self._send(self.on_sync(d.signals))     # (its Hello once more, when refused)
        if not self.joined and self.ack_in_realtime and k % max(1, round(join.HELLO_PERIOD_S / self.dt)) == 0:
            self._send([self.hello()])
        q = self._rxq
        frames = []
        while q:
            frames.append(q.popleft())
        self.stats.rx_frames += len(frames)
        self.apply(frames)
        overran = self._loop.overruns > self.stats.overruns
        self.stats.overruns = self._loop.overruns
        self._send(self.step(self.now(), k, overrun=overran, ack=self.ack_in_realtime))

    def run_realtime(self, speed: float = 1.0, duration: float | None = None, **loop_kw) -> str:
        """Step at the command period on a FixedStepLoop paced at `speed` x real time, for `duration`
        sim seconds (None: until stop()). Returns the loop's stop reason."""
        from rt.timing.loop import FixedStepLoop
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError("real-time mode needs a finite speed > 0 (use lockstep for as-fast-as-possible)")
        self._speed = float(speed)
        self._t0 = time.perf_counter_ns()
        th = threading.Thread(target=self._recv_thread, name=f"{self.node}-rx", daemon=True)
        self._loop = FixedStepLoop(self.dt, self._rt_step, speed=speed, **loop_kw)
        th.start()
        try:
            n = None if duration is None else max(0, int(round(duration / self.dt)))
            self._loop.run(n_steps=n)
            return self._loop.stop_reason or "stop"
        finally:
            self._stop.set()
            th.join(timeout=1.0)

    # ------------------------------------------------------------------ control, report
    def stop(self) -> None:
        """Ask run_lockstep / run_realtime to return (thread- and signal-handler-safe)."""
        self._stop.set()
        if self._loop is not None:
            self._loop.stop()

    def summary(self) -> dict:
        c = self.codec.stats
        out = {"node": self.node, "period_ms": self.period_ms, "last_step": self.last_step,
               "last_fault": self.last_fault, "joined": self.joined, "refused": self.refused,
               "node_stats": self.stats.as_dict(),
               "codec": {k: getattr(c, k) for k in (
                   "rx_frames", "rx_ok", "tx_frames", "bad_crc", "wrong_dlc", "unknown_id", "timeout",
                   "counter_repeated", "counter_skipped", "counter_stale", "counter_resync", "frames_lost", "out_of_range",
                   "nan", "clamped")}}
        if self.plausibility is not None:
            out["plausibility"] = self.plausibility.summary()
        if self._loop is not None:
            out["timing"] = self._loop.stats().as_dict()
        out["time_use"] = self.meter.report(self.sim_t)
        return out
