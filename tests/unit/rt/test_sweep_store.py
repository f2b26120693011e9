"""The sweep's point store (rt/offline/studies/cluster.py): every record carries a digest of its content
and key, checked on load; an edited, torn, empty, foreign or unreadable record is not used - its point is
computed again and the record counted in the report.

The points are computed in this process (metrics.run_point, the function the Dask workers run) and the
cluster is replaced by an in-process runner: what is tested is the store and `beips sweep`'s handling of
it, not Dask (tests/integration/test_sweep_dask.py runs the cluster). Validation: a recomputed row shows
its own pack - modules x module energy (thesis Tables 18, 19: 6 x 3 x 9.2 = 165.6 kWh for 6 strings,
not the 18-string pack's 496.8 kWh) - and the smaller pack the deeper SOC drop.
"""
from __future__ import annotations

import json

import pytest

from plant.params import load
from rt.cli import main
from rt.offline.studies import cluster
from rt.offline.studies.metrics import run_point
from rt.offline.studies.study import load_study

STUDY = """\
[study]
name = "store-test"
[base]
profile = "LP1"
start = 200
until = 20
dt = 0.05
soc0 = 0.6
[axes]
battery.n_parallel = [6, 18]
"""
P = load("klitsa")


def _pack_kwh(n_parallel: int) -> float:
    return n_parallel * P.battery.n_series * P.battery.module_energy_kWh      # thesis Tables 18, 19


@pytest.fixture(scope="module")
def computed(tmp_path_factory):
    """The study, and each point's record as the workers would return it (computed once)."""
    d = tmp_path_factory.mktemp("study")
    (d / "study.toml").write_text(STUDY)
    study = load_study(d / "study.toml")
    recs = {}
    for i, pt in enumerate(study.points):
        rec = run_point(study.base, pt, study.constraints, study.days_per_year)
        assert rec["status"] == "ok", rec
        recs[study.key(pt)] = {"key": study.key(pt), "index": i, "point": pt, **rec}
    return study, recs


def _fresh_store(study, recs, out):
    for key, rec in recs.items():
        cluster.save_point(out, key, rec)
    return {rec["point"]["battery.n_parallel"]: cluster.store_dir(out) / f"{key}.json" for key, rec in recs.items()}


def test_stored_records_carry_their_digest_and_load_back(computed, tmp_path):
    study, recs = computed
    files = _fresh_store(study, recs, tmp_path)
    done = cluster.load_done(tmp_path, key_of=study.key)
    assert set(done) == set(recs) and done.bad == []
    rec = json.loads(files[6].read_text())
    assert rec["digest"] == cluster.record_digest(rec) and len(rec["digest"]) == 64


def _edit(path, fn):
    rec = json.loads(path.read_text())
    path.write_text(json.dumps(fn(rec)))


TAMPER = {
    "edited min_soc": (lambda f, other: _edit(f, lambda r: {**r, "metrics": {**r["metrics"], "min_soc": 0.99}}),
                       "digest does not match"),
    "another point's record": (lambda f, other: f.write_text(other.read_text()), "the record of key"),
    "empty object": (lambda f, other: f.write_text("{}"), "no digest"),
    "a list": (lambda f, other: f.write_text("[]"), "not a record but list"),
    "torn": (lambda f, other: f.write_text(f.read_text()[:100]), "not valid JSON"),
    "no digest (older store)": (lambda f, other: _edit(f, lambda r: {k: v for k, v in r.items() if k != "digest"}),
                                "no digest"),
    "deep": (lambda f, other: f.write_text("[" * 100_000 + "]" * 100_000), "nested deeper"),
    "a directory": (lambda f, other: (f.unlink(), f.mkdir()), "a directory"),
    "not UTF-8": (lambda f, other: f.write_bytes(b'{"key": "\xff"}'), "not UTF-8"),
    "status removed, digest redone": (lambda f, other: _edit(f, lambda r: {
        **{k: v for k, v in r.items() if k != "status"},
        "digest": cluster.record_digest({k: v for k, v in r.items() if k not in ("status", "digest")})}),
        "no status"),
}


@pytest.mark.parametrize("name", TAMPER)
def test_a_bad_record_is_not_used_and_is_counted(computed, tmp_path, name):
    study, recs = computed
    files = _fresh_store(study, recs, tmp_path)
    make, why = TAMPER[name]
    make(files[6], files[18])
    done = cluster.load_done(tmp_path, key_of=study.key)
    assert study.key({"battery.n_parallel": 6}) not in done and study.key({"battery.n_parallel": 18}) in done
    assert len(done.bad) == 1 and done.bad[0][0] == files[6].name and why in done.bad[0][1], done.bad


def test_beips_sweep_recomputes_a_bad_record_and_reports_it(computed, tmp_path, monkeypatch, capsys):
    """The issue's case: the 18-string record copied under the 6-string key made the 6-string row show
    496.8 kWh. Now the rerun computes the 6-string point again, its row shows its own pack, and both the
    terminal and report.md count the bad record; exit status 0."""
    study, recs = computed
    out = tmp_path / "out"
    files = _fresh_store(study, recs, out)
    files[6].write_text(files[18].read_text())
    ran = []

    def run_points(st, todo, client, progress=True):          # the cluster, in this process
        for idx, key, point in todo:
            ran.append(point)
            cluster.save_point(st.out, key, {"key": key, "index": idx, "point": point,
                                             **run_point(st.base, point, st.constraints, st.days_per_year)})
        return 0
    monkeypatch.setattr(cluster, "open_client", lambda *a, **k: (type("C", (), {"close": lambda self: None})(), None))
    monkeypatch.setattr(cluster, "run_points", run_points)
    rc = main(["sweep", str(study.path), "--out", str(out), "--no-progress"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert ran == [{"battery.n_parallel": 6}]
    assert "1 stored record(s) failed their check and are computed again" in cap.err
    assert "1 stored record(s) failed their check and were computed again" in cap.out
    assert "1 stored point record(s) failed their check" in (out / "report.md").read_text()
    import pandas as pd
    df = pd.read_csv(out / "results.csv").set_index("battery.n_parallel")
    assert df.loc[6, "battery_kwh"] == pytest.approx(_pack_kwh(6)) and df.loc[18, "battery_kwh"] == pytest.approx(_pack_kwh(18))
    assert df.loc[6, "min_soc"] < df.loc[18, "min_soc"]                 # the smaller pack drops deeper
    assert cluster.load_done(out, key_of=study.key).bad == []            # stored again, verified
