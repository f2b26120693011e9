"""CAN log recording: `can.blf` (Vector BLF) and `can.log` (candump -L format) by default, `can.asc`
(Vector ASC) and `can.mf4` (ASAM MDF4 bus logging, for CANape, CANalyzer and asammdf; needs the `mdf`
extra) on request (`formats`), all written with python-can's own writers, so python-can, cantools,
can-utils and asammdf read them back. MDF4 is complete only when the recording closes.

Lockstep runs are recorded canonically: frames are stamped with `epoch` + *sim* time (`epoch`: the Unix
time the plant gives sim time 0, so log viewers show the run's real date; 0 keeps bare sim time) and,
within one lockstep step (between two sim-clock frames), ordered by (arbitration ID, arrival order per ID). Frames of different
senders can reach the recorder in any interleaving; this ordering makes two runs of the same scenario
give byte-identical logs. Real-time runs are recorded in arrival order with wall-clock timestamps.

The recorder is a python-can `Listener`: `on_message_received(msg)` records a frame stamped with
`clock()` (the sim time, given for lockstep recording) or, without a clock, with its own timestamp.

Flush policy: the candump log is flushed every `flush_every_s` seconds of recording (default 0.5 s) and
the BLF container is closed at the same cadence, so after a SIGKILL at most that much is lost
and both files stay readable.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import can


FORMATS = ("blf", "log", "asc", "mf4")
DEFAULT_FORMATS = ("blf", "log")


def check_formats(formats) -> tuple[str, ...]:
    """The formats, checked: ValueError for an unknown one, or mf4 without asammdf (the `mdf` extra)."""
    fs = tuple(formats)
    bad = [f for f in fs if f not in FORMATS]
    if bad or not fs:
        raise ValueError(f"unknown recording format(s) {bad or 'none'}: choose from {', '.join(FORMATS)}")
    if "mf4" in fs:
        try:
            import asammdf  # noqa: F401
        except ImportError:
            raise ValueError("mf4 recording needs asammdf: pip install -e '.[mdf]' (make test installs it)") from None
    return fs


class CanRecorder(can.Listener):
    def __init__(self, directory: str | Path, *, canonical: bool = False, flush_every_s: float = 0.5,
                 channel: str = "bench", clock: Callable[[], float] | None = None,
                 formats=DEFAULT_FORMATS, epoch: float = 0.0):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.formats = check_formats(formats)
        self.blf_path = self.dir / "can.blf"
        self.log_path = self.dir / "can.log"
        self._blf = can.BLFWriter(self.blf_path, channel=1) if "blf" in self.formats else None
        self._log = can.CanutilsLogWriter(self.log_path, channel=channel) if "log" in self.formats else None
        self._asc = can.ASCWriter(self.dir / "can.asc", channel=1) if "asc" in self.formats else None
        self._mf4 = None
        if "mf4" in self.formats:
            from can.io import MF4Writer
            self._mf4 = MF4Writer(self.dir / "can.mf4")
        self._writers = [w for w in (self._blf, self._log, self._asc, self._mf4) if w is not None]
        self.canonical = canonical
        self.clock = clock
        self.epoch = float(epoch)
        self.flush_every_s = flush_every_s
        self._bucket: list[tuple[int, int, can.Message]] = []
        self._deferred: list[can.Message] = []        # closed steps not written yet (end_step(defer=True))
        self._seq = 0
        self._last_flush = time.monotonic()
        self.frames = 0
        self._closed = False

    def write(self, msg: can.Message, sim_time: float | None = None) -> None:
        """Record one frame. In canonical mode `sim_time` replaces the timestamp and the frame waits in
        the current step's bucket until `end_step()`."""
        if self._closed:
            return
        if sim_time is not None:
            msg = _restamp(msg, self.epoch + sim_time)
        if self.canonical:
            self._bucket.append((msg.arbitration_id, self._seq, msg))
            self._seq += 1
        else:
            self._emit(msg)
        self._maybe_flush()

    def on_message_received(self, msg: can.Message) -> None:
        self.write(msg, self.clock() if self.clock is not None else None)

    def end_step(self, defer: bool = False) -> None:
        """Close the current lockstep step: its frames in canonical order are written now or, with
        `defer`, kept in that order until `write_deferred()` (or the next write to the files). The
        lockstep plant defers: it writes a step's frames while it waits for the next step's acknowledges
        instead of between the last acknowledge and its next step (its critical path)."""
        if not self._bucket:
            if not defer:
                self.write_deferred()
            return
        self._bucket.sort(key=lambda e: (e[0], e[1]))
        if defer:
            self._deferred.extend(m for _, _, m in self._bucket)
        else:
            self.write_deferred()
            for _, _, m in self._bucket:
                self._emit(m)
        self._bucket.clear()
        self._seq = 0

    def write_deferred(self) -> None:
        """Write the frames of the steps closed with `end_step(defer=True)`, in order."""
        d = self._deferred
        if d:
            self._deferred = []
            for m in d:
                self._emit(m)

    def _emit(self, msg: can.Message) -> None:
        for w in self._writers:
            w.on_message_received(msg)
        self.frames += 1

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_every_s:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        self.write_deferred()
        for w in (self._log, self._asc):
            if w is not None:
                w.file.flush()
        if self._blf is not None:
            # BLFWriter keeps frames in memory until a container fills; write the container now.
            self._blf._flush()  # noqa: SLF001 - python-can has no public flush for BLF
            self._blf.file.flush()

    def close(self) -> None:
        if self._closed:
            return
        self.end_step()
        for w in self._writers:
            w.stop()
        self._closed = True

    def stop(self) -> None:
        self.close()


def _restamp(msg: can.Message, t: float) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                       dlc=msg.dlc, data=bytes(msg.data), is_fd=msg.is_fd, channel=None,
                       check=False)
