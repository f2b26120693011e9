"""`beips validate --quick` (rt/offline/validate.py, rt/offline/checks.py): the report a reviewer reads has every
model check with its source and status, the LP1-LP3 energies against both Table 34 columns with the
calibrated / validated marks, and its figures; the command line rejects bad options.

The quick variant runs the load profiles at a 50 ms step (about a minute of CPU with the other checks)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
STATUSES = {"validated", "calibrated", "identity", "choice", "plausibility"}
COLS = ("check", "model", "reference", "source", "status", "result", "tolerance", "note")
pytestmark = pytest.mark.subprocess           # `beips validate` runs as a process


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "rt.cli", "validate", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=1800)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate")
    r = _cli("--quick", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    text = (out / "report.md").read_text()
    rows = []
    for line in text.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) == len(COLS) and cells[0] not in ("check", "---"):
            rows.append(dict(zip(COLS, cells)))
    t34 = [dict(zip(("lp", "phase", "model", "revised", "err_rev", "exp", "err_exp", "thesis_err", "bar", "status"),
                    [c.strip() for c in line.split("|")[1:-1]]))
           for line in text.splitlines() if re.match(r"\| LP[123] \| (transit|manoeuvring|berth) \|", line)]
    return out, text, rows, t34, r.stdout


def test_every_row_has_a_source_and_a_status(report):
    _, _, rows, _, stdout = report
    assert len(rows) > 50
    for r in rows:
        assert r["source"] and r["source"] != "-", r
        assert r["status"] in STATUSES, r
        assert r["result"] in ("ok", "-"), r                      # nothing outside its tolerance
        if r["result"] != "-":                                    # a tolerance says where it comes from
            assert r["tolerance"] not in ("", "-"), r
            assert (r["status"] == "plausibility") == r["tolerance"].startswith("plausibility"), r
    assert "checks (" in stdout and "report.md" in stdout


def test_wide_battery_tolerances_are_plausibility_checks(report):
    """The 5C cut-off SOC (0.86 against the thesis' 0.92) and the SOC restored pass only a judged +-0.10:
    plausibility, not validation; the 17 % and the 8 minutes are held to the precision the thesis states."""
    rows = report[2]
    claim = [r for r in rows if "against the thesis' claim" in r["check"] or "SOC restored" in r["check"]]
    assert len(claim) == 2 and all(r["status"] == "plausibility" for r in claim), claim
    fig = [r for r in rows if "against the thesis' figure" in r["check"]][0]
    assert fig["status"] == "validated" and "0.005" in fig["tolerance"]
    t8 = [r for r in rows if "time to the cut-off" in r["check"]][0]
    assert t8["status"] == "validated" and "0.5 min" in t8["tolerance"]


@pytest.mark.parametrize("needle, source", [
    ("1C (1000 A) discharge", "Table 19"),
    ("against the thesis' figure", "Fig. 90"),
    ("cut-off SOC", "Table 15"),
    ("against the thesis' claim", "92%"),
    ("CC current range above 552 V", "Table 29"),
    ("MTPA table vs closed form", "PARAMETERS.md s.4"),
    ("Table 27 maximum line current", "Tables 26-27"),
    ("field-weakening onset at 1500 N m", "433 V"),
    ("transit high", "Table 24"),
    ("berth low", "Table 24"),
    ("bare-hull resistance", "Table 13"),
    ("14 first-quadrant data points", "Table 13"),
    ("oblique-flow CFD points", "Table 5"),
    ("low J: KT", "Table 5"),
    ("energy balance", "energy conservation"),
    ("step size", "step-size"),
    ("misbehaving controller", "batt_soc"),
    ("LP1 start", "flying start"),
    ("time in the drive overload region", "I_cont"),
    ("berth charge", "ch. 7.2.2"),
])
def test_expected_checks_present(report, needle, source):
    rows = report[2]
    hits = [r for r in rows if needle in r["check"]]
    assert hits, needle
    assert any(source in r["source"] or source in r["reference"] for r in hits), (needle, hits)


def test_table34_both_columns_with_calibration_marked(report):
    _, _, rows, t34, _ = report
    assert {(d["lp"], d["phase"]) for d in t34} == {(lp, ph) for lp in ("LP1", "LP2", "LP3")
                                                     for ph in ("transit", "manoeuvring", "berth")}
    # thesis Table 34 figures (kWh) in both columns, the thesis' own revised-model error beside ours
    exp = {("LP1", "transit"): "72.5", ("LP2", "manoeuvring"): "4.6", ("LP3", "berth"): "5.1"}
    rev = {("LP1", "transit"): "78.1", ("LP2", "manoeuvring"): "3.9", ("LP3", "berth"): "5.5"}
    err = {("LP1", "transit"): "7.7 %", ("LP2", "manoeuvring"): "16.1 %", ("LP3", "berth"): "7.8 %"}
    for d in t34:
        k = (d["lp"], d["phase"])
        if k in exp:
            assert d["exp"] == exp[k] and d["revised"] == rev[k] and d["thesis_err"] == err[k], d
        # the profiles were tuned to the revised-damping column in transit and manoeuvring: calibration
        assert d["status"] == ("validated" if d["phase"] == "berth" else "calibrated"), d
    # the row list carries both comparisons per profile and phase, with the same marks
    for lp in ("LP1", "LP2", "LP3"):
        for ph in ("transit", "manoeuvring", "berth"):
            both = [r for r in rows if r["check"].startswith(f"{lp} {ph}:")]
            assert len(both) == 2 and {"revised" in r["check"] or "experiment" in r["check"] for r in both} == {True}
            assert all(r["status"] == ("validated" if ph == "berth" else "calibrated") for r in both)


def test_figures_written(report):
    pytest.importorskip("matplotlib")
    out, text, _, _, _ = report
    for name in ("battery", "drive", "thruster", "hull", "table34"):
        f = out / f"{name}.png"
        assert f.exists() and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f"({name}.png)" in text


@pytest.mark.subprocess
def test_bad_option_exit_2(tmp_path):
    r = _cli("--bogus")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    f = tmp_path / "file"
    f.write_text("x")
    r = _cli("--quick", "--out", str(f))
    assert r.returncode == 2 and "not a directory" in r.stderr and "Traceback" not in r.stderr
