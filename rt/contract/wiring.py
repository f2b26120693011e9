"""The controller <-> plant contract: for each built-in controller, which plant output feeds which
controller input and which command signal drives which plant input - one table per controller.

Each row joins three names: a controller field, the DBC `Message.Signal` that carries it, and the plant.

  `In`   an input of the controller: its field; the signal(s) it is read from on the bus and how (`bus`:
         the signal values -> the field value); the same quantity read off the plant (`plant`: (PlantOut,
         profile sample) -> the field value; the helm's set-points come from the load profile, as the
         built-in HELM sends them).
  `Out`  a command signal: the value the controller's output gives it (`ctrl`), and the plant input it sets
         (`plant`: (PlantIn, value, the message's signals) -> None; None: the plant takes it as a report only).

Every path reads the same table (docs/architecture.md shows one frame's path):
  * a controller node (rt/nodes/ctrl): bus signals -> In.bus -> controller.step -> Out.ctrl -> its frames;
  * the plant node (rt/nodes/plant/commands.py): a fresh command's signals -> Out.plant -> PlantIn;
  * the offline runner (rt/offline/runner.py), normal and fast: PlantOut -> In.plant -> controller.step ->
    Out.ctrl -> Out.plant -> PlantIn (the bus left out: no quantisation);
  * the FMU importer's safe outputs (rt/fmi/importer.py); the plant FMU's inputs are the command signals.
Adding a signal to a controller is one row here plus the signal in the DBC. tests/unit/rt/test_contract.py
checks every row against the DBC (the signal exists; value tables agree with the enumerations of
controllers/ and plant/), that In.plant equals In.bus of what the plant node sends (rt/nodes/plant/status.py)
within the signal's resolution, and that a row added in a test-only table reaches the controller.

Values on the bus are numbers: the DBC's value of an enumeration, owned by controllers/ (charge modes,
charge requests: controllers/charge.py) or plant/ (converter modes: plant/dcdc.py; inverter command modes:
plant/pmsm.py), 0/1 for the two-valued flags.

Safe outputs (`Contract.safe(params)`): what a node sends while an input is missing or implausible - fixed
command signals (the set-points from the parameter set), or the last valid command (`hold_last`) once
there is one; `safe_input`: the controller input it is stepped with meanwhile (None: not stepped).
docs/ecu.md shows these tables (tools/gen_docs.py writes them from here).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from controllers import charge as _chg
from controllers import drive as _drv
from controllers.charge import ChargeIn
from controllers.drive import DriveCtrlIn
from controllers.load_sharing import LoadSharingIn
from plant import dcdc as _dcdc
from plant import pmsm as _pmsm


@dataclass(frozen=True, slots=True)
class In:
    field: str                                  # the controller input field
    signals: tuple[str, ...]                    # "Message.Signal" on the bus, in the order `bus` takes them
    bus: Callable[..., Any]                     # signal value(s) -> field value
    plant: Callable[[Any, Any], Any]            # (PlantOut, profile sample) -> field value
    note: str = ""                              # conversion and meaning (docs/ecu.md)


@dataclass(frozen=True, slots=True)
class Out:
    signal: str                                 # "Message.Signal" of the command
    ctrl: Callable[[Any], Any]                  # controller output -> signal value
    plant: Callable[[Any, Any, dict], None] | None    # (PlantIn, value, the message's signals) -> None
    note: str = ""


def _msg(ref: str) -> str:
    return ref.partition(".")[0]


@dataclass(frozen=True)
class Contract:
    """The table of one controller node (module docstring)."""

    node: str                                   # the DBC node
    make_input: type                            # the controller's input dataclass
    inputs: tuple[In, ...]
    outputs: tuple[Out, ...]
    safe_signals: Callable[[Any], dict[str, dict[str, float]]]   # parameter set -> command -> signals
    fixed: dict = field(default_factory=dict)   # input fields fixed on every valid step
    hold_last: bool = False                     # safe output: the last valid command, once there is one
    safe_input: dict | None = None              # input fields a safe step steps the controller with

    def __post_init__(self):
        msgs = tuple(dict.fromkeys(_msg(s) for r in self.inputs for s in r.signals))
        cmds = tuple(dict.fromkeys(_msg(r.signal) for r in self.outputs))
        object.__setattr__(self, "messages", msgs)
        object.__setattr__(self, "commands", cmds)
        object.__setattr__(self, "_bus", tuple((r.field, tuple(s.partition(".")[::2] for s in r.signals), r.bus)
                                                for r in self.inputs))
        object.__setattr__(self, "_plant", tuple((r.field, r.plant) for r in self.inputs))
        object.__setattr__(self, "_cmd", tuple((_msg(r.signal), r.signal.partition(".")[2], r.ctrl)
                                                for r in self.outputs))
        object.__setattr__(self, "_apply", {m: tuple((r.signal.partition(".")[2], r.plant) for r in self.outputs
                                                     if _msg(r.signal) == m and r.plant is not None) for m in cmds})
        # the offline runner's direct path (below): `from_plant(out, sample, into=None)` - the controller
        # input read off the plant outputs and the profile sample (`into`: an input object to fill again);
        # `to_plant(inp, ctrl_out)` - a controller output into the plant inputs, `command` then `apply` in one
        object.__setattr__(self, "from_plant", _compile_from_plant(self))
        object.__setattr__(self, "to_plant", _compile_to_plant(self))

    # -- the controller's side ----------------------------------------------------------------------------
    def from_bus(self, latest: dict[str, dict[str, float]]):
        """The controller input from the latest decoded signals (message -> signal -> value)."""
        inp = self.make_input(**self.fixed)
        for name, refs, fn in self._bus:
            setattr(inp, name, fn(*(latest[m][s] for m, s in refs)))
        return inp

    def command(self, ctrl_out) -> dict[str, dict[str, Any]]:
        """The command signals (message -> signal -> value) of a controller output."""
        out: dict[str, dict[str, Any]] = {m: {} for m in self.commands}
        for m, s, fn in self._cmd:
            out[m][s] = fn(ctrl_out)
        return out

    # -- the plant's side ---------------------------------------------------------------------------------
    def apply(self, inp, message: str, signals: dict) -> None:
        """Set the plant inputs `inp` from the signals of a command message."""
        for s, fn in self._apply[message]:
            fn(inp, signals[s], signals)

    def safe(self, params) -> dict[str, dict[str, float]]:
        """The safe command signals with the parameter set `params` (a copy per call)."""
        return {m: dict(s) for m, s in self.safe_signals(params).items()}


# ------------------------------------------------------------------------ the offline runner's direct path
# `from_plant` and `to_plant` run every step of the offline runner: each is one function made from the
# table's rows (straight-line code calling the rows' own functions), not a loop over them.
def _compile_from_plant(c: Contract):
    ns = {"make": c.make_input, "fixed": c.fixed, **{f"f{k}": fn for k, (_, fn) in enumerate(c._plant)}}
    body = "".join(f"    inp.{name} = f{k}(out, sample)\n" for k, (name, _) in enumerate(c._plant))
    src = f"def from_plant(out, sample, into=None):\n    inp = make(**fixed) if into is None else into\n{body}    return inp\n"
    exec(compile(src, f"<contract {c.node} from_plant>", "exec"), ns)   # noqa: S102 - code made from field names
    return ns["from_plant"]


def _compile_to_plant(c: Contract):
    ns, lines = {}, []
    for m_i, m in enumerate(c.commands):
        rows = [(s, fn) for mm, s, fn in c._cmd if mm == m]
        for k, (s, fn) in enumerate(rows):
            ns[f"c{m_i}_{k}"] = fn
            lines.append(f"    v{m_i}_{k} = c{m_i}_{k}(o)")
        lines.append(f"    sig{m_i} = {{" + ", ".join(f"{s!r}: v{m_i}_{k}" for k, (s, _) in enumerate(rows)) + "}")
        index = {s: k for k, (s, _) in enumerate(rows)}
        for k, (s, fn) in enumerate(c._apply[m]):
            ns[f"p{m_i}_{k}"] = fn
            lines.append(f"    p{m_i}_{k}(inp, v{m_i}_{index[s]}, sig{m_i})")
    src = "def to_plant(inp, o):\n" + "\n".join(lines or ["    pass"]) + "\n"
    exec(compile(src, f"<contract {c.node} to_plant>", "exec"), ns)    # noqa: S102 - code made from field names
    return ns["to_plant"]


# -------------------------------------------------------------------------------------------- row helpers
def _flag(v) -> bool:
    return bool(int(v))


def _set(name: str, conv=float):
    def set_(inp, v, _signals) -> None:
        setattr(inp, name, conv(v))
    return set_


def _item(name: str, j: int, conv=float, pad=False):
    """Set item j of the tuple field `name` of the plant inputs (padded with `pad` to reach j)."""
    def set_(inp, v, _signals) -> None:
        t = getattr(inp, name)
        v = conv(v)
        if len(t) > j:
            if t[j] != v:                              # most commands hold their value from step to step
                setattr(inp, name, t[:j] + (v,) + t[j + 1:])
            return
        t = tuple(t) + (pad,) * (j + 1 - len(t))
        setattr(inp, name, t[:j] + (v,) + t[j + 1:])
    return set_


# -------------------------------------------------------------------------------------------- the tables
def converter(n: int = 2) -> Contract:
    """CONV_CTRL: controllers.load_sharing.LoadSharingController -> Conv_Cmd, for `n` converters (the CAN
    database carries two; other counts run offline only, `fits_can`)."""
    def faults(o, s):
        return tuple(c.mode == _dcdc.FAULT for c in o.grid.convs)

    def enable(j):
        return lambda o: int(bool(o.enables[j])) if j < len(o.enables) else 0
    return Contract(
        node="CONV_CTRL", make_input=LoadSharingIn, fixed={"run": True},
        inputs=(
            In("p_meas", ("DcBus_Status.LoadPower",), lambda v: v * 1e3, lambda o, s: o.grid.p_load,
               "kW on the bus, W to the controller; the drives' and the islanding converter's DC load, which "
               "leads the converter power by a step"),
            In("v_batt", ("Batt_Status.Vbatt",), float, lambda o, s: o.battery.v_term),
            In("i_batt_max_discharge", ("Batt_Limits.IDisMax",), float, lambda o, s: o.battery.i_max_discharge),
            In("i_batt_max_charge", ("Batt_Limits.IChgMax",), float, lambda o, s: o.battery.i_max_charge),
            In("i_charger", ("Chg_Status.IOut",), float, lambda o, s: o.charger.i_out,
               "the charger feeds the battery node too: the limits are shifted by it"),
            In("faults", tuple(f"Conv{j + 1}_Status.Mode" for j in range(n)),
               lambda *modes: tuple(int(m) == _dcdc.FAULT for m in modes), faults,
               f"Mode = FAULT ({_dcdc.FAULT}) of each converter"),
        ),
        outputs=(
            Out("Conv_Cmd.VdcRef", lambda o: o.v_set, _set("v_set")),
            Out("Conv_Cmd.IBattChgLim", lambda o: o.i_lim_charge, _set("i_lim_charge")),
            Out("Conv_Cmd.IBattDisLim", lambda o: o.i_lim_discharge, _set("i_lim_discharge")),
            *(Out(f"Conv_Cmd.Conv{j + 1}Enable", enable(j), _item("conv_enable", j, _flag)) for j in range(n)),
        ),
        safe_signals=lambda p: {"Conv_Cmd": {"VdcRef": float(p.ctrl_converter.v_set), "IBattChgLim": 0.0,
                                             "IBattDisLim": 0.0, **{f"Conv{j + 1}Enable": 0 for j in range(n)}}},
        hold_last=True)


def charger() -> Contract:
    """CHG_CTRL: controllers.charge.ChargeController -> Chg_Cmd."""
    return Contract(
        node="CHG_CTRL", make_input=ChargeIn,
        inputs=(
            In("shore_connected", ("Chg_Status.ShoreConnected",), _flag, lambda o, s: bool(o.charger.connected)),
            In("request", ("Helm_ShoreCmd.ShoreConnReq", "Helm_ShoreCmd.ChargeModeReq"),
               lambda conn, mode: bool(int(conn)) and int(mode) != _chg.CHARGE_NONE,
               lambda o, s: bool(s.shore_connected) and int(s.charge_request) != _chg.CHARGE_NONE,
               f"CONNECT (1) with a charge mode other than NONE ({_chg.CHARGE_NONE}) asks for a charge"),
            In("charge_mode", ("Helm_ShoreCmd.ChargeModeReq",), int, lambda o, s: int(s.charge_request),
               f"RAPID {_chg.CHARGE_RAPID}: CC to the cut-off; FULL {_chg.CHARGE_FULL}: CC, then CV"),
            In("v_batt", ("Batt_Status.Vbatt",), float, lambda o, s: o.battery.v_term),
            In("i_batt", ("Batt_Status.Ibatt",), float, lambda o, s: o.battery.current, "+ = discharge"),
            In("contactor_closed", ("Chg_Status.ContactorClosed",), _flag,
               lambda o, s: bool(o.charger.contactor_closed)),
        ),
        outputs=(
            Out("Chg_Cmd.IRef", lambda o: o.i_ref, _set("charger_i_ref")),
            Out("Chg_Cmd.VLim", lambda o: o.v_limit, _set("charger_v_limit")),
            Out("Chg_Cmd.ContactorReq", lambda o: int(bool(o.contactor_req)), _set("charger_contactor_req", _flag)),
            Out("Chg_Cmd.ChargeComplete", lambda o: int(bool(o.done or o.charge_complete)), None,
                "set at a rapid cut-off too"),
            Out("Chg_Cmd.Mode", lambda o: int(o.mode), None, "echoed in Chg_Status.Mode"),
        ),
        safe_signals=lambda p: {"Chg_Cmd": {"IRef": 0.0, "VLim": float(p.ctrl_charge.v_limit), "ContactorReq": 0,
                                            "ChargeComplete": 0, "Mode": _chg.MODE_OFF}})


def drive(j: int) -> Contract:
    """DRVj_CTRL: controllers.drive.DriveController -> Drvj_Cmd (j = 1, 2)."""
    if j not in (1, 2):
        raise ValueError(f"drive must be 1 or 2, got {j!r}")
    i = j - 1
    cmd = f"Drv{j}_Cmd"

    set_enable = _item("drive_enable", i, bool)

    def enable_set(inp, v, signals) -> None:
        """`PlantIn.drive_enable` with Mode: the inverter runs on Enable and Mode CURRENT"""
        set_enable(inp, bool(int(v)) and int(signals["Mode"]) == _pmsm.CMD_CURRENT, signals)

    def mode(o) -> int:
        on = o.enable and o.mode in (_drv.MODE_SPEED, _drv.MODE_TORQUE)
        return _pmsm.CMD_CURRENT if on else _pmsm.CMD_STANDBY
    return Contract(
        node=f"DRV{j}_CTRL", make_input=DriveCtrlIn, fixed={"enable": True, "mode": _drv.MODE_SPEED},
        inputs=(
            In("speed_ref_rpm", (f"Helm_Cmd.Drv{j}SpeedRef",), float, lambda o, s: s.speed_ref_rpm[i]),
            In("speed_rpm", (f"Drv{j}_Status.Speed",), float, lambda o, s: o.ship.motor_speed_rpm[i]),
            In("v_dc", ("DcBus_Status.Vdc",), float, lambda o, s: o.grid.v_bus),
            In("torque_nm", (f"Drv{j}_Status.Torque",), float, lambda o, s: o.drives[i].torque,
               "the flying start's torque"),
        ),
        outputs=(
            Out(f"{cmd}.IdRef", lambda o: o.id_ref if o.enable else 0.0, _item("id_ref", i)),
            Out(f"{cmd}.IqRef", lambda o: o.iq_ref if o.enable else 0.0, _item("iq_ref", i)),
            Out(f"{cmd}.Enable", lambda o: int(bool(o.enable)), enable_set),
            Out(f"{cmd}.Mode", mode, None,
                f"CURRENT ({_pmsm.CMD_CURRENT}) while enabled, else STANDBY ({_pmsm.CMD_STANDBY})"),
        ),
        safe_signals=lambda p: {cmd: {"IdRef": 0.0, "IqRef": 0.0, "Enable": 0, "Mode": _pmsm.CMD_STANDBY}},
        safe_input={"enable": False, "mode": _drv.MODE_OFF})


CONTRACTS: dict[str, Contract] = {c.node: c for c in (converter(), charger(), drive(1), drive(2))}
BY_COMMAND: dict[str, Contract] = {m: c for c in CONTRACTS.values() for m in c.commands}


def fits_can(p) -> None:
    """ValueError unless the parameter set's design fits the CAN database: it carries two DC/DC converters
    (Conv_Cmd Conv1Enable/Conv2Enable, Conv1_Status, Conv2_Status)."""
    n = int(p.converter.n_converters)
    if n != 2:
        raise ValueError(f"converter.n_converters = {n}: the CAN database carries two converters (Conv_Cmd "
                         "Conv1Enable/Conv2Enable, Conv1_Status/Conv2_Status); other counts run offline "
                         "(beips sim, beips sweep)")
