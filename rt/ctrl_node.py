"""Controller processes: a pure controller behind the CAN bus, as an ECU (`beips ctrl ...`).

A `ControllerNode` wraps one adapter, which wraps one pure controller object of `controllers/`:

    adapter  = make_adapter("converter")             # or "charger", ("drive", drive=1|2)
    node     = ControllerNode(adapter, bus)          # bus: any python-can bus (rt.busurl.open_bus)
    node.run_lockstep(idle_timeout=10.0)             # deterministic SIL (see rt/lockstep.py)
    node.run_realtime(speed=1.0)                     # own FixedStepLoop at the command period

The adapter maps the latest decoded status signals to the controller's input dataclass and the
controller's outputs to command signals. Message and signal names only: frame IDs, scaling, cycle times
and value tables come from the DBC (rt.codec / rt.lockstep). The node steps at the DBC cycle time of its
command message (Conv_Cmd 10 ms, Chg_Cmd 100 ms, Drv1_Cmd / Drv2_Cmd 10 ms).

Input supervision: every required input message is held at its latest accepted value. A frame is
accepted when the codec decodes it (CRC and DLC right) with fresh alive-counter data and no NaN or
out-of-range signal. An input never accepted, or not accepted for more than `timeout_factor` (3) x its
DBC cycle time, makes the step *invalid*: the adapter's safe output is sent instead of the controller's
(drive: Enable 0, zero currents; converter: hold the last valid command; charger: contactor request
off, zero current) and the Fault bit of the node's acknowledge is set. Codec events (CRC, counter,
timeouts via `Codec.check_timeouts`) are counted in `node.codec.stats`; the node's own counters are in
`node.stats`.

Plausibility (rt/plausibility.py, rules in rt/plausibility.toml; on by default, `plausibility=False`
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
from dataclasses import dataclass, field
from typing import Any

import can

from rt import lockstep
from rt.codec import Codec

KINDS = ("converter", "charger", "drive")
_TIME_EPS = 1e-7          # s: "more than 3 cycles" must not flip on float rounding
_REJECT_EVENTS = frozenset({"nan", "out_of_range", "counter_repeated", "counter_stale"})


def node_name(kind: str, drive: int = 1) -> str:
    """DBC node name of a controller kind: converter -> CONV_CTRL, charger -> CHG_CTRL, drive -> DRVn_CTRL."""
    if kind == "converter":
        return "CONV_CTRL"
    if kind == "charger":
        return "CHG_CTRL"
    if kind == "drive":
        if drive not in (1, 2):
            raise ValueError(f"--drive must be 1 or 2, got {drive!r}")
        return f"DRV{drive}_CTRL"
    raise ValueError(f"unknown controller kind {kind!r}; use one of {', '.join(KINDS)}")


def choice_value(db, message: str, signal: str, label: str) -> int:
    """Numeric value of a VAL_ label in the DBC (e.g. Conv1_Status.Mode 'FAULT' -> 3)."""
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    for value, name in (sig.choices or {}).items():
        if str(name) == label:
            return int(value)
    raise ValueError(f"{message}.{signal} has no value label {label!r}")


# ---------------------------------------------------------------------------------------------------
class Adapter:
    """Maps bus signals <-> one pure controller. Subclasses set `node`, `inputs` (required input
    messages) and implement `compute` (valid inputs) and `safe` (an input missing)."""

    node: str = ""
    inputs: tuple[str, ...] = ()

    def __init__(self, controller, db):
        self.controller = controller
        self.db = db
        self.commands = lockstep.COMMAND_MESSAGES[self.node]

    def compute(self, dt: float, v: dict[str, dict[str, float]]) -> dict[str, dict[str, Any]]:
        raise NotImplementedError

    def safe(self, dt: float, v: dict[str, dict[str, float]], invalid: list[str]) -> dict[str, dict[str, Any]]:
        raise NotImplementedError


class ConverterAdapter(Adapter):
    """CONV_CTRL: controllers.load_sharing.LoadSharingController -> Conv_Cmd.

    LoadSharingIn.p_meas          = DcBus_Status.LoadPower * 1e3   (W; drive + hotel DC load: leads the
                                                                    converter power, cuts in before overload)
    LoadSharingIn.v_batt          = Batt_Status.Vbatt
    LoadSharingIn.i_batt_max_charge / _discharge = Batt_Limits.IChgMax / IDisMax
    LoadSharingIn.i_charger       = Chg_Status.IOut
    LoadSharingIn.fault1 / fault2 = Conv1_Status.Mode / Conv2_Status.Mode == 'FAULT'
    Conv_Cmd: VdcRef = v_set, IBattChgLim = i_lim_charge, IBattDisLim = i_lim_discharge,
              Conv1Enable = enable1, Conv2Enable = enable2
    Safe output: the last valid command (hold the bus); before any valid step both converters disabled,
    zero current limits, VdcRef = v_set.
    """

    node = "CONV_CTRL"
    inputs = ("DcBus_Status", "Batt_Status", "Batt_Limits", "Chg_Status", "Conv1_Status", "Conv2_Status")

    def __init__(self, controller, db):
        super().__init__(controller, db)
        from controllers.load_sharing import LoadSharingIn
        self._In = LoadSharingIn
        self._fault1 = choice_value(db, "Conv1_Status", "Mode", "FAULT")
        self._fault2 = choice_value(db, "Conv2_Status", "Mode", "FAULT")
        self.last_valid: dict[str, dict[str, Any]] | None = None
        self.last_out = None

    def make_input(self, v):
        dc, bs, bl, cs = v["DcBus_Status"], v["Batt_Status"], v["Batt_Limits"], v["Chg_Status"]
        return self._In(
            p_meas=dc["LoadPower"] * 1e3,
            v_batt=bs["Vbatt"],
            i_batt_max_discharge=bl["IDisMax"],
            i_batt_max_charge=bl["IChgMax"],
            i_charger=cs["IOut"],
            fault1=int(v["Conv1_Status"]["Mode"]) == self._fault1,
            fault2=int(v["Conv2_Status"]["Mode"]) == self._fault2,
            run=True,
        )

    def compute(self, dt, v):
        out = self.last_out = self.controller.step(dt, self.make_input(v))
        cmd = {"Conv_Cmd": {"VdcRef": out.v_set, "IBattChgLim": out.i_lim_charge,
                            "IBattDisLim": out.i_lim_discharge,
                            "Conv1Enable": int(out.enable1), "Conv2Enable": int(out.enable2)}}
        if not all(math.isfinite(float(x)) for x in cmd["Conv_Cmd"].values()):
            raise ValueError(f"non-finite converter command {cmd}")
        self.last_valid = cmd
        return cmd

    def safe(self, dt, v, invalid):
        if self.last_valid is not None:
            return self.last_valid
        return {"Conv_Cmd": {"VdcRef": self.controller.v_set, "IBattChgLim": 0.0, "IBattDisLim": 0.0,
                             "Conv1Enable": 0, "Conv2Enable": 0}}


class ChargerAdapter(Adapter):
    """CHG_CTRL: controllers.charge.ChargeController -> Chg_Cmd.

    ChargeIn.shore_connected  = Chg_Status.ShoreConnected
    ChargeIn.contactor_closed = Chg_Status.ContactorClosed
    ChargeIn.request          = Helm_ShoreCmd.ShoreConnReq == 'CONNECT'
    ChargeIn.charge_mode      = Helm_ShoreCmd.ChargeModeReq ('NONE'/'RAPID'/'FULL' -> CHARGE_NONE/RAPID/FULL)
    ChargeIn.v_batt, i_batt   = Batt_Status.Vbatt, Batt_Status.Ibatt (+ = discharge)
    ChargeIn.i_avail          = inf (no charger-available current on the bus)
    Chg_Cmd: IRef = i_ref, VLim = v_limit, ContactorReq = contactor_req,
             ChargeComplete = done or charge_complete, Mode = MODE_* by label (OFF/CC/CV/COMPLETE/FAULT)
    Safe output: ContactorReq OPEN, IRef 0, VLim = v_limit, ChargeComplete 0, Mode OFF (controller not
    stepped: a charge interrupted by lost inputs ends in the controller's FAULT when they come back,
    because the contactor opened under it).
    """

    node = "CHG_CTRL"
    inputs = ("Batt_Status", "Chg_Status", "Helm_ShoreCmd")

    def __init__(self, controller, db):
        super().__init__(controller, db)
        from controllers import charge as ch
        self._In = ch.ChargeIn
        self._connect = choice_value(db, "Helm_ShoreCmd", "ShoreConnReq", "CONNECT")
        self._charge_mode = {
            choice_value(db, "Helm_ShoreCmd", "ChargeModeReq", "NONE"): ch.CHARGE_NONE,
            choice_value(db, "Helm_ShoreCmd", "ChargeModeReq", "RAPID"): ch.CHARGE_RAPID,
            choice_value(db, "Helm_ShoreCmd", "ChargeModeReq", "FULL"): ch.CHARGE_FULL,
        }
        self._closed = choice_value(db, "Chg_Status", "ContactorClosed", "CLOSED")
        self._shore_yes = choice_value(db, "Chg_Status", "ShoreConnected", "YES")
        self._mode_label = {ch.MODE_OFF: "OFF", ch.MODE_CC: "CC", ch.MODE_CV: "CV",
                            ch.MODE_COMPLETE: "COMPLETE", ch.MODE_FAULT: "FAULT"}
        self.last_out = None

    def make_input(self, v):
        bs, cs, hs = v["Batt_Status"], v["Chg_Status"], v["Helm_ShoreCmd"]
        return self._In(
            shore_connected=int(cs["ShoreConnected"]) == self._shore_yes,
            request=int(hs["ShoreConnReq"]) == self._connect,
            charge_mode=self._charge_mode.get(int(hs["ChargeModeReq"]), self._charge_mode[0]),
            v_batt=bs["Vbatt"],
            i_batt=bs["Ibatt"],
            contactor_closed=int(cs["ContactorClosed"]) == self._closed,
        )

    def compute(self, dt, v):
        out = self.last_out = self.controller.step(dt, self.make_input(v))
        return {"Chg_Cmd": {"IRef": out.i_ref, "VLim": out.v_limit,
                            "ContactorReq": "CLOSE" if out.contactor_req else "OPEN",
                            "ChargeComplete": int(bool(out.done or out.charge_complete)),
                            "Mode": self._mode_label[out.mode]}}

    def safe(self, dt, v, invalid):
        return {"Chg_Cmd": {"IRef": 0.0, "VLim": self.controller.v_limit, "ContactorReq": "OPEN",
                            "ChargeComplete": 0, "Mode": "OFF"}}


class DriveAdapter(Adapter):
    """DRVn_CTRL: controllers.drive.DriveController -> Drvn_Cmd (n = 1, 2).

    DriveCtrlIn.speed_ref_rpm = Helm_Cmd.DrvnSpeedRef
    DriveCtrlIn.speed_rpm     = Drvn_Status.Speed
    DriveCtrlIn.v_dc          = DcBus_Status.Vdc
    DriveCtrlIn.enable        = True (all inputs valid), mode = MODE_SPEED
    Drvn_Cmd: IdRef = id_ref, IqRef = iq_ref, Enable = enable,
              Mode = DBC label by controller mode: MODE_SPEED / MODE_TORQUE -> 'CURRENT', MODE_OFF -> 'STANDBY'
    Safe output: Enable 0, IdRef = IqRef = 0, Mode 'STANDBY'; the controller is stepped disabled (its
    speed integrator resets, so the drive restarts bumplessly from zero torque).
    """

    inputs = ()

    def __init__(self, controller, db, drive: int = 1):
        if drive not in (1, 2):
            raise ValueError(f"drive must be 1 or 2, got {drive!r}")
        self.node = f"DRV{drive}_CTRL"
        self.drive = drive
        self.inputs = ("Helm_Cmd", f"Drv{drive}_Status", "DcBus_Status")
        super().__init__(controller, db)
        from controllers import drive as dr
        self._dr = dr
        self.cmd_name = f"Drv{drive}_Cmd"
        self._ref = f"Drv{drive}SpeedRef"
        self._status = f"Drv{drive}_Status"
        self._mode_label = {dr.MODE_OFF: "STANDBY", dr.MODE_SPEED: "CURRENT", dr.MODE_TORQUE: "CURRENT"}
        self.last_out = None

    def make_input(self, v):
        return self._dr.DriveCtrlIn(
            speed_ref_rpm=v["Helm_Cmd"][self._ref],
            speed_rpm=v[self._status]["Speed"],
            v_dc=v["DcBus_Status"]["Vdc"],
            enable=True,
            mode=self._dr.MODE_SPEED,
        )

    def compute(self, dt, v):
        out = self.last_out = self.controller.step(dt, self.make_input(v))
        en = bool(out.enable)
        return {self.cmd_name: {"IdRef": out.id_ref if en else 0.0, "IqRef": out.iq_ref if en else 0.0,
                                "Enable": "ENABLE" if en else "DISABLE",
                                "Mode": self._mode_label.get(out.mode, "STANDBY") if en else "STANDBY"}}

    def safe(self, dt, v, invalid):
        self.last_out = self.controller.step(dt, self._dr.DriveCtrlIn(enable=False, mode=self._dr.MODE_OFF))
        return {self.cmd_name: {"IdRef": 0.0, "IqRef": 0.0, "Enable": "DISABLE", "Mode": "STANDBY"}}


def make_adapter(kind: str, drive: int = 1, params=None, db=None) -> Adapter:
    """Build the pure controller of `kind` from the parameter set (default 'klitsa') and its adapter."""
    from rt import dbcutil
    if params is None or isinstance(params, str):
        from plant.params import load
        params = load(params or "klitsa")
    db = dbcutil.default_database() if db is None else db
    if kind == "converter":
        from controllers.load_sharing import LoadSharingController
        return ConverterAdapter(LoadSharingController(params.ctrl_converter), db)
    if kind == "charger":
        from controllers.charge import ChargeController
        return ChargerAdapter(ChargeController(params.ctrl_charge), db)
    if kind == "drive":
        node_name(kind, drive)
        from controllers.drive import DriveController
        return DriveAdapter(DriveController(params.ctrl_drive), db, drive)
    raise ValueError(f"unknown controller kind {kind!r}; use one of {', '.join(KINDS)}")


# ---------------------------------------------------------------------------------------------------
@dataclass
class NodeStats:
    steps: int = 0                 # controller steps executed (valid or safe)
    valid_steps: int = 0
    fault_steps: int = 0           # steps with an input missing (safe output, Fault in the ack)
    acks: int = 0
    cmd_frames: int = 0
    clock_frames: int = 0          # SimClock frames processed
    clock_repeats: int = 0         # SimClock with the same step index again (ignored)
    clock_gaps: int = 0            # SimClock step index not previous + 1 (steps lost, or plant restarted)
    rx_frames: int = 0             # input frames taken from the bus
    rejected: int = 0              # input frames decoded but not used (stale counter, NaN, out of range)
    dropped: int = 0               # input frames the codec refused (CRC, DLC, ...)
    ignored: int = 0               # frames of messages this node does not read
    tx_errors: int = 0
    compute_errors: int = 0        # controller/encode raised: safe output sent instead
    overruns: int = 0              # real-time steps that missed their deadline
    invalid_inputs: dict[str, int] = field(default_factory=dict)   # message -> steps it was missing/implausible
    implausible: dict[str, dict[str, int]] = field(default_factory=dict)   # message -> rule -> violations
    redundant_frames: int = 0      # accepted frames of optional (plausibility partner) messages

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["invalid_inputs"] = dict(self.invalid_inputs)
        d["implausible"] = {m: dict(c) for m, c in self.implausible.items()}
        return d


class ControllerNode:
    """One controller on a bus. See the module docstring.

    adapter          an `Adapter` (make_adapter(...))
    bus              a python-can bus (may be None for unit use of `handle` / `on_clock` / `step`)
    codec            an `rt.codec.Codec` (default: a new one on the default database)
    timeout_factor   input timeout in DBC cycle times (3)
    plausibility     True (default: rules of rt/plausibility.toml for this node's inputs), False (off), a
                     path to a rule file, or an rt.plausibility.PlausibilityMonitor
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
        self.plausibility = None
        self._optional: frozenset[str] = frozenset()
        if plausibility is not False and plausibility is not None:
            from rt.plausibility import PlausibilityMonitor
            mon = plausibility if isinstance(plausibility, PlausibilityMonitor) else PlausibilityMonitor.for_inputs(
                self.inputs, path=None if plausibility is True else plausibility)
            self.plausibility = mon
            self._optional = frozenset(m for m in mon.extra_messages if m not in self._cycle_s)
            self._id_input.update({self.codec.frame_id(n): n for n in self._optional})
        self._clock_id = self.codec.frame_id(lockstep.CLOCK_MESSAGE)
        if bus is not None:
            # receive only SimClock and the input messages (kernel filters on SocketCAN, callback-level
            # filtering on the zenoh interface)
            bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False}
                             for i in sorted({self._clock_id, *self._id_input})])
        self.latest: dict[str, dict[str, float]] = {}     # message -> signals of the last accepted frame
        self.last_ok: dict[str, float] = {}               # message -> its time (node clock, s)
        self.pending: list[can.Message] = []               # lockstep: frames waiting for the next SimClock
        self._rxq: collections.deque = collections.deque()  # real-time: frames from the receive thread
        self.stats = NodeStats()
        if self.plausibility is not None:
            self.stats.implausible = self.plausibility.counts   # the monitor's dict: message -> rule -> n
        self.last_step: int | None = None
        self.last_clock: int | None = None
        self.last_fault = False
        self.last_invalid: list[str] = []
        self.last_commands: dict[str, dict[str, Any]] = {}
        self._stop = threading.Event()
        self._loop = None
        self._t0 = 0
        self._speed = 1.0

    # ------------------------------------------------------------------ input handling
    def wants(self, msg: can.Message) -> bool:
        return not msg.is_extended_id and (msg.arbitration_id in self._id_input
                                            or msg.arbitration_id == self._clock_id)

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
        if not invalid:
            try:
                cmds = self.adapter.compute(self.dt, self.latest)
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
            cmds = self.adapter.safe(self.dt, self.latest, invalid)
            frames = [self.codec.encode(name, sig, clamp=True) for name, sig in cmds.items()]
        st.cmd_frames += len(frames)
        fault = bool(invalid)
        if ack:
            frames.append(self.codec.encode(self.ack_message, {
                "StepIndex": int(step_index) & 0xFFFFFFFF, "Fault": "FAULT" if fault else "OK",
                "Overrun": int(bool(overrun))}))
            st.acks += 1
        self.last_step = step_index
        self.last_fault = fault
        self.last_invalid = invalid
        self.last_commands = cmds
        return frames

    # ------------------------------------------------------------------ lockstep
    def on_clock(self, step_index: int, sim_time: float) -> list[can.Message]:
        """SimClock(k, t_k) arrived: apply the buffered frames (stamped t_k); if due, step and return
        the command frame(s) followed by the acknowledge, else []."""
        st = self.stats
        k = int(step_index)
        if self.last_clock is not None:
            if k == self.last_clock:
                st.clock_repeats += 1
                return []
            if k != self.last_clock + 1:
                st.clock_gaps += 1
        self.last_clock = k
        st.clock_frames += 1
        t = round(float(sim_time), 4)     # SimTime resolution 0.1 ms
        frames, self.pending = self.pending, []
        self.apply(frames, t)
        if not lockstep.due_at(t, self.period_ms):
            return []
        return self.step(t, k)

    def handle(self, msg: can.Message) -> list[can.Message]:
        """Lockstep: process one received frame in arrival order; returns the frames to send."""
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            self.stats.ignored += 1
            return []
        fid = msg.arbitration_id
        if fid == self._clock_id:
            d = self.codec.decode(msg)
            if d is None:
                return []
            return self.on_clock(int(d.signals["StepIndex"]), float(d.signals["SimTime"]))
        if fid in self._id_input:
            self.stats.rx_frames += 1
            self.pending.append(msg)
        else:
            self.stats.ignored += 1
        return []

    def _send(self, frames) -> None:
        send_many = getattr(self.bus, "send_many", None)
        if send_many is not None and len(frames) > 1:
            try:
                send_many(frames)     # command(s) + ack in one Zenoh sample, in order
                return
            except can.CanError:
                self.stats.tx_errors += 1
                return
        for f in frames:
            try:
                self.bus.send(f)
            except can.CanError:
                self.stats.tx_errors += 1

    def run_lockstep(self, idle_timeout: float = lockstep.DEFAULT_IDLE_TIMEOUT_S,
                     start_timeout: float | None = None, poll_s: float = 0.1) -> str:
        """Serve SimClock frames until none arrived for `idle_timeout` s (wall time; before the first one:
        `start_timeout`, default = idle_timeout), or `stop()`. Returns "idle" or "stop"."""
        bus = self.bus
        start_timeout = idle_timeout if start_timeout is None else start_timeout
        last = time.monotonic()
        while not self._stop.is_set():
            msg = bus.recv(timeout=poll_s)
            now = time.monotonic()
            if msg is None:
                limit = idle_timeout if self.last_clock is not None else start_timeout
                if now - last > limit:
                    return "idle"
                continue
            if msg.arbitration_id == self._clock_id:
                last = now
            out = self.handle(msg)
            if out:
                self._send(out)
        return "stop"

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
            if msg is None:
                continue
            if not msg.is_extended_id and msg.arbitration_id in ids:
                msg.timestamp = self.now()
                q.append(msg)

    def _rt_step(self, k: int, t_sim: float) -> None:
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
        from rt.loop import FixedStepLoop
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
               "last_fault": self.last_fault, "node_stats": self.stats.as_dict(),
               "codec": {k: getattr(c, k) for k in (
                   "rx_frames", "rx_ok", "tx_frames", "bad_crc", "wrong_dlc", "unknown_id", "timeout",
                   "counter_repeated", "counter_skipped", "counter_stale", "frames_lost", "out_of_range",
                   "nan", "clamped")}}
        if self.plausibility is not None:
            out["plausibility"] = self.plausibility.summary()
        if self._loop is not None:
            out["timing"] = self._loop.stats().to_dict()
        return out
