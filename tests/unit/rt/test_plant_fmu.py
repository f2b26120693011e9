"""The plant exported as an FMU (`beips fmu export`, rt/fmi/export.py) simulated with fmpy as an outside
tool would: a co-simulation master here steps the FMU and the four built-in controllers (their adapters,
fed from the FMU's outputs, as their nodes would be from the bus) and compares the run's energies with
the offline runner (`beips sim`) on the same profile - the issue's bar is 0.5 %."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rt.frames import database
from rt.contract import registry
from rt.offline.runner import OfflineSim
from rt.timing import lockstep

pytest.importorskip("fmpy", reason="the fmi extra (pip install -e '.[fmi]')")
pytest.importorskip("pythonfmu", reason="the fmi extra (pip install -e '.[fmi]')")

SOC0 = 0.8
DT = 0.01


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory, short_profile) -> Path:
    out = tmp_path_factory.mktemp("plantfmu") / "klitsa_plant.fmu"
    r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "export", "--out", str(out), "--profile",
                        str(short_profile), "--soc0", str(SOC0)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def _number(db, msg: str, sig: str, v) -> float:
    if isinstance(v, str):                      # a VAL_ label (ENABLE, CURRENT): its value in the DBC
        for num, label in (db.get_message_by_name(msg).get_signal_by_name(sig).choices or {}).items():
            if str(label) == v:
                return float(num)
        raise ValueError(f"{msg}.{sig}: no label {v!r}")
    return float(v)


def _co_simulate(path: Path, seconds: float) -> dict:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    unzipped = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    db = database.default_database()
    adapters = [s.make_adapter() for s in registry.builtin()]
    out_vrs = [vr[n] for n in outs]
    t, k = 0.0, 0
    try:
        for k in range(int(round(seconds / DT))):
            values = dict(zip(outs, fmu.getReal(out_vrs)))
            latest: dict[str, dict[str, float]] = {}
            for name, v in values.items():
                msg, _, sig = name.partition(".")
                latest.setdefault(msg, {})[sig] = v
            for a in adapters:
                period = lockstep.controller_period_ms(a.node)
                if not lockstep.due(k, DT * 1000.0, period):
                    continue
                for msg, sigs in a.compute(period / 1000.0, latest).items():
                    names = [f"{msg}.{s}" for s in sigs]
                    fmu.setReal([vr[n] for n in names], [_number(db, msg, s, v) for s, v in sigs.items()])
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=DT)
            t += DT
        energies = dict(zip(outs, fmu.getReal(out_vrs)))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    return {k.split(".")[1]: v for k, v in energies.items() if k.startswith("Energy.")}


def test_the_plant_fmu_reproduces_the_offline_energies(plant_fmu, short_profile):
    from plant.profiles import load_profile
    seconds = load_profile(str(short_profile)).duration
    got = _co_simulate(plant_fmu, seconds)
    off = OfflineSim(str(short_profile), dt=DT, soc0=SOC0).run(progress=False).summary
    for ph in ("transit", "manoeuvring", "berth"):
        want = off["energy_kwh"][ph]
        assert want > 0.5
        assert got[f"{ph}_kWh"] == pytest.approx(want, rel=0.005), (ph, got, off["energy_kwh"])


@pytest.mark.subprocess
def test_export_refuses_bad_options(tmp_path):
    for args, says in ((["--out", str(tmp_path / "x.zip")], "ends in .fmu"), (["--profile", "LP9", "--out",
                       str(tmp_path / "x.fmu")], "LP9"), (["--soc0", "1.5", "--out", str(tmp_path / "x.fmu")], "--soc0")):
        r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "export", *args], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


@pytest.mark.long
def test_the_plant_fmu_reproduces_lp1(tmp_path):
    """The issue's figure: the whole LP1 crossing and berth charge through the exported FMU, per-phase
    energies within 0.5 % of `beips sim --profile LP1` (about ten minutes)."""
    out = tmp_path / "lp1.fmu"
    r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "export", "--out", str(out), "--profile", "LP1",
                        "--soc0", str(SOC0)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    from plant.profiles import load_profile
    got = _co_simulate(out, load_profile("LP1").duration)
    off = OfflineSim("LP1", dt=DT, soc0=SOC0).run(progress=False).summary
    for ph in ("transit", "manoeuvring", "berth"):
        assert got[f"{ph}_kWh"] == pytest.approx(off["energy_kwh"][ph], rel=0.005), (ph, got, off["energy_kwh"])
