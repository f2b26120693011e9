"""What an FMU file says about itself, read before anything is loaded: its FMI version and interfaces, its
variables (type, causality, variability, unit, start, array size, enumeration items), its co-simulation
capabilities and its FMI-LS-BUS CAN bus terminals (icons/terminalsAndIcons.xml).

    fmu = read_fmu("drive.fmu")          # FmuError (one line) if it is not an FMU the bench can run
    fmu.variables["speed"].type          # "Float32", "Int16", "Enumeration", ... (FMI 2.0: "Real", ...)
    fmu.bus_terminals                    # LS-BUS CAN terminals: Tx_Data/Tx_Clock/Rx_Data/Rx_Clock members

The model description is parsed by fmpy (the `fmi` extra); the MIME types of binary variables and the
terminals, which fmpy does not read, are taken from the XML here.
"""
from __future__ import annotations

import math
import platform
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FMI_VERSIONS = ("2.0", "3.0")
LSBUS_CAN_MIME = "application/org.fmi-standard.fmi-ls-bus.can"
LSBUS_TERMINAL = "org.fmi-ls-bus.network-terminal"
LSBUS_CONFIG_TERMINAL = "org.fmi-ls-bus.network-terminal.configuration"
MAX_MODEL_DESCRIPTION = 64 * 1024 * 1024        # bytes of modelDescription.xml read at most

# the numeric FMI types and their value range (FMI 3.0 names; FMI 2.0 "Real"/"Integer" map onto them)
INT_RANGE = {"Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-2**15, 2**15 - 1),
             "UInt16": (0, 2**16 - 1), "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1),
             "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1), "Integer": (-2**31, 2**31 - 1),
             "Enumeration": (-2**63, 2**63 - 1)}
FLOAT_TYPES = ("Float32", "Float64", "Real")
NUMERIC_TYPES = (*FLOAT_TYPES, *INT_RANGE, "Boolean")


class FmuError(ValueError):
    """The FMU, or its map, cannot play this node (one line)."""


def fmpy_module():
    """fmpy, or FmuError saying how to install it."""
    try:
        import fmpy
    except ImportError:
        raise FmuError("FMUs need fmpy: pip install -e '.[fmi]' (make test installs it)") from None
    return fmpy


@dataclass(frozen=True, slots=True)
class Variable:
    name: str
    causality: str
    variability: str
    type: str
    unit: str
    start: Any
    vr: int
    description: str = ""
    size: int = 1                           # array elements (1: a scalar)
    items: tuple = ()                       # Enumeration: ((name, value), ...)
    clocks: tuple = ()                      # value references of the clocks of a clocked variable
    mime: str = ""                          # Binary: its mimeType
    interval_variability: str = ""          # Clock
    interval: float | None = None           # Clock: intervalDecimal

    @property
    def is_array(self) -> bool:
        return self.size != 1


@dataclass(frozen=True, slots=True)
class BusTerminal:
    """An FMI-LS-BUS CAN Bus Terminal (low cut): the four member variables and the configuration."""
    name: str
    tx_data: Variable
    tx_clock: Variable
    rx_data: Variable
    rx_clock: Variable
    bus_notifications: Variable | None = None


@dataclass(frozen=True)
class Fmu:
    path: Path
    md: Any                                  # fmpy's ModelDescription
    version: str
    variables: dict
    bus_terminals: tuple = ()
    by_vr: dict = field(default_factory=dict)

    @property
    def cs(self):
        return self.md.coSimulation

    @property
    def fixed_step(self) -> float | None:
        h = getattr(self.cs, "fixedInternalStepSize", None) if self.cs is not None else None
        return float(h) if h not in (None, "") else None

    @property
    def variable_step(self) -> bool:
        return bool(getattr(self.cs, "canHandleVariableCommunicationStepSize", False))

    @property
    def has_event_mode(self) -> bool:
        return bool(getattr(self.cs, "hasEventMode", False))

    @property
    def suggested_step(self) -> float | None:
        de = self.md.defaultExperiment
        return None if de is None or de.stepSize in (None, "") else float(de.stepSize)


def _xml(p: Path, name: str) -> ET.Element | None:
    """A member XML file of the FMU archive (None if absent or unreadable)."""
    try:
        with zipfile.ZipFile(p) as z:
            info = z.getinfo(name)
            if info.file_size > MAX_MODEL_DESCRIPTION:
                raise FmuError(f"{p}: {name} is {info.file_size} bytes; at most {MAX_MODEL_DESCRIPTION} are read")
            return ET.fromstring(z.read(name))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return None


def _unit(v) -> str:
    u = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None) if getattr(v, "declaredType", None)
                                     else None)
    return str(u or "")


def _size(v, by_vr: dict) -> int:
    n = 1
    for d in getattr(v, "dimensions", None) or ():
        if d.start not in (None, ""):
            n *= int(d.start)
        else:
            ref = by_vr.get(d.valueReference)
            n *= int(ref.start) if ref is not None and ref.start not in (None, "") else 1
    return n


def _variables(md, root: ET.Element | None) -> dict[str, Variable]:
    mimes, intervals = {}, {}
    if root is not None:                  # what fmpy does not read: MIME types, clock intervals
        for el in root.iter("Binary"):
            mimes[el.get("name")] = el.get("mimeType", "")
        for el in root.iter("Clock"):
            if el.get("intervalDecimal") not in (None, ""):
                intervals[el.get("name")] = float(el.get("intervalDecimal"))
    raw_by_vr = {v.valueReference: v for v in md.modelVariables}
    out = {}
    for v in md.modelVariables:
        dt = getattr(v, "declaredType", None)
        items = tuple((it.name, int(it.value)) for it in (getattr(dt, "items", None) or ()))
        out[v.name] = Variable(
            v.name, str(v.causality or "local"), str(v.variability or ""), str(v.type), _unit(v), v.start,
            int(v.valueReference), str(v.description or ""), _size(v, raw_by_vr), items,
            tuple(int(getattr(c, "valueReference", c)) for c in (getattr(v, "clocks", None) or ()) if c is not None),
            mimes.get(v.name, ""), str(getattr(v, "intervalVariability", "") or ""), intervals.get(v.name))
    return out


def _terminals(p: Path, variables: dict[str, Variable]) -> tuple[BusTerminal, ...]:
    """The LS-BUS CAN terminals of icons/terminalsAndIcons.xml; without that file, binary variables of the
    LS-BUS CAN MIME type named <bus>.Tx_Data / <bus>.Rx_Data with their clocks."""
    root = _xml(p, "icons/terminalsAndIcons.xml")
    found = []
    if root is not None:
        for t in root.iter("Terminal"):
            if t.get("terminalKind") != LSBUS_TERMINAL:
                continue
            members = {m.get("memberName"): variables.get(m.get("variableName") or "")
                       for m in t.findall("TerminalMemberVariable")}
            notif = None
            for c in t.findall("Terminal"):
                if c.get("terminalKind") == LSBUS_CONFIG_TERMINAL:
                    for m in c.findall("TerminalMemberVariable"):
                        if m.get("memberName") == "BusNotifications":
                            notif = variables.get(m.get("variableName") or "")
            found.append((t.get("name") or "CAN", members, notif))
    else:
        for v in variables.values():
            if v.type == "Binary" and v.mime.startswith(LSBUS_CAN_MIME) and v.name.endswith(".Tx_Data"):
                bus = v.name[: -len(".Tx_Data")]
                members = {k: variables.get(f"{bus}.{k}") for k in ("Tx_Data", "Tx_Clock", "Rx_Data", "Rx_Clock")}
                found.append((bus, members, variables.get("BusNotifications")))
    out = []
    for name, members, notif in found:
        missing = [k for k in ("Tx_Data", "Tx_Clock", "Rx_Data", "Rx_Clock") if members.get(k) is None]
        if missing:
            raise FmuError(f"{p.name}: LS-BUS terminal {name!r} lacks {', '.join(missing)}")
        for k in ("Tx_Data", "Rx_Data"):
            if not members[k].mime.startswith(LSBUS_CAN_MIME):
                raise FmuError(f"{p.name}: LS-BUS terminal {name!r}: {members[k].name} has MIME type "
                               f"{members[k].mime!r}; the bench speaks {LSBUS_CAN_MIME} (CAN)")
        out.append(BusTerminal(name, members["Tx_Data"], members["Tx_Clock"], members["Rx_Data"],
                               members["Rx_Clock"], notif))
    return tuple(out)


def platform_dir(version: str) -> str:
    """The binaries/ directory of this machine for an FMI version (linux64 / x86_64-linux)."""
    arch = {"AMD64": "x86_64", "arm64": "aarch64"}.get(platform.machine(), platform.machine())
    system = {"Linux": "linux", "Darwin": "darwin", "Windows": "win"}.get(platform.system(), platform.system().lower())
    if version.startswith("2"):
        return f"{system}{64 if arch in ('x86_64', 'aarch64') else 32}"
    return f"{arch}-{'windows' if system == 'win' else system}"


def _check_binary(p: Path, version: str, identifier: str) -> None:
    ext = {"linux": ".so", "darwin": ".dylib", "windows": ".dll", "win": ".dll"}
    plat = platform_dir(version)
    suffix = next((e for k, e in ext.items() if k in plat), ".so")
    want = f"binaries/{plat}/{identifier}{suffix}"
    with zipfile.ZipFile(p) as z:
        names = z.namelist()
    if want not in names:
        has = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuError(f"{p.name}: no binary for this machine ({want}); it has "
                       f"{', '.join(has) or 'no binaries'}")


def read_fmu(path: str | Path, *, need_binary: bool = False) -> Fmu:
    """The FMU at `path` as the bench sees it; FmuError (one line) if it is not an FMU the bench can run:
    not a file, not an FMU, FMI 1.0, or (with `need_binary`) no binary for this machine."""
    fmpy = fmpy_module()
    p = Path(path)
    if not p.is_file():
        raise FmuError(f"{p}: no such FMU file")
    root = _xml(p, "modelDescription.xml")
    if root is None:
        raise FmuError(f"{p}: not an FMU (no readable modelDescription.xml in a zip archive)")
    version = root.get("fmiVersion") or "?"
    if version not in FMI_VERSIONS:
        raise FmuError(f"{p}: FMI {version}; the bench runs FMI {' and '.join(FMI_VERSIONS)} co-simulation FMUs")
    try:
        md = fmpy.read_model_description(str(p))
    except Exception as exc:           # noqa: BLE001 - bad XML, schema errors: say which file and why
        why = "; ".join(map(str, getattr(exc, "problems", [])[:2])) or (str(exc).splitlines() or [type(exc).__name__])[0]
        raise FmuError(f"{p}: not a valid FMU ({why})") from None
    variables = _variables(md, root)
    fmu = Fmu(p, md, version, variables, _terminals(p, variables) if version == "3.0" else (),
              {v.vr: v for v in variables.values()})
    if need_binary and md.coSimulation is not None:
        _check_binary(p, version, md.coSimulation.modelIdentifier)
    return fmu


def start_value(v: Variable):
    """The start value of `v` as a Python value (a list for an array; bytes for Binary)."""
    s = v.start
    if s in (None, ""):
        return None
    if v.type == "Binary":
        return bytes.fromhex(str(s).replace(" ", ""))
    if v.type == "String":
        return str(s)
    parts = str(s).split()
    conv = (lambda x: x.lower() in ("true", "1")) if v.type == "Boolean" else (
        float if v.type in FLOAT_TYPES else (lambda x: int(float(x))))
    vals = [conv(x) for x in parts]
    return vals if v.is_array else vals[0]


def finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False
