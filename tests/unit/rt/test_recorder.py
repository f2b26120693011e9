"""rt.bus.recorder.CanRecorder: canonical lockstep order, and deferred step writing (the lockstep plant closes a
step with end_step(defer=True) and writes it during the next step's wait) gives the same files."""
from __future__ import annotations

import random

import can

from rt.bus.recorder import CanRecorder


def _steps(seed: int = 3, n_steps: int = 40):
    """Per step: frames in a random arrival interleaving (ID, payload), several per ID."""
    rng = random.Random(seed)
    steps = []
    for k in range(n_steps):
        frames = [(rng.choice((0x100, 0x101, 0x200, 0x080, 0x7F0)), bytes([k & 0xFF, i])) for i in range(12)]
        steps.append(frames)
    return steps


def _record(path, steps, defer: bool, flush_at: int | None = None):
    rec = CanRecorder(path, canonical=True, flush_every_s=1e9)
    for k, frames in enumerate(steps):
        if defer:
            rec.write_deferred()          # where the plant writes the previous step (after its next burst)
        for aid, data in frames:
            rec.write(can.Message(arbitration_id=aid, data=data, is_extended_id=False), sim_time=k * 0.01)
        rec.end_step(defer=defer)
        if flush_at is not None and k == flush_at:
            rec.flush()
    rec.close()
    return rec


def test_canonical_order_within_a_step(tmp_path):
    steps = _steps()
    rec = _record(tmp_path, steps, defer=False)
    got = [(m.arbitration_id, bytes(m.data), round(m.timestamp, 6)) for m in can.LogReader(str(rec.log_path))]
    want = []
    for k, frames in enumerate(steps):   # by ID; frames of one ID in arrival order (a stable sort)
        want += [(aid, data, round(k * 0.01, 6)) for aid, data in sorted(frames, key=lambda f: f[0])]
    assert got == want
    assert rec.frames == sum(len(f) for f in steps)


def test_deferred_writing_gives_the_same_files(tmp_path):
    steps = _steps()
    a = _record(tmp_path / "now", steps, defer=False)
    b = _record(tmp_path / "deferred", steps, defer=True, flush_at=17)
    assert a.log_path.read_bytes() == b.log_path.read_bytes()
    ma = [(m.arbitration_id, bytes(m.data), m.timestamp) for m in can.LogReader(str(a.blf_path))]
    mb = [(m.arbitration_id, bytes(m.data), m.timestamp) for m in can.LogReader(str(b.blf_path))]
    assert ma == mb and len(ma) == 40 * 12


def test_deferred_step_is_written_by_flush_and_close(tmp_path):
    rec = CanRecorder(tmp_path, canonical=True, flush_every_s=1e9)
    rec.write(can.Message(arbitration_id=0x101, data=b"\x01", is_extended_id=False), sim_time=0.0)
    rec.write(can.Message(arbitration_id=0x100, data=b"\x02", is_extended_id=False), sim_time=0.0)
    rec.end_step(defer=True)
    assert rec.frames == 0                       # not written yet
    rec.flush()
    assert rec.frames == 2
    assert [m.arbitration_id for m in can.LogReader(str(rec.log_path))] == [0x100, 0x101]
    rec.write(can.Message(arbitration_id=0x7F0, data=b"\x03", is_extended_id=False), sim_time=0.01)
    rec.end_step(defer=True)
    rec.close()                                   # a deferred step at the end of the run is not lost
    assert [m.arbitration_id for m in can.LogReader(str(rec.log_path))] == [0x100, 0x101, 0x7F0]


def test_as_a_listener_it_stamps_its_clock(tmp_path):
    """on_message_received (a python-can Listener) records with the clock's sim time in canonical mode,
    and with the frame's own timestamp without a clock."""
    t = {"now": 0.0}
    rec = CanRecorder(tmp_path / "clock", canonical=True, flush_every_s=1e9, clock=lambda: t["now"])
    raw = CanRecorder(tmp_path / "raw", flush_every_s=1e9)
    for k in range(3):
        t["now"] = k * 0.01
        for aid in (0x101, 0x100):
            m = can.Message(arbitration_id=aid, data=bytes([k]), is_extended_id=False, timestamp=1000.0 + k)
            rec.on_message_received(m)
            raw(m)                                # Listener.__call__
        rec.end_step()
    rec.stop()
    raw.stop()
    got = [(m.arbitration_id, round(m.timestamp, 6)) for m in can.LogReader(str(rec.log_path))]
    assert got == [(aid, round(k * 0.01, 6)) for k in range(3) for aid in (0x100, 0x101)]
    assert [round(m.timestamp, 6) for m in can.LogReader(str(raw.log_path))] == [1000.0, 1000.0, 1001.0, 1001.0,
                                                                                  1002.0, 1002.0]


def test_lockstep_logs_carry_the_runs_start_time_with_sim_time_spacing(tmp_path):
    """By default (`beips plant`/`run`: log_epoch None) sim time 0 is the wall-clock start, so ASC/BLF
    viewers show the run's date; the frames keep sim-time spacing; a given epoch reproduces a log."""
    import time as _time

    from rt.frames import database
    from rt.bench.inprocess import InProcessBench
    clock = database.default_database().get_message_by_name("SimClock")
    t0 = _time.time()
    logs = {}
    for name, epoch in (("wall", None), ("fixed_a", 1766102400.0), ("fixed_b", 1766102400.0)):
        rig = InProcessBench(profile="LP1", record_dir=str(tmp_path / name), record_formats=("log", "blf"),
                             log_epoch=epoch)
        try:
            rig.run(0.5)
        finally:
            rig.close()
        logs[name] = (tmp_path / name / "can.log").read_bytes()
        for fmt in ("can.log", "can.blf"):
            ticks = [(m.timestamp, clock.decode(m.data)["SimTime"]) for m in can.LogReader(str(tmp_path / name / fmt))
                     if m.arbitration_id == clock.frame_id]
            base = ticks[0][0] - ticks[0][1]
            if epoch is None:
                assert int(t0) - 1 <= base <= _time.time() + 1, (fmt, base, t0)
            else:
                assert abs(base - epoch) < 1e-3, (fmt, base)
            assert len(ticks) == 50
            assert all(abs(ts - base - st) < 2e-6 for ts, st in ticks), fmt
    assert logs["fixed_a"] == logs["fixed_b"]
