"""FMUs as controller nodes (rt/fmi/importer.py): a drive speed controller built as an FMI 2.0 co-simulation
FMU with pythonfmu (tests/fmus/drive_speed.py: the bench's own controllers.drive behind FMI variables)
plays DRV1_CTRL. Where the algorithm is the same the run must be the same: the in-process lockstep
bench with the FMU as drive 1 gives the energies and commands of the bench with the built-in drive 1."""
from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from rt.fmi.importer import FmuAdapter, FmuError
from rt.bench.inprocess import InProcessBench

pytest.importorskip("fmpy", reason="the fmi extra (pip install -e '.[fmi]')")
pytest.importorskip("pythonfmu", reason="the fmi extra (pip install -e '.[fmi]')")

HERE = Path(__file__).resolve().parents[2] / "fmus"
MAP = HERE / "drive_speed_map.toml"
SECONDS = 3.0


@pytest.fixture(scope="module")
def fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder
    out = tmp_path_factory.mktemp("fmu")
    FmuBuilder.build_FMU(str(HERE / "drive_speed.py"), dest=str(out))
    return out / "DriveSpeed.fmu"


def _run(adapter=None) -> tuple[dict, list]:
    rig = InProcessBench(profile="LP1", soc0=0.8)
    if adapter is not None:                    # drive 1 from the FMU, on the node's own bus connection
        from rt.nodes.ctrl.node import ControllerNode
        _, b = rig.ctrls["DRV1_CTRL"]
        rig.ctrls["DRV1_CTRL"] = (ControllerNode(adapter, b), b)
        b.set_filters(None)
    cmds = []
    try:
        for _ in range(int(round(SECONDS / rig.node.dt))):
            rig.step()
            c = rig.node.commands.cmds["Drv1_Cmd"].signals
            cmds.append(None if c is None else (c["IdRef"], c["IqRef"], c["Enable"], c["Mode"]))
        a = rig.node.acc
        return {"shaft": [sum(a.motor_shaft[p][j] for p in a.motor_shaft) for j in (0, 1)],
                "battery": sum(a.battery_out.values()), "timeouts": rig.node.faults["timeouts"]}, cmds
    finally:
        rig.close()


def test_the_fmu_drive_controller_gives_the_built_in_run(fmu):
    builtin, cmds_builtin = _run()
    adapter = FmuAdapter(fmu, "DRV1_CTRL", mapping=MAP)
    try:
        assert adapter.inputs == ("Helm_Cmd", "Drv1_Status", "DcBus_Status")
        got, cmds = _run(adapter)
    finally:
        adapter.close()
    assert got["timeouts"] == 0 and builtin["shaft"][0] > 1e5
    assert cmds == cmds_builtin                      # every Drv1_Cmd the plant used, bit for bit
    assert got == builtin


@pytest.fixture(scope="module")
def charge_fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder
    out = tmp_path_factory.mktemp("chgfmu")
    FmuBuilder.build_FMU(str(HERE / "charge_cccv.py"), dest=str(out))
    return out / "ChargeCCCV.fmu"


@pytest.mark.slow
def test_the_fmu_charge_controller_gives_the_built_in_charge(charge_fmu, tmp_path):
    """Mapped by name (no map file), stepped at Chg_Cmd's 100 ms: through the start of a berth rapid charge
    the plant receives the built-in controller's Chg_Cmd frames, value for value."""
    from conftest import write_short_profile
    prof = str(write_short_profile(tmp_path / "berth.csv", segments=((1630.0, 1700.0),)))

    def run(adapter=None):
        rig = InProcessBench(profile=prof, soc0=0.8)
        if adapter is not None:
            from rt.nodes.ctrl.node import ControllerNode
            _, b = rig.ctrls["CHG_CTRL"]
            rig.ctrls["CHG_CTRL"] = (ControllerNode(adapter, b), b)
            b.set_filters(None)
        seen = []
        try:
            for _ in range(3000):                       # 30 s: shore connected, contactor, CC
                rig.step()
                c = rig.node.commands.cmds["Chg_Cmd"].signals
                seen.append(None if c is None else tuple(c[k] for k in ("IRef", "VLim", "ContactorReq", "Mode")))
            return seen, rig.node.acc.charge_in
        finally:
            rig.close()
    want, charged = run()
    adapter = FmuAdapter(charge_fmu, "CHG_CTRL")
    try:
        assert set(adapter.in_map.values()) >= {"Batt_Status.Vbatt", "Helm_ShoreCmd.ChargeModeReq"}
        got, charged_fmu = run(adapter)
    finally:
        adapter.close()
    assert charged > 1e6 and any(c and c[3] == 1 for c in want)       # a CC charge took place
    assert got == want and charged_fmu == charged


@pytest.mark.subprocess
def test_fmu_info_lists_the_variables(fmu):
    r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "info", str(fmu)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "FMI 2.0, co-simulation" in r.stdout
    for line in ("input     Real        speed_ref_rpm", "output    Integer     Mode"):
        assert line in r.stdout, r.stdout


def _edited(fmu: Path, tmp_path: Path, old: str, new: str) -> Path:
    out = tmp_path / "edited.fmu"
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(old, new, data.decode(), count=1).encode()
            zout.writestr(item, data)
    return out


@pytest.mark.subprocess
def test_an_input_nobody_feeds_keeps_its_start_and_a_bad_map_is_refused(fmu, tmp_path):
    from rt.fmi.importer import check
    plan = check(fmu, "DRV1_CTRL")                    # no map: its input names are no signals
    assert [v.name for v in plan.unfed] == ["speed_ref_rpm", "speed_rpm", "v_dc", "torque_nm"]
    assert "keep their start values" in plan.warnings[0]
    with pytest.raises(FmuError, match="Drv1_Status.Sped"):
        FmuAdapter(fmu, "DRV1_CTRL", mapping={"inputs": {"speed_ref_rpm": "Helm_Cmd.Drv1SpeedRef",
                                                         "speed_rpm": "Drv1_Status.Sped", "v_dc": "DcBus_Status.Vdc"}})
    with pytest.raises(FmuError, match=r"Conv_Cmd\.VdcRef.* set by no FMU output"):
        FmuAdapter(fmu, "CONV_CTRL", mapping={"inputs": {"speed_ref_rpm": "DcBus_Status.Vdc",
                                                         "speed_rpm": "DcBus_Status.Vdc", "v_dc": "DcBus_Status.Vdc",
                                                         "torque_nm": "DcBus_Status.Vdc"}})
    # a defaultExperiment stepSize is a suggestion: an FMU that suggests 3 ms still plays a 10 ms node
    step = _edited(fmu, tmp_path, "<ModelVariables>",
                   '<DefaultExperiment startTime="0" stepSize="0.003"/>\n\t<ModelVariables>')
    assert check(step, "DRV1_CTRL", MAP).warnings == []
    me = _edited(fmu, tmp_path, r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="DriveSpeed"/>')
    with pytest.raises(FmuError, match="model-exchange-only"):
        FmuAdapter(me, "DRV1_CTRL", mapping=MAP)
    v1 = _edited(fmu, tmp_path, 'fmiVersion="2.0"', 'fmiVersion="1.0"')
    with pytest.raises(FmuError, match="FMI 1.0; the bench runs FMI 2.0 and 3.0"):
        FmuAdapter(v1, "DRV1_CTRL", mapping=MAP)
    with pytest.raises(FmuError, match="no such FMU file"):
        FmuAdapter(tmp_path / "none.fmu", "DRV1_CTRL")


@pytest.mark.subprocess
def test_ctrl_fmu_refuses_with_one_line(fmu):
    r = subprocess.run([sys.executable, "-m", "rt.cli", "ctrl", "fmu", "--fmu", str(fmu), "--node", "CONV_CTRL",
                        "--mode", "lockstep", "--bus", "virtual:fmu-refused"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "set by no FMU output" in r.stderr and "Traceback" not in r.stderr, r.stderr
