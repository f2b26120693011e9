"""A co-simulation FMU (FMI 2.0 or 3.0) as the controller of a controller node: a virtual ECU.

`FmuAdapter` is an `Adapter` (rt/contract/adapters.py): the node decodes its input frames as for a built-in
controller; each step the adapter writes the mapped input signals into the FMU's inputs (converted to the
FMU's units and types), calls `doStep` for the node's period and encodes the mapped FMU outputs into the
node's command message. An FMU with FMI-LS-BUS CAN terminals exchanges frames instead
(rt/fmi/lsbus_node.py). Runs with fmpy (the `fmi` extra).

The map (a TOML file, or by name without one):

    [inputs]                        # FMU input variable = "Message.Signal" the node receives
    speed_ref_rpm = "Helm_Cmd.Drv1SpeedRef"
    [outputs]                       # "Message.Signal" of the node's command = FMU output, or a constant
    "Drv1_Cmd.IqRef" = "iq_ref"
    "Drv1_Cmd.Mode" = 2
    [parameters]                    # FMU parameter = value, set before initialization (a list: an array)
    gains = [4.0, 0.5]
    [constants]                     # FMU input = value, set every step (an input no signal feeds)
    enable = true

Without a map, an FMU variable named like a signal (`Vdc`, or `DcBus_Status.Vdc`) of a message the node
receives (inputs) or of its command message (outputs) is mapped to it. An input nobody feeds keeps its
start value (one warning line names it). Units convert where they are of one dimension (rpm <-> rad/s,
kW <-> W, degC <-> K: rt/fmi/units.py); an Enumeration whose item names are the DBC's value labels maps
label to label. `check` makes every decision without loading the FMU's binary: the launcher calls it for
each --fmu before any process starts, and a refusal is one line (`FmuError`).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rt.base.check import unknown
from rt.base.files import load_toml
from rt.contract.adapters import Adapter
from rt.fmi.model import FMI_VERSIONS, NUMERIC_TYPES, Fmu, FmuError, Variable, read_fmu
from rt.fmi.units import conversion, fmu_units
from rt.frames import database

__all__ = ["FMI_VERSIONS", "FmuAdapter", "FmuError", "Plan", "check", "info", "read_fmu"]

log = logging.getLogger(__name__)
MAP_TABLES = ("inputs", "outputs", "parameters", "constants")


@dataclass(frozen=True, slots=True)
class Link:
    """One FMU variable <-> one DBC signal: value_to = factor * value_from + offset, then the label map."""
    var: Variable
    message: str
    signal: str
    factor: float = 1.0
    offset: float = 0.0
    labels: tuple = ()              # ((from value, to value), ...) for enumerations mapped by label

    def convert(self, x: float) -> float:
        if self.labels:
            return dict(self.labels).get(int(round(x)), x)
        return self.factor * float(x) + self.offset if (self.factor, self.offset) != (1.0, 0.0) else x


@dataclass
class Plan:
    """Everything decided about an FMU playing `node`, before its binary is loaded."""
    fmu: Fmu
    node: str
    period_s: float
    inputs: list = field(default_factory=list)        # Links: signal -> FMU input
    outputs: list = field(default_factory=list)       # (message, signal, Link | constant)
    parameters: dict = field(default_factory=dict)    # Variable -> value (before initialization)
    constants: dict = field(default_factory=dict)     # Variable -> value (every step)
    unfed: list = field(default_factory=list)         # inputs left at their start value
    warnings: list = field(default_factory=list)      # one line each, said once

    @property
    def lsbus(self) -> bool:
        return bool(self.fmu.bus_terminals)


def _node_messages(node: str, db):
    from rt.contract.wiring import CONTRACTS
    from rt.timing import lockstep
    if node not in lockstep.CONTROLLER_NODES or node not in CONTRACTS:
        raise FmuError(f"unknown controller node {node!r}; controller nodes: {', '.join(sorted(lockstep.CONTROLLER_NODES))}")
    receives = {m.name: m for m in db.messages if node in database.receivers(m)}
    commands = {n: db.get_message_by_name(n) for n in CONTRACTS[node].commands}
    return receives, commands, lockstep.controller_period_ms(node) / 1000.0


def _user_signals(m) -> list:
    return [s for s in m.signals if not (database.is_counter_signal(s.name) or database.is_crc_signal(s.name))]


def _check_kind(fmu: Fmu, node: str, period: float, plan: Plan) -> None:
    name = fmu.path.name
    if fmu.cs is None:
        raise FmuError(f"{name}: a model-exchange-only FMU; a controller node needs co-simulation "
                       f"(export it for co-simulation)")
    h = fmu.fixed_step
    if h is not None and h > 0:
        n = period / h
        if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
            if not fmu.variable_step:
                raise FmuError(f"{name}: its fixedInternalStepSize {h:g} s does not divide the period "
                               f"{period:g} s of {node}, and it cannot take other communication steps")
            plan.warnings.append(f"{name}: its fixedInternalStepSize {h:g} s does not divide the period "
                                 f"{period:g} s of {node}; its outputs change at its own steps")
    s = fmu.suggested_step
    if s is not None and s > 0 and abs(s - period) > 1e-12:
        log.debug("%s: defaultExperiment stepSize %g s (a suggestion); the node communicates every %g s", name, s, period)
    if fmu.bus_terminals:
        if len(fmu.bus_terminals) != 1:
            raise FmuError(f"{name}: {len(fmu.bus_terminals)} LS-BUS CAN terminals; a node has one bus")
        if not fmu.has_event_mode:
            raise FmuError(f"{name}: LS-BUS terminal without hasEventMode=\"true\" (the standard needs Event Mode)")


def _load_map(mapping) -> dict:
    if isinstance(mapping, (str, Path)):
        mapping = load_toml(mapping, f"--map {mapping}", FmuError)
    mapping = dict(mapping or {})
    bad = [k for k in mapping if k not in MAP_TABLES]
    if bad:
        raise FmuError(f"map: {unknown('table', bad[0], MAP_TABLES)}")
    for k in MAP_TABLES:
        if not isinstance(mapping.get(k, {}), dict):
            raise FmuError(f"map: [{k}] must be a table")
    return mapping


def _by_name(var: str, messages) -> str | None:
    if "." in var and var.split(".")[0] in messages:
        return var
    hits = [f"{n}.{var}" for n, m in messages.items() if var in [s.name for s in m.signals]]
    if len(hits) > 1:
        raise FmuError(f"FMU input {var!r} matches {', '.join(hits)}: say which in the map's [inputs]")
    return hits[0] if hits else None


def _signal(ref, messages, what: str):
    if not isinstance(ref, str):
        raise FmuError(f"{what} {ref!r}: give \"Message.Signal\"")
    msg, _, sig = ref.partition(".")
    m = messages.get(msg)
    if m is None or sig not in [s.name for s in m.signals]:
        raise FmuError(f"{what} {ref!r}: not a signal of {', '.join(sorted(messages))}")
    return m, m.get_signal_by_name(sig)


def _labels(var: Variable, sig, to_fmu: bool) -> tuple:
    """Value pairs mapping an Enumeration's items onto the DBC value table of the same labels."""
    if var.type != "Enumeration" or not var.items or not sig.choices:
        return ()
    dbc = {str(label): int(v) for v, label in sig.choices.items()}
    if not all(name in dbc for name, _ in var.items):
        return ()
    pairs = [(dbc[name], value) for name, value in var.items]
    return tuple(pairs if to_fmu else [(b, a) for a, b in pairs])


def _link(fmu: Fmu, var: Variable, m, sig, to_fmu: bool) -> Link:
    if var.type not in NUMERIC_TYPES:
        raise FmuError(f"map: {var.name} is a {var.type} variable; a CAN signal maps to a number, a Boolean or "
                       f"an Enumeration (set it in [{'constants' if to_fmu else 'parameters'}])")
    if var.is_array:
        raise FmuError(f"map: {var.name} is an array of {var.size}; map a CAN signal to a scalar")
    try:
        units = fmu_units(fmu.md)
        f, o = conversion(sig.unit or "", var.unit, units) if to_fmu else conversion(var.unit, sig.unit or "", units)
    except FmuError as exc:
        raise FmuError(f"map: {var.name} is in {var.unit or '(no unit)'!r} but {m.name}.{sig.name} in "
                       f"{sig.unit or '(no unit)'!r}: {exc}") from None
    return Link(var, m.name, sig.name, f, o, _labels(var, sig, to_fmu))


def _plan_inputs(plan: Plan, given: dict, consts: dict, receives) -> None:
    fmu = plan.fmu
    ins = [v for v in fmu.variables.values() if v.causality == "input"]
    names = {v.name for v in ins}
    for var in list(given) + list(consts):
        if var not in names:
            raise FmuError(f"map: {unknown('input', var, sorted(names), listing=len(names) <= 12)} of {fmu.path.name}")
    both = set(given) & set(consts)
    if both:
        raise FmuError(f"map: {sorted(both)[0]} is in [inputs] and [constants]; give one")
    for v in ins:
        if v.name in consts:
            plan.constants[v] = _value(v, consts[v.name], "constants")
            continue
        ref = given.get(v.name) or (None if v.type not in NUMERIC_TYPES or v.is_array else _by_name(v.name, receives))
        if ref is None:
            plan.unfed.append(v)
            continue
        m, sig = _signal(ref, receives, f"map: input {v.name} =")
        plan.inputs.append(_link(fmu, v, m, sig, to_fmu=True))
    if plan.unfed:
        plan.warnings.append(f"{fmu.path.name}: input(s) {', '.join(v.name for v in plan.unfed)} fed by no signal "
                             f"of {plan.node}: they keep their start values")


def _plan_outputs(plan: Plan, given: dict, commands) -> None:
    fmu = plan.fmu
    outs = {v.name: v for v in fmu.variables.values() if v.causality == "output"}
    chosen: dict[str, Any] = {}
    for name, m in commands.items():
        for s in _user_signals(m):
            hit = next((v for v in (f"{name}.{s.name}", s.name) if v in outs), None)
            if hit:
                chosen[f"{name}.{s.name}"] = hit
    chosen.update(given)
    for ref, var in chosen.items():
        m, sig = _signal(ref, commands, "map: output")
        if isinstance(var, str):
            v = outs.get(var)
            if v is None:
                raise FmuError(f"map: output {ref} = {var!r}: {unknown('output', var, sorted(outs), listing=len(outs) <= 12)} of {fmu.path.name}")
            plan.outputs.append((m.name, sig.name, _link(fmu, v, m, sig, to_fmu=False)))
        elif isinstance(var, bool) or not isinstance(var, (int, float)) or not math.isfinite(var):
            raise FmuError(f"map: output {ref} = {var!r}: give an FMU output name or a number")
        else:
            plan.outputs.append((m.name, sig.name, float(var)))
    unset = [f"{n}.{s.name}" for n, m in commands.items() for s in _user_signals(m) if f"{n}.{s.name}" not in chosen]
    if unset:
        raise FmuError(f"{fmu.path.name}: command signal(s) {', '.join(unset)} set by no FMU output "
                       f"(map them in [outputs], an output name or a constant)")


def _value(var: Variable, value, table: str):
    from rt.fmi.instance import coerce
    if var.type == "Binary" and isinstance(value, str):
        try:
            value = bytes.fromhex(value)
        except ValueError:
            raise FmuError(f"map: [{table}] {var.name}: a Binary value is a hex string, not {value[:40]!r}") from None
    if var.type in NUMERIC_TYPES:
        vals = value if isinstance(value, list) else [value]
        if not all(isinstance(x, (int, float)) and (isinstance(x, bool) or math.isfinite(x)) for x in vals):
            raise FmuError(f"map: [{table}] {var.name} = {value!r}: give a number{' list' if var.is_array else ''}")
    try:
        return coerce(var, value)
    except (TypeError, ValueError) as exc:
        raise FmuError(f"map: [{table}] {var.name} = {value!r}: {exc}") from None


def _plan_parameters(plan: Plan, given: dict) -> None:
    fmu = plan.fmu
    params = {v.name: v for v in fmu.variables.values() if v.causality == "parameter"}
    for name, value in given.items():
        v = params.get(name)
        if v is None:
            structural = fmu.variables.get(name)
            if structural is not None and structural.causality == "structuralParameter":
                raise FmuError(f"map: [parameters] {name} is a structural parameter (not supported: the node sets "
                               f"parameters before initialization)")
            raise FmuError(f"map: [parameters] {unknown('parameter', name, sorted(params), listing=len(params) <= 12)} of {fmu.path.name}")
        if v.variability == "constant":
            raise FmuError(f"map: [parameters] {name} is a constant of the FMU")
        plan.parameters[v] = _value(v, value, "parameters")


def check(path: str | Path, node: str, mapping: dict | str | Path | None = None, db=None) -> Plan:
    """Every decision about FMU `path` playing `node` with `mapping`, without loading its binary; FmuError
    (one line) for anything that would stop the node. The plan's warnings are lines to show once."""
    db = database.default_database() if db is None else db
    receives, commands, period = _node_messages(node, db)
    fmu = read_fmu(path, need_binary=True)
    plan = Plan(fmu, node, period)
    _check_kind(fmu, node, period, plan)
    mp = _load_map(mapping)
    _plan_parameters(plan, dict(mp.get("parameters", {})))
    if plan.lsbus:
        if mp.get("inputs") or mp.get("outputs") or mp.get("constants"):
            raise FmuError(f"{fmu.path.name}: an LS-BUS FMU exchanges frames; its map takes [parameters] only")
        return plan
    _plan_inputs(plan, dict(mp.get("inputs", {})), dict(mp.get("constants", {})), receives)
    _plan_outputs(plan, dict(mp.get("outputs", {})), commands)
    return plan


def info(path: str | Path) -> dict:
    """What `beips fmu info` prints: FMI version, kinds, steps, LS-BUS terminals and every variable."""
    fmu = read_fmu(path)
    md = fmu.md
    return {"file": str(path), "model": md.modelName, "fmi_version": md.fmiVersion,
            "co_simulation": md.coSimulation is not None, "model_exchange": md.modelExchange is not None,
            "step_size": fmu.suggested_step, "fixed_internal_step": fmu.fixed_step,
            "variable_step": fmu.variable_step, "event_mode": fmu.has_event_mode,
            "bus_terminals": [t.name for t in fmu.bus_terminals],
            "variables": [{"name": v.name, "causality": v.causality, "type": v.type, "unit": v.unit,
                           "start": v.start, **({"size": v.size} if v.is_array else {})}
                          for v in fmu.variables.values()]}


class FmuAdapter(Adapter):
    """The FMU at `path` playing controller node `node` (a DBC node that sends a *_Ack), mapped by the
    `mapping` dict (the tables of the module docstring), a TOML map file, or by name."""

    def __init__(self, path: str | Path, node: str, db=None, mapping: dict | str | Path | None = None, params=None,
                 plan: Plan | None = None):
        from rt.contract.wiring import CONTRACTS
        from rt.fmi.instance import Instance
        self.plan = plan or check(path, node, mapping, db)
        if self.plan.lsbus:
            raise FmuError(f"{Path(path).name}: an LS-BUS FMU plays a node through rt/fmi/lsbus_node.py")
        super().__init__(CONTRACTS[node], None, params)
        for w in self.plan.warnings:
            log.warning(w)
        self.db = database.default_database() if db is None else db
        self.path = Path(path)
        self.period_s = self.plan.period_s
        self.inputs = tuple(dict.fromkeys(link.message for link in self.plan.inputs))
        self.in_map = {link.var.name: f"{link.message}.{link.signal}" for link in self.plan.inputs}
        self.out_map = {f"{m}.{s}": (x.var.name if isinstance(x, Link) else x) for m, s, x in self.plan.outputs}
        self.last_valid: dict | None = None
        self.stats = {"steps": 0, "early_returns": 0, "terminated_at": None}
        self._inst = Instance(self.plan.fmu, node)
        try:
            self._inst.initialize(self.plan.parameters)
            self._set_constants()
        except Exception:
            self.close()
            raise

    @property
    def t(self) -> float:
        return self._inst.t if self._inst is not None else math.nan

    def _set_constants(self) -> None:
        for var, value in self.plan.constants.items():
            self._inst.set(var, value)

    def _step(self, dt: float) -> None:
        r = self._inst.step(dt)
        self.stats["steps"] += 1
        self.stats["early_returns"] += r.early_returns
        if r.terminated and self.stats["terminated_at"] is None:
            self.stats["terminated_at"] = round(r.time, 6)
            log.warning("%s: the FMU asked to terminate at t=%.3f s; %s sends its safe output from now on",
                        self.path.name, r.time, self.node)

    # -- the adapter -------------------------------------------------------------------------------------
    def compute(self, dt: float, v: dict) -> dict:
        if self._inst.terminated:
            raise RuntimeError(f"{self.path.name} terminated")      # the node sends the safe output
        inst = self._inst
        for link in self.plan.inputs:
            inst.set(link.var, link.convert(v[link.message][link.signal]))
        if self.plan.constants:
            self._set_constants()
        self._step(dt)
        if inst.terminated:
            raise RuntimeError(f"{self.path.name} terminated")
        out: dict[str, dict[str, Any]] = {n: {} for n in self.commands}
        for msg, sig, x in self.plan.outputs:
            out[msg][sig] = x.convert(float(inst.get(x.var))) if isinstance(x, Link) else x
        self.last_valid = out
        return out

    def safe(self, dt: float, v: dict, invalid: list[str]) -> dict:
        """The node's safe output by its contract (rt/contract/wiring.py: the drives disabled, the charger's
        contactor open, the converters' last valid command held); the FMU's time goes on with the bench's."""
        if self._inst is not None and not self._inst.terminated:
            self._step(dt)
        c = self.contract
        if c.hold_last and self.last_valid is not None and not self._inst.terminated:
            return self.last_valid
        return {m: dict(s) for m, s in self._safe.items()}

    def summary(self) -> dict:
        return {"fmu": self.path.name, "fmi_version": self.plan.fmu.version, **self.stats,
                "unfed_inputs": [v.name for v in self.plan.unfed]}

    def close(self) -> None:
        inst, self._inst = getattr(self, "_inst", None), None
        if inst is not None:
            inst.close()



def check_nodes(nodes: dict) -> list[str]:
    """`check` for each node -> (FMU file, map file or None) of a run (`RunConfig.fmu_nodes`): the lines to
    show once (warnings), or ConfigError with the first refusal, before any process starts."""
    from rt.base.check import ConfigError
    lines = []
    for node, (path, mapping) in nodes.items():
        try:
            plan = check(path, node, mapping)
        except FmuError as exc:
            raise ConfigError(f"--fmu {node}: {exc}") from None
        kind = "LS-BUS CAN frames" if plan.lsbus else f"{len(plan.inputs)} inputs, {len(plan.outputs)} command signals"
        lines.append(f"{node}: {plan.fmu.path.name} (FMI {plan.fmu.version}, {kind})")
        lines.extend(plan.warnings)
    return lines
