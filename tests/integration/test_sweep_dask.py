"""`beips sweep` on Dask: a 3 x 3 x 2 study (battery strings x charger power x damping) on a local cluster
of one worker and on a separately started `dask scheduler` + two `dask worker` processes (loopback only,
no dashboards) gives identical tables (so also independent of the worker count and completion order); killed with SIGKILL halfway, a rerun recomputes only the missing points and ends
with the same table. The table's physics is checked too: min SOC rises with the strings, the shore
energy stays within the charger rating x the shore-connected time and rises with the charger power.

Base scenario: LP1 from 1595 s for 115 s (end of manoeuvring, arrival at 1607 s, shore connection at
1637 s: about 70 s of charge at soc0 0.6, CC on the charger's power limit)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("dask.distributed")
pytest.importorskip("rainflow")
pd = pytest.importorskip("pandas")

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
STUDY = """\
[study]
name = "sweep-test"
[base]
profile = "LP1"
start = 1595
until = 115
dt = 0.05
soc0 = 0.6
[axes]
battery.n_parallel = [16, 20, 24]
"charger.p_max" = [1.0e6, 2.0e6, 2.76e6]
damping = ["revised", "linear"]
"""
ENV = {**os.environ, "CI": "true", "PYTHONUNBUFFERED": "1"}


def _sweep(study, out, *extra, timeout=150):
    return subprocess.run([str(BIN / "beips"), "sweep", str(study), "--out", str(out), "--no-progress", *extra],
                          capture_output=True, text=True, timeout=timeout, cwd=REPO, env=ENV)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    p = d / "study.toml"
    p.write_text(STUDY)
    return p


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """A `dask scheduler` and two single-threaded `dask worker` processes on 127.0.0.1."""
    d = tmp_path_factory.mktemp("dask")
    sf = d / "scheduler.json"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sf)],
                              stdout=open(d / "scheduler.log", "w"), stderr=subprocess.STDOUT, cwd=d, env=ENV)]
    try:
        t0 = time.monotonic()
        while not sf.exists() and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        assert sf.exists(), "dask scheduler did not start"
        time.sleep(0.3)
        addr = json.loads(sf.read_text())["address"]
        assert addr.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(subprocess.Popen([str(BIN / "dask"), "worker", addr, "--host", "127.0.0.1",
                                           "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                                          stdout=open(d / "worker.log", "a"), stderr=subprocess.STDOUT, cwd=d, env=ENV))
        from dask.distributed import Client
        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(2, timeout=180)
        yield addr
    finally:
        for group in (procs[1:], procs[:1]):           # the workers first, then the scheduler
            for p in group:
                p.terminate()
            for p in group:
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


@pytest.fixture(scope="module")
def local_table(study, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    r = _sweep(study, out, "--workers", "1")
    assert r.returncode == 0, r.stderr[-2000:]
    return pd.read_parquet(out / "results.parquet"), out


def test_local_cluster_physics(local_table):
    df, out = local_table
    assert len(df) == 18 and (df["status"] == "ok").all()
    assert (out / "report.md").exists() and (out / "results.csv").exists()
    for (pmax, damping), g in df.groupby(["charger.p_max", "damping"]):
        g = g.sort_values("battery.n_parallel")
        assert g["min_soc"].is_monotonic_increasing and g["min_soc"].iloc[-1] > g["min_soc"].iloc[0]
        # a larger pack sees a lower C-rate for the same charger
        assert g["c_rate_chg_max"].is_monotonic_decreasing
    # shore energy: within charger rating x shore-connected time, and rising with the rating
    cap_kwh = df["charger.p_max"] / 1e3 * df["shore_connected_s"] / 3600.0
    assert (df["shore_kwh"] <= cap_kwh * 1.01).all() and (df["shore_kwh"] > 0).all()
    for (n, damping), g in df.groupby(["battery.n_parallel", "damping"]):
        g = g.sort_values("charger.p_max")
        assert g["shore_kwh"].is_monotonic_increasing
        assert (g["p_charger_max_kw"] <= g["charger.p_max"] / 1e3 * 1.001).all()
    assert df["feasible"].all()


def test_external_scheduler_identical(local_table, study, scheduler, tmp_path):
    r = _sweep(study, tmp_path / "ext", "--scheduler", scheduler)
    assert r.returncode == 0, r.stderr[-2000:]
    ext = pd.read_parquet(tmp_path / "ext" / "results.parquet")
    pd.testing.assert_frame_equal(local_table[0], ext, check_exact=True)
    assert (tmp_path / "ext" / "results.csv").read_bytes() == (local_table[1] / "results.csv").read_bytes()


def test_resume_after_sigkill(local_table, study, scheduler, tmp_path):
    out = tmp_path / "resume"
    pts = out / "points"
    p = subprocess.Popen([str(BIN / "beips"), "sweep", str(study), "--out", str(out), "--no-progress",
                          "--scheduler", scheduler], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         cwd=REPO, env=ENV)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and p.poll() is None:
        if pts.is_dir() and len(list(pts.glob("*.json"))) >= 5:
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    assert p.wait(timeout=10) == -signal.SIGKILL, "the sweep ended before it could be killed"
    first = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in pts.glob("*.json")}
    assert 5 <= len(first) < 18
    r = _sweep(study, out, "--scheduler", scheduler)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"{len(first)} already done, {18 - len(first)} to run" in r.stderr
    after = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in pts.glob("*.json")}
    assert len(after) == 18
    assert all(after[k] == v for k, v in first.items()), "a stored point was recomputed"
    pd.testing.assert_frame_equal(local_table[0], pd.read_parquet(out / "results.parquet"), check_exact=True)
