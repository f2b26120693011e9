"""`beips calibrate` on logs synthesised from the model with known, perturbed parameter values (tools/synth_day.py:
the truth is the offline plant with the vessel dynamics and the changed parameters; the log carries sensor
noise, the DBC's quantisation and the defects `beips replay` counts - dropouts, not-available torques, a wrong
length, an out-of-order stamp, frames of another network, a bad NMEA checksum).

What must hold: the fit recovers every identifiable value within the tolerance it states (its 95 % interval
plus the closure test's bias of the replay chain; the tolerance much narrower than the perturbation, so
the check can fail); the hold-out error (eq. 7-2, eq. 7-1)
falls; the overlay it writes reproduces its "after" numbers in `beips replay`; a parameter the data cannot
determine is reported as such. The fit machinery is also checked against independent computations: the
interval of a linear least-squares problem, and Ctrl-C keeping the best point.

Calibration or validation: these are tests of the method on data the model made (it can only recover what
the model can represent); they say nothing about the model's validity against the ship.
"""
from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
pytest.importorskip("scipy")
pytest.importorskip("pynmeagps")


def _synth():
    spec = importlib.util.spec_from_file_location("synth_day", ROOT / "tools" / "synth_day.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GROUPS = "damping,thrust_deduction,resistance"
# true multipliers of drivetrain.b_linear, drivetrain.p_damping_min, the thrust deduction t(u), the resistance R(u)
X_TRUE = {"drivetrain.b_linear": 1.2, "drivetrain.p_damping_min": 0.857, "thrust_deduction_scale": 0.85,
          "resistance_scale": 1.15}


@pytest.fixture(scope="module")
def day(tmp_path_factory):
    """Three short crossings (LP1 out, LP3 back, LP1 out; 1500 m route, 120 s berths) of the perturbed truth."""
    from plant.params import load
    from rt.offline.calibrate.knobs import changes, knobs_for
    sd = _synth()
    p = load("klitsa")
    kn = knobs_for(GROUPS.split(","), "revised", p)
    truth = changes(p, kn, [X_TRUE[k.name] for k in kn])
    out = tmp_path_factory.mktemp("synth")
    r = sd.synthesize(out, truth, profile=sd.day_profile(3, 1500.0, 120.0), seed=3)
    return r["log"], r["gps"], truth


@pytest.fixture(scope="module")
def calibrated(day, tmp_path_factory):
    from rt.cli import main
    log, gps, _ = day
    out = tmp_path_factory.mktemp("cal")
    assert main(["calibrate", str(log), "--gps", str(gps), "--fit", GROUPS, "--folds", "2", "--fold", "1",
                 "--serial", "--no-progress", "--out", str(out)]) == 0
    return json.loads((out / "calibration.json").read_text()), out


@pytest.mark.slow
def test_fit_recovers_the_true_values_within_the_stated_tolerance(calibrated):
    rec, _ = calibrated
    assert rec["request"]["dynamics"] == "1dof" and rec["request"]["speed_residuals"]
    assert [c["set"] for c in rec["crossings"]] == ["hold-out", "fit", "hold-out"]
    est = {e["knob"]: e for e in rec["estimates"]}
    assert set(est) == set(X_TRUE)
    for name, x in X_TRUE.items():
        e = est[name]
        assert e["identifiable"], (name, e["why"])
        assert e["tolerance"] == pytest.approx(e["ci95_multiplier"] + abs(e["closure_bias"]))
        assert abs(e["multiplier"] - x) <= e["tolerance"], (name, e["multiplier"], x, e["tolerance"])
        assert e["tolerance"] < 0.25 * abs(x - 1.0), (name, e["tolerance"])   # narrower than the perturbation
    assert rec["fit"]["status"] == "converged" and rec["fit"]["cost_after"] < 0.5 * rec["fit"]["cost_before"]
    cor = rec["correlation"]
    assert len(cor["matrix"]) == 4 and all(abs(cor["matrix"][i][i] - 1.0) < 1e-6 for i in range(4))


@pytest.mark.slow
def test_holdout_error_falls(calibrated):
    rec, _ = calibrated
    b, a = rec["errors"]["before"]["sets"]["hold-out"], rec["errors"]["after"]["sets"]["hold-out"]
    for ph in ("transit", "manoeuvring", "berth"):
        assert a[ph]["eq7_2"] < b[ph]["eq7_2"], (ph, b[ph], a[ph])
        assert all(y < x for x, y in zip(b[ph]["eq7_1_mean"], a[ph]["eq7_1_mean"])), (ph, b[ph], a[ph])
    assert a["all"]["eq7_2"] < b["all"]["eq7_2"]
    # the logged energy does not depend on the parameters: the same in both replays
    assert a["transit"]["logged_kwh"] == b["transit"]["logged_kwh"] > 0


@pytest.mark.slow
def test_overlay_reproduces_the_reported_numbers_in_beips_replay(calibrated, day, tmp_path):
    """`beips replay --params calibration.toml` of the log: its per-crossing predictions are the report's
    "after" column, without the overlay its "before" column; every value names where it was calibrated."""
    from rt.base.params import resolve
    from rt.cli import main
    rec, out = calibrated
    log, gps, truth = day
    ov = out / "calibration.toml"
    p = resolve(ov)
    assert set(p.changes) == {k for e in rec["estimates"] for k in e["parameters"]}
    for key, ch in p.changes.items():
        assert ch["source"].startswith("calibrated from day.blf (2026-12-") and "eq. 7-2" in ch["source"], key
    assert p.drivetrain.b_linear == pytest.approx(truth["drivetrain.b_linear"], rel=0.02)
    for tag, params, col in (("after", str(ov), "after"), ("before", None, "before")):
        args = ["replay", str(log), "--gps", str(gps), "--vessel-dynamics", "--fast", "--dt", "0.05",
                "--damping", "revised", "--out", str(tmp_path / tag), "--no-plot", "--no-progress"]
        assert main(args + (["--params", params] if params else [])) == 0
        s = json.loads((tmp_path / tag / "summary.json").read_text())
        got = {c["crossing"]: c for c in s["comparison"]["crossings"]}
        for row in rec["errors"][col]["crossings"]:
            for ph in ("transit", "manoeuvring", "berth"):
                assert got[row["index"]][ph]["predicted_kwh"] == row[ph]["predicted_kwh"], (tag, row["index"], ph)
    text = (out / "report.md").read_text()
    assert "beips replay" in text and "--params" in text and "## Estimates" in text and "hold-out" in text


def _steady_transit(sd):
    """LP1 from 400 s to 700 s: steady transit only, no acceleration."""
    from plant.profiles import Profile, load_profile
    lp1 = load_profile("LP1")
    idx = [i for i, t in enumerate(lp1.t) if 400.0 <= t <= 700.0]
    a, b = idx[0], idx[-1] + 1
    return Profile("transit", [t - lp1.t[a] for t in lp1.t[a:b]], lp1.phase[a:b],
                   {k: v[a:b] for k, v in lp1.columns.items()})


@pytest.fixture(scope="module")
def transit_log(tmp_path_factory):
    sd = _synth()
    out = tmp_path_factory.mktemp("transit")
    r = sd.synthesize(out, {"hull.mass": 0.8 * 435395.0}, profile=_steady_transit(sd), defects=False, seed=5)
    return r["log"], r["gps"]


def test_surge_inertia_from_transit_only_data_is_reported_not_identifiable(transit_log, tmp_path):
    """Five minutes of steady transit say nothing about the mass: the report says so, before the fit (too
    little acceleration in the data) and after it (no sensitivity or an interval wider than the value), and
    the overlay leaves the mass alone."""
    from rt.offline.calibrate import run_calibration
    log, gps = transit_log
    rec = run_calibration([log], [gps], groups=("mass",), folds=1, max_evals=6, out_dir=tmp_path, dt=0.1)
    e = rec["estimates"][0]
    assert e["knob"] == "hull.mass" and e["identifiable"] is False and e["why"], e
    assert any("transit-only" in w for w in rec["warnings"]), rec["warnings"]
    assert rec["overlay_changes"] == []
    assert "**no**" in (tmp_path / "report.md").read_text()


def test_hotel_mean_is_the_logged_mean(transit_log, tmp_path):
    """The hotel group: a constant fitted to the logged AC load - its value is the mean of the ElecPower
    frames of the fit crossings (an independent reading of the log), within the DBC's 0.132 kW resolution."""
    from rt.offline.calibrate import run_calibration
    from rt.offline.replay.daqlog import read_daq_log
    log, gps = transit_log
    rec = run_calibration([log], [gps], groups=("hotel",), folds=1, out_dir=tmp_path, replays=False)
    e = rec["estimates"][0]
    _, kw = read_daq_log(log).series["ElecPower_Signals.Elec_Pwr_Act"]
    assert e["identifiable"] and e["parameters"]["hotel.p_mean"]["value"] / 1e3 == pytest.approx(kw[100:].mean(), abs=0.132)
    assert "fit" not in rec                                     # no simulation needed


@pytest.mark.subprocess
@pytest.mark.slow
def test_objective_evaluations_on_the_dask_cluster_match_this_process(transit_log, tmp_path):
    """The same fit with the simulations on a local Dask cluster (one worker on 127.0.0.1) and in this
    process: the same estimate (each simulation is deterministic)."""
    pytest.importorskip("dask.distributed")
    from rt.offline.calibrate import run_calibration
    log, gps = transit_log
    kw = dict(groups=("damping",), damping="linear", folds=1, max_evals=6, dt=0.1, replays=False)
    a = run_calibration([log], [gps], out_dir=tmp_path / "a", **kw)
    b = run_calibration([log], [gps], out_dir=tmp_path / "b", executor="dask", workers=1, **kw)
    assert a["estimates"][0]["multiplier"] == b["estimates"][0]["multiplier"]
    assert a["fit"]["evaluations"] == b["fit"]["evaluations"]


# -- the fit machinery against independent computations -------------------------------------------------
class _Linear:
    """r = A x - y: a least-squares problem whose solution and covariance are known in closed form."""

    def __init__(self, A, y, interrupt_after=None):
        from rt.offline.calibrate.knobs import Knob
        self.A, self.y = A, y
        self.knobs = [Knob(f"k{i}", "damping", (), -10.0, 10.0, "", False, "", "") for i in range(A.shape[1])]
        self.best = (math.inf, None, None)
        self.evaluations = 0
        self.interrupt_after = interrupt_after

    def fun(self, x):
        self.evaluations += 1
        if self.interrupt_after is not None and self.evaluations > self.interrupt_after:
            raise KeyboardInterrupt
        r = self.A @ x - self.y
        c = 0.5 * float(np.sum(2.0 * (np.sqrt(1.0 + r ** 2) - 1.0)))
        if c < self.best[0]:
            self.best = (c, np.array(x), r)
        return r

    def jac(self, x, lo, hi):
        self.fun(x)
        return self.A


def test_interval_of_a_linear_problem_matches_the_closed_form():
    """With small white residuals the soft-L1 loss is quadratic: the 95 % interval is 1.96 sqrt(s^2 (A^T A)^-1)."""
    from rt.offline.calibrate.fit import run_fit, uncertainty
    rng = np.random.default_rng(0)
    A = np.column_stack([np.ones(400), np.linspace(0, 1, 400)])
    y = A @ np.array([1.3, 0.7]) + rng.normal(0, 0.01, 400)
    prob = _Linear(A, y)
    fit = run_fit(prob, 200)
    uncertainty(fit, prob.knobs, 1, 1)
    xs, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = A @ xs - y
    s2 = float(r @ r) / (400 - 2)
    rho = float(np.dot(r[1:] - r.mean(), r[:-1] - r.mean()) / np.dot(r - r.mean(), r - r.mean()))
    se = np.sqrt(np.diag(s2 * max(1.0, (1 + rho) / (1 - rho)) * np.linalg.inv(A.T @ A)))
    assert np.allclose(fit.x, xs, atol=1e-5)
    for e, s in zip(fit.estimates, se):
        assert e["ci95"] == pytest.approx(1.96 * s, rel=0.05)
        assert e["identifiable"]
    # a column the residuals do not respond to is reported
    prob2 = _Linear(np.column_stack([A, np.zeros(400)]), y)
    fit2 = run_fit(prob2, 200)
    uncertainty(fit2, prob2.knobs, 1, 1)
    assert fit2.estimates[2]["identifiable"] is False and "zero sensitivity" in fit2.estimates[2]["why"]


def test_ctrl_c_keeps_the_best_point_so_far():
    from rt.offline.calibrate.fit import run_fit
    A = np.column_stack([np.ones(50), np.linspace(0, 1, 50)])
    prob = _Linear(A, A @ np.array([2.0, -1.0]), interrupt_after=4)
    fit = run_fit(prob, 200)
    assert fit.status == "interrupted"
    assert np.array_equal(fit.x, prob.best[1])
    assert fit.cost < fit.cost0


def test_cli_bad_requests_are_one_line_exit_2(tmp_path, capsys):
    from rt.cli import main
    log = tmp_path / "x.blf"
    log.write_bytes(b"")
    for args, text in ((["--fit", "dampng"], "did you mean 'damping'"),
                       (["--folds", "2", "--fold", "3"], "--fold"),
                       (["--gps", str(log), str(log)], "tracks for 1 logs"),
                       (["--gps-offset", "5"], "needs --gps"),
                       (["--serial", "--workers", "2"], "--serial"),
                       ([], "the file is empty")):
        assert main(["calibrate", str(log), "--out", str(tmp_path / "o"), "--no-progress", *args]) == 2, args
        err = [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("beips calibrate: 1 log")]
        assert len(err) == 1 and text in err[0], (args, err)


@pytest.mark.long
def test_a_day_of_the_thesis_profiles(tmp_path):
    """LP1, LP2 and LP3 as the thesis' three crossings (the bundled profiles' shapes, 5.4 km) of one day with
    a perturbed damping (b 1.25x, the floor 0.8x): fitting the damping on LP1 and LP3 with the logged speed
    prescribed (the thesis' "no vessel dynamics" runs) recovers both within their intervals, and LP2's held-out
    energy error falls in every phase."""
    from plant.params import load
    from plant.profiles import Profile, load_profile
    from rt.offline.calibrate import run_calibration
    sd = _synth()
    t, ph, cols = [], [], {}
    for k, name in enumerate(("LP1", "LP2", "LP3"), start=1):
        lp = load_profile(name)
        t0 = t[-1] + 1.0 if t else 0.0
        t += [t0 + x for x in lp.t]
        ph += list(lp.phase)
        for c, v in lp.columns.items():
            cols.setdefault(c, []).extend([float(k)] * len(v) if c == "crossing" else v)
    p = load("klitsa")
    truth = {"drivetrain.b_linear": 1.25 * p.drivetrain.b_linear, "drivetrain.p_damping_min": 0.8 * p.drivetrain.p_damping_min}
    r = sd.synthesize(tmp_path / "day", truth, profile=Profile("lp123", t, ph, cols), seed=11)
    rec = run_calibration([r["log"]], [r["gps"]], groups=("damping",), folds=3, fold=2, out_dir=tmp_path / "cal")
    assert rec["request"]["dynamics"] == "prescribed"
    est = {e["knob"]: e for e in rec["estimates"]}
    for name, x in (("drivetrain.b_linear", 1.25), ("drivetrain.p_damping_min", 0.8)):
        assert est[name]["identifiable"] and abs(est[name]["multiplier"] - x) <= est[name]["ci95_multiplier"], est[name]
    b, a = rec["errors"]["before"]["sets"]["hold-out"], rec["errors"]["after"]["sets"]["hold-out"]
    assert all(a[ph]["eq7_2"] < b[ph]["eq7_2"] for ph in ("transit", "manoeuvring", "berth")), (b, a)
