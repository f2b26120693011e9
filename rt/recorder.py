"""CAN log recording: `can.blf` (Vector BLF) and `can.log` (candump -L format), both written with
python-can's own writers, so python-can, cantools and can-utils read them back.

Lockstep runs are recorded canonically: frames are stamped with *sim* time and, within one lockstep
step (between two sim-clock frames), ordered by (arbitration ID, arrival order per ID). Frames of different
senders can reach the recorder in any interleaving; this ordering makes two runs of the same scenario
give byte-identical logs. Real-time runs are recorded in arrival order with wall-clock timestamps.

Flush policy: the candump log is flushed every `flush_every_s` seconds of recording (default 0.5 s) and
the BLF container is closed at the same cadence, so after a SIGKILL at most that much is lost
and both files stay readable.
"""
from __future__ import annotations

import time
from pathlib import Path

import can


class CanRecorder:
    def __init__(self, directory: str | Path, *, canonical: bool = False, flush_every_s: float = 0.5,
                 channel: str = "bench"):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.blf_path = self.dir / "can.blf"
        self.log_path = self.dir / "can.log"
        self._blf = can.BLFWriter(self.blf_path, channel=1)
        self._log = can.CanutilsLogWriter(self.log_path, channel=channel)
        self.canonical = canonical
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
            msg = _restamp(msg, sim_time)
        if self.canonical:
            self._bucket.append((msg.arbitration_id, self._seq, msg))
            self._seq += 1
        else:
            self._emit(msg)
        self._maybe_flush()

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

    def discard_step(self) -> None:
        """Drop the frames of the current (canonical) step, e.g. a repeated start-up burst."""
        self._bucket.clear()
        self._seq = 0

    def _emit(self, msg: can.Message) -> None:
        self._blf.on_message_received(msg)
        self._log.on_message_received(msg)
        self.frames += 1

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_every_s:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        self.write_deferred()
        self._log.file.flush()
        # BLFWriter keeps frames in memory until a container fills; write the container now.
        self._blf._flush()  # noqa: SLF001 - python-can has no public flush for BLF
        self._blf.file.flush()

    def close(self) -> None:
        if self._closed:
            return
        self.end_step()
        self._blf.stop()
        self._log.stop()
        self._closed = True


def _restamp(msg: can.Message, t: float) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                       dlc=msg.dlc, data=bytes(msg.data), is_fd=msg.is_fd, channel=None,
                       check=False)


def read_log(path: str | Path) -> list[can.Message]:
    """Read a recorded can.blf or can.log back with python-can."""
    return list(can.LogReader(str(path)))
