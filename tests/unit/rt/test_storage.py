"""The record under storage faults (issue 29, item 2) and a record directory used twice (item 1), in this
process: a full file system is a small tmpfs (tests/helpers_storage.py; root only, never the real disk).

- a write that does not fit is cut back: the file ends with the last whole piece, python-can reads every CAN
  log to its end, and the error is one line naming the file and the error;
- a summary keeps its room from the start and is written on a full disk;
- a record directory deleted while the files are open is put back with what they held;
- a torn tail left by a kill is cut off so that python-can reads the file to the end, BLF included, and a BLF
  cut off without its writer's close keeps its start time (the CAN log's epoch);
- a directory holding a previous record is refused unless --overwrite, which clears it (only a record).
"""
from __future__ import annotations

import errno
import json
import shutil

import can
import pytest

from helpers_storage import fill, small_disk
from rt.base.check import ConfigError
from rt.base.storage import PieceFile, ReservedFile, StorageError, prepare_record_dir, restore_vanished
from rt.bus.recorder import CanRecorder, rebuild_mf4, trim_torn_tail

EPOCH = 1797000000.0


def _frame(k: int) -> can.Message:
    return can.Message(arbitration_id=0x100 + k % 7, data=bytes([k & 0xFF] * 8), is_extended_id=False)


def test_a_piece_that_does_not_fit_is_cut_back_and_named(tmp_path):
    with small_disk(tmp_path / "disk", kb=64) as d:
        f = PieceFile(d / "can.log")
        lines = 0
        with pytest.raises(StorageError) as e:
            while True:
                for _ in range(50):
                    f.write(f"({lines:012d}.000000) bench 123#0011223344556677\n")
                    lines += 1
                f.commit()
        kept = (d / "can.log").read_bytes()
    assert e.value.errno == errno.ENOSPC and str(d / "can.log") in str(e.value) and "\n" not in str(e.value)
    assert kept.endswith(b"\n") and len(kept) % 50 == 0 and 0 < len(kept) // 50 < lines   # whole pieces only
    assert kept.count(b"\n") == len(kept.splitlines())


def test_the_recorder_on_a_full_disk_leaves_logs_python_can_reads_to_the_end(tmp_path):
    with small_disk(tmp_path / "disk", kb=96) as d:
        rec = CanRecorder(d / "rec", canonical=True, flush_every_s=1e9, epoch=EPOCH)
        k = 0
        with pytest.raises(StorageError) as e:
            while True:
                for _ in range(200):
                    rec.write(_frame(k), sim_time=k * 0.01)
                    rec.end_step()
                    k += 1
                rec.flush()
        rec.close()                                  # after the error: quiet, nothing more written
        log = list(can.LogReader(str(d / "rec" / "can.log")))
        blf = list(can.BLFReader(str(d / "rec" / "can.blf")))
    assert rec.error is e.value and e.value.errno == errno.ENOSPC
    assert e.value.path.endswith(("can.log", "can.blf"))
    assert len(log) % 200 == 0 and 0 < len(log) < k          # the flushes before the failing one, whole
    assert [bytes(m.data) for m in log] == [bytes(_frame(i).data) for i in range(len(log))]
    assert len(blf) in (len(log), len(log) + 200, len(log) - 200) and blf
    assert blf[0].timestamp == pytest.approx(EPOCH, abs=1e-3) == log[0].timestamp


def test_a_summary_keeps_its_room_and_is_written_on_a_full_disk(tmp_path):
    with small_disk(tmp_path / "disk", kb=256) as d:
        r = ReservedFile(d / "summary.json", {"exit": "incomplete"})
        assert json.loads((d / "summary.json").read_text()) == {"exit": "incomplete"}
        fill(d)
        with pytest.raises(OSError):
            (d / "other.json").write_text("x" * 10000)            # the disk is full
        final = {"exit": "storage error", "faults": {"log": [f"t={i} something happened" for i in range(500)]}}
        r.write_json(final)
        r.close()
        assert json.loads((d / "summary.json").read_text()) == final


def test_a_deleted_record_directory_is_put_back_with_what_was_written(tmp_path):
    rec = CanRecorder(tmp_path / "rec", canonical=True, flush_every_s=1e9, epoch=EPOCH)
    for k in range(300):
        rec.write(_frame(k), sim_time=k * 0.01)
        rec.end_step()
    rec.flush()
    side = open(tmp_path / "rec" / "ctrl.log", "ab")                 # a node's log the launcher holds
    side.write(b"a line of the controller\n")
    side.flush()
    shutil.rmtree(tmp_path / "rec")
    rec.write(_frame(300), sim_time=3.0)
    rec.end_step()
    with pytest.raises(StorageError, match="deleted while the run wrote it"):
        rec.flush()
    assert restore_vanished(side.fileno(), tmp_path / "rec" / "ctrl.log")
    side.close()
    assert len(list(can.LogReader(str(tmp_path / "rec" / "can.log")))) == 300
    assert len(list(can.BLFReader(str(tmp_path / "rec" / "can.blf")))) == 300
    assert (tmp_path / "rec" / "ctrl.log").read_bytes() == b"a line of the controller\n"


def test_a_reserved_summary_whose_directory_vanished_is_written_anew(tmp_path):
    (tmp_path / "rec").mkdir()
    r = ReservedFile(tmp_path / "rec" / "summary.json", {"exit": "incomplete"})
    shutil.rmtree(tmp_path / "rec")
    r.write_json({"exit": "storage error"})
    assert json.loads((tmp_path / "rec" / "summary.json").read_text()) == {"exit": "storage error"}


def test_a_killed_writers_torn_tail_is_cut_and_the_blf_keeps_its_epoch(tmp_path):
    """What a SIGKILL leaves: no close (the BLF header was only written at the flushes), and half a line /
    half an object after the last whole one."""
    rec = CanRecorder(tmp_path, canonical=True, flush_every_s=1e9, epoch=EPOCH)
    for k in range(500):
        rec.write(_frame(k), sim_time=k * 0.01)
        rec.end_step()
    rec.flush()                                     # ... and the process dies here: no close()
    with open(tmp_path / "can.log", "ab") as f:
        f.write(b"(1797000005.000000) bench 12")
    with open(tmp_path / "can.blf", "ab") as f:
        f.write(b"LOBJ\x10\x00")
    with pytest.raises(Exception):
        list(can.LogReader(str(tmp_path / "can.log")))
    assert sorted(trim_torn_tail(tmp_path)) == ["can.blf", "can.log"]
    log = list(can.LogReader(str(tmp_path / "can.log")))
    blf = list(can.BLFReader(str(tmp_path / "can.blf")))
    assert len(log) == len(blf) == 500
    assert [round(m.timestamp, 3) for m in blf] == [round(m.timestamp, 3) for m in log]
    assert blf[0].timestamp == pytest.approx(EPOCH)                  # not 0: the header has the start
    assert trim_torn_tail(tmp_path) == []                            # whole files are left alone


def test_a_previous_record_is_refused_unless_overwrite_clears_it(tmp_path):
    rec = tmp_path / "rec"
    prepare_record_dir(rec, overwrite=False)                         # new: fine
    (rec / "summary.json").write_text("{}")
    (rec / "can.log").write_text("")
    (rec / "old").mkdir()
    with pytest.raises(ConfigError, match="holds a previous record.*--overwrite"):
        prepare_record_dir(rec, overwrite=False)
    prepare_record_dir(rec, overwrite=True)
    assert list(rec.iterdir()) == []
    # the plant looks only for its own files: the launcher's are not a previous record
    (rec / "summary.json").write_text("{}")
    prepare_record_dir(rec, overwrite=False, names=("can.log", "plant_summary.json"))
    (rec / "can.log").write_text("")
    with pytest.raises(ConfigError, match="can.log"):
        prepare_record_dir(rec, overwrite=False, names=("can.log", "plant_summary.json"))
    prepare_record_dir(rec, overwrite=True, names=("can.log", "plant_summary.json"))
    assert [p.name for p in rec.iterdir()] == ["summary.json"]


def test_overwrite_never_empties_a_directory_that_is_not_a_record(tmp_path):
    mine = tmp_path / "my_notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(ConfigError, match="not a record directory"):
        prepare_record_dir(mine, overwrite=True)
    assert (mine / "thesis.tex").read_text() == "precious"


def test_mdf4_appears_only_when_complete_and_is_made_again_from_can_log(tmp_path):
    """MDF4 is written at the close: before it the file does not exist (a kill leaves no half file), and the
    launcher makes it from can.log for a plant that could not close it."""
    pytest.importorskip("asammdf")
    rec = CanRecorder(tmp_path, canonical=True, flush_every_s=1e9, epoch=EPOCH, formats=("log", "mf4"))
    for k in range(300):
        rec.write(_frame(k), sim_time=k * 0.01)
        rec.end_step()
    rec.flush()
    assert not (tmp_path / "can.mf4").exists()          # ... and the plant is killed here
    assert rebuild_mf4(tmp_path) == "can.log"
    log = list(can.LogReader(str(tmp_path / "can.log")))
    mf4 = list(can.LogReader(str(tmp_path / "can.mf4")))
    assert [(m.arbitration_id, bytes(m.data)) for m in mf4] == [(m.arbitration_id, bytes(m.data)) for m in log]
    assert [round(m.timestamp, 5) for m in mf4] == [round(m.timestamp, 5) for m in log]
    assert rebuild_mf4(tmp_path) is None                  # a whole one is left alone
