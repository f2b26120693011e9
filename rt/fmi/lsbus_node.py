"""An FMI 3.0 FMU with an FMI-LS-BUS CAN terminal (Network Abstraction) as a controller node: the bench is
the FMU's bus simulation ("importer with integrated bus simulation", FMI-LS-BUS 1.0.0 ch. 2.2.3).

    node = LsBusNode(LsBusFmu(plan), bus)        # plan: rt.fmi.importer.check(...) of an LS-BUS FMU
    node.run_lockstep()                          # as any ControllerNode (rt/nodes/ctrl/node.py)

Each step of the node (its DBC period) at time t_k:

1. the frames the node received since the last step - every message the DBC lists the node as a receiver
   of, as they came, counters and CRCs included - become CAN Transmit operations in Rx_Data (Rx_Clock
   ticks); a received frame whose end-to-end CRC is wrong is a CAN CRC error: the FMU gets a Bus Error
   (CRC_ERROR, not the sender) instead of the frame;
2. the Tx_Clock ticks (an input clock: periodic at its interval, or aperiodic at the interval the FMU
   announces; an output clock: when the FMU raises it) and the FMU's Tx_Data is read: each CAN Transmit is
   put on the bench bus as it is - identifier, bytes, counter, CRC - followed by the node's acknowledge
   (the lockstep protocol is the bench's, not the FMU's);
3. doStep to t_k+1 (in smaller steps where a time-based Tx_Clock ticks in between; its frames go out at
   t_k+1).

Bus notifications (the FMU's BusNotifications parameter is set true when it has one): a frame that went on
the bus is confirmed (Confirm, delivered with the next Rx_Data); a frame the run's fault scenario drops
(`drop`, `stop`, `bus_off` of the node) is a Bus Error with Is Sender set (BIT_ERROR for bus_off, ACK_ERROR
otherwise), a frame it corrupts (`corrupt`, `bad_crc`) a CRC_ERROR - neither goes on the bus. The FMU keeps
its error counters and reports Status (error-active, error-passive, bus-off); after bus-off the node puts
nothing of it on the bus. The node's summary counts all of it. Not simulated: arbitration (frames of one
step go on the bus in their order; no Arbitration Lost), CAN FD/XL (refused as Format Error), wake-up.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import can

from rt.fmi import lsbus
from rt.fmi.importer import Plan
from rt.fmi.instance import Instance
from rt.frames import database
from rt.frames.e2e import frame_crc
from rt.nodes.ctrl.node import ControllerNode
from rt.timing import lockstep

log = logging.getLogger(__name__)
_EPS = 1e-9


@dataclass
class BusStats:
    rx_frames: int = 0
    tx_frames: int = 0
    confirms: int = 0
    bus_errors_rx: int = 0
    bus_errors_tx: int = 0
    refused_bus_off: int = 0
    format_errors: int = 0
    unsupported: int = 0
    tx_ticks: int = 0
    status: str = "error-active"
    status_changes: list = field(default_factory=list)     # [t, status]
    config: dict = field(default_factory=dict)


class LsBusFmu:
    """The FMU side of an LS-BUS node: the instance in Event Mode, its terminal and its Tx clock schedule.
    `faults`: a fault scenario file whose bus faults on the FMU's own frames become Bus Errors."""

    def __init__(self, plan: Plan, *, faults: str | None = None, db=None):
        self.plan, self.node, self.fmu = plan, plan.node, plan.fmu
        self.term = plan.fmu.bus_terminals[0]
        self.db = database.default_database() if db is None else db
        self.receives = tuple(m.name for m in self.db.messages if self.node in database.receivers(m))
        self.stats = BusStats()
        self.terminated_at: float | None = None
        self._pending_rx: list[bytes] = []       # notifications for the next Rx_Data
        self._injector = _injector(faults, self.node, self.db) if faults else None
        self._crc_byte = {}                      # frame id -> (CRC byte, DLC) of the messages with a CRC
        for msg in self.db.messages:
            sig = next((s for s in msg.signals if database.is_crc_signal(s.name)), None)
            if sig is not None:
                self._crc_byte[msg.frame_id] = (sig.start // 8, msg.length)
        params = dict(plan.parameters)
        notif = self.term.bus_notifications
        self.notifications = notif is not None
        if notif is not None and notif not in params:
            params[notif] = True
        self.inst = Instance(plan.fmu, self.node, event_mode=True, early_return=False)
        self.inst.initialize(params)
        tx = self.term.tx_clock
        self._tx_input = tx.causality == "input"
        # periodic input Tx clocks (constant, fixed, tunable) tick from t = 0 at their interval (at every
        # node step while it is unknown); aperiodic ones (countdown, changing) only when the FMU announced one
        self._periodic = tx.interval_variability not in ("countdown", "changing")
        self._next_tick: float | None = 0.0 if self._tx_input and self._periodic else None
        self._in_event = True                    # FMI 3.0 CS with Event Mode: in Event Mode after initialization
        self._interval: float | None = tx.interval

    # -- the Tx clock -----------------------------------------------------------------------------------
    def _schedule(self, t: float) -> None:
        """The next tick of an input Tx clock, asked at an event at `t` (after a tick, or - aperiodic -
        while none is announced)."""
        tx = self.term.tx_clock
        h = tx.interval if tx.interval_variability == "constant" else None
        if h is None:
            try:
                h, q = self.inst.interval(tx)
            except Exception:   # noqa: BLE001 - no interval call: periodic: every node step; aperiodic: none
                h, q = None, 0
            if q == 1 and self._periodic:        # unchanged: the interval it had
                h = self._interval
            elif q == 1:                         # aperiodic, unchanged: a tick still ahead stays, one past is gone
                if self._next_tick is not None and self._next_tick <= t + _EPS:
                    self._next_tick = None
                return
        self._interval = h
        self._next_tick = t + h if h and h > 0 else None

    def _due(self, t: float) -> bool:
        if self._next_tick is None:
            return self._periodic
        return self._next_tick <= t + _EPS

    # -- one exchange ------------------------------------------------------------------------------------
    def exchange(self, t: float, rx_ops: bytes) -> list[can.Message]:
        """The event at node time `t` (the FMU's time is `t`): deliver `rx_ops`, tick the Tx clock, read
        Tx_Data; returns the frames for the bus (notifications for the FMU are queued)."""
        inst, term = self.inst, self.term
        if not self._in_event:
            inst.enter_event_mode()
        rx = b"".join(self._pending_rx) + rx_ops
        self._pending_rx = []
        if rx:
            inst.set(term.rx_data, rx)
            inst.set(term.rx_clock, True)
        tick = True
        if self._tx_input:
            tick = self._due(t)
            if tick:
                inst.set(term.tx_clock, True)
        frames = self._read_tx(t) if tick or not self._tx_input else []
        ended, _ = inst.update_discrete_states()
        if self._tx_input and (tick or (not self._periodic and self._next_tick is None)):
            self._schedule(t)                    # after the FMU handled the tick: what it announces next
        inst.enter_step_mode()
        self._in_event = False
        if ended:
            self._terminate(t)
        return frames

    def advance(self, t_from: float, t_to: float) -> list[can.Message]:
        """doStep from `t_from` to `t_to`, with an event wherever a time-based Tx clock ticks in between
        or the FMU asks for one; the frames of those events (sent at `t_to`)."""
        frames: list[can.Message] = []
        t = t_from
        inst = self.inst
        for _ in range(10_000):
            if t >= t_to - _EPS or self.terminated_at is not None:
                break
            stop = t_to
            if self._tx_input and self._next_tick is not None and t + _EPS < self._next_tick < t_to - _EPS \
                    and self.fmu.variable_step:
                stop = self._next_tick
            r = inst.step(stop - t)
            t = inst.t
            if r.terminated:
                self._terminate(t)
                break
            inner = t < t_to - _EPS
            if inner and (r.event_needed or (self._next_tick is not None and self._next_tick <= t + _EPS)):
                frames.extend(self.exchange(t, b""))
        return frames

    def _read_tx(self, t: float) -> list[can.Message]:
        inst, term, st = self.inst, self.term, self.stats
        if not self._tx_input:
            try:
                if not inst.get(term.tx_clock):
                    return []
            except Exception:   # noqa: BLE001 - a clock the FMU does not report: read the data anyway
                pass
        st.tx_ticks += 1
        raw = inst.get(term.tx_data) or b""
        try:
            ops = lsbus.parse(raw)
        except lsbus.FormatError as exc:
            st.format_errors += 1
            log.warning("%s: Tx_Data at t=%.3f: %s", self.fmu.path.name, t, exc)
            self._pending_rx.append(lsbus.format_error(exc.data))
            ops = exc.ops
        return [m for op in ops for m in self._handle_op(t, op)]

    def _handle_op(self, t: float, op: lsbus.Op) -> list[can.Message]:
        st = self.stats
        if op.code == lsbus.OP_STATUS:
            name = lsbus.STATUS_NAMES.get(op.status, f"status {op.status}")
            if name != st.status:
                st.status = name
                st.status_changes.append([round(t, 6), name])
                log.info("%s: %s at t=%.3f s", self.node, name, t)
            return []
        if op.code == lsbus.OP_CONFIGURATION:
            st.config[str(op.parameter)] = op.value
            return []
        if op.code in (lsbus.OP_WAKEUP, lsbus.OP_FORMAT_ERROR):
            return []
        if op.code != lsbus.OP_CAN_TRANSMIT:
            st.unsupported += 1
            self._pending_rx.append(lsbus.format_error(lsbus._op(op.code, b"")))   # noqa: SLF001
            return []
        if st.status == "bus-off":
            st.refused_bus_off += 1
            return []
        msg = can.Message(arbitration_id=op.id, is_extended_id=op.ide, is_remote_frame=op.rtr, data=op.data,
                          dlc=len(op.data), timestamp=t, check=False)
        verdict = self._verdict(t, msg)
        if verdict is not None:
            st.bus_errors_tx += 1
            if self.notifications:
                self._pending_rx.append(lsbus.bus_error(op.id, verdict[0], verdict[1], True))
            return []
        st.tx_frames += 1
        if self.notifications:
            st.confirms += 1
            self._pending_rx.append(lsbus.confirm(op.id))
        return [msg]

    def _verdict(self, t: float, msg: can.Message):
        """(error code, error flag) if the run's fault scenario spoils this frame, else None."""
        inj = self._injector
        if inj is None:
            return None
        inj.update(t)
        out = inj.tx(t, [msg])
        bus_off = any(f.kind == "bus_off" and f.active for f in inj.faults)
        if not out:
            return (lsbus.ERR_BIT, lsbus.FLAG_PRIMARY) if bus_off else (lsbus.ERR_ACK, lsbus.FLAG_PRIMARY)
        if bytes(out[0].data) != bytes(msg.data):
            return lsbus.ERR_CRC, lsbus.FLAG_SECONDARY
        return None

    def rx_ops(self, frames) -> bytes:
        """Rx_Data for the frames the node received: CAN Transmit each, or Bus Error for a bad CRC."""
        out = []
        for m in frames:
            if self._crc_bad(m):
                self.stats.bus_errors_rx += 1
                if self.notifications:
                    out.append(lsbus.bus_error(m.arbitration_id, lsbus.ERR_CRC, lsbus.FLAG_PRIMARY, False))
                continue
            self.stats.rx_frames += 1
            out.append(lsbus.transmit(m.arbitration_id, bytes(m.data), ide=m.is_extended_id, rtr=m.is_remote_frame))
        return b"".join(out)

    def _crc_bad(self, m: can.Message) -> bool:
        info = self._crc_byte.get(m.arbitration_id)
        if info is None or m.is_extended_id:
            return False
        byte, length = info
        data = bytes(m.data)
        return len(data) != length or frame_crc(data, byte) != data[byte]

    def _terminate(self, t: float) -> None:
        if self.terminated_at is None:
            self.terminated_at = round(t, 6)
            log.warning("%s: the FMU asked to terminate at t=%.3f s; it sends nothing from now on",
                        self.fmu.path.name, t)

    def summary(self) -> dict:
        s = self.stats
        return {"fmu": self.fmu.path.name, "fmi_version": "3.0", "lsbus_terminal": self.term.name,
                "bus_notifications": self.notifications, "terminated_at": self.terminated_at,
                **{k: getattr(s, k) for k in s.__dataclass_fields__}}

    def close(self) -> None:
        self.inst.close()


def _injector(path: str, node: str, db):
    """A FaultInjector with the bus faults of scenario `path` that spoil frames `node` sends."""
    from rt.faults.injector import FaultInjector
    from rt.faults.spec import load_scenario
    sends = {m.name for m in db.messages if m.senders and m.senders[0] == node}
    inj = FaultInjector(db)
    for f in load_scenario(path, db):
        if (f.kind == "bus_off" and f.node == node) or (f.kind in ("drop", "stop", "corrupt", "bad_crc")
                                                      and f.message in sends):
            inj.add(f)
    return inj


class _FrameAdapter:
    """What ControllerNode needs of an adapter, for a node whose FMU exchanges frames itself."""

    def __init__(self, fmu: LsBusFmu):
        self.fmu = fmu
        self.node = fmu.node
        self.inputs = ()
        from rt.contract.wiring import CONTRACTS
        self.commands = tuple(CONTRACTS[fmu.node].commands)

    def close(self) -> None:
        self.fmu.close()

    def summary(self) -> dict:
        return self.fmu.summary()


class LsBusNode(ControllerNode):
    """A controller node whose FMU speaks CAN frames (LsBusFmu): the node's join, SimClock handling and
    acknowledges are ControllerNode's; the frames in and out are the FMU's, as they are."""

    def __init__(self, fmu: LsBusFmu, bus: can.BusABC | None = None, *, ack_in_realtime: bool = True, **_ignored):
        self.adapter = _FrameAdapter(fmu)
        super().__init__(self.adapter, bus, ack_in_realtime=ack_in_realtime, plausibility=False)
        self.lsbus = fmu
        # every message the DBC lets the node receive reaches the FMU (its acceptance filter)
        self._id_input = {self.codec.frame_id(n): n for n in fmu.receives
                          if n not in (lockstep.CLOCK_MESSAGE,) and self.codec.frame_id(n) != self._sync_id}
        if bus is not None:
            bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False}
                             for i in sorted({self._clock_id, self._sync_id, *self._id_input, *self._own_ids})])
        self._raw: list[can.Message] = []
        self._t_fmu = 0.0
        self._first = True

    def apply(self, frames, now: float | None = None) -> None:
        for m in frames:
            if now is not None:
                m.timestamp = now
            self._raw.append(m)

    def step(self, now: float, step_index: int, *, overrun: bool = False, ack: bool = True) -> list[can.Message]:
        """Advance the FMU to `now`, exchange the frames, then the acknowledge."""
        st, fmu = self.stats, self.lsbus
        st.steps += 1
        frames: list[can.Message] = []
        if fmu.terminated_at is None:
            if not self._first:
                frames.extend(fmu.advance(self._t_fmu, now))
            self._t_fmu = now
            self._first = False
            if fmu.terminated_at is None:
                raw, self._raw = self._raw, []
                frames.extend(fmu.exchange(now, fmu.rx_ops(raw)))
        fault = fmu.terminated_at is not None or fmu.stats.status == "bus-off"
        if fault:
            st.fault_steps += 1
        else:
            st.valid_steps += 1
        st.cmd_frames += len(frames)
        if ack:
            self._last_ack = self.codec.encode(self.ack_message, {
                "StepIndex": int(step_index) & 0xFFFFFFFF, "Fault": "FAULT" if fault else "OK",
                "Overrun": int(bool(overrun))})
            frames.append(self._last_ack)
            st.acks += 1
        self.last_step, self.last_fault, self.last_invalid = step_index, fault, []
        return frames

    def summary(self) -> dict:
        out = super().summary()
        out["lsbus"] = self.lsbus.summary()
        return out
