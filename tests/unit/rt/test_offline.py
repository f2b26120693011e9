"""Offline runner validation (issue 4): the plant + built-in controllers in-process (rt/offline/runner.py OfflineSim)
against the thesis' Table 34, the full operating day, energy conservation, step-size independence and the
`beips sim` command line.

The Table 34 figures are written here from the thesis text (ch. 7.2, "Table 34: Energy Consumption Results
and Relative Error Against Experimental", total propulsive motor energy, both drives, kWh, "No Vessel Dyn."
rows = prescribed speed), not read from rt/summary/render.py.

Note on calibration: the transit rpm and the ramp-down of LP1-LP3 were chosen (tools/make_profiles.py) so that
the model's transit and manoeuvring energies land near the thesis' revised-damping model: those two checks are
calibration (a consistency check of the calibrated chain, and their error against the experiment is by
construction the thesis model's own); the berth and linear-damping checks are not calibrated. `beips validate`
reports the same split (docs/validation.md).

CPU budget (2-core CI box): the Table 34 runs at the default 10 ms step (~25 s CPU per LP1), the full day at
a 50 ms step (see test_day_step_50ms_matches_10ms: per-phase energies of LP1 at 50 ms within 1 % of 10 ms),
the 1 ms step-size check on the short stitched LP1 excerpt (tests/conftest.py), as LP1 at 1 ms alone would
cost ~4 CPU minutes.
"""
from __future__ import annotations

import csv
import functools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from plant import reference
from plant.params import load
from rt.offline.runner import OfflineSim

ROOT = Path(__file__).resolve().parents[3]
PHASES = ("transit", "manoeuvring", "berth")
# thesis Table 34 (kWh): transit, manoeuvring, berth (plant/reference/thesis.toml)
T34 = reference.table34()
EXPERIMENT = {lp: c["experiment"] for lp, c in T34.items()}
MODEL_REVISED = {lp: c["model_revised"] for lp, c in T34.items()}
MODEL_LINEAR = {lp: c["model_linear"] for lp, c in T34.items()}
# thesis Table 34 relative errors of the linear-damping model in berth vs the experiment
LINEAR_BERTH_ERR = {lp: c["model_linear_rel_error"][2] for lp, c in T34.items()}
DAY_DT = 0.05


def _run(profile, dt=0.01, damping="revised", **kw):
    return OfflineSim(profile, dt=dt, dynamics="prescribed", damping=damping, **kw).run(progress=False)


def _cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "rt.cli", "sim", *args], cwd=cwd or ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


# ----------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def cli_lp1(tmp_path_factory):
    """`beips sim --profile LP1 --out DIR` (10 ms, prescribed speed, revised damping): its summary is
    also the LP1 Table 34 run."""
    out = tmp_path_factory.mktemp("cli") / "lp1"
    r = _cli("--profile", "LP1", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    return out, json.loads((out / "summary.json").read_text()), r.stdout


@pytest.fixture(scope="module")
def revised(cli_lp1):
    res = {"LP1": cli_lp1[1]}
    for lp in ("LP2", "LP3"):
        res[lp] = _run(lp).summary
    return res


@pytest.fixture(scope="module")
def linear():
    return {lp: _run(lp, damping="linear").summary for lp in ("LP1", "LP2", "LP3")}


def _rel(model, ref):
    return (model - ref) / ref


# ----------------------------------------------------------------------------------------- Table 34
@pytest.mark.slow
@pytest.mark.parametrize("lp", ["LP1", "LP2", "LP3"])
def test_table34_revised_damping_prescribed_speed(revised, lp, record_property):
    """Transit and manoeuvring: calibration (the profile was tuned to this column); berth: not tuned."""
    e = revised[lp]["energy_kwh"]
    errs = {ph: _rel(e[ph], ref) for ph, ref in zip(PHASES, MODEL_REVISED[lp])}
    msg = "  ".join(f"{ph} {e[ph]:.2f} vs {ref} kWh ({100*errs[ph]:+.1f} %)" for ph, ref in zip(PHASES, MODEL_REVISED[lp]))
    print(f"\n{lp} revised: {msg}")
    record_property(f"{lp}_revised", msg)
    assert abs(errs["transit"]) < 0.10, msg
    assert abs(errs["berth"]) < 0.10, msg
    # manoeuvring is only reported by the issue (LP2 is known to be ~30 % high); a loose guard
    assert abs(errs["manoeuvring"]) < 0.40, msg
    # and against the experiment, the thesis' own revised-model errors are 6-8 % (transit), 6-16 % (man.),
    # 6-8 % (berth): ours stay within 20 % in transit and berth
    for ph, ex in zip(PHASES, EXPERIMENT[lp]):
        if ph != "manoeuvring":
            assert abs(_rel(e[ph], ex)) < 0.20, (ph, e[ph], ex)
    assert abs(revised[lp]["energy_balance_rel_error"]) < 0.005


@pytest.mark.slow
@pytest.mark.parametrize("lp", ["LP1", "LP2", "LP3"])
def test_linear_damping_underpredicts_berth(linear, revised, lp, record_property):
    e = linear[lp]["energy_kwh"]
    ex = EXPERIMENT[lp][2]
    err = (ex - e["berth"]) / ex
    msg = (f"berth {e['berth']:.2f} kWh vs experiment {ex} ({100*err:.1f} % under; thesis "
           f"{100*LINEAR_BERTH_ERR[lp]:.1f} %); transit {e['transit']:.2f} vs thesis linear {MODEL_LINEAR[lp][0]}")
    print(f"\n{lp} linear: {msg}")
    record_property(f"{lp}_linear", msg)
    assert 0.40 < err < 0.75, msg
    assert e["berth"] < revised[lp]["energy_kwh"]["berth"]
    # the thesis' linear model in berth (8.3 / 6.2 / 2.4 kWh) within 25 %, in transit within 10 %
    assert abs(_rel(e["berth"], MODEL_LINEAR[lp][2])) < 0.25, msg
    assert abs(_rel(e["transit"], MODEL_LINEAR[lp][0])) < 0.10, msg
    assert abs(linear[lp]["energy_balance_rel_error"]) < 0.005


# ----------------------------------------------------------------------------------------- full day
def bms_min_soc(p) -> float:
    """SOC at which the pack OCV reaches the BMS minimum (Table 19: 480 V), from Table 15 scaled 3S:
    the Table 15 OCV curve extended linearly below its first point toward the Table 18 module minimum."""
    b = p.battery
    ns = b.n_series
    soc, ocv = list(b.soc_table), [v * ns for v in b.ocv_table]
    v_min = 480.0
    assert v_min == pytest.approx(b.module_v_min * ns)          # Table 18 module minimum x 3 = Table 19
    slope = (ocv[1] - ocv[0]) / (soc[1] - soc[0])
    return max(0.0, soc[0] - (ocv[0] - v_min) / slope)


def run_day(dt: float) -> dict:
    """The 18-crossing day, stepped here so the per-crossing figures and an independent energy balance
    can be summed step by step from the plant outputs."""
    sim = OfflineSim("day", dt=dt, dynamics="prescribed", record_every_s=10.0)
    prof = sim.profile
    starts = {}
    for t, c in zip(prof.t, prof.columns["crossing"]):
        starts.setdefault(int(c), t)
    bounds = sorted(starts.items())
    n = int(math.floor(prof.duration / dt + 1e-9))
    cross = {c: dict(shaft=0.0, soc_start=math.nan, soc_min=math.inf, batt_out=0.0, charge=0.0) for c, _ in bounds}
    nxt = 0
    cur = None
    v_min = math.inf
    src = sink = thr = 0.0
    plant = sim.plant
    for k in range(n):
        t = k * dt
        while nxt < len(bounds) and t >= bounds[nxt][1] - 1e-9:
            cur = cross[bounds[nxt][0]]
            cur["soc_start"] = plant.out.battery.soc
            nxt += 1
        sim.step()
        o = plant.out
        b, g, d0, d1 = o.battery, o.grid, o.drives[0], o.drives[1]
        cur["shaft"] += (d0.p_mech + d1.p_mech) * dt
        pb = b.v_term * b.current
        cur["batt_out"] += pb * dt
        cur["charge"] += o.charger.p_out * dt
        if b.soc < cur["soc_min"]:
            cur["soc_min"] = b.soc
        if b.contactor_closed and b.v_term < v_min:
            v_min = b.v_term
        src += (pb + o.charger.p_out) * dt
        thr += (abs(pb) + o.charger.p_out) * dt
        sink += (d0.p_dc + d1.p_dc + o.islanding.p_dc + g.p_loss + g.p_chopper - g.p_unserved) * dt + g.dW
    resid, ref = plant.energy_residual()
    return dict(cross=cross, v_min=v_min, balance=(src - sink) / thr, residual=resid / ref,
                soc_end=plant.out.battery.soc, soc_min=min(c["soc_min"] for c in cross.values()),
                soc0=1.0, steps=n, charge_ends=list(sim.charge_ends))


def rapid_cutoff_soc_bound(p, i_charge: float) -> float:
    """SOC at which OCV + I (R0 + R1 + R2) reaches 630 V (Table 15 x 3S20P, OCV extended to 630 V at SOC 1)."""
    import numpy as np
    from scipy.optimize import brentq
    b = p.battery
    s = np.array(b.soc_table)
    ocv = lambda x: float(np.interp(x, np.r_[0.0, s, 1.0], np.r_[b.module_v_min, b.ocv_table, b.module_v_max] * 3))
    r = lambda x: sum(float(np.interp(x, s, getattr(b, n))) for n in ("r0_table", "r1_table", "r2_table")) * 3 / 20
    return brentq(lambda x: ocv(x) + i_charge * r(x) - 630.0, 0.5, 1.0)


@functools.lru_cache(maxsize=None)
def _charge_mode_before(c: int) -> int:
    """Charge request of the berth/layover before crossing c in the day profile (1 rapid, 2 full)."""
    from plant.profiles import load_profile
    cols = load_profile("day").columns
    return max(int(q) for x, q in zip(cols["crossing"], cols["charge_request"]) if int(x) == c - 1)


@pytest.fixture(scope="module")
def day():
    return run_day(DAY_DT)


@pytest.mark.slow
def test_day_soc_stays_above_bms_minimum(day):
    p = load("klitsa")
    s_min = bms_min_soc(p)
    print(f"\nday: SOC min {day['soc_min']:.3f} (OCV 480 V at SOC {s_min:.3f}; Table 15 data from 0.132), "
          f"v_term min {day['v_min']:.1f} V, SOC end {day['soc_end']:.3f}")
    assert day["soc_min"] > s_min
    assert day["soc_min"] > p.battery.soc_table[0]       # never below the measured range of Table 15 either
    assert day["v_min"] >= 480.0 - 0.5                   # terminal voltage within the Table 19 window


@pytest.mark.slow
def test_day_charging_restores_each_crossing(day):
    cr = day["cross"]
    ids = sorted(cr)
    assert ids == list(range(1, 19))
    socs = [cr[c]["soc_start"] for c in ids]
    print("\nday: SOC at crossing starts " + " ".join(f"{s:.3f}" for s in socs))
    print("day: DoD per crossing " + " ".join(f"{cr[c]['soc_start'] - cr[c]['soc_min']:.3f}" for c in ids))
    # Rapid charges (10 min, 5C) stop at the 630 V cut-off, i.e. below 100 % SOC (thesis ch. 5.2.4: ~92 %),
    # full charges (mid-day layover, day end) go on in CV to ~100 %. Crossing 1 starts from 100 %, so
    # the crossings after a rapid charge start at the cut-off SOC: the same level all day (no drift),
    # and the crossing after the layover starts back near the day's start value.
    after_full = {c for c in ids if c > 1 and _charge_mode_before(c) == 2}
    rapid = [c for c in ids[1:] if c not in after_full]
    lvl = [cr[c]["soc_start"] for c in rapid]
    assert max(lvl) - min(lvl) < 0.01, lvl
    # the rapid cut-off SOC - where each rapid charge ended, not where the next crossing starts (the berth's
    # idle load draws from the battery between the two) - is above the Table 15 quasi-static bound:
    # OCV + I (R0 + R1 + R2) = 630 V with the RC branches fully polarised, at the charger's power-capped
    # current 2.76 MW / 630 V (Table 29)
    cut = [e["soc"] for e in day["charge_ends"] if e["end"].startswith("cut-off at 630 V")]
    assert len(cut) >= len(rapid) and min(cut) > rapid_cutoff_soc_bound(load("klitsa"), 2.76e6 / 630.0) - 0.01
    assert after_full, "no full charge in the day (mid-day layover)"
    for c in after_full:
        assert cr[c]["soc_start"] > socs[0] - 0.03
    assert day["soc_end"] > socs[0] - 0.03              # the day ends with a full charge
    # each berth charge puts back at least what the crossing took from the battery node (loads + losses
    # of the crossing; the excess covers the battery's own loss) - except the crossings that start from a
    # full charge (1 and the one after the layover), which a rapid charge only returns to the cut-off SOC
    for c in rapid:
        took = cr[c]["batt_out"] + cr[c]["charge"]        # energy the bus side drew in crossing c
        assert cr[c]["charge"] > took, (c, cr[c]["charge"] / 3.6e6, took / 3.6e6)


@pytest.mark.slow
def test_day_deepest_cycle_order_of_20_percent(day):
    cr = day["cross"]
    dod = max(c["soc_start"] - c["soc_min"] for c in cr.values())
    print(f"\nday: deepest cycle DoD {dod:.3f} (thesis: about 20 %)")
    assert 0.10 < dod < 0.30


@pytest.mark.slow
def test_day_energy_conservation(day):
    print(f"\nday: balance step-by-step {day['balance']:.2e}, plant residual {day['residual']:.2e}")
    assert abs(day["balance"]) < 0.005
    assert abs(day["residual"]) < 0.005


@pytest.mark.slow
def test_day_step_50ms_matches_10ms(cli_lp1):
    """The day runs at DAY_DT: per-phase LP1 energies at that step within 1 % of the 10 ms run."""
    e50 = _run("LP1", dt=DAY_DT).summary["energy_kwh"]
    e10 = cli_lp1[1]["energy_kwh"]
    for ph in PHASES:
        assert e50[ph] == pytest.approx(e10[ph], rel=0.01), (ph, e50, e10)


# ----------------------------------------------------------------------------------------- step size
@pytest.mark.slow
def test_step_size_independence_short_profile(short_profile):
    """10 ms vs 1 ms on the short stitched LP1 excerpt (ramp-up into transit, end of manoeuvring, berth
    with a rapid charge): per-phase energies within 1 %, energy balance within 0.5 % at both."""
    s1 = _run(str(short_profile), dt=0.001).summary
    s10 = _run(str(short_profile), dt=0.01).summary
    print("\nshort profile 10 ms vs 1 ms: " + "  ".join(
        f"{ph} {s10['energy_kwh'][ph]:.4f} / {s1['energy_kwh'][ph]:.4f}" for ph in PHASES))
    for ph in PHASES:
        assert s1["energy_kwh"][ph] > 0.2
        assert s10["energy_kwh"][ph] == pytest.approx(s1["energy_kwh"][ph], rel=0.01), ph
    assert s10["charge_energy_kwh"] == pytest.approx(s1["charge_energy_kwh"], rel=0.02)
    for s in (s1, s10):
        assert abs(s["energy_balance_rel_error"]) < 0.005


@pytest.mark.slow
@pytest.mark.long            # test_step_size_independence_short_profile checks it on every run
def test_step_size_independence_lp1(cli_lp1):
    """The issue's figure: LP1 per-phase energies at a 10 ms step within 1 % of a 1 ms run (about 3 CPU
    minutes for the 1 ms run)."""
    _, s10, _ = cli_lp1                     # `beips sim --profile LP1` at the default 10 ms
    s1 = _run("LP1", dt=0.001).summary
    print("\nLP1 10 ms vs 1 ms: " + "  ".join(
        f"{ph} {s10['energy_kwh'][ph]:.3f} / {s1['energy_kwh'][ph]:.3f}" for ph in PHASES))
    for ph in PHASES:
        assert s10["energy_kwh"][ph] == pytest.approx(s1["energy_kwh"][ph], rel=0.01), ph
    assert abs(s1["energy_balance_rel_error"]) < 0.005


# ----------------------------------------------------------------------------------------- CLI
@pytest.mark.subprocess
@pytest.mark.slow
def test_cli_summary_and_series(cli_lp1):
    out, s, stdout = cli_lp1
    assert set(s["energy_kwh"]) >= set(PHASES)
    assert all(isinstance(s["energy_kwh"][ph], float) and s["energy_kwh"][ph] > 0 for ph in PHASES)
    assert {"start", "end", "min"} <= set(s["soc"])
    assert 0.0 < s["soc"]["min"] <= s["soc"]["end"] <= s["soc"]["start"] <= 1.0
    assert s["dt_s"] == 0.01
    assert abs(s["energy_balance_rel_error"]) < 0.005
    with (out / "series.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {"t_s", "phase", "soc", "v_bus", "p_shaft_kw_1", "p_shaft_kw_2"} <= set(rows[0])
    t_end = float(rows[-1]["t_s"])
    from plant.profiles import load_profile
    assert t_end == pytest.approx(load_profile("LP1").duration, abs=0.2)   # the series covers the profile
    assert {r["phase"] for r in rows} == set(PHASES)
    # the series integrates to the summary's energy (0.1 s samples, within 2 %)
    e_tr = sum(float(r["p_shaft_kw_1"]) + float(r["p_shaft_kw_2"]) for r in rows if r["phase"] == "transit") * 0.1 / 3600
    assert e_tr == pytest.approx(s["energy_kwh"]["transit"], rel=0.02)
    assert "transit" in stdout and "summary.json" in stdout


@pytest.mark.subprocess
def test_cli_plot_writes_pngs(tmp_path, short_profile):
    out = tmp_path / "plot"
    r = _cli("--profile", str(short_profile), "--until", "60", "--out", str(out), "--plot", "--no-progress")
    assert r.returncode == 0, r.stderr
    pngs = sorted(out.glob("*.png"))
    assert pngs, r.stdout
    for f in pngs:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000
    assert (out / "summary.json").exists() and (out / "series.csv").exists()


@pytest.mark.subprocess
@pytest.mark.parametrize("args, needle", [
    (("--profile", "LP9"), "LP9"),
    (("--profile", "/nonexistent/x.csv"), "x.csv"),
    (("--dt", "5"), "--dt"),
    (("--dt", "0"), "--dt"),
    (("--soc0", "1.5"), "--soc0"),
    (("--damping", "quadratic"), "invalid choice"),
    (("--dof", "2"), "invalid choice"),
    (("--dt", "abc"), "invalid float"),
])
@pytest.mark.subprocess
def test_cli_bad_arguments(tmp_path, args, needle):
    r = _cli(*args, "--out", str(tmp_path / "o"), "--no-progress")
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert needle in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "summary.json").exists()


@pytest.mark.subprocess
def test_cli_malformed_profile(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,phase\n0,transit\n")
    r = _cli("--profile", str(bad), "--out", str(tmp_path / "o"), "--no-progress")
    assert r.returncode == 2 and "bad.csv" in r.stderr and "Traceback" not in r.stderr
