"""The record is the truth (issue 29, item 1), in this process: the plant's `exit` comes from what happened (an
unhandled exception is "crashed" with its message, a storage error "storage error" naming the file); a
string fault the pack cannot take is refused - at injection, in a scenario, or when it would activate - and
never crashes the plant; a record directory holding a previous record is refused before anything starts; a
real-time CAN log has one time base (the wall clock for every frame, sim time in the side file); the MDF4
and ASC files start at the first frame (the run's start); a plant outliving its launcher completes the
launcher's summary.json."""
from __future__ import annotations

import json
import re
import signal
import time
from datetime import datetime

import can
import pytest

from rt import cli
from rt.base.storage import ReservedFile, StorageError
from rt.bus.recorder import CanRecorder
from rt.faults import FaultInjector, FaultSpecError
from rt.nodes.plant.node import PlantNode

EPOCH = 1797000000.0


@pytest.fixture
def handlers():
    """`beips plant` installs SIGTERM/SIGINT handlers in this process: put pytest's back."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in old.items():
        signal.signal(s, h)


def _plant(tmp_path, *extra):
    return cli.main(["plant", "--bus", f"virtual:truth{time.monotonic_ns()}", "--record", str(tmp_path / "rec"),
                     "--until", "1", "--no-progress", "--no-summary", *extra])


def test_an_unhandled_exception_is_crashed_with_its_message(tmp_path, monkeypatch, capsys, handlers):
    def boom(self, *a, **k):
        raise ValueError("battery: need at least one parallel string, got -18")
    monkeypatch.setattr(PlantNode, "run", boom)
    assert _plant(tmp_path) == 1
    s = json.loads((tmp_path / "rec" / "plant_summary.json").read_text())
    assert s["exit"] == "crashed"                                        # not "completed"
    assert s["exit_detail"] == "ValueError: battery: need at least one parallel string, got -18"
    assert "boom" in s["exit_traceback"]
    err = capsys.readouterr().err
    assert "crashed: ValueError: battery" in err and "Traceback" not in err


def test_a_storage_error_is_the_exit_and_names_the_file(tmp_path, monkeypatch, capsys, handlers):
    def full(self, *a, **k):
        raise StorageError(tmp_path / "rec" / "can.log", 28, "No space left on device")
    monkeypatch.setattr(PlantNode, "run", full)
    assert _plant(tmp_path) == 4
    s = json.loads((tmp_path / "rec" / "plant_summary.json").read_text())
    assert s["exit"] == "storage error" and s["exit_detail"].endswith("can.log: No space left on device (errno 28)")
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"beips plant: storage error, the run ends: {tmp_path}/rec/can.log: No space left on device "
                   f"(errno 28)"]


def test_a_plant_record_directory_is_not_reused_without_overwrite(tmp_path, monkeypatch, capsys, handlers):
    monkeypatch.setattr(PlantNode, "run", lambda self, *a, **k: None)
    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "can.log").write_text("(1.0) bench 010#00\n")
    assert _plant(tmp_path) == 2
    assert "holds a previous record (can.log); give --overwrite" in capsys.readouterr().err
    assert _plant(tmp_path, "--overwrite") == 1
    s = json.loads((tmp_path / "rec" / "plant_summary.json").read_text())
    assert s["exit"] == "ended early" and s["sim_time_s"] == 0.0          # run() returned at step 0 of 100


def test_beips_run_refuses_a_previous_record_before_starting_anything(tmp_path, capsys):
    """A stale plant_summary.json or can.events.jsonl would be read or appended to: refused, one line, exit 2
    (nothing is started: the autouse guard of tests/conftest.py would fail a process start)."""
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "plant_summary.json").write_text(json.dumps({"exit": "completed", "sim_time_s": 120.0}))
    (rec / "can.events.jsonl").write_text("{}\n")
    assert cli.main(["run", "--record", str(rec), "--until", "5", "--no-telemetry"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds a previous record" in err and "--overwrite" in err


def test_two_string_faults_the_pack_cannot_take_are_refused_not_a_crash(tmp_path, capsys):
    """Two string_lost of 19 strings each (each valid alone): the second is refused on the control key, in a
    scenario (`beips run --faults`, before anything starts) and - without a pack to check against when added -
    when it would activate; the plant keeps its last string and runs on."""
    inj = FaultInjector(strings=lambda: 20)
    assert inj.submit({"op": "inject", "kind": "string_lost", "value": 19})["ok"]
    r = inj.submit({"op": "inject", "kind": "string_lost", "value": 19})
    assert not r["ok"] and "would leave none of the pack's 20 parallel strings" in r["error"]
    # a timed one after the first is cleared is fine
    inj2 = FaultInjector(strings=lambda: 20)
    inj2.add("string_lost", value=19, start=1.0, duration=1.0)
    inj2.add("string_lost", value=19, start=2.0)
    with pytest.raises(FaultSpecError):
        inj2.add("string_lost", value=1, start=1.5)

    scen = tmp_path / "two.toml"
    scen.write_text('[[event]]\nt = 1.0\nkind = "string_lost"\nvalue = 19\n'
                    '[[event]]\nt = 2.0\nkind = "string_lost"\nvalue = 19\n')
    assert cli.main(["run", "--faults", str(scen), "--until", "5", "--no-telemetry",
                     "--record", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "event 2" in err and "at least one must stay connected" in err

    from rt.bench.inprocess import InProcessBench
    rig = InProcessBench(profile="LP1")
    try:
        blind = FaultInjector()                     # no pack to check against: refused when it activates
        blind.add("string_lost", value=19, start=0.0)
        blind.add("string_lost", value=19, start=0.0)
        blind.update(0.0, rig.node.plant)
        assert rig.node.plant.battery.np == 1
        assert [f.refused is not None for f in blind.all()] == [False, True]
        assert "refused" in blind.summary()["log"][-1]
        rig.run(0.5)                                # the plant runs on with its last string
        assert rig.out.battery.soc > 0
    finally:
        rig.close()


def test_a_realtime_can_log_has_one_time_base(tmp_path):
    """Real time: every frame of every file is stamped with the wall clock - the plant's own at the moment it
    sent them, a received one at its arrival - and the side file pairs sim time with wall time."""
    from rt.config.processes import PlantNodeConfig
    from rt.frames.database import default_database
    chan = f"rt{time.monotonic_ns()}"
    bus = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    other = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    rec = tmp_path / "rec"
    cfg = PlantNodeConfig(mode="realtime", dt=0.01, until=1.2, record_dir=str(rec), progress=False, control=False)
    node = PlantNode(bus, cfg)
    t0 = time.time()
    ack = default_database().get_message_by_name("ConvCtrl_Ack")
    other.send(can.Message(arbitration_id=ack.frame_id, data=bytes(ack.length), is_extended_id=False))
    try:
        node.run()
    finally:
        node.close()
        bus.shutdown()
        other.shutdown()
    t1 = time.time()
    for reader in (can.LogReader(str(rec / "can.log")), can.BLFReader(str(rec / "can.blf"))):
        msgs = list(reader)
        assert len(msgs) > 100 and any(m.arbitration_id == ack.frame_id for m in msgs)
        assert all(t0 - 0.01 <= m.timestamp <= t1 + 0.01 for m in msgs), (min(m.timestamp for m in msgs), t0)
    clock = [json.loads(x) for x in (rec / "can.events.jsonl").read_text().splitlines()]
    assert [c["t"] for c in clock if c["kind"] == "clock"] == [0.0, 1.0]
    assert all(t0 <= c["timestamp"] <= t1 for c in clock)


def test_mdf4_and_asc_start_at_the_first_frame(tmp_path):
    pytest.importorskip("asammdf")
    from asammdf import MDF
    rec = CanRecorder(tmp_path, canonical=True, flush_every_s=1e9, epoch=EPOCH, formats=("asc", "mf4"))
    for k in range(50):
        rec.write(can.Message(arbitration_id=0x10, data=bytes(8), is_extended_id=False), sim_time=k * 0.01)
        rec.end_step()
    time.sleep(0.3)                                 # the writers were made well before the first frame
    rec.close()
    with MDF(str(tmp_path / "can.mf4")) as m:
        assert m.header.start_time.timestamp() == pytest.approx(EPOCH)
        t = m.get("CAN_DataFrame.ID").timestamps
        assert t[0] == pytest.approx(0.0, abs=1e-6) and t[-1] == pytest.approx(0.49, abs=1e-6)
    date = (tmp_path / "can.asc").read_text().splitlines()[0]
    assert date.startswith("date ")
    when = datetime.strptime(re.sub(r"\.\d+ ", " ", date[5:]), "%a %b %d %H:%M:%S %Y")      # ms dropped
    assert when == datetime.fromtimestamp(EPOCH)
    asc = list(can.ASCReader(str(tmp_path / "can.asc"), relative_timestamp=False))
    assert asc[0].timestamp == pytest.approx(EPOCH, abs=1e-3)


def test_a_plant_outliving_its_launcher_completes_the_launchers_summary(tmp_path):
    from rt.cli import plant as plant_cli
    rec = tmp_path / "rec"
    rec.mkdir()
    ReservedFile(rec / "summary.json", {"exit": plant_cli.INCOMPLETE}).close()     # the launcher's, at start
    plant_cli._stand_in_for_launcher(rec / "summary.json", {"exit": "stopped", "exit_detail": "SIGTERM",
                                                            "sim_time_s": 41.3}, ppid=12345)
    s = json.loads((rec / "summary.json").read_text())
    assert s["exit"] == "launcher died" and s["plant_exit"] == "stopped" and s["sim_time_s"] == 41.3
    assert "pid 12345" in s["exit_detail"] and "41.3" in s["exit_detail"]
    # a finished run's summary is never replaced
    (rec / "summary.json").write_text(json.dumps({"exit": "completed"}))
    plant_cli._stand_in_for_launcher(rec / "summary.json", {"exit": "stopped"}, ppid=1)
    assert json.loads((rec / "summary.json").read_text()) == {"exit": "completed"}
