"""Adapters: the mapping between bus signals and one pure controller of `controllers/`.

An adapter maps the latest decoded status signals (message -> signal -> value, as the codec decodes them)
to its controller's input dataclass and the controller's outputs to command signals (`compute`), and says
what to send when an input is missing or implausible (`safe`). Message and signal names only: frame IDs,
scaling, cycle times and value tables come from the DBC. A `ControllerNode` (rt/nodes/controller.py)
runs one adapter on a bus; rt/nodes/registry.py lists the built-in ones and builds them:

    from rt.nodes import registry
    adapter = registry.by_node("DRV1_CTRL").make_adapter()       # DriveController(params) + DriveAdapter
    adapter = DriveAdapter(my_controller, db, drive=1)            # a controller object of your own
"""
from __future__ import annotations

import math
from typing import Any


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
        from rt.timing import lockstep      # loads the DBC: not at import (rt.nodes.registry is imported by --help)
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
    LoadSharingIn.faults          = Conv1_Status.Mode, Conv2_Status.Mode == 'FAULT'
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
            faults=(int(v["Conv1_Status"]["Mode"]) == self._fault1, int(v["Conv2_Status"]["Mode"]) == self._fault2),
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
