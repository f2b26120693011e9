"""The plant process: the Klitsa plant behind the bus.

Every step it
  * drains the bus: each frame is recorded, decoded by the codec (counter/CRC/DLC/range checks, counted)
    and, if it is a valid, fresh command, stored as the latest command of its message;
  * applies the latest commands, with per-message timeouts (3 cycle times of the DBC, in sim time) and
    the safe state of each component on a stale or invalid command:
      drive      - current references ramp to zero (torque ramps to zero), then the inverter is disabled;
      charger    - contactors open (current reference 0);
      converters - hold the bus with the last valid enables; trip (both off, mode FAULT) when the timeout
                   persists longer than `conv_trip_s`;
    each flagged in the status messages (DrvN_Status.CmdTimeout, DcBus_Status ConvNMode = FAULT,
    Plant_Faults counters); valid traffic restores normal operation at once;
  * advances the physics one fixed step;
  * sends every plant message of both DBC files due at this step (rest-bus: the thesis DAQ messages too -
    engines become the two motors, thruster messages the azimuth state, electrical power the hotel load,
    wind from the scenario), plus the helm commands from the profile (built-in HELM node) unless HELM is
    external.

Fault injection (rt/faults.py): an optional FaultInjector (`fault_injector()`, cfg.faults scenario file,
the Zenoh control key beips/control/<channel>/faults answered on zenoh buses) is consulted every step:
update() in drain(), rx() on every received frame, signals()/tx() in the send burst, apply_plant() after
the commands. The plant's physical protections (plant/protection.py) appear in the status messages
(Batt_Limits.ContactorState FAULT, ConvNMode FAULT, DrvN_Status.Fault, Chg_Status.Fault) and in the
summary's faults; a monitor flags a stuck azimuth servo.

Lockstep (rt/lockstep.py): status frames due at step k, then SimClock(k); wait for the acknowledges of
the controllers due at k; apply the commands; advance the physics to t_{k+1}. Real time: the same step
body on a FixedStepLoop (rt/loop.py) with absolute deadlines; controllers run on their own clocks.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from plant.klitsa import KlitsaPlant, PlantIn
from plant.params import load
from plant.profiles import load_profile
from rt import lockstep
from rt.codec import Codec
from rt.recorder import CanRecorder
from rt.rtutil import GcIdleCollector, realtime_context
from rt.sim import accumulate
from rt.summary import PhaseAccumulator, build_summary

PHASE_ENUM = {"berth": 0, "manoeuvring": 1, "transit": 2, "layover": 0}   # Vessel_Status.Phase VAL_
NM_TO_FTLB = 0.737562149
CHARGE_MODE_NAMES = {0: "OFF", 1: "CC", 2: "CV", 3: "COMPLETE", 4: "FAULT"}

# command message -> controller node, from the DBC via rt/lockstep.py
CMD_NODE = {m: n for n, ms in lockstep.COMMAND_MESSAGES.items() for m in ms}
HELM_MESSAGES = ("Helm_Cmd", "Helm_ShoreCmd")


def _wrap180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class CommandState:
    signals: dict | None = None
    t_valid: float = -math.inf     # sim time of the last valid frame
    timed_out: bool = False
    timeouts: int = 0              # timeout episodes
    rejected: int = 0              # invalid frames (out of range, stale counter)


@dataclass
class PlantNodeConfig:
    profile: str = "LP1"
    dt: float = 0.01
    mode: str = "lockstep"                 # lockstep | realtime
    speed: float = 1.0                     # real-time pacing factor
    external: tuple = ()                   # nodes left to external ECUs (e.g. DRV1_CTRL, HELM)
    dynamics: str = "prescribed"
    damping: str = "revised"
    soc0: float = 1.0
    until: float | None = None             # sim time to stop (default: profile end)
    ack_timeout_s: float = lockstep.DEFAULT_ACK_TIMEOUT_S
    timeout_cycles: float = 3.0            # command timeout in DBC cycle times
    startup_grace_s: float = 1.0           # commands are not missed before this sim time
    conv_trip_s: float = 1.0               # converter command timeout that trips the converters
    drive_ramp_a_per_s: float = 2000.0     # current-reference ramp to zero in the drive safe state
    record_dir: str | None = None
    overrun_policy: str = "continue"
    progress: bool = True
    startup_timeout_s: float = 60.0        # lockstep: time for the controllers to join at step 0
    resend_s: float = 1.0                  # lockstep: re-send the first step's burst this often
    wait_log_s: float = 0.0                # before the first step, wait up to this long for a reader of the
                                           # zenoh log stream (the launcher's telemetry node), so that it
                                           # records from t = 0
    # real-time mode: OS knobs for the loop thread (rt/rtutil.py realtime_context; each applied when
    # permitted, never required; the process-wide SCHED_FIFO is `beips plant --rt-priority`)
    gc: str | None = None                  # None/"off", "freeze" (collections in idle time), "gen0", "disable"
    lock_memory: bool = False              # mlockall(MCL_CURRENT | MCL_FUTURE)
    cpus: tuple | None = None              # CPU affinity of the loop thread
    faults: str | None = None              # fault scenario file (rt/faults.py), timed events
    control: bool | None = None            # answer `beips fault` on the Zenoh control key (None: on zenoh buses)
    az_stuck_s: float = 2.0                # azimuth monitor: servo not moving with an error > az_stuck_deg
    az_stuck_deg: float = 5.0


class PlantNode:
    def __init__(self, bus: can.BusABC, cfg: PlantNodeConfig, *, echo=print):
        self.bus = bus
        self.cfg = cfg
        self.echo = echo
        self.params = load("klitsa")
        self.profile = load_profile(cfg.profile)
        self.plant = KlitsaPlant(self.params, dynamics=cfg.dynamics, damping=cfg.damping, soc0=cfg.soc0)
        s0 = self.profile.sample(0.0)
        self.plant.reset_ship(motor_speed_rpm=s0.speed_ref_rpm, azimuth_deg=s0.azimuth_ref_deg,
                              clutch=s0.clutch, u=s0.surge_u_m_s)
        self.dt = cfg.dt
        self.dt_ms = cfg.dt * 1000.0
        self._p_rated = float(self.params.drive.P_max)                 # W, thesis Table 25/27
        self._n_max_rpm = float(self.params.drive.n_max_rpm)           # rpm, thesis Table 25
        self._n_prop_max_rpm = float(self.params.drivetrain.n_prop_max_rpm)  # rpm, thesis ch. 3.3.1.1
        self.codec = Codec(on_event=self._on_codec_event)
        self.external = tuple(cfg.external)
        self.helm_internal = "HELM" not in self.external
        senders = ["PLANT", *lockstep.daq_senders()]
        if self.helm_internal:
            senders.append("HELM")
        self.senders = tuple(senders)
        self.controllers = tuple(lockstep.CONTROLLER_NODES)     # built-in or external: all take part
        self.tracker = lockstep.AckTracker(timeout_s=cfg.ack_timeout_s)
        self.cmds = {name: CommandState() for name in CMD_NODE}
        self.helm = {name: CommandState() for name in HELM_MESSAGES}
        from rt import dbcutil
        db = dbcutil.default_database()
        self.cmd_timeout = {name: cfg.timeout_cycles * dbcutil.cycle_time_s(db.get_message_by_name(name))
                            for name in list(CMD_NODE) + list(HELM_MESSAGES)}
        self.inp = PlantIn()
        self.acc = PhaseAccumulator()
        self.k = 0
        self.t = 0.0
        self.sample = s0
        self.helm_override: dict = {}
        self.recorder = CanRecorder(cfg.record_dir, canonical=cfg.mode == "lockstep") if cfg.record_dir else None
        # the log stream (zenoh interface, `stream="log"` buses, e.g. the launcher's telemetry node): every
        # frame this node sends or receives, in that order, with its wall time, published in batches
        self._n_active = None                   # converters active at the previous step (switch count)
        self._log_publish = getattr(bus, "publish_log", None)
        self._log_buf: list = []
        self._log_last = time.monotonic()
        self.log_errors = 0
        self.exec_last_us = 0.0
        self.exec_max_us = 0.0
        self.overruns = 0
        self.faults: dict[str, int] = {"timeouts": 0, "rejected_commands": 0, "conv_trips": 0}
        self.fault_log: list[str] = []
        self._conv_timeout_since: float | None = None
        self._conv_tripped = False
        self._drive_ramp = [None, None]
        self._charge_mode_last = None
        self._chg_mode = 0
        self.loop = None
        self.rt_report = None                   # real-time mode: what realtime_context applied/refused
        self.stopped = False
        self._first_step = 0
        self._burst: list = []
        # lockstep lanes (rt/zenoh_can.py): the frames for the controllers that step less often than the
        # plant (the charger, Chg_Cmd 100 ms) are republished in batches, two per period (`_flush_lanes`)
        self.lanes: tuple[int, ...] = ()
        if cfg.mode == "lockstep" and hasattr(bus, "open_lane"):
            self.lanes = tuple(sorted({p for p in (lockstep.lane_period_ms(n, self.dt_ms) for n in self.controllers)
                                       if p}))
            for p in self.lanes:
                bus.open_lane(p)
        self.tap = None          # optional callable(t_sim, can.Message) for every frame sent or received
        self._exec_max_win = 0.0
        # fault injection (rt/faults.py) and the plant-side monitors
        self.injector = None
        self.control = None
        self.faults.update({"azimuth_stuck": 0, "protection_trips": 0})
        self.ctrl_fault_acks: dict[str, int] = {}
        self._az_mon = [[None, 0.0, False], [None, 0.0, False]]   # last actual, time not moving, flagged
        self._prot_trips_seen = 0
        self._prot_causes_seen = 0
        if cfg.faults:
            self.fault_injector().load(cfg.faults)
        if cfg.control or (cfg.control is None and hasattr(bus, "_shared")):
            self.enable_control()

    def enable_control(self):
        """Answer `beips fault` commands on beips/control/<channel>/faults (Zenoh buses only)."""
        if self.control is not None or not hasattr(self.bus, "_shared"):
            return self.control
        from rt.faults import ControlServer
        self.control = ControlServer(self.bus, self.fault_injector())
        return self.control

    def fault_injector(self):
        """The node's FaultInjector (created on first use). Under `beips run` its process hook kills a
        controller named in the record directory's pids.json."""
        if self.injector is None:
            from rt.faults import FaultInjector
            self.injector = FaultInjector()
        if self.injector.process_hook is None and self.cfg.record_dir:
            from rt.faults import pidfile_killer
            self.injector.process_hook = pidfile_killer(Path(self.cfg.record_dir) / "pids.json")
        return self.injector

    # -- receive -----------------------------------------------------------------------------------
    def _on_codec_event(self, ev) -> None:
        if ev.kind == "clamped":
            return      # counted in codec.stats.clamped
        if len(self.fault_log) < 1000:
            self.fault_log.append(f"t={self.t:.2f} {ev.kind} {ev.message or hex(ev.frame_id or 0)}: {ev.detail}")

    def handle(self, msg: can.Message) -> None:
        if self.injector is not None:
            for m in self.injector.rx(self.t, msg):
                self._handle(m)
            return
        self._handle(msg)

    def _handle(self, msg: can.Message) -> None:
        if self.tap is not None:
            self.tap(self.t, msg)
        if self.recorder:
            self.recorder.write(msg, self.t if self.cfg.mode == "lockstep" else None)
        if self._log_publish is not None:
            self._log_buf.append((msg, msg.timestamp))      # arrival (wall) time
        d = self.codec.decode(msg)
        if d is None:
            return
        if d.name in lockstep.ACK_NODE:
            # acknowledges only matter in lockstep (in real time the tracker never expects a step, and
            # feeding it would keep every acknowledge as 'early' - unbounded memory)
            if self.cfg.mode == "lockstep":
                self.tracker.on_decoded(d)
            elif d.ok and d.signals.get("Fault"):
                # real time: count the acknowledges that report a fault (input timeout or implausible
                # input, rt/ctrl_node.py), as the lockstep path does from the tracker
                node = lockstep.ACK_NODE[d.name]
                self.ctrl_fault_acks[node] = self.ctrl_fault_acks.get(node, 0) + 1
            return
        st = self.cmds.get(d.name) or (self.helm.get(d.name) if not self.helm_internal else None)
        if st is None:
            return
        if not d.ok:
            st.rejected += 1
            self.faults["rejected_commands"] += 1
            return
        st.signals = d.signals
        st.t_valid = self.t
        if st.timed_out:
            st.timed_out = False
            self.fault_log.append(f"t={self.t:.2f} {d.name}: valid again")

    def drain(self) -> None:
        if self.injector is not None:
            self.injector.update(self.t, self.plant)
            for m in self.injector.rx_due(self.t):
                self._handle(m)
        recv = self.bus.recv
        while True:
            m = recv(0.0)
            if m is None:
                return
            self.handle(m)

    # -- commands -> plant inputs --------------------------------------------------------------------
    def _fresh(self, name: str, states: dict) -> dict | None:
        st = states[name]
        late = self.t - st.t_valid > self.cmd_timeout[name] + 1e-9
        if st.signals is None and self.t < self.cfg.startup_grace_s:
            return None
        if st.signals is None or late:
            if not st.timed_out:
                st.timed_out = True
                st.timeouts += 1
                self.faults["timeouts"] += 1
                self.fault_log.append(f"t={self.t:.2f} {name}: command timeout -> safe state")
            return None
        return st.signals

    def apply_commands(self) -> None:
        inp = self.inp
        s = self.sample
        idr, iqr, en = list(inp.id_ref), list(inp.iq_ref), list(inp.drive_enable)
        for j, name in enumerate(("Drv1_Cmd", "Drv2_Cmd")):
            c = self._fresh(name, self.cmds)
            if c is not None:
                self._drive_ramp[j] = None
                on = bool(c["Enable"]) and c["Mode"] == 2      # Mode CURRENT
                idr[j], iqr[j], en[j] = float(c["IdRef"]), float(c["IqRef"]), on
            elif self.cmds[name].timed_out:
                # safe state: ramp the current references (torque) to zero, then disable
                step = self.cfg.drive_ramp_a_per_s * self.dt
                idr[j] = math.copysign(max(abs(idr[j]) - step, 0.0), idr[j])
                iqr[j] = math.copysign(max(abs(iqr[j]) - step, 0.0), iqr[j])
                if idr[j] == 0.0 and iqr[j] == 0.0:
                    en[j] = False
            else:
                en[j] = False
        inp.id_ref, inp.iq_ref, inp.drive_enable = tuple(idr), tuple(iqr), tuple(en)

        c = self._fresh("Conv_Cmd", self.cmds)
        if c is not None:
            self._conv_timeout_since = None
            self._conv_tripped = False
            inp.conv_enable = (bool(c["Conv1Enable"]), bool(c["Conv2Enable"]))
            inp.v_set = float(c["VdcRef"])
            inp.i_lim_discharge = float(c["IBattDisLim"])
            inp.i_lim_charge = float(c["IBattChgLim"])
        elif self.cmds["Conv_Cmd"].timed_out:
            if self._conv_timeout_since is None:
                self._conv_timeout_since = self.t
            if not self._conv_tripped and self.t - self._conv_timeout_since >= self.cfg.conv_trip_s:
                self._conv_tripped = True
                self.faults["conv_trips"] += 1
                self.fault_log.append(f"t={self.t:.2f} Conv_Cmd timeout persists: converters tripped")
        else:
            # before the first command: converter 1 holds the bus at its local default set-point
            b = self.plant.out.battery
            inp.conv_enable = (True, False)
            inp.i_lim_discharge, inp.i_lim_charge = b.i_max_discharge, b.i_max_charge
        inp.conv_fault = (self._conv_tripped, self._conv_tripped)

        c = self._fresh("Chg_Cmd", self.cmds)
        if c is not None:
            inp.charger_contactor_req = bool(c["ContactorReq"])
            inp.charger_i_ref = float(c["IRef"])
            inp.charger_v_limit = float(c["VLim"])
            self._chg_mode = int(c["Mode"])
        else:
            inp.charger_contactor_req, inp.charger_i_ref = False, 0.0
            self._chg_mode = 0
        if self._chg_mode != self._charge_mode_last:
            self.acc.charge_modes.append((round(self.t, 2), CHARGE_MODE_NAMES.get(self._chg_mode, "?")))
            self._charge_mode_last = self._chg_mode

        # helm and scenario
        inp.hotel_ac_w = s.hotel_kw * 1e3
        inp.prescribed_speed = s.surge_u_m_s
        inp.berth = s.berth
        if self.helm_internal:
            h = self._helm_signals()
            inp.azimuth_ref_deg = (h["Az1Ref"] % 360.0, h["Az2Ref"] % 360.0)
            inp.clutch = (bool(h["Clutch1"]), bool(h["Clutch2"]))
            inp.shore_connected = bool(self._shore_signals()["ShoreConnReq"])
        else:
            h = self._fresh("Helm_Cmd", self.helm)
            if h is not None:
                inp.azimuth_ref_deg = (h["Az1Ref"] % 360.0, h["Az2Ref"] % 360.0)
                inp.clutch = (bool(h["Clutch1"]), bool(h["Clutch2"]))
            sh = self._fresh("Helm_ShoreCmd", self.helm)
            inp.shore_connected = bool(sh["ShoreConnReq"]) if sh is not None else False
        if self.injector is not None:
            self.injector.reset_plant_inputs(inp)
            self.injector.apply_plant(self.t, inp, self.plant)

    # -- helm (built-in HELM node: the profile) --------------------------------------------------------
    def _helm_signals(self) -> dict:
        s = self.sample
        h = {"Drv1SpeedRef": round(s.speed_ref_rpm[0]), "Drv2SpeedRef": round(s.speed_ref_rpm[1]),
             "Az1Ref": _wrap180(s.azimuth_ref_deg[0]), "Az2Ref": _wrap180(s.azimuth_ref_deg[1]),
             "Clutch1": int(s.clutch[0]), "Clutch2": int(s.clutch[1])}
        h.update({k: v for k, v in self.helm_override.items() if k in h})
        return h

    def _shore_signals(self) -> dict:
        s = self.sample
        h = {"ShoreConnReq": int(s.shore_connected), "ChargeModeReq": int(s.charge_request)}
        h.update({k: v for k, v in self.helm_override.items() if k in h})
        return h

    # -- status frames ---------------------------------------------------------------------------------
    def _signals(self, name: str) -> dict:
        o = self.plant.out
        b, g, ch, sh = o.battery, o.grid, o.charger, o.ship
        if name in ("Drv1_Status", "Drv2_Status"):
            j = 0 if name == "Drv1_Status" else 1
            d = o.drives[j]
            cmd = "Drv1_Cmd" if j == 0 else "Drv2_Cmd"
            pr = o.protection
            fault = bool(d.fault & 3) or (pr is not None and pr.drive_trip[j]) or bool(self.inp.drive_phase_fault[j])
            return {"Speed": sh.motor_speed_rpm[j], "Torque": d.torque, "Id": d.id, "Iq": d.iq, "Idc": d.i_dc,
                    "Fault": int(fault), "CmdTimeout": int(self.cmds[cmd].timed_out)}
        if name == "DcBus_Status":
            return {"Vdc": g.v_bus, "ConvPower": g.p_conv / 1e3, "ConvActive": g.n_active,
                    "Conv1Mode": g.conv1.mode, "Conv2Mode": g.conv2.mode, "LoadPower": g.p_load / 1e3}
        if name == "Batt_Status":
            return {"Vbatt": b.v_term, "Ibatt": b.current, "SOC": b.soc, "Temp": b.temp_c}
        if name == "Batt_Limits":
            return {"IChgMax": b.i_max_charge, "IDisMax": b.i_max_discharge, "VMax": b.v_max, "VMin": b.v_min,
                    "ContactorState": 3 if (o.protection is not None and o.protection.battery_trip)
                    else (2 if b.contactor_closed else 0)}
        if name in ("Conv1_Status", "Conv2_Status"):
            c = g.conv1 if name == "Conv1_Status" else g.conv2
            return {"Power": c.p_out / 1e3, "ILow": c.i_in, "Mode": c.mode}
        if name == "Chg_Status":
            return {"ShoreConnected": int(ch.connected), "ContactorClosed": int(ch.contactor_closed),
                    "Fault": int(ch.fault or (o.protection is not None and o.protection.charger_trip)),
                    "Mode": self._chg_mode, "IOut": ch.i_out, "VOut": ch.v_out,
                    "ShorePower": ch.p_out / 1e3}
        if name == "Vessel_Status":
            return {"SpeedThroughWater": sh.u, "Heading": sh.heading_deg % 360.0, "PosNorth": sh.north,
                    "PosEast": sh.east, "Phase": PHASE_ENUM.get(self.sample.phase, 3)}
        if name == "Thr_Status":
            return {"Az1Act": _wrap180(sh.azimuth_deg[0]), "Az2Act": _wrap180(sh.azimuth_deg[1]),
                    "Clutch1Engaged": int(self.inp.clutch[0]), "Clutch2Engaged": int(self.inp.clutch[1]),
                    "Thrust1": sh.thrust[0] / 1e3, "Thrust2": sh.thrust[1] / 1e3}
        if name == "Hotel_Status":
            return {"AcLoad": o.hotel_ac_w / 1e3, "IslandIdc": o.islanding.i_dc}
        if name == "Plant_Timing":
            # ExecMax: the maximum since the previous Plant_Timing frame (the run maximum is in the summary)
            # In lockstep the frame carries no wall-clock figures (zeros), so that the bus traffic - and
            # the recorded log - is deterministic; the measured timing is in the run summary.
            win, self._exec_max_win = self._exec_max_win, 0.0
            if self.cfg.mode == "lockstep":
                return {"StepCount": self.k & 0xFFFFFF, "ExecLast": 0, "ExecMax": 0, "Overruns": 0}
            return {"StepCount": self.k & 0xFFFFFF, "ExecLast": self.exec_last_us, "ExecMax": max(win, self.exec_last_us),
                    "Overruns": self.overruns & 0xFFF}
        if name == "Plant_Faults":
            st = self.codec.stats
            return {"Timeouts": self.faults["timeouts"] & 0xFFF, "CrcErrors": st.bad_crc & 0xFFF,
                    "CounterErrors": st.counter_errors & 0xFFF, "DlcErrors": st.wrong_dlc & 0xFFF,
                    "UnknownIds": st.unknown_id & 0xFFF}
        if name == "Helm_Cmd":
            return self._helm_signals()
        if name == "Helm_ShoreCmd":
            return self._shore_signals()
        if name in ("Eng1_Signals", "Eng2_Signals"):
            j = 0 if name == "Eng1_Signals" else 1
            n = "Eng1_" if j == 0 else "Eng2_"
            d = o.drives[j]
            # DAQ percentages of the drive ratings: power of thesis Table 25/27, speed range of Table 25
            return {n + "Speed": max(sh.motor_speed_rpm[j], 0.0), n + "Load": max(d.p_mech, 0.0) / self._p_rated * 100.0,
                    n + "Trq": max(d.torque, 0.0) * NM_TO_FTLB,
                    n + "Throt": max(self.sample.speed_ref_rpm[j], 0.0) / self._n_max_rpm * 100.0}
        if name in ("Thrust1_Signals", "Thrust2_Signals"):
            j = 0 if name == "Thrust1_Signals" else 1
            return {"Thrst_Pos_Ref": self.sample.azimuth_ref_deg[j] % 360.0,
                    "Thrst_Pos_Act": sh.azimuth_deg[j] % 360.0,
                    "Thrst_Per": max(self.sample.speed_ref_rpm[j], 0.0) / self._n_max_rpm * 100.0,
                    "Prop_Spd": abs(sh.prop_speed_rpm[j]) / self._n_prop_max_rpm * 100.0,
                    "Clutch_Ena": int(self.inp.clutch[j])}
        if name == "ElecPower_Signals":
            return {"Elec_Pwr_Act": o.hotel_ac_w / 1e3}
        if name == "Wind_Signals":
            return {"Wind_Spd_Act": 0.0, "Wind_Dir_Act": 0.0}    # calm (the scenario has no wind)
        raise KeyError(name)

    def send(self, name: str, signals: dict) -> None:
        if self.injector is not None:
            signals = self.injector.signals(self.t, name, signals, self.codec)
        msg = self.codec.encode(name, signals, clamp=True, timestamp=self.t)
        if self.injector is not None:
            msgs = self.injector.tx(self.t, [msg])
            if not msgs:
                return
            msg = msgs[0]
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            self.fault_log.append(f"t={self.t:.2f} send {name} failed: {exc}")
            return
        if self.tap is not None:
            self.tap(self.t, msg)
        if self.recorder:
            self.recorder.write(msg, self.t if self.cfg.mode == "lockstep" else None)
        if self._log_publish is not None:
            self._log_buf.append((msg, time.time()))

    def send_due(self, k: int) -> None:
        """Every message due at step k, then SimClock(k) last - as one burst (one Zenoh sample on the
        zenoh interface, `send_many`; frame by frame on other buses)."""
        burst = []
        inj = self.injector
        for name in lockstep.messages_due(k, self.dt_ms, self.senders):
            sig = self._signals(name)
            if inj is not None:
                sig = inj.signals(self.t, name, sig, self.codec)
            try:
                burst.append(self.codec.encode(name, sig, clamp=True, timestamp=self.t))
            except ValueError as exc:        # NaN from the physics or a signal fault: skip the frame, count it
                self.faults["encode_errors"] = self.faults.get("encode_errors", 0) + 1
                if len(self.fault_log) < 5000:
                    self.fault_log.append(f"t={self.t:.2f} {name} not sent: {exc}")
        if inj is not None:
            burst = inj.tx(self.t, burst) + inj.tx_due(self.t)
        burst.append(self.codec.encode(lockstep.CLOCK_MESSAGE, lockstep.clock_signals(k, self.dt_ms),
                                       timestamp=self.t))
        self._burst = burst
        self._transmit(burst)
        self._flush_lanes(k)
        tap, rec = self.tap, self.recorder
        for msg in burst:
            if tap is not None:
                tap(self.t, msg)
            if rec is not None:
                rec.write(msg, self.t if self.cfg.mode == "lockstep" else None)
        if self._log_publish is not None:
            now = time.time()
            self._log_buf.extend((m, now) for m in burst)

    def publish_log(self, force: bool = False) -> None:
        """Publish the buffered frames on the log stream every 128 frames or 50 ms of wall time."""
        buf = self._log_buf
        if not buf or (not force and len(buf) < 128 and time.monotonic() - self._log_last < 0.05):
            return
        self._log_buf = []
        self._log_last = time.monotonic()
        try:
            self._log_publish(buf)
        except Exception as exc:  # noqa: BLE001 - the log stream must never stop the plant
            self.log_errors += 1
            if self.log_errors == 1:
                self.fault_log.append(f"t={self.t:.2f} log stream publish failed: {exc}")

    def _transmit(self, msgs: list) -> None:
        send_many = getattr(self.bus, "send_many", None)
        try:
            if send_many is not None:
                send_many(msgs)
            else:
                for m in msgs:
                    self.bus.send(m)
        except can.CanError as exc:
            self.fault_log.append(f"t={self.t:.2f} send failed: {exc}")

    def resend_burst(self) -> None:
        """Send the step's frames again, byte for byte (same alive counters), and do not record them:
        the log then does not depend on when a late controller joined."""
        self._transmit(self._burst)
        self._flush_lanes(self.k)

    def _flush_lanes(self, k: int) -> None:
        """Flush a lane at the step before its nodes are due and at the due step itself: the slow node
        digests the plant's intermediate bursts while it is not due (off the critical path: it does not
        acknowledge that step) and has only the due step's burst to read when the plant waits for it."""
        for p in self.lanes:
            if lockstep.due(k, self.dt_ms, p) or lockstep.due(k + 1, self.dt_ms, p):
                try:
                    self.bus.flush_lane(p)
                except can.CanError as exc:
                    self.fault_log.append(f"t={self.t:.2f} lane {p} ms flush failed: {exc}")

    # -- the step --------------------------------------------------------------------------------------
    def physics_step(self) -> None:
        t0 = time.perf_counter()
        ocv0 = self.plant.out.battery.energy_ocv_J
        o = self.plant.step(self.dt, self.inp)
        accumulate(self.acc, self.sample.phase, self.dt, o, ocv0)
        n = o.grid.n_active
        if (n, self._n_active) in ((1, 2), (2, 1)):      # a cut-in or cut-out of the second converter
            self.acc.switches += 1
        self._n_active = n
        if self.k % 10 == 0:
            self.acc.v_bus.append(o.grid.v_bus)
        self.k += 1
        self.t = self.k * self.dt
        self.sample = self.profile.sample(self.t)
        self._monitors(o)
        us = (time.perf_counter() - t0) * 1e6
        self.exec_last_us = us
        if us > self.exec_max_us:
            self.exec_max_us = us
        if us > self._exec_max_win:
            self._exec_max_win = us

    def _monitors(self, o) -> None:
        """Plant-side monitors: protection trips into the fault counters/log; a stuck azimuth servo
        (error > az_stuck_deg and the thruster not moving for az_stuck_s)."""
        pr = o.protection
        if pr is not None:
            n = sum(pr.trips.values())
            if n != self._prot_trips_seen:
                self.faults["protection_trips"] += n - self._prot_trips_seen
                self._prot_trips_seen = n
            new = pr.n_causes - self._prot_causes_seen
            if new > 0:
                for tt, text in pr.causes[-min(new, len(pr.causes)):]:
                    if len(self.fault_log) < 5000:
                        self.fault_log.append(f"t={tt:.2f} protection: {text}")
                self._prot_causes_seen = pr.n_causes
        az_act, az_ref = o.ship.azimuth_deg, self.inp.azimuth_ref_deg
        for j in (0, 1):
            m = self._az_mon[j]
            err = abs(_wrap180(az_ref[j] - az_act[j]))
            moving = m[0] is not None and abs(_wrap180(az_act[j] - m[0])) > 1e-6
            m[0] = az_act[j]
            m[1] = m[1] + self.dt if (err > self.cfg.az_stuck_deg and not moving) else 0.0
            if m[1] >= self.cfg.az_stuck_s and not m[2]:
                m[2] = True
                self.faults["azimuth_stuck"] += 1
                self.fault_log.append(f"t={self.t:.2f} thruster {j + 1} azimuth stuck at {az_act[j]:.1f} deg "
                                      f"(reference {az_ref[j]:.1f} deg)")
            elif m[1] == 0.0 and m[2] and err <= self.cfg.az_stuck_deg:
                m[2] = False
                self.fault_log.append(f"t={self.t:.2f} thruster {j + 1} azimuth following again")

    def azimuth_stuck_flags(self) -> tuple[bool, bool]:
        return (self._az_mon[0][2], self._az_mon[1][2])

    def step_interrupted(self) -> bool:
        """Lockstep: did the acknowledge wait of the current step end in an exception (LockstepTimeout,
        Ctrl-C)? Then the next `lockstep_step` resumes that step instead of starting it again."""
        tr = self.tracker
        return self.cfg.mode == "lockstep" and tr.step is not None and tr.step == self.k and not tr.complete

    def lockstep_step(self) -> None:
        k = self.k
        if self.step_interrupted():
            # resume: the controllers that acknowledged step k will not do it again (they ignore a
            # repeated SimClock), so waiting anew would time out naming them; re-send the burst (not
            # recorded) for the missing ones (e.g. a restarted controller) with a fresh ack timeout
            self.tracker._t_expect = time.monotonic()   # noqa: SLF001 - restart the ack timeout
            self.resend_burst()
        else:
            self.drain()
            self.tracker.expect(k, lockstep.nodes_due(k, self.dt_ms, self.controllers))
            self.send_due(k)
            if k == self._first_step:
                self._startup(k)
        # the previous step's recording and log-stream batch, now that the controllers have this step's
        # frames (off the critical path: between the last acknowledge and the next burst)
        if self.recorder:
            self.recorder.write_deferred()
        if self._log_publish is not None:
            self.publish_log()
        resend = time.monotonic() + self.cfg.resend_s
        while not self.tracker.complete:
            m = self.bus.recv(min(0.2, max(self.tracker.remaining(), 1e-3)))
            if m is not None:
                self.handle(m)
            elif time.monotonic() >= resend and not self.tracker.complete:
                # a controller is late (e.g. restarted): repeat the burst; those that already
                # acknowledged ignore the repeated SimClock
                self.resend_burst()
                resend = time.monotonic() + self.cfg.resend_s
            self.tracker.raise_if_expired()
        if self.recorder:
            self.recorder.end_step(defer=True)      # written during the next step's wait
        for node, f in self.tracker.faults.items():
            if f:
                self.ctrl_fault_acks[node] = self.ctrl_fault_acks.get(node, 0) + 1
        self.apply_commands()
        self.physics_step()

    def _startup(self, k: int) -> None:
        """First lockstep step: controllers may still be connecting. Re-send the step's burst every
        `resend_s` until every controller has acknowledged (up to `startup_timeout_s`); a controller that
        already acknowledged ignores the repeated SimClock. The repeated bursts are not recorded."""
        t_start = time.monotonic()
        resend = time.monotonic() + self.cfg.resend_s
        while not self.tracker.complete:
            m = self.bus.recv(0.05)
            if m is not None:
                self.handle(m)
            now = time.monotonic()
            if now - t_start > self.cfg.startup_timeout_s:
                self.tracker.timeout_s = 0.0
                self.tracker.raise_if_expired()
            if now >= resend and not self.tracker.complete:
                # repeated bursts are not recorded: the log keeps the first burst and every frame received,
                # so it does not depend on how long the controllers took to join
                self.tracker._t_expect = now   # noqa: SLF001 - restart the ack timeout
                self.resend_burst()
                resend = now + self.cfg.resend_s
        self.tracker.timeout_s = self.cfg.ack_timeout_s

    def realtime_step(self, k: int, t_sim: float) -> None:
        t0 = time.perf_counter()
        self.drain()
        self.apply_commands()
        self.physics_step()
        self.send_due(self.k)
        if self._log_publish is not None:
            self.publish_log()
        self.exec_last_us = us = (time.perf_counter() - t0) * 1e6
        if us > self.exec_max_us:
            self.exec_max_us = us
        if us > self._exec_max_win:
            self._exec_max_win = us
        if self.loop is not None and self.k % 100 == 0:
            self.overruns = self.loop.stats().overruns if self.k % 1000 == 0 else self.overruns

    # -- run -------------------------------------------------------------------------------------------
    def run(self, until: float | None = None, condition=None) -> None:
        """Run to `until` (sim s; default: cfg.until or the profile end) or until `condition()` is true."""
        t_end = until if until is not None else (self.cfg.until if self.cfg.until is not None
                                                 else self.profile.duration)
        n_end = int(math.floor(t_end / self.dt + 1e-9))
        bar = None
        if self.cfg.progress:
            from tqdm import tqdm
            bar = tqdm(total=round(t_end), initial=round(self.t), unit="sim-s", file=sys.stderr,
                       desc=f"plant {self.profile.name} {self.cfg.mode}", dynamic_ncols=True, mininterval=1.0)
        try:
            if self.k == self._first_step:
                self._wait_log_reader()
            if self.cfg.mode == "lockstep":
                while self.k < n_end and not self.stopped:
                    self.lockstep_step()
                    if bar is not None and self.k % 100 == 0:
                        bar.update(round(self.t) - bar.n)
                    if condition is not None and condition():
                        break
            else:
                from rt.loop import FixedStepLoop
                self.send_due(self.k)

                def until_fn():
                    if bar is not None and self.k % 100 == 0:
                        bar.update(round(self.t) - bar.n)
                    return self.stopped or self.k >= n_end or (condition is not None and condition())
                cfg = self.cfg
                with realtime_context(cpus=cfg.cpus, lock_memory=cfg.lock_memory, gc=cfg.gc) as rep:
                    self.rt_report = rep
                    self.loop = FixedStepLoop(self.dt, self.realtime_step, speed=cfg.speed,
                                              overrun_policy=cfg.overrun_policy, idle_fn=rep.idle)
                    self.loop.run(until=until_fn)
                self.overruns = self.loop.stats().overruns
        finally:
            if bar is not None:
                bar.update(round(self.t) - bar.n)
                bar.close()

    def _wait_log_reader(self) -> None:
        wait = getattr(self.bus, "wait_log_subscriber", None)
        if self.cfg.wait_log_s <= 0 or wait is None:
            return
        if not wait(self.cfg.wait_log_s):
            self.fault_log.append(f"no log-stream reader after {self.cfg.wait_log_s:g} s: started without it")
            print(f"plant: no log-stream reader (telemetry) after {self.cfg.wait_log_s:g} s: starting without it",
                  file=sys.stderr)

    def stop(self) -> None:
        self.stopped = True
        if self.loop is not None:
            self.loop.stop()

    def close(self) -> None:
        if self._log_publish is not None:
            self.publish_log(force=True)
        if self.control is not None:
            self.control.close()
            self.control = None
        if self.recorder:
            self.recorder.close()

    # -- results ---------------------------------------------------------------------------------------
    def timing(self) -> dict:
        d = {"steps": self.k, "exec_last_us": round(self.exec_last_us, 1), "exec_max_us": round(self.exec_max_us, 1),
             "overruns": self.overruns, "mode": self.cfg.mode, "dt_s": self.dt}
        if self.loop is not None:
            d["loop"] = self.loop.stats().to_dict()
        if self.rt_report is not None and (self.rt_report.applied or self.rt_report.refused):
            d["loop_knobs"] = self.rt_report.to_dict()
            if isinstance(self.rt_report.idle, GcIdleCollector):
                d["loop_knobs"]["idle_gc_collections"] = list(self.rt_report.idle.collections)
        return d

    def fault_summary(self) -> dict:
        st = self.codec.stats
        return {"command_timeouts": self.faults["timeouts"], "rejected_commands": self.faults["rejected_commands"],
                "converter_trips": self.faults["conv_trips"], "crc_errors": st.bad_crc,
                "counter_errors": st.counter_errors, "dlc_errors": st.wrong_dlc, "unknown_ids": st.unknown_id,
                "out_of_range": st.out_of_range, "clamped_on_send": st.clamped,
                "drive_cmd_timeout_flags": [self.cmds["Drv1_Cmd"].timeouts, self.cmds["Drv2_Cmd"].timeouts],
                "lockstep": dict(self.tracker.stats), "controller_fault_acks": dict(self.ctrl_fault_acks),
                "protection": self._protection_summary(), "azimuth_stuck": self.faults["azimuth_stuck"],
                "injection": self.injector.summary() if self.injector is not None else None,
                "log": self.fault_log[-50:]}

    def _protection_summary(self) -> dict:
        pr = self.plant.out.protection
        if pr is None:
            return {}
        return {"trips": dict(pr.trips), "battery_open": pr.battery_trip, "converters_tripped": pr.conv_trip,
                "drives_tripped": list(pr.drive_trip), "charger_tripped": pr.charger_trip}

    def summary(self) -> dict:
        return build_summary(self.acc, profile=self.profile.name, dt=self.dt, damping=self.cfg.damping,
                             dynamics=self.cfg.dynamics, extra={"faults": self.fault_summary(),
                                                                "timing": self.timing(),
                                                                "sim_time_s": round(self.t, 3)})


def write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, default=str) + "\n")
