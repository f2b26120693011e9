"""Lockstep (deterministic SIL) protocol: constants and pure helpers shared by the plant and the controllers.

Everything is derived from the DBC files (`rt.frames.database`): which node acknowledges with which message, which
command messages a controller sends, and at which period it steps (the cycle time of its command).

Protocol (one plant step k, sim time t_k = k * dt_plant, dt_plant default 10 ms)
--------------------------------------------------------------------------------
1. PLANT sends every status frame due at step k (`messages_due(k, dt_ms)`: a message of cycle c ms is due
   when (k * dt_ms) % c == 0; frame-identifier order), then ``SimClock(StepIndex=k, SimTime=t_k)`` LAST
   (`clock_signals(k, dt_ms)`).
2. A controller receiving SimClock(k) is due when round(t_k * 1000) % period_ms == 0 (`due_at(t_k,
   period_ms)`; the plant computes the same with `due(k, dt_ms, period_ms)`). If due it applies every
   frame received before that SimClock (in arrival order), steps its controller with dt = its period,
   sends its command frame(s), then its acknowledge (`ACK_MESSAGE[node]`, StepIndex = k, Fault = an
   input missing / timed out, Overrun = 0). If not due it does nothing (no acknowledge).
3. PLANT waits for the acknowledges of step k from every controller node due at step k (`AckTracker`),
   with a timeout (default 30 s) that ends the run with `LockstepTimeout` naming the missing node(s); then
   it applies the commands and advances the physics to t_{k+1}. While it waits it repeats the step's
   burst every second, preceded by a Plant_Sync naming the missing acknowledges (a controller that had
   acknowledged sends it again: a lost frame is recovered).
The first step is the join (protocol 2, rt/timing/join.py): every controller announces itself with its
*_Hello until the plant's Plant_Sync lists it, and the plant repeats step 0 until every controller has
joined (`join_timeout_s`), so a slow start is told apart from a hung node. docs/lockstep.md has it all.

Sim times are compared in microseconds, so dt_ms may be fractional; it must be a multiple of 0.1 ms (the
resolution of SimClock.SimTime) for `due` and `due_at` to agree.
"""
from __future__ import annotations

import functools
import time
from typing import Callable, Iterable

from rt.frames import database

CLOCK_MESSAGE = "SimClock"
CLOCK_SENDER = "PLANT"
ACK_SUFFIX = "_Ack"
HELLO_SUFFIX = "_Hello"               # the join frames (rt/timing/join.py), not commands
DEFAULT_PLANT_DT_MS = 10.0
DEFAULT_REALTIME_RATE_HZ = 1000.0     # the runtime issue's real-time rate
DEFAULT_ACK_TIMEOUT_S = 30.0     # after the join: a hung node, not a slow start (a loaded 2-core box stalls seconds)
DEFAULT_IDLE_TIMEOUT_S = 120.0    # a controller gives the plant up only after this long without SimClock


def _ack_table(db) -> dict[str, str]:
    out: dict[str, str] = {}
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        if m.name.endswith(ACK_SUFFIX):
            for s in m.senders:
                if s in out:
                    raise ValueError(f"node {s} sends two acknowledge messages: {out[s]}, {m.name}")
                out[s] = m.name
    return out


def _command_table(db, acks: dict[str, str]) -> dict[str, tuple[str, ...]]:
    return {node: tuple(m.name for m in database.messages_sent_by(node, db)
                        if m.name != ack and not m.name.endswith(HELLO_SUFFIX))
            for node, ack in acks.items()}


_DB = database.default_database()

#: controller node -> its lockstep acknowledge message, e.g. {"CONV_CTRL": "ConvCtrl_Ack", ...}
ACK_MESSAGE: dict[str, str] = _ack_table(_DB)
#: acknowledge message -> node
ACK_NODE: dict[str, str] = {v: k for k, v in ACK_MESSAGE.items()}
#: controller node -> the command message(s) it sends every step (frame-identifier order)
COMMAND_MESSAGES: dict[str, tuple[str, ...]] = _command_table(_DB, ACK_MESSAGE)
#: the nodes that take part in lockstep as controllers, in acknowledge-identifier order
CONTROLLER_NODES: tuple[str, ...] = tuple(ACK_MESSAGE)
#: acknowledge message -> the modulus of its alive counter (16 for the 4-bit counters)
ACK_COUNTER_MOD: dict[str, int] = {
    a: 1 << database.counter_signal(_DB.get_message_by_name(a)).length for a in ACK_NODE
    if database.counter_signal(_DB.get_message_by_name(a)) is not None}


def _cycle_ms(msg) -> float | None:
    return None if not msg.cycle_time else float(msg.cycle_time)


def controller_period_ms(node: str, db=None) -> int:
    """Step period of a controller node in ms: the DBC cycle time of its command message (the shortest,
    if it sends several). Conv_Cmd 10, Chg_Cmd 100, Drv1_Cmd/Drv2_Cmd 10."""
    return _period_ms(node) if db is None else _period_of(node, db)


@functools.lru_cache(maxsize=64)
def _period_ms(node: str) -> int:
    return _period_of(node, None)


def _period_of(node: str, db) -> int:
    if db is None:
        cmds = COMMAND_MESSAGES.get(node)
        db = _DB
    else:
        cmds = _command_table(db, _ack_table(db)).get(node)
    if not cmds:
        raise ValueError(f"{node!r} is not a lockstep controller node; known: {', '.join(CONTROLLER_NODES)}")
    cycles = [_cycle_ms(db.get_message_by_name(n)) for n in cmds]
    cycles = [c for c in cycles if c]
    if not cycles:
        raise ValueError(f"{node}: none of its command messages {cmds} has a GenMsgCycleTime")
    return int(round(min(cycles)))


def _us(ms: float) -> int:
    return int(round(ms * 1000.0))


def plant_rate_hz(mode: str, rate: float | None = None) -> float:
    """The plant step rate `beips plant` uses: `rate` if given, else 100 Hz (the 10 ms offline step) in
    lockstep and 1 kHz in real time."""
    return float(rate) if rate else (1000.0 / DEFAULT_PLANT_DT_MS if mode == "lockstep" else DEFAULT_REALTIME_RATE_HZ)


def lane_period_ms(node: str, plant_dt_ms: float) -> int | None:
    """Lockstep: the period of the plant's lane a controller node reads (rt/bus/zenoh/bus.py lanes) - its step
    period if that is longer than the plant step (the charger, 100 ms), else None (it reads every burst)."""
    p = controller_period_ms(node)
    return p if p > plant_dt_ms + 1e-9 else None


def sim_time_s(step_index: int, dt_ms: float = DEFAULT_PLANT_DT_MS) -> float:
    """t_k = k * dt (seconds)."""
    return step_index * dt_ms / 1000.0


def clock_signals(step_index: int, dt_ms: float = DEFAULT_PLANT_DT_MS) -> dict[str, float | int]:
    """Signals of SimClock for step k (for Codec.encode(CLOCK_MESSAGE, ...))."""
    return {"StepIndex": int(step_index) & 0xFFFFFFFF, "SimTime": sim_time_s(step_index, dt_ms)}


def due(step_index: int, dt_ms: float, period_ms: float) -> bool:
    """Is a node of period `period_ms` due at plant step k (sim time k * dt_ms)? (plant side)"""
    p = _us(period_ms)
    if p <= 0:
        raise ValueError(f"period must be positive, got {period_ms!r} ms")
    return _us(step_index * dt_ms) % p == 0


def due_at(sim_time: float, period_ms: float) -> bool:
    """Is a node of period `period_ms` due at sim time `sim_time` (s, from SimClock.SimTime)? (node side)"""
    p = _us(period_ms)
    if p <= 0:
        raise ValueError(f"period must be positive, got {period_ms!r} ms")
    return int(round(sim_time * 1e6)) % p == 0


@functools.lru_cache(maxsize=32)
def _schedule(senders: tuple[str, ...]) -> tuple[tuple[str, int], ...]:
    return _build_schedule(_DB, senders)


def _build_schedule(db, senders: tuple[str, ...]) -> tuple[tuple[str, int], ...]:
    rows = []
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        if m.name == CLOCK_MESSAGE or not m.cycle_time:
            continue
        if any(s in senders for s in m.senders):
            rows.append((m.name, _us(float(m.cycle_time))))
    return tuple(rows)


def daq_senders() -> tuple[str, ...]:
    """Sender nodes of the thesis DAQ database (dbc/klitsa_daq.dbc): the rest-bus nodes the plant
    impersonates (MABX_ENG_GW, ARD_THR1, ...)."""
    return _daq_senders()


@functools.lru_cache(maxsize=1)
def _daq_senders() -> tuple[str, ...]:
    import cantools

    import dbc
    part = cantools.database.load_file(str(dbc.DAQ), database_format="dbc")
    out: list[str] = []
    for m in sorted(part.messages, key=lambda m: m.frame_id):
        for s in m.senders:
            if s not in out:
                out.append(s)
    return tuple(out)


def messages_due(step_index: int, dt_ms: float = DEFAULT_PLANT_DT_MS,
                 senders: Iterable[str] = (CLOCK_SENDER,), db=None) -> list[str]:
    """Names of the messages sent by `senders` (default PLANT) that are due at plant step k, in
    frame-identifier order, SimClock excluded (it is sent last, after these). Messages without a
    GenMsgCycleTime are never due. E.g. ``messages_due(k, 10, ("PLANT", "HELM", *daq_senders()))``."""
    key = tuple(senders)
    sched = _schedule(key) if db is None else _build_schedule(db, key)
    t = _us(step_index * dt_ms)
    return [name for name, c in sched if t % c == 0]


def nodes_due(step_index: int, dt_ms: float = DEFAULT_PLANT_DT_MS,
              nodes: Iterable[str] = CONTROLLER_NODES) -> list[str]:
    """The controller nodes (of `nodes`) due at plant step k, in the given order."""
    t = _us(step_index * dt_ms)
    return [n for n, p in _periods_us(tuple(nodes)) if t % p == 0]


@functools.lru_cache(maxsize=32)
def _periods_us(nodes: tuple[str, ...]) -> tuple[tuple[str, int], ...]:
    return tuple((n, _us(controller_period_ms(n))) for n in nodes)


# ---------------------------------------------------------------------------------------------------
class LockstepTimeout(RuntimeError):
    """Acknowledges missing after the timeout. `.step` and `.missing` (node names)."""

    def __init__(self, step: int, missing: list[str], timeout_s: float, joining: bool = False):
        self.step = step
        self.missing = list(missing)
        self.timeout_s = timeout_s
        names = ", ".join(f"{n} ({ACK_MESSAGE.get(n, '?')})" for n in self.missing)
        if joining:
            super().__init__(f"lockstep: {', '.join(self.missing)} did not join within {timeout_s:g} s (no Hello, "
                             f"no acknowledge of the first step: not started, or not connected to this bus?)")
        else:
            super().__init__(f"lockstep: no acknowledge of step {step} from {names} within {timeout_s:g} s "
                             f"(controller process stopped, hung, or not connected to the bus?)")


class AckTracker:
    """Plant-side bookkeeping of the acknowledges of one lockstep step.

        tracker = AckTracker(timeout_s=5.0)
        tracker.expect(k, nodes_due(k, dt_ms, active_nodes))   # before sending SimClock(k)
        ... send status frames, then SimClock(k) ...
        while not tracker.complete:
            msg = bus.recv(timeout=tracker.remaining())
            d = codec.decode(msg) if msg else None
            if d is None or not tracker.on_decoded(d):   # not an ack: a command, keep it
                ...
            tracker.raise_if_expired()                    # LockstepTimeout naming the missing node(s)

    Acknowledges of a later step than the expected one are kept and applied by the next `expect`
    (cannot happen with the protocol, but costs nothing); older ones are counted as `late`; a second ack
    of the same node and step as `duplicate`; acks of nodes not expected as `unexpected`.
    ``faults`` maps the nodes that acknowledged the current step to their Fault flag.

    The alive counter (`on_decoded`): a node's acknowledges form one sequence - it sends the next one only
    after the plant advanced, and sends a lost one again byte for byte (same counter). So an acknowledge is
    used only when its counter is the node's previous one + 1; the first acknowledge of a node, and its
    first after `restart(node)` (its Hello: a new process), starts the sequence. Any other (a replayed
    frame, a counter jump) is counted as `bad_counter`, ignored, and leaves the sequence as it was: the
    genuine node's next acknowledge is used as if it had not been there.
    """

    MAX_EARLY = 256          # acknowledges of future steps kept at most

    def __init__(self, timeout_s: float = DEFAULT_ACK_TIMEOUT_S, clock: Callable[[], float] = time.monotonic):
        self.timeout_s = float(timeout_s)
        self._clock = clock
        self.step: int | None = None
        self.expected: tuple[str, ...] = ()
        self._pending: set[str] = set()
        self.faults: dict[str, bool] = {}
        self._early: dict[tuple[str, int], bool] = {}
        self._t_expect = 0.0
        self._counter: dict[str, int] = {}     # node -> alive counter of its last acknowledge in sequence
        self.stats = {"steps": 0, "acks": 0, "late": 0, "early": 0, "early_dropped": 0, "duplicate": 0,
                      "unexpected": 0, "fault_acks": 0, "bad_counter": 0}

    def expect(self, step: int, nodes: Iterable[str], now: float | None = None) -> None:
        """Start waiting for the acknowledges of `step` from `nodes` (the timeout starts now)."""
        self.step = int(step)
        self.expected = tuple(nodes)
        self._pending = set(self.expected)
        self.faults = {}
        self._t_expect = self._clock() if now is None else now
        self.stats["steps"] += 1
        for (node, k), fault in list(self._early.items()):
            if k <= self.step:
                del self._early[(node, k)]
                if k == self.step:
                    self.on_ack(node, k, fault)

    def on_ack(self, node: str, step: int, fault: bool = False) -> bool:
        """Record an acknowledge; True if it was one of the current step's awaited acknowledges."""
        step = int(step)
        if self.step is None or step > self.step:
            # kept for the next expect(); bounded: a node (or a corrupted StepIndex) flooding future steps
            # must not grow memory - beyond MAX_EARLY entries the oldest-inserted one is dropped (counted)
            if len(self._early) >= self.MAX_EARLY and (node, step) not in self._early:
                del self._early[next(iter(self._early))]
                self.stats["early_dropped"] += 1
            self._early[(node, step)] = bool(fault)
            self.stats["early"] += 1
            return False
        if step < self.step:
            self.stats["late"] += 1
            return False
        if node not in self.expected:
            self.stats["unexpected"] += 1
            return False
        if node not in self._pending:
            self.stats["duplicate"] += 1
            return False
        self._pending.discard(node)
        self.faults[node] = bool(fault)
        self.stats["acks"] += 1
        if fault:
            self.stats["fault_acks"] += 1
        return True

    def on_decoded(self, d) -> bool:
        """Feed a `rt.frames.codec.Decoded`; True if it is an acknowledge message (of any step, used or not:
        one whose counter is out of sequence is counted and ignored, see the class docstring), else False."""
        node = ACK_NODE.get(d.name)
        if node is None:
            return False
        if d.counter is not None:
            last = self._counter.get(node)
            if last is not None and d.counter != (last + 1) % ACK_COUNTER_MOD.get(d.name, 16):
                self.stats["bad_counter"] += 1
                return True
            self._counter[node] = d.counter
        self.on_ack(node, int(d.signals["StepIndex"]), bool(d.signals.get("Fault", 0)))
        return True

    def restart(self, node: str) -> None:
        """`node` (re)started (its Hello arrived): its next acknowledge starts a new counter sequence."""
        self._counter.pop(node, None)

    @property
    def complete(self) -> bool:
        return not self._pending

    def missing(self) -> list[str]:
        """Nodes whose acknowledge of the current step is still missing, in expected order."""
        return [n for n in self.expected if n in self._pending]

    def remaining(self, now: float | None = None) -> float:
        """Seconds left before the timeout (>= 0)."""
        now = self._clock() if now is None else now
        return max(0.0, self._t_expect + self.timeout_s - now)

    def expired(self, now: float | None = None) -> bool:
        return bool(self._pending) and self.remaining(now) <= 0.0

    def raise_if_expired(self, now: float | None = None) -> None:
        if self.expired(now):
            raise LockstepTimeout(self.step if self.step is not None else -1, self.missing(), self.timeout_s)
