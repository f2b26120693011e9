"""The fast step policy of the offline runner (rt/offline/runner.py, OfflineSim(fast=True)) against the 10 ms
reference on a short stretch of LP1 that has every kind of event of a day: the end of the transit, the
manoeuvring into the berth, the berth restraint, the shore connection and the start of a CC/CV charge.
The full-day comparison is the `day_fast` row of tools/bench.py (docs/benchmarks.md)."""
from __future__ import annotations

import pytest

from plant.profiles import Profile, load_profile
from rt.offline.runner import OfflineSim

T0, T1 = 1330.0, 1800.0          # s of LP1: transit end, manoeuvring 1359-1607, berth, charge from 1637
pytestmark = pytest.mark.slow             # a whole-profile run shared by every test


TOL = 1e-3                       # the fast day's accuracy criterion: 0.1 % of the 10 ms reference


def _segment() -> Profile:
    p = load_profile("LP1")
    i0 = max(i for i, t in enumerate(p.t) if t <= T0)
    i1 = min(i for i, t in enumerate(p.t) if t >= T1)
    t = [x - p.t[i0] for x in p.t[i0:i1 + 1]]
    cols = {k: v[i0:i1 + 1] for k, v in p.columns.items()}
    return Profile("LP1-segment", t, p.phase[i0:i1 + 1], cols)


@pytest.fixture(scope="module")
def runs():
    prof = _segment()
    ref = OfflineSim(prof, dt=0.01, record_every_s=1.0)
    r = ref.run(None, progress=False)
    fast = OfflineSim(prof, dt=0.01, record_every_s=1.0, fast=True)
    f = fast.run(None, progress=False)
    return r, f, ref, fast


def test_segment_has_the_events(runs):
    r, _, _, _ = runs
    s = r.summary
    assert all(s["phase_time_s"][ph] > 20.0 for ph in ("transit", "manoeuvring", "berth"))
    assert s["charge_energy_kwh"] > 10.0                        # the charge has started


def test_fast_matches_reference_per_phase_and_soc(runs):
    r, f, _, _ = runs
    for ph in ("transit", "manoeuvring", "berth"):
        e_ref, e_fast = r.summary["energy_kwh"][ph], f.summary["energy_kwh"][ph]
        assert e_fast == pytest.approx(e_ref, rel=TOL), ph
    assert f.summary["soc"]["min"] == pytest.approx(r.summary["soc"]["min"], rel=TOL)
    assert f.summary["soc"]["end"] == pytest.approx(r.summary["soc"]["end"], rel=TOL)
    assert f.summary["charge_energy_kwh"] == pytest.approx(r.summary["charge_energy_kwh"], rel=TOL)


def test_fast_per_crossing_breakdown(runs):
    r, f, _, _ = runs
    (cr,), (cf,) = r.summary["crossings"], f.summary["crossings"]
    assert cr["crossing"] == cf["crossing"] == 1
    # the breakdown adds up to the run totals (independent accumulators)
    for ph in ("transit", "manoeuvring", "berth"):
        assert cr["energy_kwh"][ph] == pytest.approx(r.summary["energy_kwh"][ph], abs=2e-3)
        assert cf["energy_kwh"][ph] == pytest.approx(cr["energy_kwh"][ph], rel=TOL)
    assert cr["shore_energy_kwh"] == pytest.approx(r.summary["charge_energy_kwh"], abs=2e-3)
    assert cf["soc_min"] == pytest.approx(cr["soc_min"], rel=TOL)


def test_fast_takes_macro_steps_and_same_time_grid(runs):
    r, f, ref, fast = runs
    assert ref.k == fast.k                                     # both end on the same tick of dt
    assert f.steps < r.steps / 5                               # mostly fast_dt steps
    assert f.summary["phase_time_s"] == pytest.approx(r.summary["phase_time_s"], abs=0.011)
    # records on the same 1 s grid (a record shows the end of the step that starts on the grid)
    assert f.series["t_s"][:5] == pytest.approx(r.series["t_s"][:5], abs=fast.fast_dt)
    assert len(f.series["t_s"]) == len(r.series["t_s"])


def test_fast_energy_balance_closes(runs):
    _, f, _, fast = runs
    resid, refj = fast.plant.energy_residual()
    assert abs(resid / refj) < 1e-4


def test_cli_fast_writes_the_per_crossing_summary(tmp_path):
    import json

    from rt.cli import main
    out = tmp_path / "day"
    assert main(["sim", "--profile", "day", "--fast", "--until", "60", "--no-progress", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["step_policy"]["fast"] is True and s["step_policy"]["fast_dt_s"] == pytest.approx(0.15)
    assert s["step_policy"]["plant_steps"] < 6000 / 5                # 60 s at 10 ms would be 6000
    (c,) = s["crossings"]
    assert c["crossing"] == 1 and sum(c["phase_time_s"].values()) == pytest.approx(60.0, abs=0.02)
