"""FMUs nobody here wrote the importer for: the Modelica Association's Reference FMUs (Feedthrough, Stair;
FMI 2.0 and 3.0, built from their vendored C sources) and the suite's own DriveLaw (a C FMI 3.0
controller with a variable of every FMI 3.0 type, tests/fmi/c/DriveLaw). Validation, not calibration:
the expected values are the Reference FMUs' documented semantics (Feedthrough: every output equals its
input; Stair: a counter that counts the seconds and ends the simulation at 10) and DriveLaw's law
written out here, never the importer's own output."""
from __future__ import annotations

import math
import re
import sys
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("fmpy", reason="the fmi extra (pip install -e '.[fmi]')")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fmi"))
import build  # noqa: E402  (tests/fmi/build.py)

from rt.fmi.importer import FmuAdapter, FmuError, check  # noqa: E402
from rt.fmi.instance import Instance  # noqa: E402
from rt.fmi.model import read_fmu  # noqa: E402

pytestmark = pytest.mark.subprocess          # the fixtures compile C with gcc
LAW_MAP = Path(build.OWN) / "DriveLaw" / "map.toml"
RPM = 2.0 * math.pi / 60.0


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict:
    if build.compiler() is None:
        pytest.skip("no C compiler (gcc or cc): the C FMUs cannot be built")
    out = tmp_path_factory.mktemp("cfmus")
    return {f"{n}{v}": build.build(n, v, out) for n, v in (("Feedthrough", 3), ("Feedthrough", 2), ("Stair", 3),
                                                            ("Stair", 2), ("DriveLaw", 3))}


def _edited(fmu: Path, out: Path, old: str, new: str, drop: str | None = None) -> Path:
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            if drop and item.filename.startswith(drop):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(old, new, data.decode(), count=1, flags=re.S).encode()
            zout.writestr(item, data)
    return out


def test_feedthrough_3_passes_every_type_through_its_own_call(fmus):
    fmu = read_fmu(fmus["Feedthrough3"])
    v = fmu.variables
    given = {"Float32_continuous_input": 1.5, "Float64_continuous_input": -2.25, "Int8_input": -7,
             "UInt8_input": 200, "Int16_input": -30000, "UInt16_input": 60000, "Int32_input": -2_000_000_000,
             "UInt32_input": 4_000_000_000, "Int64_input": -2**62, "UInt64_input": 2**63 + 5,
             "Boolean_input": True, "String_input": "Klitsa", "Binary_input": b"\x01\x02\xff",
             "Enumeration_input": 2}
    inst = Instance(fmu, "t")
    try:
        inst.initialize()
        for name, value in given.items():
            inst.set(v[name], value)
        inst.step(0.1)
        for name, value in given.items():
            assert inst.get(v[name.replace("_input", "_output")]) == value, name
    finally:
        inst.close()


def test_feedthrough_2_real_integer_boolean_string(fmus):
    fmu = read_fmu(fmus["Feedthrough2"])
    v = fmu.variables
    inst = Instance(fmu, "t")
    try:
        inst.initialize()
        given = {"Float64_continuous_input": 3.5, "Int32_input": -12, "Boolean_input": True,
                 "String_input": "abc", "Enumeration_input": 2}
        for name, value in given.items():
            inst.set(v[name], value)
        inst.step(0.1)
        for name, value in given.items():
            assert inst.get(v[name.replace("_input", "_output")]) == value, name
    finally:
        inst.close()


def test_stair_returns_early_at_its_events_and_terminates(fmus):
    """Stair counts 1, 2, ... at each whole second and asks to terminate when it reaches 10 (t = 9 s);
    the 0.7 s steps here fall between most of its events, so those are early returns in FMI 3.0."""
    for key in ("Stair3", "Stair2"):
        fmu = read_fmu(fmus[key])
        inst = Instance(fmu, "t")
        try:
            inst.initialize()
            seen, early = [], 0
            while not inst.terminated and inst.t < 20:
                r = inst.step(0.7)
                early += r.early_returns
                seen.append((round(inst.t, 6), inst.get(fmu.variables["counter"])))
            t_end, counter = seen[-1]
            assert inst.terminated and counter == 10, seen
            assert 9.0 <= t_end <= 9.8
            for t, c in seen[:-1]:
                assert c == 1 + math.floor(t + 1e-9), (t, c)       # the counter at each communication point
            # events inside a step (1, 2, 3, 4, 5, 6, 8 s; 7 s is a communication point, 9 s the end) are early
            # returns in FMI 3.0; FMI 2.0 has none
            assert early == (7 if key == "Stair3" else 0), early
        finally:
            inst.close()


def test_drive_law_every_type_units_parameters_constants(fmus):
    plan = check(fmus["DriveLaw3"], "DRV1_CTRL", LAW_MAP)
    assert [v.name for v in plan.unfed] == ["spare"] and "spare" in plan.warnings[0]
    a = FmuAdapter(fmus["DriveLaw3"], "DRV1_CTRL", mapping=LAW_MAP, plan=plan)
    try:
        v = {"Helm_Cmd": {"Drv1SpeedRef": 900.0}, "Drv1_Status": {"Speed": 700.0, "Torque": 120.0},
             "DcBus_Status": {"Vdc": 748.0}}
        cmd = a.compute(0.01, v)["Drv1_Cmd"]
        # the law of tests/fmi/c/DriveLaw/config.h with gains = [2.5, 0], i_max = 1200 (the map's [parameters])
        assert cmd["IqRef"] == pytest.approx(2.5 * (900 - 700), abs=0.05)     # kA in the FMU, A on the bus
        assert (cmd["IdRef"], cmd["Enable"], cmd["Mode"]) == (0.0, 1.0, 2)
        v["Helm_Cmd"]["Drv1SpeedRef"] = 2000.0
        assert a.compute(0.01, v)["Drv1_Cmd"]["IqRef"] == pytest.approx(1200.0, abs=0.05)   # i_max (Float32)
        f, inst = a.plan.fmu.variables, a._inst                                  # noqa: SLF001
        got = {n: inst.get(f[n]) for n in ("steps", "t_ms", "err_sign", "vdc_volts", "tag_len", "blob_len", "echo",
                                           "tag_out", "blob_out", "torque_out", "gains", "spare")}
        assert got == {"steps": 4, "t_ms": 20, "err_sign": 1, "vdc_volts": 748, "tag_len": 6, "blob_len": 3,
                       "echo": 2000, "tag_out": "klitsa", "blob_out": b"\x00\xff\x10", "torque_out": 120,
                       "gains": [2.5, 0.0], "spare": 7}
        v["DcBus_Status"]["Vdc"] = 250.0                                       # under 0.3 kV: disabled
        assert a.compute(0.01, v)["Drv1_Cmd"] == {"IdRef": 0.0, "IqRef": 0.0, "Enable": 0.0, "Mode": 1}
    finally:
        a.close()


@pytest.mark.parametrize("key", ["Stair3", "Stair2"])
def test_a_reference_fmu_plays_a_node_in_the_lockstep_bench(fmus, key):
    """Stair (FMI 3.0 and 2.0) as drive 1: IqRef = its counter, the rest constants. Through the node the plant
    gets 1 A, 2 A, ... one per second, then - after Stair ends the simulation at 9 s - the drive's safe output."""
    from rt.bench.inprocess import InProcessBench
    from rt.nodes.ctrl.node import ControllerNode
    mapping = {"outputs": {"Drv1_Cmd.IqRef": "counter", "Drv1_Cmd.IdRef": 0, "Drv1_Cmd.Enable": 1,
                           "Drv1_Cmd.Mode": 2}}
    a = FmuAdapter(fmus[key], "DRV1_CTRL", mapping=mapping)
    rig = InProcessBench(profile="LP1", soc0=0.8)
    _, b = rig.ctrls["DRV1_CTRL"]
    rig.ctrls["DRV1_CTRL"] = (ControllerNode(a, b, plausibility=False), b)
    b.set_filters(None)
    seen = {}
    try:
        for _ in range(1050):
            rig.step()
            c = rig.node.commands.cmds["Drv1_Cmd"].signals
            if c is not None:
                seen[round(rig.node.t, 2)] = (c["IqRef"], c["Enable"])
    finally:
        rig.close()
        a.close()
    assert seen[0.5] == (1.0, 1.0) and seen[3.5] == (4.0, 1.0) and seen[8.5] == (9.0, 1.0)
    assert seen[9.5] == (0.0, 0.0) and a.stats["terminated_at"] == pytest.approx(9.0, abs=0.011)


def test_what_cannot_play_a_node_is_refused_with_one_line(fmus, tmp_path):
    law = fmus["DriveLaw3"]
    cases = [
        (_edited(law, tmp_path / "v1.fmu", 'fmiVersion="3.0"', 'fmiVersion="1.0"'), LAW_MAP,
         "FMI 1.0; the bench runs FMI 2.0 and 3.0"),
        (_edited(law, tmp_path / "me.fmu", r"<CoSimulation[^>]*/>", '<ModelExchange modelIdentifier="DriveLaw"/>'),
         LAW_MAP, "model-exchange-only"),
        (_edited(law, tmp_path / "step.fmu", 'canHandleVariableCommunicationStepSize="true" fixedInternalStepSize="0.005"',
                 'fixedInternalStepSize="0.003"'), LAW_MAP, "fixedInternalStepSize 0.003 s does not divide"),
        (_edited(law, tmp_path / "nobin.fmu", "x", "x", drop="binaries/"), LAW_MAP, "no binary for this machine"),
        (law, {"inputs": {"v_dc": "Drv1_Status.Speed"}}, "'kV' but Drv1_Status.Speed in 'rpm'"),
        (law, {"inputs": {"tag": "Drv1_Status.Speed"}}, "tag is a String variable"),
        (law, {"parameters": {"gainz": [1, 2]}}, "did you mean 'gains'"),
        (law, {"parameters": {"gains": [1.0]}}, "an array of 2 values, not 1"),
        (law, {"outputs": {"Drv1_Cmd.IqRef": "iq_reff"}}, "did you mean 'iq_ref'"),
        (law, {"inptus": {}}, "did you mean 'inputs'"),
    ]
    for path, mapping, says in cases:
        with pytest.raises(FmuError, match=re.escape(says)):
            check(path, "DRV1_CTRL", mapping)
    ok = check(law, "DRV1_CTRL", {"inputs": {"speed": "Drv1_Status.Speed"}, "outputs": {
        "Drv1_Cmd.IdRef": 0, "Drv1_Cmd.IqRef": "iq_ref", "Drv1_Cmd.Enable": "enable", "Drv1_Cmd.Mode": "mode"}})
    assert {v.name for v in ok.unfed} >= {"speed_ref", "v_dc", "enable_req"}       # start values, one warning


def test_fmu_info_shows_fmi3_types_arrays_and_steps(fmus):
    import subprocess
    r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "info", str(fmus["DriveLaw3"])], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "FMI 3.0, co-simulation, fixed internal step 0.005 s, suggested step 0.1 s" in r.stdout
    for line in ("parameter Float64     gains[2]", "input     Float32     speed ", "output    Enumeration mode",
                 "input     Binary      blob"):
        assert line in r.stdout, r.stdout
