"""The controller <-> plant contract (rt/contract/wiring.py): every row against the DBC, the enumerations
against the DBC's value tables, the plant side of each input against what the plant node sends, and one
row added in a test-only table reaching a controller on the bus and offline."""
from __future__ import annotations

import dataclasses

import pytest

from rt.contract import wiring
from rt.base.params import resolve
from rt.contract.adapters import Adapter
from rt.frames import database

DB = database.default_database()


def _signal(ref: str):
    msg, _, sig = ref.partition(".")
    return DB.get_message_by_name(msg), DB.get_message_by_name(msg).get_signal_by_name(sig)


@pytest.mark.parametrize("node", sorted(wiring.CONTRACTS))
def test_every_row_names_a_signal_the_node_reads_or_sends(node):
    c = wiring.CONTRACTS[node]
    for row in c.inputs:
        for ref in row.signals:
            m, _ = _signal(ref)                                   # KeyError if not in the DBC
            assert node in database.receivers(m), f"{node} reads {ref} but is not a receiver of {m.name}"
    for row in c.outputs:
        m, _ = _signal(row.signal)
        assert m.senders == [node], f"{row.signal}: sent by {m.senders}, not {node}"


@pytest.mark.parametrize("node", sorted(wiring.CONTRACTS))
def test_every_command_signal_is_set_once(node):
    c = wiring.CONTRACTS[node]
    set_ = [r.signal for r in c.outputs]
    assert len(set_) == len(set(set_))
    for name in c.commands:
        m = DB.get_message_by_name(name)
        want = {f"{name}.{s.name}" for s in m.signals
                if not (database.is_counter_signal(s.name) or database.is_crc_signal(s.name))}
        assert want == {s for s in set_ if s.startswith(name + ".")}
        safe = c.safe(resolve(None))
        assert {f"{name}.{k}" for k in safe[name]} == want, "the safe output sets every signal too"


def _labels(ref: str) -> dict[int, str]:
    _, s = _signal(ref)
    return {int(v): str(k) for v, k in (s.choices or {}).items()}


def test_the_enumerations_are_the_dbc_value_tables():
    from controllers import charge
    from plant import dcdc, pmsm
    assert _labels("Chg_Cmd.Mode") == charge.MODE_NAMES == _labels("Chg_Status.Mode")
    assert _labels("Helm_ShoreCmd.ChargeModeReq") == {charge.CHARGE_NONE: "NONE", charge.CHARGE_RAPID: "RAPID",
                                                     charge.CHARGE_FULL: "FULL"}
    for j in (1, 2):
        assert _labels(f"Conv{j}_Status.Mode") == dcdc.MODE_NAMES
        assert _labels(f"Drv{j}_Cmd.Mode") == {pmsm.CMD_OFF: "OFF", pmsm.CMD_STANDBY: "STANDBY",
                                              pmsm.CMD_CURRENT: "CURRENT", pmsm.CMD_FAULT_RESET: "FAULT_RESET"}
    for ref, one in (("Chg_Status.ShoreConnected", "YES"), ("Chg_Status.ContactorClosed", "CLOSED"),
                     ("Helm_ShoreCmd.ShoreConnReq", "CONNECT"), ("Chg_Cmd.ContactorReq", "CLOSE"),
                     ("Conv_Cmd.Conv1Enable", "ENABLE"), ("Drv1_Cmd.Enable", "ENABLE")):
        assert _labels(ref)[1] == one, f"{ref}: 1 is {_labels(ref)[1]!r}, the contract reads 1 as {one}"


def _resolution(ref: str, row) -> float:
    """How far the bus value of `row` may lie from its plant value: the signal's scale through `row.bus`."""
    _, s = _signal(ref)
    step = abs(float(s.scale))
    return abs(row.bus(step) - row.bus(0.0)) if len(row.signals) == 1 else 0.0


@pytest.fixture(scope="module")
def moments(short_profile):
    """At moments that exercise every row (start, two converters in transit, the berth's shore charge of
    the short profile of tests/conftest.py), each contract input as the bus carries it (In.bus of the
    signals the plant node sends) and as the offline runner reads it (In.plant of the plant outputs)."""
    from rt.bench.inprocess import InProcessBench
    from rt.nodes.plant.status import STATUS
    rig = InProcessBench(profile=str(short_profile), soc0=0.8)
    out = []
    try:
        for t in (0.5, 100.0, 240.0, 300.0):
            rig.run_to(t)
            status = {m: rig.status(m) for m in STATUS}
            for node, c in wiring.CONTRACTS.items():
                for row in c.inputs:
                    bus = row.bus(*(status[r.partition(".")[0]][r.partition(".")[2]] for r in row.signals))
                    out.append((t, node, row, bus, row.plant(rig.out, rig.node.sample)))
    finally:
        rig.close()
    return out


@pytest.mark.parametrize("node", sorted(wiring.CONTRACTS))
@pytest.mark.slow
def test_the_plant_side_of_each_input_is_what_the_plant_node_sends(node, moments):
    """In.plant (the offline runner's input) equals In.bus of the signal the plant node sends, within the
    signal's resolution: the two paths see the same plant."""
    seen = set()
    for t, n, row, bus, plant in moments:
        if n != node:
            continue
        if isinstance(plant, (tuple, bool)):
            assert bus == plant, f"t={t} {node}.{row.field}: bus {bus} vs plant {plant}"
        else:
            tol = 0.51 * _resolution(row.signals[0], row) + 1e-9
            assert abs(bus - plant) <= tol, f"t={t} {node}.{row.field}: bus {bus} vs plant {plant} (+-{tol})"
        seen.add(row.field)
    assert seen == {r.field for r in wiring.CONTRACTS[node].inputs}


# -- a row added in a test-only table --------------------------------------------------------------------
@dataclasses.dataclass(slots=True)
class _In:
    speed_ref_rpm: float = 0.0
    speed_rpm: float = 0.0
    v_dc: float = 0.0
    enable: bool = False
    mode: int = 0
    torque_nm: float = 0.0
    soc: float = -1.0                   # the new field: Batt_Status.SOC, a message the drive does not read


class _Recorder:
    """A drive controller that records its inputs and commands nothing (disabled)."""

    def __init__(self):
        self.seen: list[_In] = []

    def step(self, dt, inp):
        self.seen.append(dataclasses.replace(inp))
        from controllers.drive import DriveCtrlOut
        return DriveCtrlOut()


def _with_soc_row():
    base = wiring.drive(1)
    row = wiring.In("soc", ("Batt_Status.SOC",), float, lambda o, s: o.battery.soc)
    return dataclasses.replace(base, make_input=_In, inputs=(*base.inputs, row))


def test_one_row_added_in_a_table_reaches_the_controller_on_the_bus_and_offline():
    from rt.bench.inprocess import InProcessBench
    from rt.nodes.ctrl.node import ControllerNode
    contract = _with_soc_row()
    assert "Batt_Status" in contract.messages and "Batt_Status" not in wiring.drive(1).messages
    rec = _Recorder()
    rig = InProcessBench(profile="LP1", soc0=0.8)
    try:
        _, b = rig.ctrls["DRV1_CTRL"]
        rig.ctrls["DRV1_CTRL"] = (ControllerNode(Adapter(contract, rec), b), b)
        b.set_filters(None)
        rig.run(2.0)
        bus_soc = [i.soc for i in rec.seen if i.enable]
        assert bus_soc and all(abs(s - rig.out.battery.soc) < 2e-3 for s in bus_soc[-10:])
        offline = contract.from_plant(rig.out, rig.node.sample)
        assert offline.soc == rig.out.battery.soc and offline.enable and offline.speed_rpm == \
            rig.out.ship.motor_speed_rpm[0]
    finally:
        rig.close()


def _outputs():
    """Controller outputs that exercise every branch of the command rows: drives on, off, in torque mode and
    stopped in speed mode; converters none / one / both; a charger charging and done."""
    from controllers.charge import ChargeOut
    from controllers.drive import MODE_OFF, MODE_SPEED, MODE_TORQUE, DriveCtrlOut
    from controllers.load_sharing import LoadSharingOut
    drives = [DriveCtrlOut(12.5, -340.25, 800.0, True, MODE_SPEED), DriveCtrlOut(),
              DriveCtrlOut(-3.0, 77.0, 10.0, True, MODE_TORQUE), DriveCtrlOut(5.0, 6.0, 0.0, False, MODE_OFF)]
    convs = [LoadSharingOut((False, False), 750.0, 0.0, 0.0), LoadSharingOut((True, False), 748.5, 2900.0, 6100.0),
             LoadSharingOut((True, True), 751.0, 3000.0, 7000.0)]
    chargers = [ChargeOut(True, 1800.0, 630.0, 2, 3, False, False, False),
                ChargeOut(False, 0.0, 625.5, 0, 0, True, True, False)]
    return drives, convs, chargers


@pytest.mark.parametrize("tuples", [None, 1, 3])
def test_the_compiled_offline_path_sets_what_the_bus_path_sets(tuples):
    """`to_plant` (straight-line code made from the table, and the two drives' grouped one) leaves the plant
    inputs exactly as `command` then `apply` - the plant node's path for a received frame - on the same
    start (`tuples`: the plant's tuple fields pre-set to that length, None: as PlantIn has them)."""
    from plant.klitsa import PlantIn

    def fresh():
        inp = PlantIn()
        if tuples is not None:
            for f in ("id_ref", "iq_ref", "drive_enable", "conv_enable"):
                setattr(inp, f, tuple(getattr(inp, f)[:1]) * tuples)
        return inp

    def by_bus(contract, inp, out):
        for m, sig in contract.command(out).items():
            contract.apply(inp, m, sig)

    drives, convs, chargers = _outputs()
    cases = [(wiring.drive(1), d) for d in drives] + [(wiring.drive(2), d) for d in drives]
    cases += [(wiring.converter(2), c) for c in convs] + [(wiring.charger(), c) for c in chargers]
    for contract, out in cases:
        a, b = fresh(), fresh()
        contract.to_plant(a, out)
        by_bus(contract, b, out)
        assert a == b, (contract.node, out)
    both = wiring.to_plant_of((wiring.drive(1), wiring.drive(2)))
    for d1 in drives:
        for d2 in drives:
            a, b = fresh(), fresh()
            both(a, d1, d2)
            by_bus(wiring.drive(1), b, d1)
            by_bus(wiring.drive(2), b, d2)
            assert a == b, (d1, d2)
