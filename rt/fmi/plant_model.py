"""The plant FMU's variables and its modelDescription.xml (FMI 2.0 and 3.0), from the DBC files - the one
table that the native FMU's C code (by value reference), the plant process behind it
(rt/fmi/plant_server.py, by position) and the model description share.

    table = variables(db)                        # inputs: the command signals; outputs: what the plant sends
    xml = model_description(table, version=3, step=0.01, stop=3600.0, guid=..., lsbus=True)

Value references: inputs 1..n_in, outputs n_in+1..n_in+n_out, in table order; the FMI 3.0 LS-BUS CAN
terminal (Rx/Tx data and clocks, BusNotifications) at LSBUS_VR. A signal with a DBC value table is an
Enumeration (its labels the items), an unscaled unitless one an Integer (FMI 3.0: Int32), every other a
Real/Float64 with the DBC's unit; the energies of the run are Real outputs in kWh.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from xml.sax.saxutils import escape

from rt.frames import database
from rt.summary.accounting import PHASES
from rt.timing import lockstep

MODEL_IDENTIFIER = "KlitsaPlant"
BUILTIN_VR = 900010          # Boolean parameter: the plant process runs the bench's own four controllers
BUILTIN_DOC = ("run the bench's own controllers (load sharing, CC/CV charging, drive speed/MTPA) in the plant process, "
               "as `beips sim` does; command signals the host sets override theirs")
LSBUS_VR = {"Rx_Data": 900001, "Rx_Clock": 900002, "Tx_Data": 900003, "Tx_Clock": 900004, "BusNotifications": 900005}
LSBUS_MIME = 'application/org.fmi-standard.fmi-ls-bus.can; version="1.0.0"'
ENERGY_DOC = {"transit_kWh": "motor shaft energy of both drives in transit", "manoeuvring_kWh": "... in manoeuvring",
              "berth_kWh": "... at berth", "charge_kWh": "energy the shore charger put into the battery",
              "battery_out_kWh": "energy the battery gave (discharge minus charge)"}

# base units of the units the DBC uses (FMI <BaseUnit>: kg, m, s, A, K, rad exponents, factor, offset)
BASE_UNITS = {"V": dict(kg=1, m=2, s=-3, A=-1), "A": dict(A=1), "kW": dict(kg=1, m=2, s=-3, factor=1000),
              "rpm": dict(s=-1, rad=1, factor=0.10471975511965977), "Nm": dict(kg=1, m=2, s=-2),
              "degC": dict(K=1, offset=273.15), "deg": dict(rad=1, factor=0.017453292519943295),
              "s": dict(s=1), "m/s": dict(m=1, s=-1), "kWh": dict(kg=1, m=2, s=-2, factor=3.6e6),
              "ms": dict(s=1, factor=0.001), "us": dict(s=1, factor=1e-6), "m": dict(m=1), "kN": dict(kg=1, m=1, s=-2, factor=1000),
              "Hz": dict(s=-1), "%": dict(factor=0.01)}


@dataclass(frozen=True, slots=True)
class PlantVar:
    name: str                 # "Message.Signal" or "Energy.<phase>_kWh"
    vr: int
    causality: str            # input | output
    kind: str                 # real | integer | enum
    unit: str
    description: str
    items: tuple = ()         # enum: ((label, value), ...)
    type_name: str = ""       # enum: its declared type


def _kind(sig) -> tuple[str, tuple]:
    if sig.choices:
        return "enum", tuple(sorted(((str(label), int(v)) for v, label in sig.choices.items()), key=lambda x: x[1]))
    if not sig.unit and float(sig.scale) == 1.0 and float(sig.offset) == 0.0 and not sig.is_float:
        return "integer", ()
    return "real", ()


def _describe(m, sig) -> str:
    rng = f"{sig.minimum:g}..{sig.maximum:g}" if sig.minimum is not None and sig.maximum is not None else ""
    cyc = f", every {m.cycle_time} ms" if m.cycle_time else ""
    head = (sig.comment or "").strip().split("\n")[0]
    return f"{m.name}.{sig.name}{(': ' + head) if head else ''} [{rng}{(' ' + sig.unit) if sig.unit else ''}]" \
           f" (0x{m.frame_id:03X}, {m.senders[0] if m.senders else '?'}{cyc})"


def variables(db=None) -> list[PlantVar]:
    """Inputs (the controllers' command signals) then outputs (every signal the plant sends, then the
    energies), with their value references."""
    db = database.default_database() if db is None else db
    senders = ("PLANT", *lockstep.daq_senders(), "HELM")         # as the plant node sends (rt/nodes/plant/node.py)
    commands = [db.get_message_by_name(n) for ms in lockstep.COMMAND_MESSAGES.values() for n in ms]
    sent = [m for m in db.messages if m.senders and m.senders[0] in senders
            and m.name not in (lockstep.CLOCK_MESSAGE, "Plant_Sync")]
    out: list[PlantVar] = []
    for causality, msgs in (("input", commands), ("output", sent)):
        for m in msgs:
            for s in m.signals:
                if causality == "input" and (database.is_counter_signal(s.name) or database.is_crc_signal(s.name)):
                    continue
                kind, items = _kind(s)
                out.append(PlantVar(f"{m.name}.{s.name}", len(out) + 1, causality, kind, s.unit or "",
                                    _describe(m, s), items, f"{m.name}_{s.name}" if kind == "enum" else ""))
    for e in (*(f"{p}_kWh" for p in PHASES), "charge_kWh", "battery_out_kWh"):
        out.append(PlantVar(f"Energy.{e}", len(out) + 1, "output", "real", "kWh",
                            f"run energy: {ENERGY_DOC.get(e, e)}"))
    return out


def table_hash(table: list[PlantVar]) -> str:
    """A digest of the table (names, kinds, value references): the plant process refuses an FMU exported
    from another DBC."""
    h = hashlib.sha256()
    for v in table:
        h.update(f"{v.vr}|{v.name}|{v.causality}|{v.kind}|{v.items}\n".encode())
    return h.hexdigest()[:16]


def _units_xml(table, extra=()) -> str:
    used = sorted({v.unit for v in table if v.unit and v.kind == "real"} | set(extra))
    rows = []
    for u in used:
        b = BASE_UNITS.get(u)
        attrs = " ".join(f'{k}="{x}"' for k, x in (b or {}).items())
        rows.append(f'    <Unit name="{escape(u)}">' + (f"<BaseUnit {attrs}/>" if b else "") + "</Unit>")
    return "  <UnitDefinitions>\n" + "\n".join(rows) + "\n  </UnitDefinitions>\n" if rows else ""


def _types_xml(table, version: int) -> str:
    rows = []
    seen = set()
    for v in table:
        if v.kind != "enum" or v.type_name in seen:
            continue
        seen.add(v.type_name)
        items = "".join(f'<Item name="{escape(n)}" value="{x}"/>' for n, x in v.items)
        if version == 2:
            rows.append(f'    <SimpleType name="{v.type_name}"><Enumeration>{items}</Enumeration></SimpleType>')
        else:
            rows.append(f'    <EnumerationType name="{v.type_name}">{items}</EnumerationType>')
    return "  <TypeDefinitions>\n" + "\n".join(rows) + "\n  </TypeDefinitions>\n" if rows else ""


def _start(v: PlantVar) -> str:
    return str(v.items[0][1]) if v.kind == "enum" else "0"


def _var2(v: PlantVar) -> str:
    var = "discrete" if v.kind != "real" else "continuous"
    head = (f'    <ScalarVariable name="{escape(v.name)}" valueReference="{v.vr}" description="{escape(v.description)}" '
            f'causality="{v.causality}" variability="{var}"' + (' initial="exact"' if v.causality == "output" else "") + ">")
    unit = f' unit="{escape(v.unit)}"' if v.unit and v.kind == "real" else ""
    decl = f' declaredType="{v.type_name}"' if v.kind == "enum" else ""
    tag = {"real": "Real", "integer": "Integer", "enum": "Enumeration"}[v.kind]
    return f'{head}<{tag}{decl}{unit} start="{_start(v)}"/></ScalarVariable>'


def _var3(v: PlantVar) -> str:
    var = "discrete" if v.kind != "real" else "continuous"
    tag = {"real": "Float64", "integer": "Int32", "enum": "Enumeration"}[v.kind]
    unit = f' unit="{escape(v.unit)}"' if v.unit and v.kind == "real" else ""
    decl = f' declaredType="{v.type_name}"' if v.kind == "enum" else ""
    init = ' initial="exact"' if v.causality == "output" else ""
    return (f'    <{tag} name="{escape(v.name)}" valueReference="{v.vr}" description="{escape(v.description)}" '
            f'causality="{v.causality}" variability="{var}"{decl}{unit}{init} start="{_start(v)}"/>')


def _lsbus3(step: float) -> str:
    r = LSBUS_VR
    return (f'    <Binary name="CAN.Rx_Data" valueReference="{r["Rx_Data"]}" causality="input" variability="discrete" '
            f'clocks="{r["Rx_Clock"]}" mimeType="{escape(LSBUS_MIME, {chr(34): "&quot;"})}" '
            f'description="FMI-LS-BUS CAN operations to the plant: the controllers\' command frames">'
            f'<Start value=""/></Binary>\n'
            f'    <Clock name="CAN.Rx_Clock" valueReference="{r["Rx_Clock"]}" causality="input" variability="discrete" '
            f'intervalVariability="triggered"/>\n'
            f'    <Binary name="CAN.Tx_Data" valueReference="{r["Tx_Data"]}" causality="output" variability="discrete" '
            f'clocks="{r["Tx_Clock"]}" mimeType="{escape(LSBUS_MIME, {chr(34): "&quot;"})}" '
            f'description="FMI-LS-BUS CAN operations from the plant: its status frames, each at its DBC cycle"/>\n'
            f'    <Clock name="CAN.Tx_Clock" valueReference="{r["Tx_Clock"]}" causality="input" variability="discrete" '
            f'intervalVariability="constant" intervalDecimal="{step:g}"/>\n'
            f'    <Boolean name="CAN.BusNotifications" valueReference="{r["BusNotifications"]}" causality="parameter" '
            f'variability="fixed" start="false" description="the plant needs no Confirm (fire and forget)"/>')


def model_description(table: list[PlantVar], *, version: int, step: float, stop: float, guid: str,
                      lsbus: bool = True) -> str:
    """modelDescription.xml of the native plant FMU (FMI `version` 2 or 3), with `step` the plant step."""
    outs = [v for v in table if v.causality == "output"]
    common = (f'modelName="KlitsaPlant" description="M.V. Klitsa BEIPS plant (ship, thrusters, drives, battery, converters, '
              f'charger) behind its CAN signals; runs the beips-hil plant process (tool coupling)" '
              f'generationTool="beips-hil fmu export" author="beips-hil"')
    dexp = f'  <DefaultExperiment startTime="0" stopTime="{stop:g}" stepSize="{step:g}"/>\n'
    if version == 2:
        head = (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" {common} guid="{guid}" '
                f'variableNamingConvention="flat" numberOfEventIndicators="0">\n'
                f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" needsExecutionTool="true" '
                f'canHandleVariableCommunicationStepSize="true" canNotUseMemoryManagementFunctions="true"/>\n')
        body = "\n".join(_var2(v) for v in table) + (
            f'\n    <ScalarVariable name="builtin_controllers" valueReference="{BUILTIN_VR}" causality="parameter" '
            f'variability="fixed" description="{escape(BUILTIN_DOC)}"><Boolean start="false"/></ScalarVariable>')
        idx = {v.vr: i + 1 for i, v in enumerate(table)}
        unknowns = "".join(f'      <Unknown index="{idx[v.vr]}" dependencies=""/>\n' for v in outs)
        struct = f"  <ModelStructure>\n    <Outputs>\n{unknowns}    </Outputs>\n  </ModelStructure>\n"
        return (head + _units_xml(table) + _types_xml(table, 2) + dexp + "  <ModelVariables>\n" + body +
                "\n  </ModelVariables>\n" + struct + "</fmiModelDescription>\n")
    head = (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" {common} '
            f'instantiationToken="{guid}" variableNamingConvention="structured">\n'
            f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" needsExecutionTool="true" '
            f'canHandleVariableCommunicationStepSize="true" fixedInternalStepSize="{step:g}" '
            f'hasEventMode="{"true" if lsbus else "false"}"/>\n')
    time = ('    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" '
            'description="simulation time" unit="s"/>\n')
    body = time + "\n".join(_var3(v) for v in table) + (
        f'\n    <Boolean name="builtin_controllers" valueReference="{BUILTIN_VR}" causality="parameter" '
        f'variability="fixed" start="false" description="{escape(BUILTIN_DOC)}"/>') + ("\n" + _lsbus3(step) if lsbus else "")
    struct_rows = [f'    <Output valueReference="{v.vr}"/>' for v in outs]
    if lsbus:
        struct_rows.append(f'    <Output valueReference="{LSBUS_VR["Tx_Data"]}"/>')
    struct = "  <ModelStructure>\n" + "\n".join(struct_rows) + "\n  </ModelStructure>\n"
    return (head + _units_xml(table, ("s",)) + _types_xml(table, 3) + dexp + "  <ModelVariables>\n" + body +
            "\n  </ModelVariables>\n" + struct + "</fmiModelDescription>\n")


def terminals_xml() -> str:
    """icons/terminalsAndIcons.xml: the FMI-LS-BUS CAN Bus Terminal of the FMI 3.0 plant FMU."""
    members = "".join(f'      <TerminalMemberVariable variableKind="signal" variableName="CAN.{m}" memberName="{m}"/>\n'
                      for m in ("Rx_Data", "Rx_Clock", "Tx_Data", "Tx_Clock"))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiTerminalsAndIcons fmiVersion="3.0">\n  <Terminals>\n'
            '    <Terminal terminalKind="org.fmi-ls-bus.network-terminal" name="CAN" matchingRule="org.fmi-ls-bus.transceiver" '
            'description="the bench CAN bus (dbc/beips_hil.dbc, dbc/klitsa_daq.dbc)">\n' + members +
            '      <Terminal terminalKind="org.fmi-ls-bus.network-terminal.configuration" name="Configuration" matchingRule="bus">\n'
            '        <TerminalMemberVariable variableKind="signal" variableName="CAN.BusNotifications" memberName="BusNotifications"/>\n'
            '      </Terminal>\n    </Terminal>\n  </Terminals>\n</fmiTerminalsAndIcons>\n')


def lsbus_manifest() -> str:
    """extra/org.fmi-standard.fmi-ls-bus/fmi-ls-manifest.xml: a Network FMU, not a Bus Simulation FMU."""
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiLayeredStandardManifest '
            'xmlns:fmi-ls="http://fmi-standard.org/fmi-ls-manifest" fmi-ls:fmi-ls-name="org.fmi-standard.fmi-ls-bus" '
            'fmi-ls:fmi-ls-version="1.0.0" fmi-ls:fmi-ls-description="FMI-LS-BUS CAN (Network Abstraction)" '
            'isBusSimulationFMU="false"/>\n')
