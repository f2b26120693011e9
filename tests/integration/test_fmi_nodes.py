"""C FMUs as bench nodes, end to end: `beips run --fmu DRV1_CTRL=DriveLaw3.fmu` (tests/fmi/c/DriveLaw, an FMI
3.0 controller built from C here) drives propeller 1 through the start of LP1 in lockstep, and its CAN log
shows its law frame by frame - checked here with cantools and the law written out, not with the bench's
codec. FMUs the bench cannot run are refused before any process starts: one line, exit 2, an empty record."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import can
import cantools
import pytest

import dbc

pytest.importorskip("fmpy", reason="the fmi extra (pip install -e '.[fmi]')")
REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "fmi"))
sys.path.insert(0, str(REPO / "tests"))
import build  # noqa: E402  (tests/fmi/build.py)

LAW_MAP = build.OWN / "DriveLaw" / "map.toml"
HIL = cantools.database.load_file(str(dbc.HIL))
KP, I_MAX = 2.5, 1200.0          # the map's [parameters] gains[0] and i_max


@pytest.fixture(scope="module")
def law_fmu(tmp_path_factory) -> Path:
    if build.compiler() is None:
        pytest.skip("no C compiler (gcc or cc): the C FMUs cannot be built")
    return build.build("DriveLaw", 3, tmp_path_factory.mktemp("cfmu"))


def _beips(*args: str, cwd=REPO, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rt.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def _decode(m: can.Message, name: str) -> dict:
    return HIL.get_message_by_name(name).decode(bytes(m.data), decode_choices=False)


@pytest.mark.slow
def test_drive_law_fmu_drives_propeller_1_by_its_law(law_fmu, short_profile, tmp_path):
    rec = tmp_path / "rec"
    r = _beips("run", "--profile", str(short_profile), "--record", str(rec), "--no-telemetry", "--no-progress",
               "--until", "6", "--log-epoch", "0", "--fmu", f"DRV1_CTRL={law_fmu}", "--fmu-map",
               f"DRV1_CTRL={LAW_MAP}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert r.stdout.count("input(s) spare fed by no signal") == 1, r.stdout[:3000]   # said once, before the run
    s = json.loads((rec / "summary.json").read_text())
    assert s["exit"] == "completed" and s["faults"]["command_timeouts"] == 0, s["faults"]
    ids = {n: HIL.get_message_by_name(n).frame_id for n in ("Helm_Cmd", "Drv1_Status", "Drv1_Cmd", "Drv1Ctrl_Ack")}
    # the log holds, at each step's time t_k: SimClock(k), the commands and acknowledges of step k, the
    # plant's status burst of step k - the inputs the node used for its command of step k
    by_t: dict[float, list] = {}
    for m in can.LogReader(str(rec / "can.log")):
        by_t.setdefault(round(m.timestamp, 6), []).append(m)
    latest: dict[str, dict] = {}
    checked = 0
    for t in sorted(by_t):
        named = [(next((n for n, i in ids.items() if i == m.arbitration_id and not m.is_extended_id), None), m)
                 for m in by_t[t]]
        for name, m in named:
            if name in ("Helm_Cmd", "Drv1_Status"):
                latest[name] = _decode(m, name)
        cmds = [_decode(m, n) for n, m in named if n == "Drv1_Cmd"]
        acks = [_decode(m, n) for n, m in named if n == "Drv1Ctrl_Ack"]
        if len(cmds) != 1 or len(acks) != 1 or acks[0]["Fault"] or len(latest) < 2:
            continue                                       # no step of the node here, or its safe output
        cmd, helm, status = cmds[0], latest["Helm_Cmd"], latest["Drv1_Status"]
        want = max(-I_MAX, min(I_MAX, KP * (helm["Drv1SpeedRef"] - status["Speed"])))
        assert cmd["IqRef"] == pytest.approx(want, abs=0.051), (t, cmd, helm, status)
        assert (cmd["IdRef"], cmd["Enable"], cmd["Mode"]) == (0.0, 1, 2), (t, cmd)
        checked += 1
    assert checked > 500, checked
    assert s["energy_kwh_per_drive"]["transit"][0] > 0.0 or s["energy_kwh"]["transit"] > 0.0


def _edited(fmu: Path, out: Path, old: str, new: str) -> Path:
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(old, new, data.decode(), count=1, flags=re.S).encode()
            zout.writestr(item, data)
    return out


def test_fmi1_and_model_exchange_are_refused_before_any_process_starts(law_fmu, tmp_path):
    cases = ((_edited(law_fmu, tmp_path / "v1.fmu", 'fmiVersion="3.0"', 'fmiVersion="1.0"'), "FMI 1.0"),
             (_edited(law_fmu, tmp_path / "me.fmu", r"<CoSimulation[^>]*/>", '<ModelExchange modelIdentifier="DriveLaw"/>'),
              "model-exchange-only"),
             (law_fmu, "set by no FMU output"))                  # no map: its outputs are no signal names
    for fmu, says in cases:
        rec = tmp_path / f"rec-{fmu.stem}"
        t0 = time.monotonic()
        r = _beips("run", "--record", str(rec), "--no-telemetry", "--fmu", f"DRV1_CTRL={fmu}", timeout=120)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and says in lines[0] and "Traceback" not in r.stderr, r.stderr
        assert lines[0].startswith("beips run: --fmu DRV1_CTRL: "), lines
        # nothing started, nothing written (the option check makes the record directory, as for any run)
        assert not any(rec.iterdir()) and "PLANT" not in r.stdout, (r.stdout, list(rec.iterdir()))
        assert time.monotonic() - t0 < 60


@pytest.mark.slow
def test_an_lsbus_fmu_node_in_the_bench_with_the_runs_faults(short_profile, tmp_path):
    """`beips run --fmu DRV1_CTRL=DriveBus3.fmu --faults F`: the FMU's frames are on the bench bus byte for
    byte as it built them (its counter from 0 in steps of one, its CRC), until the run's fault on Drv1_Cmd
    turns it error-passive and then bus-off (the launcher gives the node the run's scenario)."""
    from helpers_frames import crc8_j1850
    fmu = build.build("DriveBus", 3, tmp_path)
    (tmp_path / "map.toml").write_text("[parameters]\nkp = 2.5\n")
    # `stop` on Drv1_Cmd: its frames lost from 1.5 s (a bus_off of the node would drop its acknowledges too,
    # and a lockstep plant waits for those)
    (tmp_path / "faults.toml").write_text('[[event]]\nt = 1.5\nkind = "stop"\nmessage = "Drv1_Cmd"\n')
    rec = tmp_path / "rec"
    r = _beips("run", "--profile", str(short_profile), "--record", str(rec), "--no-telemetry", "--no-progress",
               "--until", "3", "--log-epoch", "0", "--faults", str(tmp_path / "faults.toml"),
               "--fmu", f"DRV1_CTRL={fmu}", "--fmu-map", f"DRV1_CTRL={tmp_path / 'map.toml'}")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "LS-BUS CAN frames" in r.stdout
    node = [json.loads(ln) for ln in (rec / "drv1_ctrl.log").read_text().splitlines() if ln.startswith("{")][-1]
    changes = node["lsbus"]["status_changes"]
    assert [s for _, s in changes] == ["error-passive", "bus-off"], node["lsbus"]
    assert changes[0][0] == pytest.approx(1.66, abs=0.011) and changes[1][0] == pytest.approx(1.82, abs=0.011)
    cmd_id = HIL.get_message_by_name("Drv1_Cmd").frame_id
    cmds = [m for m in can.LogReader(str(rec / "can.log")) if m.arbitration_id == cmd_id and not m.is_extended_id]
    assert len(cmds) == 150 and max(m.timestamp for m in cmds) < 1.5      # none on the bus from the fault on
    for k, m in enumerate(cmds):
        d = bytes(m.data)
        assert d[4] & 0x0F == k % 16 and d[5] == crc8_j1850(d[:5]), (k, d.hex())
    s = json.loads((rec / "summary.json").read_text())
    assert s["faults"]["command_timeouts"] > 0, s["faults"]
