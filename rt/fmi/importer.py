"""A co-simulation FMU (FMI 2.0 or 3.0) as the controller of a controller node: a virtual ECU.

`FmuAdapter` is an `Adapter` (rt/contract/adapters.py): the node decodes its input frames as for a built-in
controller; each step the adapter writes the mapped input signals into the FMU's inputs, calls `doStep`
for the node's period (in several FMU steps when the FMU fixes a smaller step that divides it), and
encodes the mapped FMU outputs into the node's command message. Runs with fmpy (the `fmi` extra).

The map (a TOML file, or by name without one):

    [inputs]                        # FMU input variable = "Message.Signal" the node receives
    speed_ref_rpm = "Helm_Cmd.Drv1SpeedRef"
    speed_rpm = "Drv1_Status.Speed"
    [outputs]                       # "Message.Signal" of the node's command = FMU output, or a constant
    "Drv1_Cmd.IqRef" = "iq_ref"
    "Drv1_Cmd.Mode" = 2

Without a map, an FMU variable named like a signal (`Vdc`, or `DcBus_Status.Vdc`) of a message the node
receives (inputs) or of its command message (outputs) is mapped to it. Refused with one line
(`FmuError`): FMI 1.0, a model-exchange-only FMU, an FMU input nobody feeds, a command signal nobody
sets, a unit that differs from the DBC's, a fixed FMU step that does not divide the node period.
Safe output while an input is missing: the drives disabled with zero currents, the charger's contactor
open, the converters' last command held (as the built-in adapters do).
"""
from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rt.frames import database
from rt.contract.adapters import Adapter
from rt.base.files import load_toml

FMI_VERSIONS = ("2.0", "3.0")


class FmuError(ValueError):
    """The FMU, or its map, cannot play this node (one line)."""


def _fmpy():
    try:
        import fmpy
    except ImportError:
        raise FmuError("FMUs need fmpy: pip install -e '.[fmi]' (make test installs it)") from None
    return fmpy


@dataclass(frozen=True, slots=True)
class Variable:
    name: str
    causality: str
    type: str
    unit: str
    start: Any
    vr: int


def _unit(v) -> str:
    u = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None) if getattr(v, "declaredType", None)
                                     else None)
    return str(u or "")


def _fmi_version(p: Path) -> str | None:
    """The fmiVersion attribute of an FMU's modelDescription.xml (None if it cannot be read)."""
    import xml.etree.ElementTree as ET
    import zipfile
    try:
        with zipfile.ZipFile(p) as z:
            return ET.fromstring(z.read("modelDescription.xml")).get("fmiVersion")
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return None


def read_fmu(path: str | Path):
    """(model description, variables by name) of an FMU file; FmuError if it is not one."""
    fmpy = _fmpy()
    p = Path(path)
    if not p.is_file():
        raise FmuError(f"{p}: no such FMU file")
    version = _fmi_version(p)
    if version is not None and version not in FMI_VERSIONS:
        raise FmuError(f"{p}: FMI {version}; the bench runs FMI {' and '.join(FMI_VERSIONS)} co-simulation FMUs")
    try:
        md = fmpy.read_model_description(str(p))
    except Exception as exc:           # a zip without modelDescription.xml, bad XML: say which file and why
        why = "; ".join(map(str, getattr(exc, "problems", [])[:2])) or (str(exc).splitlines() or [type(exc).__name__])[0]
        raise FmuError(f"{p}: not a valid FMU ({why})") from None
    variables = {v.name: Variable(v.name, v.causality, v.type, _unit(v), v.start, v.valueReference)
                 for v in md.modelVariables}
    return md, variables


def info(path: str | Path) -> dict:
    """What `beips fmu info` prints: FMI version, kinds, step, and every variable."""
    md, variables = read_fmu(path)
    de = md.defaultExperiment
    return {"file": str(path), "model": md.modelName, "fmi_version": md.fmiVersion,
            "co_simulation": md.coSimulation is not None, "model_exchange": md.modelExchange is not None,
            "step_size": None if de is None or de.stepSize in (None, "") else float(de.stepSize),
            "variables": [{"name": v.name, "causality": v.causality, "type": v.type, "unit": v.unit,
                           "start": v.start} for v in variables.values()]}


def _units_agree(a: str, b: str) -> bool:
    norm = {"": "", "-": "", "1": ""}
    return norm.get(a, a) == norm.get(b, b) or not a or not b


class FmuAdapter(Adapter):
    """The FMU at `path` playing controller node `node` (a DBC node that sends a *_Ack), mapped by the
    `mapping` dict ({"inputs": {...}, "outputs": {...}}), a TOML map file, or by name."""

    def __init__(self, path: str | Path, node: str, db=None, mapping: dict | str | Path | None = None, params=None):
        from rt.contract.wiring import CONTRACTS
        from rt.timing import lockstep
        if node not in lockstep.CONTROLLER_NODES or node not in CONTRACTS:
            raise FmuError(f"unknown controller node {node!r}; controller nodes: "
                           f"{', '.join(sorted(lockstep.CONTROLLER_NODES))}")
        super().__init__(CONTRACTS[node], None, params)
        self.db = db = database.default_database() if db is None else db
        self.path = Path(path)
        self.md, self.vars = read_fmu(self.path)
        self.period_s = lockstep.controller_period_ms(node) / 1000.0
        self._check_kind()
        self.n_sub = self._substeps()
        self.receives = {m.name: m for m in db.messages if node in database.receivers(m)}
        self.in_map, self.out_map = self._map(mapping)
        self.inputs = tuple(dict.fromkeys(ref.split(".")[0] for ref in self.in_map.values()))
        self.last_valid: dict | None = None
        self.t = 0.0
        self._fmu = self._unzipped = None
        self._instantiate()

    # -- checks ------------------------------------------------------------------------------------------
    def _check_kind(self) -> None:
        md = self.md
        if md.fmiVersion not in FMI_VERSIONS:
            raise FmuError(f"{self.path}: FMI {md.fmiVersion}; the bench runs FMI {' and '.join(FMI_VERSIONS)}")
        if md.coSimulation is None:
            raise FmuError(f"{self.path}: a model-exchange-only FMU; a controller node needs co-simulation "
                           f"(export it for co-simulation)")

    def _substeps(self) -> int:
        de = self.md.defaultExperiment
        if de is None or de.stepSize in (None, ""):
            return 1
        h = float(de.stepSize)
        n = self.period_s / h if h > 0 else math.nan
        if not (h > 0 and abs(n - round(n)) < 1e-9 * max(1.0, n)):
            raise FmuError(f"{self.path}: its step size {h:g} s does not divide the node period "
                           f"{self.period_s:g} s of {self.node}")
        return int(round(n))

    def _signal(self, ref: str, messages, what: str):
        msg, _, sig = ref.partition(".")
        m = messages.get(msg)
        if m is None or sig not in [s.name for s in m.signals]:
            raise FmuError(f"{what} {ref!r}: not a signal of {', '.join(sorted(messages))}")
        return m.get_signal_by_name(sig)

    def _map(self, mapping):
        if isinstance(mapping, (str, Path)):
            mapping = load_toml(mapping, f"--map {mapping}", FmuError)
        commands = {n: self.db.get_message_by_name(n) for n in self.commands}
        fmu_in = [v for v in self.vars.values() if v.causality == "input"]
        fmu_out = {v.name: v for v in self.vars.values() if v.causality == "output"}
        mapping = mapping or {}
        unknown = set(mapping) - {"inputs", "outputs"}
        if unknown:
            raise FmuError(f"map: unknown table(s) {sorted(unknown)}; use [inputs] and [outputs]")
        given_in, given_out = dict(mapping.get("inputs", {})), dict(mapping.get("outputs", {}))
        in_map = {}
        for v in fmu_in:                      # the map's word, else by name
            ref = given_in.get(v.name) or self._by_name(v.name, self.receives)
            if ref:
                in_map[v.name] = ref
        in_map.update(given_in)
        out_map = {}
        for name, m in commands.items():
            for s in m.signals:
                if not (database.is_counter_signal(s.name) or database.is_crc_signal(s.name)):
                    hit = next((v for v in (f"{name}.{s.name}", s.name) if v in fmu_out), None)
                    if hit:
                        out_map[f"{name}.{s.name}"] = hit
        out_map.update(given_out)
        for var, ref in in_map.items():
            v = self.vars.get(var)
            if v is None or v.causality != "input":
                raise FmuError(f"map: {var!r} is not an input of {self.path.name}")
            s = self._signal(ref, self.receives, f"map: input {var} =")
            if not _units_agree(v.unit, s.unit or ""):
                raise FmuError(f"map: {var} is in {v.unit!r} but {ref} in {s.unit!r}")
        missing = [v.name for v in fmu_in if v.name not in in_map]
        if missing:
            raise FmuError(f"{self.path.name}: input(s) {', '.join(missing)} not fed by any signal of "
                           f"{', '.join(sorted(self.receives))} (map them in [inputs])")
        for ref, var in out_map.items():
            s = self._signal(ref, commands, "map: output")
            if isinstance(var, str):
                v = fmu_out.get(var)
                if v is None:
                    raise FmuError(f"map: output {ref} = {var!r}: not an output of {self.path.name}")
                if not _units_agree(v.unit, s.unit or ""):
                    raise FmuError(f"map: {var} is in {v.unit!r} but {ref} in {s.unit!r}")
            elif isinstance(var, bool) or not isinstance(var, (int, float)):
                raise FmuError(f"map: output {ref} = {var!r}: give an FMU output name or a number")
        unset = [f"{n}.{s.name}" for n, m in commands.items() for s in m.signals
                 if not (database.is_counter_signal(s.name) or database.is_crc_signal(s.name))
                 and f"{n}.{s.name}" not in out_map]
        if unset:
            raise FmuError(f"{self.path.name}: command signal(s) {', '.join(unset)} set by no FMU output "
                           f"(map them in [outputs], an output name or a constant)")
        return in_map, out_map

    @staticmethod
    def _by_name(var: str, messages) -> str | None:
        if "." in var and var.split(".")[0] in messages:
            return var
        hits = [f"{n}.{var}" for n, m in messages.items() if var in [s.name for s in m.signals]]
        if len(hits) > 1:
            raise FmuError(f"FMU input {var!r} matches {', '.join(hits)}: say which in the map's [inputs]")
        return hits[0] if hits else None

    # -- the FMU -----------------------------------------------------------------------------------------
    def _instantiate(self) -> None:
        fmpy = _fmpy()
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave
        md = self.md
        self._unzipped = tempfile.mkdtemp(prefix="beips_fmu_")
        fmpy.extract(str(self.path), self._unzipped)
        cs = md.coSimulation
        if md.fmiVersion == "2.0":
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipped, modelIdentifier=cs.modelIdentifier,
                            instanceName=self.node)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        else:
            fmu = FMU3Slave(guid=md.guid, unzipDirectory=self._unzipped, modelIdentifier=cs.modelIdentifier,
                            instanceName=self.node)
            fmu.instantiate()
            fmu.enterInitializationMode(startTime=0.0)
            fmu.exitInitializationMode()
        self._fmu = fmu
        self._v3 = md.fmiVersion == "3.0"

    def _set(self, var: Variable, value: float) -> None:
        f, vr = self._fmu, [var.vr]
        if var.type in ("Real", "Float64", "Float32"):
            (f.setFloat64 if self._v3 else f.setReal)(vr, [float(value)])
        elif var.type == "Boolean":
            f.setBoolean(vr, [bool(value)])
        else:
            (f.setInt32 if self._v3 else f.setInteger)(vr, [int(round(value))])

    def _get(self, var: Variable) -> float:
        f, vr = self._fmu, [var.vr]
        if var.type in ("Real", "Float64", "Float32"):
            return (f.getFloat64 if self._v3 else f.getReal)(vr)[0]
        if var.type == "Boolean":
            return int(bool(f.getBoolean(vr)[0]))
        return (f.getInt32 if self._v3 else f.getInteger)(vr)[0]

    def _step(self, dt: float) -> None:
        h = dt / self.n_sub
        for _ in range(self.n_sub):
            self._fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
            self.t += h

    # -- the adapter -------------------------------------------------------------------------------------
    def compute(self, dt: float, v: dict) -> dict:
        for var, ref in self.in_map.items():
            msg, _, sig = ref.partition(".")
            self._set(self.vars[var], v[msg][sig])
        self._step(dt)
        out: dict[str, dict[str, Any]] = {n: {} for n in self.commands}
        for ref, var in self.out_map.items():
            msg, _, sig = ref.partition(".")
            out[msg][sig] = self._get(self.vars[var]) if isinstance(var, str) else var
        self.last_valid = out
        return out

    def safe(self, dt: float, v: dict, invalid: list[str]) -> dict:
        """The node's safe output by its contract (rt/contract/wiring.py: the drives disabled, the charger's
        contactor open, the converters' last valid command held); the FMU's time goes on with the bench's."""
        self._step(dt)
        c = self.contract
        if c.hold_last and self.last_valid is not None:
            return self.last_valid
        return {m: dict(s) for m, s in self._safe.items()}

    def close(self) -> None:
        if self._fmu is not None:
            try:
                self._fmu.terminate()
                self._fmu.freeInstance()
            except Exception:   # noqa: BLE001 - a broken FMU must not stop the node's shutdown
                pass
            self._fmu = None
        if self._unzipped:
            shutil.rmtree(self._unzipped, ignore_errors=True)
            self._unzipped = None
