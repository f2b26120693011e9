"""The native plant FMU (`beips fmu export`, rt/fmi/export.py) as other tools load it: fmpy's validator
accepts both versions; a C host (tests/fmi/c/host/plant_host.c: dlopen, no Python, no FMI library) runs
60 s of LP1 (transit, manoeuvring, berth) with the plant's built-in controllers and its per-phase energies
match `beips sim`'s within 0.5 %; fmpy simulates it with its default options, or says in its log why it cannot; a co-simulation master
here steps it with the bench's four controllers on the short LP1 excerpt (transit, manoeuvring, berth
charge) within 0.5 % of `beips sim`. Validation: the reference is the offline runner, another path through
the plant with no FMU, no process and no protocol in it."""
from __future__ import annotations

import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from rt.contract import registry
from rt.frames import database
from rt.offline.runner import OfflineSim
from rt.timing import lockstep

pytest.importorskip("fmpy", reason="the fmi extra (pip install -e '.[fmi]')")
pytestmark = pytest.mark.subprocess          # gcc, the plant process, the C host
REPO = Path(__file__).resolve().parents[3]
HOST_SRC = REPO / "tests" / "fmi" / "c" / "host" / "plant_host.c"
SOC0 = 0.8
DT = 0.01
BUILTIN_VR = 900010


def _export(out: Path, profile, fmi: int) -> Path:
    r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "export", "--out", str(out), "--profile", str(profile),
                        "--soc0", str(SOC0), "--fmi", str(fmi)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def lp1_60(tmp_path_factory) -> Path:
    """60 s of LP1 with each phase in it: 21 s of transit, the last 27 s of manoeuvring, 13 s at berth."""
    from conftest import write_short_profile
    return write_short_profile(tmp_path_factory.mktemp("prof") / "lp1_60.csv", segments=((0.0, 20.0), (1580.0, 1619.0)))


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, lp1_60) -> dict:
    import shutil
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler: the native plant FMU is compiled at export")
    d = tmp_path_factory.mktemp("plantfmu")
    return {v: _export(d / f"klitsa{v}.fmu", lp1_60, v) for v in (2, 3)}


@pytest.fixture(scope="module")
def offline_60(lp1_60) -> dict:
    """`beips sim`'s motor shaft energy per phase, unrounded (the summary's definition)."""
    from rt.summary.accounting import J_PER_KWH
    sim = OfflineSim(str(lp1_60), dt=DT, soc0=SOC0)
    sim.run(progress=False)
    return {p: sum(sim.acc.motor_shaft[p]) / J_PER_KWH for p in ("transit", "manoeuvring", "berth")}


def _energy_vrs(md) -> dict[str, int]:
    return {v.name.split(".")[1][: -len("_kWh")]: v.valueReference for v in md.modelVariables
            if v.name.startswith("Energy.")}


def test_both_versions_pass_fmpy_validate_and_link_no_python(fmus):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    for v, path in fmus.items():
        assert validate_fmu(str(path)) == [], (v, validate_fmu(str(path)))
        md = read_model_description(str(path))
        assert md.coSimulation.needsExecutionTool and md.defaultExperiment.stepSize == "0.01"
        types = {x.name: x.type for x in md.modelVariables}
        assert types["Drv1_Cmd.Mode"] == "Enumeration" and types["Drv1_Cmd.IqRef"] == ("Real" if v == 2 else "Float64")
        assert types["Plant_Timing.Overruns"] == ("Integer" if v == 2 else "Int32")
        units = {x.name: x.unit for x in md.modelVariables}
        assert units["Drv1_Status.Speed"] == "rpm" and units["Batt_Status.Temp"] == "degC"
        with zipfile.ZipFile(path) as z:
            so = next(n for n in z.namelist() if n.endswith("KlitsaPlant.so"))
            elf = z.read(so)
        assert b"libpython" not in elf and b"Py_Initialize" not in elf      # no Python linked or loaded by name
    with zipfile.ZipFile(fmus[3]) as z:
        assert "icons/terminalsAndIcons.xml" in z.namelist()


def _host(tmp_path: Path) -> Path:
    exe = tmp_path / "plant_host"
    r = subprocess.run(["gcc", "-O1", "-std=gnu11", f"-I{REPO / 'tests' / 'fmi' / 'reference' / 'include'}",
                        str(HOST_SRC), "-o", str(exe), "-ldl"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return exe


def _serving(marker: str) -> list[str]:
    """Processes whose command line names `marker` (an FMU's unzipped resources)."""
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if marker in cmd and "fmu serve" in cmd:
                out.append(cmd)
    return out


def test_a_c_host_runs_60_s_of_lp1_like_beips_sim(fmus, offline_60, tmp_path):
    from fmpy import extract, read_model_description
    host = _host(tmp_path)
    for v, path in fmus.items():
        md = read_model_description(str(path))
        vrs = _energy_vrs(md)
        unz = Path(extract(str(path), str(tmp_path / f"u{v}")))
        t0 = time.monotonic()
        r = subprocess.run([str(host), str(unz), str(v), "60", str(DT), str(BUILTIN_VR), *map(str, vrs.values())],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        got = dict(line.split() for line in r.stdout.splitlines())
        assert got["steps"] == "6000"
        energy = {ph: float(got[str(vrs[ph])]) for ph in ("transit", "manoeuvring", "berth")}
        for ph, want in offline_60.items():
            assert want > 0.2
            assert energy[ph] == pytest.approx(want, rel=0.005), (v, ph, energy, offline_60)
        assert not _serving(str(unz)), "the plant process outlived fmi*Terminate"
        print(f"FMI {v}: 60 s of LP1 in {time.monotonic() - t0:.1f} s wall")


def test_no_plant_process_outlives_a_killed_host(fmus, tmp_path):
    """The host dies mid-run (SIGKILL: no fmi*Terminate, no freeInstance): its plant process ends too."""
    import signal

    from fmpy import extract
    host = _host(tmp_path)
    unz = Path(extract(str(fmus[3]), str(tmp_path / "killed")))
    p = subprocess.Popen([str(host), str(unz), "3", "60", str(DT), str(BUILTIN_VR), "1"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not _serving(str(unz)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _serving(str(unz)), "the plant process never started"
        time.sleep(1.0)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        deadline = time.monotonic() + 20
        while _serving(str(unz)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _serving(str(unz)), "an orphaned plant process"
    finally:
        if p.poll() is None:
            p.kill()


def test_fmpy_simulates_it_with_default_options_or_says_why(fmus, tmp_path):
    from fmpy import simulate_fmu
    for v, path in fmus.items():
        res = simulate_fmu(str(path))                  # stop time and step from the DefaultExperiment
        assert res["time"][-1] == pytest.approx(60.0) and "Batt_Status.SOC" in res.dtype.names
        assert res["Batt_Status.SOC"][-1] == pytest.approx(SOC0, abs=0.01)
    script = ("import fmpy, sys\ntry:\n    fmpy.simulate_fmu(sys.argv[1])\nexcept Exception as e:\n"
              "    print('raised:', e)\n")
    env = dict(os.environ, BEIPS_PYTHON="/bin/false")
    r = subprocess.run([sys.executable, "-c", script, str(fmus[3])], capture_output=True, text=True, env=env, timeout=300)
    log = r.stdout + r.stderr
    assert "the plant process (/bin/false -m rt.cli fmu serve) ended before it answered" in log, log[-2000:]
    assert "raised:" in log


def _number(db, msg: str, sig: str, v) -> float:
    if isinstance(v, str):                      # a VAL_ label (ENABLE, CURRENT): its value in the DBC
        for num, label in (db.get_message_by_name(msg).get_signal_by_name(sig).choices or {}).items():
            if str(label) == v:
                return float(num)
        raise ValueError(f"{msg}.{sig}: no label {v!r}")
    return float(v)


def _co_simulate(path: Path, seconds: float) -> dict:
    """A master of the FMU and the bench's four controller adapters, fed from its outputs as their nodes
    are from the bus, the commands set through the FMU's inputs by their types."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(path))
    var = {v.name: v for v in md.modelVariables}
    outs = [v for v in md.modelVariables if v.causality == "output"]
    unzipped = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    db = database.default_database()
    adapters = [s.make_adapter() for s in registry.builtin()]
    reals = [v.valueReference for v in outs if v.type == "Real"]
    ints = [v.valueReference for v in outs if v.type != "Real"]
    names = [v.name for v in outs if v.type == "Real"] + [v.name for v in outs if v.type != "Real"]
    t = 0.0
    try:
        for k in range(int(round(seconds / DT))):
            values = dict(zip(names, list(fmu.getReal(reals)) + list(fmu.getInteger(ints))))
            latest: dict[str, dict[str, float]] = {}
            for name, v in values.items():
                msg, _, sig = name.partition(".")
                latest.setdefault(msg, {})[sig] = v
            for a in adapters:
                period = lockstep.controller_period_ms(a.node)
                if not lockstep.due(k, DT * 1000.0, period):
                    continue
                for msg, sigs in a.compute(period / 1000.0, latest).items():
                    for s, x in sigs.items():
                        v = var[f"{msg}.{s}"]
                        (fmu.setReal if v.type == "Real" else fmu.setInteger)(
                            [v.valueReference], [_number(db, msg, s, x) if v.type == "Real" else int(_number(db, msg, s, x))])
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=DT)
            t += DT
        energies = dict(zip(names, list(fmu.getReal(reals)) + list(fmu.getInteger(ints))))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    return {k.split(".")[1]: v for k, v in energies.items() if k.startswith("Energy.")}


@pytest.mark.long
def test_the_plant_fmu_reproduces_the_offline_energies(short_profile, tmp_path):
    """The bench's controllers stepped here through fmpy, 36,000 steps (minutes)."""
    from plant.profiles import load_profile
    path = _export(tmp_path / "short.fmu", short_profile, 2)
    seconds = load_profile(str(short_profile)).duration
    got = _co_simulate(path, seconds)
    off = OfflineSim(str(short_profile), dt=DT, soc0=SOC0).run(progress=False).summary
    for ph in ("transit", "manoeuvring", "berth"):
        want = off["energy_kwh"][ph]
        assert want > 0.5
        assert got[f"{ph}_kWh"] == pytest.approx(want, rel=0.005), (ph, got, off["energy_kwh"])


@pytest.mark.subprocess
def test_export_refuses_bad_options(tmp_path):
    for args, says in ((["--out", str(tmp_path / "x.zip")], "ends in .fmu"), (["--profile", "LP9", "--out",
                       str(tmp_path / "x.fmu")], "LP9"), (["--soc0", "1.5", "--out", str(tmp_path / "x.fmu")], "--soc0"),
                       (["--fmi", "1", "--out", str(tmp_path / "x.fmu")], "--fmi")):
        r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "export", *args], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


@pytest.mark.long
def test_the_plant_fmu_reproduces_lp1(tmp_path):
    """The whole LP1 crossing and berth charge through the exported FMU, per-phase energies within 0.5 % of
    `beips sim --profile LP1` (about ten minutes)."""
    from plant.profiles import load_profile
    path = _export(tmp_path / "lp1.fmu", "LP1", 2)
    got = _co_simulate(path, load_profile("LP1").duration)
    off = OfflineSim("LP1", dt=DT, soc0=SOC0).run(progress=False).summary
    for ph in ("transit", "manoeuvring", "berth"):
        assert got[f"{ph}_kWh"] == pytest.approx(off["energy_kwh"][ph], rel=0.005), (ph, got, off["energy_kwh"])
