"""Designs with another DC/DC converter count (parameter converter.n_converters; the ship has two, thesis
Table 24): offline runs and design studies take them, a bench behind the CAN database refuses them."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from plant.params import load
from rt.offline.runner import OfflineSim
from rt.offline.studies.metrics import params_of

REPO = Path(__file__).resolve().parents[3]
P = load("klitsa")
T_END = 300.0          # LP1 up to the transit: the second converter cuts in at about 71 s


def _run(params):
    return OfflineSim("LP1", dt=0.01, params=params, record_every_s=1.0).run(T_END, progress=False)


@pytest.fixture(scope="module")
def two():
    return _run(P)


@pytest.mark.slow
def test_a_third_converter_that_never_cuts_in_changes_nothing(two):
    # LP1's converter load stays under 300 kW, below the third's cut-in at 2 x 270 kW: the run is the
    # two-converter run to the last bit
    three = _run(P.replace(**{"converter.n_converters": 3}))
    assert max(two.series["p_conv_kw"]) < 540.0 and max(two.series["converters_active"]) == 2
    assert three.series == two.series


@pytest.mark.slow
def test_four_half_size_converters_in_a_study_follow_the_90_percent_rule(two):
    p = params_of({"profile": "LP1"}, {"converter.n_converters": 4, "converter.p_rated": 150e3})
    assert p.ctrl_converter.p_cut_in == pytest.approx(135e3) and p.ctrl_converter.p_hysteresis == pytest.approx(10e3)
    r = _run(p)
    s = r.series
    # every sample above 2 x 135 kW (+ the bus load's lead and a margin) has three converters on
    hi = [n for pc, n in zip(s["p_conv_kw"], s["converters_active"]) if pc > 275.0]
    assert hi and min(hi) >= 3
    assert max(s["converters_active"]) <= 4
    # the same installed 600 kW carries the same load: the bus holds its set-point and the propulsion
    # energy (shaft side, set by the profile) is the two-converter run's
    assert min(s["v_bus"]) > 740.0
    e2 = sum(two.summary["energy_kwh"].values())
    assert sum(r.summary["energy_kwh"].values()) == pytest.approx(e2, rel=1e-3)


def _overlay(tmp_path) -> Path:
    f = tmp_path / "three.toml"
    f.write_text("[converter]\nn_converters = 3\n")
    return f


@pytest.mark.subprocess
def test_offline_sim_takes_the_count(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rt.cli", "sim", "--profile", "LP1", "--until", "2", "--no-progress",
                        "--params", str(_overlay(tmp_path)), "--out", str(tmp_path / "out")],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-1500:]


@pytest.mark.subprocess
@pytest.mark.parametrize("command", ["run", "plant"])
def test_a_bench_on_can_refuses_another_count(tmp_path, command):
    r = subprocess.run([sys.executable, "-m", "rt.cli", command, "--params", str(_overlay(tmp_path)),
                        "--record", str(tmp_path / "rec")], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, (r.stdout[-800:], r.stderr[-800:])
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "n_converters = 3" in err[0] and "carries two converters" in err[0], err
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "rec").exists()


@pytest.mark.slow
def test_a_study_point_with_too_little_converter_power_is_infeasible():
    """One 200 kW converter for LP1's ~300 kW transit: the bus sits at its floor and the load it cannot
    carry is counted, so the point fails the converter constraint (its peak power alone would pass)."""
    from rt.offline.studies.metrics import run_point
    base = {"profile": "LP1", "until": 200.0, "dt": 0.01, "dynamics": "prescribed", "damping": "revised",
            "soc0": 1.0, "record_s": 1.0, "charge": "profile", "crossings_per_day": 18}
    cons = {"soc_min": 0.2, "soc_max": 1.0}
    bad = run_point(base, {"converter.n_converters": 1, "converter.p_rated": 200e3}, cons)
    good = run_point(base, {"converter.n_converters": 1}, cons)
    assert bad["status"] == good["status"] == "ok", (bad, good)
    mb, mg = bad["metrics"], good["metrics"]
    assert mb["p_conv_max_kw"] <= 200.0 * 1.001                   # at its rating, never above
    assert mb["e_unserved_kwh"] > 1.0 and not mb["ok_converter"] and not mb["feasible"]
    assert mg["e_unserved_kwh"] == 0.0 and mg["ok_converter"]


@pytest.mark.subprocess
def test_the_plant_fmu_refuses_another_count(tmp_path):
    pytest.importorskip("pythonfmu", reason="the fmi extra (pip install -e '.[fmi]')")
    r = subprocess.run([sys.executable, "-m", "rt.cli", "fmu", "export", "--out", str(tmp_path / "p.fmu"),
                        "--params", str(_overlay(tmp_path))], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "carries two converters" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "p.fmu").exists()
