"""ASAM MDF4: a run recorded with `--formats ...,mf4` opens in asammdf with every frame, and `beips export
--mdf` gives every DBC signal of the frames sent, with its DBC unit and value table, under a unique name
`Message.Signal`, on a time axis whose 0 is the run's start - from can.mf4 and from a BLF or candump log
alike (issues: virtual ECUs, MDF4; 27 item 5). The launcher's record line names every file of the record."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

import dbc

asammdf = pytest.importorskip("asammdf")
REPO = Path(__file__).resolve().parents[2]


_RUN = {}


@pytest.fixture(scope="module")
def record(tmp_path_factory, short_profile):
    rec = tmp_path_factory.mktemp("mdf") / "rec"
    r = subprocess.run([sys.executable, "-m", "rt.cli", "run", "--profile", str(short_profile), "--until", "3",
                        "--no-telemetry", "--no-progress", "--rt-priority", "0", "--record", str(rec), "--formats",
                        "blf,log,mf4,asc"],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    _RUN["stdout"] = r.stdout
    return rec


def _export(src: Path, out: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "rt.cli", "export", "--mdf", str(out), str(src)], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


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


@pytest.mark.parametrize("source", ["can.mf4", "can.blf", "can.log"])
def test_decoded_names_are_unique_and_time_0_is_the_runs_start(record, tmp_path, source):
    """Lockstep: sim time 0 is the run's start, so each sample's time equals the SimClock.SimTime it carries
    (an independent clock: the plant's step counter), from whichever log the export reads."""
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(record / source, src / source)
    out = tmp_path / "decoded.mf4"
    _export(src, out)
    epoch = next(iter(can.LogReader(str(record / "can.log")))).timestamp
    with asammdf.MDF(str(out)) as m:
        assert [n for n, where in m.channels_db.items() if len(where) > 1] == []
        assert m.header.start_time.timestamp() == pytest.approx(epoch, abs=1e-3)
        clock = m.get("SimClock.SimTime")
        assert clock.timestamps[0] == pytest.approx(0.0, abs=1e-6)
        np.testing.assert_allclose(clock.timestamps, clock.samples, atol=2e-6)
        speed = m.get("Drv1_Status.Speed")                 # no "Multiple occurrences" of a bare `Speed`
        assert speed.unit == "rpm" and len(speed.samples) == len(clock.samples)
        mode = m.get("Drv1_Cmd.Mode")                      # the DBC's value table, as text
        names = {str(v) for v in _choices("Drv1_Cmd", "Mode").values()}
        assert mode.samples.size and {x.decode() for x in mode.samples} <= names


def _choices(message: str, signal: str) -> dict:
    db = cantools.database.Database()
    for p in dbc.paths():
        db.add_dbc_file(str(p))
    return db.get_message_by_name(message).get_signal_by_name(signal).choices


def test_the_mf4_bus_log_starts_at_the_runs_start(record):
    epoch = next(iter(can.LogReader(str(record / "can.log")))).timestamp
    with asammdf.MDF(str(record / "can.mf4")) as m:
        assert m.header.start_time.timestamp() == pytest.approx(epoch, abs=1e-3)
        assert m.get("CAN_DataFrame.ID").timestamps[0] == pytest.approx(0.0, abs=1e-6)
    asc = next(iter(can.ASCReader(str(record / "can.asc"), relative_timestamp=False)))
    assert asc.timestamp == pytest.approx(epoch, abs=1e-3)


def test_the_record_line_names_every_file_and_the_log_what_the_docs_say(record):
    line = next(ln for ln in _RUN["stdout"].splitlines() if ln.startswith("[launcher] record "))
    files = sorted(p.name for p in record.iterdir() if p.is_file())
    assert line.split(": ", 1)[1].split(", ") == files
    assert {"can.asc", "can.mf4", "can.blf", "can.log", "summary.json", "plant_summary.json"} <= set(files)
    # what the log leaves out is what docs/running.md lists: the join handshake
    db = cantools.database.Database()
    for p in dbc.paths():
        db.add_dbc_file(str(p))
    logged = {db.get_message_by_frame_id(m.arbitration_id).name for m in can.LogReader(str(record / "can.log"))}
    left_out = {m.name for m in db.messages if m.name.endswith("_Hello") or m.name == "Plant_Sync"}
    assert not logged & left_out
    docs = (REPO / "docs" / "running.md").read_text()
    assert all(f"`{n}`" in docs for n in ("Plant_Sync", "<Node>_Hello"))
