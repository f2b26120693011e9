"""FMI-LS-BUS CAN: the bench as the bus simulation of a Network FMU written independently of it
(tests/fmi/c/DriveBus: C, the layered standard's headers, the DBC's frame layout as docs/ecu.md documents
it). Its frames reach the plant as it built them - its alive counter and CRC, checked here bit by bit
(tests/helpers_frames.py) - and the plant's frames reach it; Confirm, Bus Error and the FMU's Status
(error-active, error-passive, bus-off) follow from the fault scenario and the CAN fault confinement rules
(a transmitter +8 per error, a receiver detecting first +8; passive from 128, bus-off from 256)."""
from __future__ import annotations

import struct
import sys
from pathlib import Path

import pytest

pytest.importorskip("fmpy", reason="the fmi extra (pip install -e '.[fmi]')")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fmi"))
import build  # noqa: E402  (tests/fmi/build.py)
from helpers_frames import crc8_j1850  # noqa: E402

from rt.fmi import lsbus  # noqa: E402
from rt.fmi.importer import FmuError, check  # noqa: E402

KP = 2.5


def test_operations_have_the_layout_of_the_standard_headers():
    # fmi3LsBusCan.h: static_assert sizes 8 + 4 + 1 + 1 + 2 (Transmit), 8 + 4 (Confirm), 8 + 4 + 1 + 1 + 1 (Bus Error),
    # 8 + 1 (Status); little endian, no padding
    tx = lsbus.transmit(0x123, b"\x01\x02\x03")
    assert tx == struct.pack("<IIIBBH", 0x10, 19, 0x123, 0, 0, 3) + b"\x01\x02\x03"
    assert lsbus.confirm(0x20) == struct.pack("<III", 0x20, 12, 0x20)
    assert lsbus.bus_error(0x20, lsbus.ERR_CRC, lsbus.FLAG_PRIMARY, True) == struct.pack("<IIIBBB", 0x31, 15, 0x20, 4, 1, 1)
    assert lsbus.status(lsbus.STATUS_BUS_OFF) == struct.pack("<IIB", 0x41, 9, 3)
    ops = lsbus.parse(tx + lsbus.confirm(0x20) + lsbus.status(2))
    assert [(o.code, o.id, o.data, o.status) for o in ops] == [(0x10, 0x123, b"\x01\x02\x03", 0), (0x20, 0x20, b"", 0),
                                                             (0x41, 0, b"", 2)]
    for bad in (tx[:-1], struct.pack("<II", 0x99, 8), struct.pack("<III", 0x20, 13, 1)):
        with pytest.raises(lsbus.FormatError):
            lsbus.parse(lsbus.confirm(1) + bad)


@pytest.fixture(scope="module")
def drive_bus(tmp_path_factory) -> Path:
    if build.compiler() is None:
        pytest.skip("no C compiler (gcc or cc): the C FMUs cannot be built")
    return build.build("DriveBus", 3, tmp_path_factory.mktemp("lsbus"))


def _rig(fmu_path: Path, faults: Path | None = None):
    from rt.bench.inprocess import InProcessBench
    from rt.fmi.lsbus_node import LsBusFmu, LsBusNode
    plan = check(fmu_path, "DRV1_CTRL", {"parameters": {"kp": KP}})
    assert plan.lsbus and not plan.warnings
    fmu = LsBusFmu(plan, faults=str(faults) if faults else None)
    rig = InProcessBench(profile="LP1", soc0=0.8)
    _, b = rig.ctrls["DRV1_CTRL"]
    node = LsBusNode(fmu, b)
    rig.ctrls["DRV1_CTRL"] = (node, b)
    b.set_filters(None)
    return rig, node, fmu


@pytest.mark.subprocess
def test_an_lsbus_fmu_plays_drive_1_with_its_own_frames(drive_bus):
    rig, node, fmu = _rig(drive_bus)
    frames = []
    try:
        for _ in range(400):
            speed = rig.status("Drv1_Status")["Speed"]
            ref = rig.status("Helm_Cmd")["Drv1SpeedRef"]
            rig.step()
            frames.append((dict(rig.node.commands.cmds["Drv1_Cmd"].signals), speed, ref))
        faults = dict(rig.node.faults)
        v = fmu.plan.fmu.variables
        counts = {n: fmu.inst.get(v[n]) for n in ("n_rx", "n_tx", "n_confirm", "n_crc_bad", "node_state")}
    finally:
        rig.close()
        fmu.close()
    assert faults["timeouts"] == 0 and faults["rejected_commands"] == 0, faults
    counters = [s["Counter"] for s, _, _ in frames]
    assert counters == [k % 16 for k in range(len(frames))]           # the FMU's own alive counter, every step
    for s, speed, ref in frames[5:]:
        assert s["IqRef"] == pytest.approx(max(-1200.0, min(1200.0, KP * (ref - speed))), abs=0.051)
        assert (s["Enable"], s["Mode"]) == (1, 2)
    assert counts["n_tx"] == 400 and counts["n_confirm"] == 399 and counts["n_crc_bad"] == 0 and counts["node_state"] == 1
    assert counts["n_rx"] == node.lsbus.stats.rx_frames > 400          # the plant's frames reached it


@pytest.mark.subprocess
def test_frames_on_the_bus_are_the_fmus_bytes(drive_bus):
    """The node forwards the Transmit operations unchanged: the CRC the plant checked is the FMU's."""
    from rt.fmi.lsbus_node import LsBusFmu
    plan = check(drive_bus, "DRV1_CTRL")
    fmu = LsBusFmu(plan)
    try:
        out = fmu.exchange(0.0, lsbus.transmit(0x040, bytes(8)) + lsbus.transmit(0x060, _helm(900)))
    finally:
        fmu.close()
    assert len(out) == 1 and out[0].arbitration_id == 0x020 and not out[0].is_extended_id
    data = bytes(out[0].data)
    assert data[5] == crc8_j1850(data[:5]) and data[4] == 0x50        # counter 0, Enable 1, Mode 2 (CURRENT)
    assert struct.unpack_from("<h", data, 2)[0] == round(10 * min(1200.0, KP * 900))


def _helm(ref_rpm: int) -> bytes:
    raw = ref_rpm & 0x1FFF
    d = bytearray(8)
    d[0], d[1] = raw & 0xFF, raw >> 8
    d[7] = crc8_j1850(bytes(d[:7]))
    return bytes(d)


@pytest.mark.subprocess
def test_bus_off_and_crc_errors_from_the_fault_scenario(drive_bus, tmp_path):
    scenario = tmp_path / "faults.toml"
    scenario.write_text('[[event]]\nt = 1.0\nkind = "bus_off"\nnode = "DRV1_CTRL"\n')
    rig, node, fmu = _rig(drive_bus, scenario)
    rig.inj.add("bad_crc", message="Helm_Cmd", start=0.3, duration=0.25)   # the plant spoils what it sends
    try:
        for _ in range(200):
            rig.step()
        v = fmu.plan.fmu.variables
        rec_mid = fmu.inst.get(v["rec"])
        for _ in range(200):
            rig.step()
        st = node.lsbus.stats
        got = {n: fmu.inst.get(v[n]) for n in ("tec", "rec", "node_state", "n_bus_error", "n_tx")}
        timeouts = rig.node.faults["timeouts"]
    finally:
        rig.close()
        fmu.close()
    # Helm_Cmd every 100 ms: 3 spoiled frames in 0.3..0.55 s, each a CRC error the FMU detects first (+8)
    assert st.bus_errors_rx == 3 and rec_mid == 24, (st.bus_errors_rx, rec_mid)
    # from 1.0 s every transmission fails (+8): error-passive after 16 errors, bus-off after 32
    (t_passive, s1), (t_off, s2) = st.status_changes
    assert (s1, s2) == ("error-passive", "bus-off")
    assert t_passive == pytest.approx(1.16, abs=0.011) and t_off == pytest.approx(1.32, abs=0.011)
    assert got["node_state"] == 3 and got["tec"] == 256 and got["n_tx"] == 132 and st.tx_frames == 100
    assert timeouts > 0                                  # the plant lost drive 1's commands (its safe state)


@pytest.mark.subprocess
def test_an_lsbus_fmu_without_event_mode_is_refused(drive_bus, tmp_path):
    import re
    import zipfile
    out = tmp_path / "noev.fmu"
    with zipfile.ZipFile(drive_bus) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(r'\s*hasEventMode="true"', "", data.decode()).encode()
            zout.writestr(item, data)
    with pytest.raises(FmuError, match="without hasEventMode"):
        check(out, "DRV1_CTRL")
    with pytest.raises(FmuError, match=r"takes \[parameters\] only"):
        check(drive_bus, "DRV1_CTRL", {"inputs": {"x": "Drv1_Status.Speed"}})


def _fmi3(path: Path, name: str):
    """An FMI 3.0 co-simulation instance in Event Mode, through fmpy directly (not the bench's importer)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(str(path))
    s = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    s.instantiate(eventModeUsed=True)
    return s, {v.name: v.valueReference for v in md.modelVariables}


@pytest.mark.subprocess
def test_the_exported_plant_hosts_an_lsbus_drive_over_its_bus_terminal(drive_bus, tmp_path):
    """The plant FMU (FMI 3.0, its LS-BUS CAN terminal) and DriveBus connected directly, as an FMI 3.0
    importer connects two Network FMUs: Tx_Data -> Rx_Data both ways at each 10 ms tick of their Tx clocks.
    The plant's frames arrive at their DBC cycles with CRCs an independent decoder accepts; the drive's
    commands act on the plant (its other controllers are the built-in ones: builtin_controllers)."""
    import subprocess
    import cantools

    import dbc
    out = tmp_path / "plant3.fmu"
    r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "export", "--out", str(out), "--soc0", "0.8"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    hil = cantools.database.load_file(str(dbc.HIL))
    plant, pv = _fmi3(out, "plant")
    drive, dv = _fmi3(drive_bus, "drive")
    plant.setBoolean([pv["builtin_controllers"]], [True])
    drive.setFloat64([dv["kp"]], [KP])
    for s in (plant, drive):
        s.enterInitializationMode()
        s.exitInitializationMode()
    seen: dict[int, int] = {}
    cmds, t = [], 0.0
    try:
        for k in range(300):
            plant.setClock([pv["CAN.Tx_Clock"]], [True])
            ptx = plant.getBinary([pv["CAN.Tx_Data"]])[0] or b""
            for op in lsbus.parse(ptx):
                seen[op.id] = seen.get(op.id, 0) + 1
            drive.setBinary([dv["CAN.Rx_Data"]], [ptx])
            drive.setClock([dv["CAN.Rx_Clock"], dv["CAN.Tx_Clock"]], [True, True])
            dtx = drive.getBinary([dv["CAN.Tx_Data"]])[0] or b""
            ops = lsbus.parse(dtx)
            if ops:
                cmds.append((k, hil.get_message_by_name("Drv1_Cmd").decode(ops[0].data, decode_choices=False)))
                plant.setBinary([pv["CAN.Rx_Data"]], [dtx])
                plant.setClock([pv["CAN.Rx_Clock"]], [True])
            for s in (plant, drive):
                s.updateDiscreteStates()
                s.enterStepMode()
                s.doStep(currentCommunicationPoint=t, communicationStepSize=0.01)
                s.enterEventMode()
            t += 0.01
        names = ("Plant_Faults.CrcErrors", "Plant_Faults.CounterErrors", "Plant_Faults.Timeouts", "Drv1_Status.Iq",
                 "Energy.transit_kWh")
        got = dict(zip(names, plant.getFloat64([pv[n] for n in names])))
        crc_bad = drive.getUInt32([dv["n_crc_bad"]])[0]
    finally:
        for s in (plant, drive):
            s.terminate()
            s.freeInstance()
    ids = {n: hil.get_message_by_name(n).frame_id for n in ("Drv1_Status", "Batt_Status", "Batt_Limits", "Helm_Cmd")}
    assert (seen[ids["Drv1_Status"]], seen[ids["Batt_Status"]], seen[ids["Batt_Limits"]]) == (300, 150, 30)  # 10/20/100 ms
    assert crc_bad == 0 and seen[ids["Helm_Cmd"]] == 30
    assert got["Plant_Faults.CrcErrors"] == got["Plant_Faults.CounterErrors"] == got["Plant_Faults.Timeouts"] == 0, got
    assert len(cmds) == 300 and all(c["Enable"] == 1 for _, c in cmds[1:])
    assert got["Drv1_Status.Iq"] == pytest.approx(cmds[-2][1]["IqRef"], abs=15.0)     # the current loop followed
    assert got["Energy.transit_kWh"] > 0.0


@pytest.mark.subprocess
def test_a_tx_clock_faster_than_the_node_ticks_between_its_steps(drive_bus, tmp_path):
    """DriveBus with its Tx_Clock at 5 ms under a 10 ms node: the tick between two steps is an event of its
    own (the FMU takes variable steps); its frame goes out with the next step, in order."""
    import re
    import zipfile

    from rt.fmi.lsbus_node import LsBusFmu
    fast = tmp_path / "fast.fmu"
    with zipfile.ZipFile(drive_bus) as zin, zipfile.ZipFile(fast, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(r'intervalDecimal="0.01"', 'intervalDecimal="0.005"', data.decode()).encode()
            zout.writestr(item, data)
    fmu = LsBusFmu(check(fast, "DRV1_CTRL"))
    try:
        rx = lsbus.transmit(0x040, bytes(8)) + lsbus.transmit(0x060, _helm(100))
        out = [fmu.exchange(0.0, rx)]
        for k in range(1, 4):
            out.append(fmu.advance((k - 1) * 0.01, k * 0.01) + fmu.exchange(k * 0.01, b""))
    finally:
        fmu.close()
    assert [len(o) for o in out] == [1, 2, 2, 2]                     # 0 | 5, 10 ms | 15, 20 ms | 25, 30 ms
    counters = [bytes(m.data)[4] & 0x0F for o in out for m in o]
    assert counters == list(range(7)) and fmu.stats.tx_ticks == 7


@pytest.mark.subprocess
def test_the_run_gives_its_fault_scenario_to_an_fmu_node(drive_bus, tmp_path):
    from rt.base.check import ConfigError
    from rt.config.processes import CtrlConfig, RunConfig
    from rt.contract import registry
    faults = tmp_path / "f.toml"
    faults.write_text('[[event]]\nt = 1.0\nkind = "stop"\nmessage = "Drv1_Cmd"\n')
    run = RunConfig(fmu=(f"DRV1_CTRL={drive_bus}",), faults=str(faults))
    c = run.ctrl_config(registry.by_node("DRV1_CTRL"), "virtual:x")
    assert c.kind == "fmu" and c.faults == str(faults.resolve()) and "--faults" in c.to_argv()
    assert run.ctrl_config(registry.by_node("DRV2_CTRL"), "virtual:x").kind == "drive"      # built-in: no faults
    with pytest.raises(ConfigError, match="are for `beips ctrl fmu`"):
        CtrlConfig(kind="drive", faults=str(faults)).validate()


@pytest.mark.subprocess
def test_a_countdown_tx_clock_ticks_where_the_fmu_announces(drive_bus, tmp_path):
    """The same FMU with its Tx_Clock declared a countdown clock: the node asks for the interval after each
    tick (fmi3GetIntervalDecimal: 10 ms, changed) and ticks there - the frames of the periodic clock."""
    import re
    import zipfile

    from rt.fmi.lsbus_node import LsBusFmu
    cd = tmp_path / "countdown.fmu"
    with zipfile.ZipFile(drive_bus) as zin, zipfile.ZipFile(cd, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(r'intervalVariability="constant"\s*intervalDecimal="0.01"', 'intervalVariability="countdown"',
                              data.decode()).encode()
            zout.writestr(item, data)
    plan = check(cd, "DRV1_CTRL")
    assert plan.fmu.bus_terminals[0].tx_clock.interval_variability == "countdown"
    fmu = LsBusFmu(plan)
    try:
        rx = lsbus.transmit(0x040, bytes(8)) + lsbus.transmit(0x060, _helm(100))
        out = [fmu.exchange(0.0, rx)]                  # no tick announced yet at t = 0
        for k in range(1, 5):
            out.append(fmu.advance((k - 1) * 0.01, k * 0.01) + fmu.exchange(k * 0.01, b""))
    finally:
        fmu.close()
    assert [len(o) for o in out] == [0, 1, 1, 1, 1], out
    assert [bytes(m.data)[4] & 0x0F for o in out for m in o] == [0, 1, 2, 3]
