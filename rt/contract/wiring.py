"""The controller <-> plant contract: for each built-in controller, which plant output feeds which
controller input and which command signal drives which plant input - one table per controller.

Each row joins three names: a controller field, the DBC `Message.Signal` that carries it, and the plant.

  `In`   an input of the controller: its field; the signal(s) it is read from on the bus and how (`bus`:
         the signal values -> the field value); the same quantity read off the plant (`plant`: an expression
         in the PlantOut `o` and the profile sample `s`, or such a function; the helm's set-points come from
         the load profile, as the built-in HELM sends them).
  `Out`  a command signal: the value the controller's output `o` gives it (`ctrl`, an expression or a
         function), and the plant input it sets (`plant`: (PlantIn, value, the message's signals) -> None,
         made by `_set` / `_item` / `_item_of`; None: the plant takes it as a report only).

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

import re
import string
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


def _expr(src: str, args: str):
    """A function of `args` returning the Python expression `src`; `src` stays on it (`fn.src`) so the
    offline path can inline it (below) and docs/ecu.md can print it."""
    fn = eval(compile(f"lambda {args}: {src}", f"<contract: {src}>", "eval"), {})   # noqa: S307 - the tables' own text
    fn.src = src
    return fn


@dataclass(frozen=True, slots=True)
class In:
    field: str                                  # the controller input field
    signals: tuple[str, ...]                    # "Message.Signal" on the bus, in the order `bus` takes them
    bus: Callable[..., Any]                     # signal value(s) -> field value
    plant: Callable[[Any, Any], Any] | str      # (PlantOut o, profile sample s) -> field value, or that expression
    note: str = ""                              # conversion and meaning (docs/ecu.md)

    def __post_init__(self):
        if isinstance(self.plant, str):
            object.__setattr__(self, "plant", _expr(self.plant, "o, s"))


@dataclass(frozen=True, slots=True)
class Out:
    signal: str                                 # "Message.Signal" of the command
    ctrl: Callable[[Any], Any] | str            # controller output o -> signal value, or that expression
    plant: Callable[[Any, Any, dict], None] | None    # (PlantIn, value, the message's signals) -> None
    note: str = ""

    def __post_init__(self):
        if isinstance(self.ctrl, str):
            object.__setattr__(self, "ctrl", _expr(self.ctrl, "o"))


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
# table's rows - straight-line code with the rows' expressions (`fn.src`) and setters (`fn.sets`) written
# in place, and calls of the rows' own functions where a row has neither.
def _compile_from_plant(c: Contract):
    ns = {"make": c.make_input, "fixed": c.fixed}
    vals = []
    for k, (name, fn) in enumerate(c._plant):
        ns[f"f{k}"] = fn
        vals.append((name, f"({fn.src})" if hasattr(fn, "src") else f"f{k}(o, s)"))
    fill = "".join(f"    into.{name} = {v}\n" for name, v in vals)
    args = ", ".join([*(f"{n}={v!r}" for n, v in c.fixed.items()), *(f"{n}={v}" for n, v in vals)])
    src = (f"def from_plant(o, s, into=None):\n    if into is None:\n        return make({args})\n"
           f"{fill}    return into\n")
    return _exec(src, f"<contract {c.node} from_plant>", ns, "from_plant")


def _compile_to_plant(c: Contract):
    return to_plant_of((c,), f"<contract {c.node} to_plant>")


def to_plant_of(contracts, where: str = "<contracts to_plant>"):
    """One function `to_plant(inp, out_0, ..., out_n-1)`: the outputs of the controllers of `contracts` into
    the plant inputs, as each contract's `to_plant` in turn. Items of one tuple field that the group sets
    (both drives' `id_ref`) are put together into one new tuple when they are all of it."""
    ns, lines, items = {}, [], {}
    for c_i, c in enumerate(contracts):
        for m_i, m in enumerate(c.commands):
            lines += _message_lines(c, m, f"{c_i}_{m_i}", f"o{c_i}", ns, items)
    for field_, by_j in items.items():
        lines += _tuple_lines(field_, by_j)
    args = "".join(f", o{k}" for k in range(len(contracts)))
    src = f"def to_plant(inp{args}):\n" + "\n".join(lines or ["    pass"]) + "\n"
    return _exec(src, where, ns, "to_plant")


def _message_lines(c: Contract, m: str, p: str, o: str, ns: dict, items: dict) -> list[str]:
    """Code for command message `m` of contract `c` (names suffixed `p`, the controller output named `o`):
    the signal values its setters need, then the setters - written out where they say what they set
    (`fn.sets`), tuple items collected into `items` (field -> index -> (setter, value, conversion))."""
    rows = [(s, fn) for mm, s, fn in c._cmd if mm == m]
    setters = c._apply[m]
    custom = any(not hasattr(fn, "sets") for _s, fn in setters)        # needs the message's signals
    needed = {s for s, _fn in setters} | {n for _s, fn in setters for n in getattr(fn, "reads", ())}
    var = {s: f"v{p}_{k}" for k, (s, _) in enumerate(rows)}
    lines = []
    for k, (s, fn) in enumerate(rows):
        if s in needed or custom:
            ns[f"c{p}_{k}"] = fn
            expr = re.sub(r"\bo\b", o, fn.src) if hasattr(fn, "src") else None
            lines.append(f"    {var[s]} = ({expr})" if expr else f"    {var[s]} = c{p}_{k}({o})")
    if custom:
        lines.append(f"    sig{p} = {{" + ", ".join(f"{s!r}: {v}" for s, v in var.items()) + "}")
    for k, (s, fn) in enumerate(setters):
        name = f"p{p}_{k}"
        ns[name] = fn
        sets = getattr(fn, "sets", None)
        if sets is None:
            lines.append(f"    {name}(inp, {var[s]}, sig{p})")
            continue
        field_, j, conv = sets
        ns[f"{name}_conv"] = conv
        value = f"({fn.value.format_map(var)})" if hasattr(fn, "value") else var[s]
        if j is None:
            lines.append(f"    inp.{field_} = {_converted(conv, name, value)}")
        else:
            items.setdefault(field_, {})[j] = (name, value, conv)
    return lines


def _converted(conv, name: str, v: str) -> str:
    """conv(v) as code (`_flag` written out: it runs for every flag of every command)."""
    return f"bool(int({v}))" if conv is _flag else f"{name}_conv({v})"


def _tuple_lines(field_: str, by_j: dict) -> list[str]:
    """Set the items `by_j` (index -> (setter, value, conversion)) of the tuple field `field_`: one new tuple
    when they are all of it, else item by item (`put`, which pads a short tuple)."""
    n = len(by_j)
    each = [f"    {name}.put(inp, {v})" for _j, (name, v, _c) in sorted(by_j.items())]
    if set(by_j) != set(range(n)):
        return each
    whole = "".join(f"{_converted(conv, name, v)}, " for name, v, conv in (by_j[j] for j in range(n)))
    return [f"    if len(inp.{field_}) == {n}:", f"        inp.{field_} = ({whole})", "    else:",
            *("    " + e for e in each)]


def _exec(src: str, where: str, ns: dict, name: str):
    exec(compile(src, where, "exec"), ns)       # noqa: S102 - code made from the tables' field names and text
    return ns[name]


# -------------------------------------------------------------------------------------------- row helpers
def _flag(v) -> bool:
    return bool(int(v))


def _set(name: str, conv=float):
    """Set the plant input field `name` to conv(value)."""
    def set_(inp, v, _signals) -> None:
        setattr(inp, name, conv(v))
    set_.sets = (name, None, conv)
    return set_


def _item(name: str, j: int, conv=float, pad=False):
    """Set item j of the tuple field `name` of the plant inputs (padded with `pad` to reach j)."""
    def set_(inp, v, _signals=None) -> None:
        t = getattr(inp, name)
        v = conv(v)
        if len(t) > j:
            if t[j] != v:                              # most commands hold their value from step to step
                setattr(inp, name, t[:j] + (v,) + t[j + 1:])
            return
        t = tuple(t) + (pad,) * (j + 1 - len(t))
        setattr(inp, name, t[:j] + (v,) + t[j + 1:])
    set_.sets, set_.put = (name, j, conv), set_          # put(inp, value): the item without the signals
    return set_


def _item_of(name: str, j: int, value: str, conv, doc: str):
    """Set item j of the tuple field `name` to conv(`value`), an expression over the signals of the command
    message ("{Enable} and {Mode} == 1")."""
    reads = tuple(f for _t, f, _s, _c in string.Formatter().parse(value) if f)
    of = eval(compile("lambda sig: " + value.format_map({f: f"sig[{f!r}]" for f in reads}), f"<contract: {value}>",
                      "eval"), {})                                      # noqa: S307 - the tables' own text
    item = _item(name, j, conv)

    def set_(inp, _v, signals) -> None:
        item.put(inp, of(signals))
    set_.__doc__ = doc
    set_.sets, set_.put, set_.value, set_.reads = item.sets, item.put, value, reads
    return set_


# -------------------------------------------------------------------------------------------- the tables
def converter(n: int = 2) -> Contract:
    """CONV_CTRL: controllers.load_sharing.LoadSharingController -> Conv_Cmd, for `n` converters (the CAN
    database carries two; other counts run offline only, `fits_can`)."""
    faults = f"tuple(c.mode == {_dcdc.FAULT} for c in o.grid.convs)"

    def enable(j):
        return f"int(bool(o.enables[{j}])) if {j} < len(o.enables) else 0"
    return Contract(
        node="CONV_CTRL", make_input=LoadSharingIn, fixed={"run": True},
        inputs=(
            In("p_meas", ("DcBus_Status.LoadPower",), lambda v: v * 1e3, "o.grid.p_load",
               "kW on the bus, W to the controller; the drives' and the islanding converter's DC load, which "
               "leads the converter power by a step"),
            In("v_batt", ("Batt_Status.Vbatt",), float, "o.battery.v_term"),
            In("i_batt_max_discharge", ("Batt_Limits.IDisMax",), float, "o.battery.i_max_discharge"),
            In("i_batt_max_charge", ("Batt_Limits.IChgMax",), float, "o.battery.i_max_charge"),
            In("i_charger", ("Chg_Status.IOut",), float, "o.charger.i_out",
               "the charger feeds the battery node too: the limits are shifted by it"),
            In("faults", tuple(f"Conv{j + 1}_Status.Mode" for j in range(n)),
               lambda *modes: tuple(int(m) == _dcdc.FAULT for m in modes), faults,
               f"Mode = FAULT ({_dcdc.FAULT}) of each converter"),
        ),
        outputs=(
            Out("Conv_Cmd.VdcRef", "o.v_set", _set("v_set")),
            Out("Conv_Cmd.IBattChgLim", "o.i_lim_charge", _set("i_lim_charge")),
            Out("Conv_Cmd.IBattDisLim", "o.i_lim_discharge", _set("i_lim_discharge")),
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
            In("shore_connected", ("Chg_Status.ShoreConnected",), _flag, "bool(o.charger.connected)"),
            In("request", ("Helm_ShoreCmd.ShoreConnReq", "Helm_ShoreCmd.ChargeModeReq"),
               lambda conn, mode: bool(int(conn)) and int(mode) != _chg.CHARGE_NONE,
               f"bool(s.shore_connected) and int(s.charge_request) != {_chg.CHARGE_NONE}",
               f"CONNECT (1) with a charge mode other than NONE ({_chg.CHARGE_NONE}) asks for a charge"),
            In("charge_mode", ("Helm_ShoreCmd.ChargeModeReq",), int, "int(s.charge_request)",
               f"RAPID {_chg.CHARGE_RAPID}: CC to the cut-off; FULL {_chg.CHARGE_FULL}: CC, then CV"),
            In("v_batt", ("Batt_Status.Vbatt",), float, "o.battery.v_term"),
            In("i_batt", ("Batt_Status.Ibatt",), float, "o.battery.current", "+ = discharge"),
            In("contactor_closed", ("Chg_Status.ContactorClosed",), _flag,
               "bool(o.charger.contactor_closed)"),
        ),
        outputs=(
            Out("Chg_Cmd.IRef", "o.i_ref", _set("charger_i_ref")),
            Out("Chg_Cmd.VLim", "o.v_limit", _set("charger_v_limit")),
            Out("Chg_Cmd.ContactorReq", "int(bool(o.contactor_req))", _set("charger_contactor_req", _flag)),
            Out("Chg_Cmd.ChargeComplete", "int(bool(o.done or o.charge_complete))", None,
                "set at a rapid cut-off too"),
            Out("Chg_Cmd.Mode", "int(o.mode)", None, "echoed in Chg_Status.Mode"),
        ),
        safe_signals=lambda p: {"Chg_Cmd": {"IRef": 0.0, "VLim": float(p.ctrl_charge.v_limit), "ContactorReq": 0,
                                            "ChargeComplete": 0, "Mode": _chg.MODE_OFF}})


def drive(j: int) -> Contract:
    """DRVj_CTRL: controllers.drive.DriveController -> Drvj_Cmd (j = 1, 2)."""
    if j not in (1, 2):
        raise ValueError(f"drive must be 1 or 2, got {j!r}")
    i = j - 1
    cmd = f"Drv{j}_Cmd"

    enable_set = _item_of("drive_enable", i, f"int({{Enable}}) != 0 and int({{Mode}}) == {_pmsm.CMD_CURRENT}", bool,
                          "`PlantIn.drive_enable` with Mode: the inverter runs on Enable and Mode CURRENT")
    mode = (f"{_pmsm.CMD_CURRENT} if o.enable and o.mode in ({_drv.MODE_SPEED}, {_drv.MODE_TORQUE}) "
            f"else {_pmsm.CMD_STANDBY}")
    return Contract(
        node=f"DRV{j}_CTRL", make_input=DriveCtrlIn, fixed={"enable": True, "mode": _drv.MODE_SPEED},
        inputs=(
            In("speed_ref_rpm", (f"Helm_Cmd.Drv{j}SpeedRef",), float, f"s.speed_ref_rpm[{i}]"),
            In("speed_rpm", (f"Drv{j}_Status.Speed",), float, f"o.ship.motor_speed_rpm[{i}]"),
            In("v_dc", ("DcBus_Status.Vdc",), float, "o.grid.v_bus"),
            In("torque_nm", (f"Drv{j}_Status.Torque",), float, f"o.drives[{i}].torque",
               "the flying start's torque"),
        ),
        outputs=(
            Out(f"{cmd}.IdRef", "o.id_ref if o.enable else 0.0", _item("id_ref", i)),
            Out(f"{cmd}.IqRef", "o.iq_ref if o.enable else 0.0", _item("iq_ref", i)),
            Out(f"{cmd}.Enable", "int(bool(o.enable))", enable_set),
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
