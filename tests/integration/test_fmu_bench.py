"""An FMU as a bench node, end to end: `beips run --fmu DRV1_CTRL=drive.fmu` starts `beips ctrl fmu` as
drive 1 (tests/fmus/drive_speed.py built with pythonfmu: the bench's own drive controller behind FMI 2.0).
In lockstep the run's CAN log is byte-identical to the run with the built-in drive 1 - deterministic, and
the same algorithm gives the same frames; in real time the FMU drives propeller 1."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_frames import log_difference

pytest.importorskip("fmpy", reason="the fmi extra (pip install -e '.[fmi]')")
pytest.importorskip("pythonfmu", reason="the fmi extra (pip install -e '.[fmi]')")

REPO = Path(__file__).resolve().parents[2]
FMUS = REPO / "tests" / "fmus"
EPOCH = "1766102400"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder
    out = tmp_path_factory.mktemp("fmu")
    FmuBuilder.build_FMU(str(FMUS / "drive_speed.py"), dest=str(out))
    return out / "DriveSpeed.fmu"


def _run(rec: Path, profile, *args: str, check: bool = True, timeout: float = 300) -> dict:
    r = subprocess.run([sys.executable, "-m", "rt.cli", "run", "--profile", str(profile), "--record", str(rec),
                        "--no-telemetry", "--no-progress", *args], cwd=REPO, capture_output=True, text=True,
                       timeout=timeout)
    logs = "".join(f"\n--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(rec.glob("*.log")) if p.name != "can.log")
    assert r.returncode == 0 or not check, r.stdout[:1500] + r.stderr[-2000:] + logs
    return json.loads((rec / "summary.json").read_text())


def test_fmu_drive_in_lockstep_gives_the_built_in_log(fmu, short_profile, tmp_path):
    fmu_args = ("--fmu", f"DRV1_CTRL={fmu}", "--fmu-map", f"DRV1_CTRL={FMUS / 'drive_speed_map.toml'}")
    s = _run(tmp_path / "fmu", short_profile, "--until", "8", "--log-epoch", EPOCH, *fmu_args)
    _run(tmp_path / "builtin", short_profile, "--until", "8", "--log-epoch", EPOCH)
    assert s["exit"] == "completed" and s["faults"]["command_timeouts"] == 0, s["faults"]
    fmu_log, builtin_log = ((tmp_path / d / "can.log").read_bytes() for d in ("fmu", "builtin"))
    assert len(fmu_log.splitlines()) > 5000
    assert fmu_log == builtin_log


def test_fmu_drive_in_real_time(fmu, short_profile, tmp_path):
    """The FMU node on its own clock beside the real-time plant. On a loaded machine the processes start
    while the plant already runs, so command timeouts at the start are the machine's, not the FMU's."""
    s = _run(tmp_path, short_profile, "--mode", "realtime", "--until", "12", "--fmu", f"DRV1_CTRL={fmu}",
             "--fmu-map", f"DRV1_CTRL={FMUS / 'drive_speed_map.toml'}", check=False)
    assert s["exit"] == "completed", s["exit"]
    assert s["processes"]["DRV1_CTRL"]["exit"] == "exit status 0", s["processes"]
    assert s["energy_kwh_per_drive"]["transit"][0] > 0.05, s["energy_kwh_per_drive"]    # propeller 1 turned
    node = [json.loads(line) for line in (tmp_path / "drv1_ctrl.log").read_text().splitlines() if line.startswith("{")]
    assert node and node[-1]["node_stats"]["valid_steps"] > 200, node[-1:]       # the FMU computed them


def test_bad_fmu_options_are_refused_before_anything_starts(tmp_path):
    for args, says in ((["--fmu", "DRV9_CTRL=x.fmu"], "NODE one of"),
                       (["--fmu", f"DRV1_CTRL={tmp_path / 'none.fmu'}"], "no such file"),
                       (["--fmu-map", f"DRV1_CTRL={FMUS / 'drive_speed_map.toml'}"], "without --fmu")):
        r = subprocess.run([sys.executable, "-m", "rt.cli", "run", *args], cwd=tmp_path, capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


@pytest.mark.long
def test_fmu_drive_takes_drive1_through_lp1(fmu, tmp_path):
    """The issue's figure: the whole LP1 crossing and berth charge with the FMU as drive 1, in lockstep: the
    CAN log is byte-identical to the built-in run's (about 15 minutes for the two runs)."""
    fmu_args = ("--fmu", f"DRV1_CTRL={fmu}", "--fmu-map", f"DRV1_CTRL={FMUS / 'drive_speed_map.toml'}")
    s = _run(tmp_path / "fmu", "LP1", "--log-epoch", EPOCH, *fmu_args, timeout=1800)
    _run(tmp_path / "builtin", "LP1", "--log-epoch", EPOCH, timeout=1800)
    assert s["exit"] == "completed" and s["phase_complete"]["berth"], s["exit"]
    diff = log_difference((tmp_path / "builtin" / "can.log").read_bytes(), (tmp_path / "fmu" / "can.log").read_bytes())
    assert diff is None, f"built-in vs FMU: {diff}"
