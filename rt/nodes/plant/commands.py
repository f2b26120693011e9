"""Command supervision of the plant: the latest valid command of each message, its freshness, and the
safe state of each component while its command is stale.

A command is fresh for `timeout_cycles` cycle times of its DBC message (sim time) after its last valid
frame; a message that never arrived is not missed before `startup_grace_s`. On a timeout each component
takes its safe state:
  drive      - the current references ramp to zero at `drive_ramp_a_per_s` (the torque ramps to zero),
               then the inverter is disabled;
  charger    - the contactors open (current reference 0);
  converters - hold the bus with the last valid enables; trip (both off, mode FAULT) when the timeout
               persists for `conv_trip_s`.
Valid traffic restores normal operation at once. A frame that fails the codec's checks (range, counter,
CRC, DLC) is counted as rejected and leaves the last valid command in place.

HELM is either built in (the profile: `helm_signals`, `shore_signals`, with the bench's overrides) or
external (its Helm_Cmd and Helm_ShoreCmd supervised like the controllers' commands).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from plant.klitsa import PlantIn
from rt.base.check import is_number, shown, unknown
from rt.contract.wiring import BY_COMMAND
from rt.frames import database
from rt.timing import lockstep

# command message -> controller node, from the DBC via rt/timing/lockstep.py
CMD_NODE = {m: n for n, ms in lockstep.COMMAND_MESSAGES.items() for m in ms}
HELM_MESSAGES = ("Helm_Cmd", "Helm_ShoreCmd")
# the set-points the built-in HELM node sends (helm_signals, shore_signals), by message
HELM_SIGNALS = {"Helm_Cmd": ("Drv1SpeedRef", "Drv2SpeedRef", "Az1Ref", "Az2Ref", "Clutch1", "Clutch2"),
                "Helm_ShoreCmd": ("ShoreConnReq", "ChargeModeReq")}
DRIVE_COMMANDS = ("Drv1_Cmd", "Drv2_Cmd")


def wrap180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def helm_signals(sample, override: dict) -> dict:
    """Helm_Cmd of the built-in HELM node: the profile's references, then the overrides."""
    s = sample
    h = {"Drv1SpeedRef": round(s.speed_ref_rpm[0]), "Drv2SpeedRef": round(s.speed_ref_rpm[1]),
         "Az1Ref": wrap180(s.azimuth_ref_deg[0]), "Az2Ref": wrap180(s.azimuth_ref_deg[1]),
         "Clutch1": int(s.clutch[0]), "Clutch2": int(s.clutch[1])}
    h.update({k: v for k, v in override.items() if k in h})
    return h


def shore_signals(sample, override: dict) -> dict:
    """Helm_ShoreCmd of the built-in HELM node: the profile's shore connection and charge request."""
    h = {"ShoreConnReq": int(sample.shore_connected), "ChargeModeReq": int(sample.charge_request)}
    h.update({k: v for k, v in override.items() if k in h})
    return h


@dataclass(slots=True)
class CommandState:
    signals: dict | None = None
    t_valid: float = -math.inf     # sim time of the last valid frame
    timed_out: bool = False
    timeouts: int = 0              # timeout episodes
    rejected: int = 0              # invalid frames (out of range, stale counter)


class CommandSupervisor:
    """The plant's view of its commands. `receive(decoded, t)` for every decoded frame, `apply(inp, ...)`
    once a step. Counts into the shared `faults` counters (timeouts, rejected_commands, conv_trips) and
    writes its events into `log` (the node's fault log)."""

    def __init__(self, cfg, *, helm_internal: bool, faults: dict, log: list):
        self.cfg = cfg
        self.helm_internal = helm_internal
        self.faults = faults
        self.log = log
        self.cmds = {name: CommandState() for name in CMD_NODE}
        self.helm = {name: CommandState() for name in HELM_MESSAGES}
        self.helm_override: dict = {}       # Helm_Cmd/Helm_ShoreCmd signals the bench sets (built-in HELM)
        self._states = {**self.cmds, **self.helm}
        self._supervised = self.cmds if helm_internal else self._states
        db = database.default_database()
        self.timeout = {name: cfg.timeout_cycles * database.cycle_time_s(db.get_message_by_name(name))
                        for name in self._states}
        self.conv_tripped = False
        self._conv_timeout_since: float | None = None
        self.chg_mode = 0                   # Chg_Cmd.Mode of the last fresh command (Chg_Status.Mode)

    # -- receive -----------------------------------------------------------------------------------------
    def receive(self, d, t: float) -> None:
        """A decoded frame: if it is a supervised command, its latest valid value (or one more rejected)."""
        st = self._supervised.get(d.name)
        if st is None:
            return
        if not d.ok:
            st.rejected += 1
            self.faults["rejected_commands"] += 1
            return
        st.signals = d.signals
        st.t_valid = t
        if st.timed_out:
            st.timed_out = False
            self.log.append(f"t={t:.2f} {d.name}: valid again")

    def fresh(self, name: str, t: float) -> dict | None:
        """The command's signals if fresh at sim time t; None (and a timeout episode counted) if not."""
        st = self._states[name]
        late = t - st.t_valid > self.timeout[name] + 1e-9
        if st.signals is None and t < self.cfg.startup_grace_s:
            return None
        if st.signals is None or late:
            if not st.timed_out:
                st.timed_out = True
                st.timeouts += 1
                self.faults["timeouts"] += 1
                self.log.append(f"t={t:.2f} {name}: command timeout -> safe state")
            return None
        return st.signals

    # -- the helm set-points from outside (`beips helm`, the control key) ---------------------------------
    def helm_command(self, cmd: dict, codec, t: float) -> dict:
        """{"op": "helm", "set": {signal: value, ...}} | {"op": "helm", "clear": true} | {"op": "helm"}: change
        the built-in HELM's set-points (Helm_Cmd, Helm_ShoreCmd signals, each within its DBC range) from
        the next step on; the reply holds the overrides in force. Called from the control thread."""
        if not self.helm_internal:
            return {"ok": False, "error": "HELM is an external node on this bench: its set-points are its own"}
        sets = cmd.get("set") or {}
        if not isinstance(sets, dict):
            return {"ok": False, "error": "helm: 'set' must be an object of signal: value"}
        checked = {}
        for name, v in sets.items():
            msg = next((m for m in HELM_MESSAGES if name in HELM_SIGNALS[m]), None)
            if msg is None:
                known = [n for m in HELM_MESSAGES for n in HELM_SIGNALS[m]]
                return {"ok": False, "error": f"helm: {unknown('set-point', name, known)}"}
            lo, hi = codec.signal_range(msg, name)
            if not is_number(v) or not (lo <= v <= hi):
                return {"ok": False, "error": f"helm: {name} = {shown(v)} outside {msg}.{name}'s range [{lo:g}, {hi:g}]"}
            checked[name] = v
        if cmd.get("clear"):
            self.helm_override = {}
            self.log.append(f"t={t:.2f} helm set-points back to the profile's (control key)")
        if checked:
            self.helm_override = {**self.helm_override, **checked}      # one assignment: the step sees all
            self.log.append(f"t={t:.2f} helm set " + " ".join(f"{k}={v:g}" for k, v in checked.items())
                            + " (control key)")
        return {"ok": True, "t": t, "override": dict(self.helm_override)}

    # -- commands -> plant inputs --------------------------------------------------------------------------
    def apply(self, inp: PlantIn, t: float, sample, battery) -> None:
        """The latest fresh commands (or the safe states) into the plant inputs `inp` at sim time t;
        `sample` is the profile now (built-in HELM), `battery` the battery outputs (its current limits
        before the first converter command)."""
        self._drives(inp, t)
        self._converters(inp, t, battery)
        self._charger(inp, t)
        self._helm(inp, t, sample)

    def _drives(self, inp: PlantIn, t: float) -> None:
        for j, name in enumerate(DRIVE_COMMANDS):
            c = self.fresh(name, t)
            if c is not None:
                BY_COMMAND[name].apply(inp, name, c)        # rt/contract/wiring.py drive(j)
            elif self.cmds[name].timed_out:
                # safe state: ramp the current references (torque) to zero, then disable
                step = self.cfg.drive_ramp_a_per_s * self.cfg.dt
                idr, iqr = inp.id_ref[j], inp.iq_ref[j]
                idr = math.copysign(max(abs(idr) - step, 0.0), idr)
                iqr = math.copysign(max(abs(iqr) - step, 0.0), iqr)
                inp.id_ref = _with(inp.id_ref, j, idr)
                inp.iq_ref = _with(inp.iq_ref, j, iqr)
                if idr == 0.0 and iqr == 0.0:
                    inp.drive_enable = _with(inp.drive_enable, j, False)
            else:
                inp.drive_enable = _with(inp.drive_enable, j, False)

    def _converters(self, inp: PlantIn, t: float, battery) -> None:
        c = self.fresh("Conv_Cmd", t)
        if c is not None:
            self._conv_timeout_since = None
            self.conv_tripped = False
            BY_COMMAND["Conv_Cmd"].apply(inp, "Conv_Cmd", c)     # rt/contract/wiring.py converter()
        elif self.cmds["Conv_Cmd"].timed_out:
            if self._conv_timeout_since is None:
                self._conv_timeout_since = t
            if not self.conv_tripped and t - self._conv_timeout_since >= self.cfg.conv_trip_s:
                self.conv_tripped = True
                self.faults["conv_trips"] += 1
                self.log.append(f"t={t:.2f} Conv_Cmd timeout persists: converters tripped")
        else:
            # before the first command: converter 1 holds the bus at its local default set-point
            inp.conv_enable = (True, False)
            inp.i_lim_discharge, inp.i_lim_charge = battery.i_max_discharge, battery.i_max_charge
        inp.conv_fault = (self.conv_tripped, self.conv_tripped)

    def _charger(self, inp: PlantIn, t: float) -> None:
        c = self.fresh("Chg_Cmd", t)
        if c is not None:
            BY_COMMAND["Chg_Cmd"].apply(inp, "Chg_Cmd", c)       # rt/contract/wiring.py charger()
            self.chg_mode = int(c["Mode"])
        else:
            inp.charger_contactor_req, inp.charger_i_ref = False, 0.0
            self.chg_mode = 0

    def _helm(self, inp: PlantIn, t: float, sample) -> None:
        if self.helm_internal:
            h = helm_signals(sample, self.helm_override)
            inp.azimuth_ref_deg = (h["Az1Ref"] % 360.0, h["Az2Ref"] % 360.0)
            inp.clutch = (bool(h["Clutch1"]), bool(h["Clutch2"]))
            inp.shore_connected = bool(shore_signals(sample, self.helm_override)["ShoreConnReq"])
            return
        h = self.fresh("Helm_Cmd", t)
        if h is not None:
            inp.azimuth_ref_deg = (h["Az1Ref"] % 360.0, h["Az2Ref"] % 360.0)
            inp.clutch = (bool(h["Clutch1"]), bool(h["Clutch2"]))
        sh = self.fresh("Helm_ShoreCmd", t)
        inp.shore_connected = bool(sh["ShoreConnReq"]) if sh is not None else False


def _with(t: tuple, j: int, v) -> tuple:
    return t[:j] + (v,) + t[j + 1:]
