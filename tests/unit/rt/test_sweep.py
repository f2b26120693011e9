"""`beips sweep` pieces without a cluster: the study file (validation, did-you-mean, ranges), the day
schedule built from one crossing, the LTO cycle-life curve at its sourced point, rainflow counting against
a count known by construction, the Pareto front, and a failing point recorded instead of raised."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from rt.offline.studies import cycle_life
from rt.offline.studies.study import StudyError, load_study

EXCERPTS = Path(__file__).resolve().parents[2] / "data" / "thesis_excerpts.txt"   # verbatim thesis sentences


def _study(tmp_path, axes: str, base: str = 'profile = "LP1"\nuntil = 60', extra: str = "") -> Path:
    p = tmp_path / "s.toml"
    p.write_text(f"[base]\n{base}\n[axes]\n{axes}\n{extra}")
    return p


# -- study file -----------------------------------------------------------------------------------
def test_converter_rating_and_count_are_axes(tmp_path):
    s = load_study(_study(tmp_path, '"converter.n_converters" = [1, 2, 3]\n"converter.p_rated" = [200e3, 300e3]'))
    assert len(s.points) == 6 and {p["converter.n_converters"] for p in s.points} == {1, 2, 3}


def test_grid_and_ranges(tmp_path):
    s = load_study(_study(tmp_path, 'battery.n_parallel = { start = 16, stop = 24, step = 4 }\n'
                                    '"charger.p_max" = { start = 1.0e6, stop = 2.0e6, num = 3 }\n'
                                    'damping = ["revised", "linear"]'))
    assert s.axes["battery.n_parallel"] == [16, 20, 24]
    assert s.axes["charger.p_max"] == [1.0e6, 1.5e6, 2.0e6]
    assert len(s.points) == 18
    assert s.points[0] == {"battery.n_parallel": 16, "charger.p_max": 1.0e6, "damping": "revised"}
    assert s.points[1]["damping"] == "linear"              # the last axis varies fastest
    keys = {s.key(p) for p in s.points}
    assert len(keys) == 18
    assert load_study(s.path).key(s.points[5]) == s.key(s.points[5])   # stable across loads


@pytest.mark.parametrize("axes, msg", [
    ('"battery.n_paralel" = [16]', "did you mean 'battery.n_parallel'"),
    ('dampng = ["linear"]', "did you mean 'damping'"),
    ('"converter.n_converters" = [0, 2]', "0 outside the allowed range"),
    ('battery.n_parallel = [16.5]', "whole number"),
    ('"charger.p_max" = [-1.0]', "-1.0 outside the allowed range .27600, 2.76e.08. .within x100 of the Klitsa value"),
    ('damping = ["quadratic"]', "choose from revised, linear"),
    ('"charger.p_max" = { start = 1.0, stop = 2.0 }', "one of num or step"),
    ('battery.n_parallel = []', "empty list"),
])
def test_bad_axes_one_line(tmp_path, axes, msg):
    with pytest.raises(StudyError, match=msg.replace("(", r"\(")) as ei:
        load_study(_study(tmp_path, axes))
    assert "\n" not in str(ei.value)


def test_bad_base_and_schedule(tmp_path):
    with pytest.raises(StudyError, match="did you mean 'until'"):
        load_study(_study(tmp_path, "damping = ['linear']", base='profile = "LP1"\nuntill = 5'))
    with pytest.raises(StudyError, match="no profile 'LP9'"):
        load_study(_study(tmp_path, "damping = ['linear']", base='profile = "LP9"'))
    with pytest.raises(StudyError, match="already is a day"):
        load_study(_study(tmp_path, "berth_s = [300]", base='profile = "day"'))
    with pytest.raises(StudyError, match="no such file"):
        load_study(_study(tmp_path, "damping = ['linear']", base='log = "nope.log"'))
    with pytest.raises(StudyError, match="only with fast = true"):
        load_study(_study(tmp_path, "damping = ['linear']", base='profile = "LP1"\nfast_dt = 0.1'))
    with pytest.raises(StudyError, match="multiple of dt"):
        load_study(_study(tmp_path, "damping = ['linear']", base='profile = "LP1"\nfast = true\nfast_dt = 0.12'))


def test_cli_exit_2_one_line(tmp_path, capsys):
    from rt.cli import main
    p = _study(tmp_path, '"battery.n_paralel" = [16]')
    assert main(["sweep", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("beips sweep:") and "did you mean" in err and "\n" not in err
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert main(["sweep", str(_study(tmp_path, "damping = ['linear']")), "--scheduler", "tcp://h:x"]) == 2


def test_dry_run_lists_points(tmp_path, capsys):
    from rt.cli import main
    p = _study(tmp_path, 'battery.n_parallel = [16, 20]\n"hotel_kw" = [10, 35]')
    assert main(["sweep", str(p), "--dry-run", "--out", str(tmp_path / "o")]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and all("todo" in ln for ln in lines)


# -- day schedule ----------------------------------------------------------------------------------
def test_day_schedule_from_one_crossing():
    from plant.profiles import load_profile
    from rt.offline.studies.schedule import berth_layout, build_day
    lp1 = load_profile("LP1")
    t_arr, t_on, t_off, t_end = berth_layout(lp1)
    sail = lp1.phase_durations()["transit"] + lp1.phase_durations()["manoeuvring"]
    day = build_day(lp1, 4, 600.0)
    assert day.duration == pytest.approx(4 * (sail + 600.0))
    ph = day.phase_durations()
    assert ph["berth"] == pytest.approx(4 * 600.0)
    t, sc = day.array("t_s"), day.array("shore_connected")
    shore = sum((t[i + 1] - t[i]) for i in range(len(t) - 1) if sc[i] > 0.5)
    assert shore == pytest.approx(4 * (600.0 - (t_on - t_arr) - (t_end - t_off)))
    cr = day.array("crossing")
    assert sorted(set(cr)) == [1, 2, 3, 4]
    u, s = day.array("surge_u_m_s"), day.array("route_s_m")
    assert u[cr == 1].max() > 0 and u[cr == 2].min() < 0 and u[cr == 2].max() <= 0    # way back mirrored
    assert s[cr == 1][-1] == pytest.approx(max(lp1.columns["route_s_m"])) and s[cr == 2][-1] == pytest.approx(0)
    # no azimuth jump at the joints: the day's steepest azimuth rate is the profile's own
    import numpy as np
    for c in ("azimuth_ref_deg_1", "azimuth_ref_deg_2"):
        rate = lambda p: (np.abs(np.diff(p.array(c))) / np.diff(p.array("t_s"))).max()
        assert rate(day) <= rate(lp1) + 1e-9


def test_hotel_axis_replaces_the_column():
    from plant.profiles import load_profile
    from rt.offline.studies.schedule import with_hotel
    p = with_hotel(load_profile("LP2"), 35.0)
    assert set(p.columns["hotel_kw"]) == {35.0} and p.sample(100.0).hotel_kw == 35.0


# -- cycle life ------------------------------------------------------------------------------------
def test_curve_at_the_thesis_point():
    text = EXCERPTS.read_text()                # the sourced point is what the thesis says (ch. 8.1)
    assert "deepest DoD of 20%" in text and "30,000 cycles" in text
    assert cycle_life.cycles_to_failure(0.20) == pytest.approx(30000.0)
    pts = cycle_life.load_curve()
    assert all(src.strip() for _, _, src in pts)
    # log-log interpolation: the geometric mean of two neighbouring points at the geometric mean DoD
    (d0, n0, _), (d1, n1, _) = pts[0], pts[1]
    assert cycle_life.cycles_to_failure(math.sqrt(d0 * d1)) == pytest.approx(math.sqrt(n0 * n1))
    assert cycle_life.cycles_to_failure(0.5) < cycle_life.cycles_to_failure(0.2)     # deeper, shorter


def test_rainflow_against_a_known_count():
    # each period: a 0.9 -> 0.95 -> 0.9 inner cycle (range 0.05) inside a 1.0 -> 0.8 -> 1.0 cycle (0.2)
    n = 12
    soc = [1.0, 0.9, 0.95, 0.8] * n + [1.0]
    cyc = cycle_life.rainflow_cycles(soc)
    count = {}
    for r, c in cyc:
        count[round(r, 9)] = count.get(round(r, 9), 0.0) + c
    assert count == {0.05: n, 0.2: n}
    d = cycle_life.damage(cyc)
    assert d == pytest.approx(n / cycle_life.cycles_to_failure(0.05) + n / cycle_life.cycles_to_failure(0.2))
    life = cycle_life.life_summary(soc, runs_per_day=2.0, days_per_year=365.0)
    assert life["dod_max"] == pytest.approx(0.2)
    assert life["life_days"] == pytest.approx(1.0 / d / 2.0)
    assert life["rainflow_cycles"] == 2 * n and life["life_cycles"] == pytest.approx(2 * n / d)


# -- report ----------------------------------------------------------------------------------------
def test_pareto_front():
    """Battery size, cycle life, shore energy with the SOC deficit made good, charger and converter ratings
    are all objectives: a point is on the front unless another is at least as good in all of them."""
    pd = pytest.importorskip("pandas")
    from rt.offline.studies.report import pareto
    df = pd.DataFrame({"index": [0, 1, 2, 3, 4, 5, 6],
                       "battery_modules": [48, 60, 60, 72, 48, 60, 60],
                       "life_years": [5.0, 8.0, 7.0, 8.0, 9.0, 8.0, 8.0],
                       "shore_day_total_kwh": [900.0, 800.0, 800.0, 800.0, 950.0, 800.0, 800.0],
                       "charger_kw": [2760.0] * 5 + [1000.0, 2760.0],
                       "converter_kw": [600.0] * 6 + [300.0],
                       "feasible": [True, True, True, True, False, True, True]})
    # 2 is dominated by 1 (same size and shore, shorter life), 3 by 1 (bigger), 1 by 5 (a smaller charger)
    # and by 6 (less converter power); 4 infeasible
    assert pareto(df) == [0, 5, 6]
    # a day that ends short of charge no longer wins on shore energy: its deficit counts
    df2 = pd.DataFrame({"index": [0, 1], "battery_modules": [60, 60], "life_years": [5.0, 5.0],
                        "shore_day_kwh": [700.0, 800.0], "shore_day_total_kwh": [820.0, 800.0],
                        "charger_kw": [2760.0] * 2, "converter_kw": [600.0] * 2, "feasible": [True, True]})
    assert pareto(df2) == [1]


def test_failing_point_is_recorded():
    from rt.offline.studies.metrics import run_point
    base = {"profile": "LP1", "start": 0.0, "dt": 0.05, "dynamics": "prescribed", "damping": "revised",
            "charge": "profile", "soc0": 1.0, "record_s": 1.0, "crossings_per_day": 18,
            "schedule": {}, "until": 5.0}
    rec = run_point(base, {"berth_s": 10.0}, {"soc_min": 0.0, "soc_max": 1.0})
    assert rec["status"] == "error" and "berth_s 10 s is shorter" in rec["error"]


def test_optimize_bisection_finds_the_smallest_feasible_pack(tmp_path):
    """Bisection against a stand-in feasibility (n_parallel >= threshold, per damping): the smallest
    feasible value, each found in about log2(range) evaluations, shared through the point store."""
    from rt.offline.studies.optimize import optimize
    s = load_study(_study(tmp_path, "battery.n_parallel = [4, 40]\ndamping = ['revised', 'linear']"))
    need = {"revised": 17, "linear": 13}
    store, calls = {}, []

    def run_points(study, todo, client, progress=True):
        for _, key, p in todo:
            calls.append(p)
            store[key] = {"status": "ok", "point": p,
                          "metrics": {"feasible": p["battery.n_parallel"] >= need[p["damping"]]}}
        return 0
    rows = optimize(s, None, run_points, lambda out: dict(store), progress=False)
    assert {r["damping"]: r["n_parallel_min"] for r in rows} == need
    assert len(calls) <= 2 * (1 + math.ceil(math.log2(40 - 4 + 1)))
    n = len(calls)
    optimize(s, None, run_points, lambda out: dict(store), progress=False)
    assert len(calls) == n                                  # a rerun evaluates nothing new
    need["linear"] = 99
    store.clear()
    rows = optimize(s, None, run_points, lambda out: dict(store), progress=False)
    assert [r["n_parallel_min"] for r in rows if r["damping"] == "linear"] == [None]


def test_key_follows_the_input_files(tmp_path):
    """Editing an input file (here a parameter overlay) changes every key; rewriting it unchanged does not."""
    ov = tmp_path / "ov.toml"
    ov.write_text("[hotel]\np_mean = 12000.0\n")
    p = _study(tmp_path, "damping = ['linear']", base='profile = "LP1"\nparams = "ov.toml"')
    k0 = load_study(p).key({"damping": "linear"})
    ov.write_text("[hotel]\np_mean = 12000.0\n")
    assert load_study(p).key({"damping": "linear"}) == k0
    ov.write_text("[hotel]\np_mean = 13000.0\n")
    assert load_study(p).key({"damping": "linear"}) != k0


def test_replayed_log_as_base(tmp_path):
    """A bench-made DAQ log (the replay tests' writer) as the base: a bigger pack, a higher min SOC."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("_replay_helpers", Path(__file__).with_name("test_replay.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.write_log(tmp_path / "day.log", mod.frames(60.0))
    from rt.offline.studies.metrics import run_point
    p = tmp_path / "s.toml"
    p.write_text('[base]\nlog = "day.log"\n[axes]\nbattery.n_parallel = [10, 20]\n')
    s = load_study(p)
    assert s.base["dynamics"] == "1dof"           # no GPS track: the hull computes the speed
    a, b = (run_point(s.base, pt, s.constraints) for pt in s.points)
    assert a["status"] == b["status"] == "ok", (a.get("error"), b.get("error"))
    assert a["metrics"]["min_soc"] < b["metrics"]["min_soc"] < 1.0
    # the same energy leaves either pack, to within the difference in its losses
    assert a["metrics"]["e_batt_out_kwh"] == pytest.approx(b["metrics"]["e_batt_out_kwh"], rel=0.01)


# -- study numbers -----------------------------------------------------------------------------------
ENERGY_METRICS = ("e_prop_kwh", "e_crossing_prop_kwh", "e_crossing_prop_max_kwh", "e_batt_out_kwh",
                  "e_crossing_kwh", "e_crossing_max_kwh", "e_day_kwh", "shore_kwh", "shore_day_kwh",
                  "e_deficit_kwh", "shore_day_total_kwh")


@pytest.mark.slow
def test_fast_sweep_metrics_match_the_10ms_run_with_records_below_the_macro_step():
    """The end of LP1's transit, the manoeuvring and the berth with a rapid charge from SOC 0.6, recorded
    every 0.1 s (below the fast policy's 0.15 s macro step): every energy metric, the charging time and the
    converter utilisation of the fast point agree with the 10 ms point within the fast mode's 0.1 %
    criterion (docs/fast-day.md); the energies are integrals over the plant steps, not over records."""
    from rt.offline.studies.metrics import run_point
    base = {"profile": "LP1", "start": 1500.0, "dt": 0.01, "dynamics": "prescribed", "damping": "revised",
            "charge": "rapid", "soc0": 0.6, "record_s": 0.1, "crossings_per_day": 18}
    con = {"soc_min": 0.0, "soc_max": 1.0}
    ref = run_point(base, {}, con)["metrics"]
    fast = run_point({**base, "fast": True}, {}, con)["metrics"]
    assert ref["shore_kwh"] > 100.0 and ref["e_batt_out_kwh"] > 10.0        # the scenario charges and sails
    for k in ENERGY_METRICS + ("shore_connected_s", "conv_util_mean"):
        assert fast[k] == pytest.approx(ref[k], rel=1e-3, abs=1e-9), k


def test_energies_do_not_depend_on_the_record_interval():
    """The issue's case: LP1's first 300 s in fast mode at record_s 0.1 gave two thirds of the battery
    energy; now the normal step at record_s 1.0 and fast at record_s 0.1 agree (LP1 300 s: 19.18 kWh)."""
    from rt.offline.studies.metrics import run_point
    base = {"profile": "LP1", "start": 0.0, "dt": 0.05, "dynamics": "prescribed", "damping": "revised",
            "charge": "profile", "soc0": 1.0, "record_s": 1.0, "crossings_per_day": 18, "until": 300.0}
    con = {"soc_min": 0.0, "soc_max": 1.0}
    a = run_point(base, {}, con)["metrics"]
    b = run_point({**base, "fast": True, "record_s": 0.1}, {}, con)["metrics"]
    assert a["e_batt_out_kwh"] == pytest.approx(19.18, abs=0.05)
    for k in ("e_batt_out_kwh", "e_prop_kwh", "conv_util_mean"):
        assert b[k] == pytest.approx(a[k], rel=1e-3), k


def test_axis_at_the_base_value_is_the_same_point(tmp_path):
    """An axis that repeats the base value does not change any point's key: the points a study without
    that axis computed are reused."""
    s1 = load_study(_study(tmp_path, 'damping = ["revised", "linear"]'))
    s2 = load_study(_study(tmp_path, 'damping = ["revised", "linear"]\nbattery.n_parallel = [20]\n'
                                     '"charger.p_max" = [2.76e6]\nsoc0 = [1.0]'))
    assert [s1.key(p) for p in s1.points] == [s2.key(p) for p in s2.points]
    s3 = load_study(_study(tmp_path, 'damping = ["revised", "linear"]\nbattery.n_parallel = [19]'))
    assert not {s1.key(p) for p in s1.points} & {s3.key(p) for p in s3.points}


def test_a_run_counts_as_its_share_of_the_operating_day(tmp_path):
    """Cycle life and per-day figures: a run of N crossings is crossings_per_day / N runs of the day -
    one LP1 crossing 18, a 2-crossing schedule 9, the 18-crossing day 1; a crossings axis makes the
    schedule the day."""
    from rt.offline.studies.metrics import scenario
    base = {"profile": "LP1", "crossings_per_day": 18, "start": 0.0}
    assert scenario(base, {})[1] == 18.0
    assert scenario({**base, "schedule": {"crossings": 2, "berth_s": 600.0}}, {})[1] == 9.0
    assert scenario({**base, "profile": "day"}, {})[1] == 1.0
    assert scenario({**base, "schedule": {"berth_s": 600.0}}, {"crossings": 4})[1] == 1.0


def test_report_sentences_follow_the_checks_and_the_curve(tmp_path):
    """report.md states the checks the table has (the converter check as n_converters x p_rated plus
    unserved energy) and the cycle-life curve file the study names, each point with its source, and labels
    a point taken from the thesis as calibration by construction."""
    pd = pytest.importorskip("pandas")
    from rt.offline.studies.report import report_md
    curve = tmp_path / "maker.toml"
    curve.write_text('[[point]]\ndod = 0.1\ncycles = 50000\nsource = "cell maker datasheet X"\n'
                     '[[point]]\ndod = 1.0\ncycles = 4000\nsource = "cell maker datasheet X"\n')
    s = load_study(_study(tmp_path, 'damping = ["revised"]', base='profile = "LP1"\ncycle_life = "maker.toml"'))
    df = pd.DataFrame({"index": [0], "key": ["k"], "damping": ["revised"], "status": ["ok"], "error": [""],
                       "ok_soc_window": [True], "ok_converter": [True], "feasible": [True]})
    text = report_md(df, s, tmp_path, []).read_text()
    assert "converter.n_converters x converter.p_rated" in text and "unserved" in text
    assert "SOC within [" in text and "charger power" not in text           # only the checks the table has
    assert "maker.toml" in text and "50,000 cycles (cell maker datasheet X)" in text
    assert "30,000" not in text and "calibration by construction" not in text
    s2 = load_study(_study(tmp_path, 'damping = ["revised"]'))
    text2 = report_md(df, s2, tmp_path, []).read_text()
    assert "lto_cycle_life.toml" in text2 and "30,000 cycles (thesis ch. 8.1" in text2
    assert "calibration by construction" in text2


def test_study_constraint_soc_end_and_deficit_cost():
    """A day that ends short of charge pays its SOC deficit as shore energy; soc_end_min makes it a check."""
    from rt.offline.studies.metrics import _checks, _energies
    from plant.params import load
    p = load("klitsa")
    summary = {"tally": {"battery_discharge_kwh": {"1": 100.0}, "charging_s": 0.0,
                         "converter_abs_energy_kwh": 0.0, "time_s": 10.0},
               "soc": {"start": 1.0, "end": 0.8}, "charge_energy_kwh": 50.0, "crossings": []}
    e = _energies(summary, p, 2.0)
    assert e["e_deficit_kwh"] == pytest.approx(0.2 * 552.0) and e["shore_day_total_kwh"] == pytest.approx(2 * (50 + 110.4))
    m = {"min_soc": 0.5, "soc_end": 0.8, "p_charger_max_kw": 0.0, "i_charger_max_a": 0.0, "c_rate_dis_max": 0.0,
         "c_rate_chg_max": 0.0, "p_conv_max_kw": 0.0, "e_unserved_kwh": 0.0, "trips": 0}
    ok = _checks(m, summary, [1.0, 0.8], p, {"soc_min": 0.3, "soc_max": 1.0})
    assert "ok_recharged" not in ok and all(ok.values())
    ok = _checks(m, summary, [1.0, 0.8], p, {"soc_min": 0.3, "soc_max": 1.0, "soc_end_min": 0.9})
    assert ok["ok_recharged"] is False


@pytest.mark.slow
def test_smallest_pack_does_not_grow_with_charger_power(tmp_path):
    """--optimize on a 2-crossing day (LP1 out and back, 300 s berths, CC/CV charges, min SOC 0.45): the
    charge current follows the pack (5C of its own capacity), so the 2.76 MW charger needs no bigger pack
    than the 1 MW one. With the old fixed 5000 A the small packs took 7-14C and tripped."""
    from rt.offline.studies.metrics import run_point
    from rt.offline.studies.optimize import optimize
    p = _study(tmp_path, 'battery.n_parallel = [4, 12]\n"charger.p_max" = [1.0e6, 2.76e6]',
               base='profile = "LP1"\nfast = true\ncharge = "full"\n[base.schedule]\ncrossings = 2\nberth_s = 300',
               extra="[constraints]\nsoc_min = 0.45\n")
    s = load_study(p)
    store = {}

    def run_points(study, todo, client, progress=True):
        for _, key, pt in todo:
            store[key] = {"point": pt, **run_point(study.base, pt, study.constraints, study.days_per_year)}
        return 0
    rows = optimize(s, None, run_points, lambda out: dict(store), progress=False)
    n_min = {r["charger.p_max"]: r["n_parallel_min"] for r in rows}
    assert None not in n_min.values() and 4 < n_min[1.0e6] < 12, n_min
    assert n_min[2.76e6] <= n_min[1.0e6], n_min
    for rec in store.values():
        m = rec["metrics"]
        assert m["c_rate_chg_max"] <= 5.0 * 1.01 and m["trips"] == 0, rec["point"]
