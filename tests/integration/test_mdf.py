"""ASAM MDF4: a run recorded with `--formats ...,mf4` opens in asammdf with every frame, and `beips export
--mdf` gives every DBC signal of the frames sent, with its DBC unit (issue: virtual ECUs, MDF4)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import cantools
import pytest

import dbc

asammdf = pytest.importorskip("asammdf")
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def record(tmp_path_factory, short_profile):
    rec = tmp_path_factory.mktemp("mdf") / "rec"
    r = subprocess.run([sys.executable, "-m", "rt.cli", "run", "--profile", str(short_profile), "--until", "3",
                        "--no-telemetry", "--no-progress", "--record", str(rec), "--formats", "blf,log,mf4,asc"],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return rec


def test_the_mf4_recording_has_every_frame(record):
    log = list(can.LogReader(str(record / "can.log")))
    mf4 = list(can.LogReader(str(record / "can.mf4")))       # python-can's MF4 reader (asammdf underneath)
    asc = list(can.LogReader(str(record / "can.asc")))
    assert len(log) > 1000 and len(mf4) == len(log) == len(asc)
    assert [(m.arbitration_id, bytes(m.data)) for m in mf4] == [(m.arbitration_id, bytes(m.data)) for m in log]
    with asammdf.MDF(str(record / "can.mf4")) as m:             # and asammdf opens it as bus logging
        assert any("CAN_DataFrame" in name for name in m.channels_db)


def test_decoded_mdf_has_every_signal_with_its_unit(record, tmp_path):
    out = tmp_path / "decoded.mf4"
    r = subprocess.run([sys.executable, "-m", "rt.cli", "export", "--mdf", str(out), str(record)], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    sent = {m.arbitration_id for m in can.LogReader(str(record / "can.log"))}
    db = cantools.database.Database()
    for p in dbc.paths():
        db.add_dbc_file(str(p))
    with asammdf.MDF(str(out)) as m:
        for msg in db.messages:
            if msg.frame_id not in sent:
                continue
            for s in msg.signals:
                name = f"{msg.name}.{s.name}"
                assert name in m.channels_db, name
                assert (m.get(name).unit or "") == (s.unit or ""), name


def test_export_of_a_directory_without_a_log_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rt.cli", "export", "--mdf", str(tmp_path / "x.mf4"), str(tmp_path)],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("beips export:") and r.stderr.count("\n") == 1
