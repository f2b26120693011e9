"""CAN log recording: `can.blf` (Vector BLF) and `can.log` (candump -L format) by default, `can.asc`
(Vector ASC) and `can.mf4` (ASAM MDF4 bus logging, for CANape, CANalyzer and asammdf; needs the `mdf`
extra) on request (`formats`), all written with python-can's own writers, so python-can, cantools,
can-utils and asammdf read them back. MDF4 is written when the recording closes and appears only then
(a killed plant leaves none; `rebuild_mf4` makes it from can.log).

One time base per run, in every file. Lockstep runs are recorded canonically: frames are stamped with
`epoch` + *sim* time (`epoch`: the Unix time the plant gives sim time 0, so log viewers show the run's real
date; 0 keeps bare sim time) and, within one lockstep step (between two sim-clock frames), ordered by
(arbitration ID, arrival order per ID). Frames of different senders can reach the recorder in any
interleaving; this ordering makes two runs of the same scenario give byte-identical logs. Real-time runs
are recorded in arrival order, every frame stamped with the wall clock by the `clock` the plant gives (its
own frames at the moment it sent them, received ones at their arrival); the sim time is in the SimClock
frames and the side file. The time 0 of the BLF header, the ASC date and the MDF4 start is the first
frame's time: the run's start.

The recorder is a python-can `Listener`: `on_message_received(msg)` records a frame stamped with
`clock()` (+ `epoch`) or, without a clock, with its own timestamp.

Flush policy: every `flush_every_s` seconds of recording (default 0.5 s) the candump and ASC lines and the
pending BLF container are appended, each file with one write of whole lines / whole containers
(rt/base/storage.py PieceFile), and the BLF header is rewritten (its start time and size): after a SIGKILL
at most that much is lost and every file reads to its end. `trim_torn_tail` cuts off what a write
interrupted by a kill left half-written.

Storage faults (disk full, a file-size limit, the record directory deleted): the write that fails is cut back
to the last whole piece, every file is closed as it was, a deleted directory is put back with what the
files held, and `flush()` raises StorageError (rt/base/storage.py) naming the file and the error; the run
ends there. `error` keeps it; `close()` never raises (it sets `error`).
"""
from __future__ import annotations

import struct
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

import can
from can.io import MF4Writer

from rt.base.storage import NamedOnClose, PieceFile, StorageError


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


class RunMF4Writer(MF4Writer):
    """python-can's MF4Writer with the time axis starting at the first frame (the run's start), not at the
    moment the writer was made."""

    def __init__(self, file, **kw):
        super().__init__(file, **kw)
        self._started = False

    def on_message_received(self, msg: can.Message) -> None:
        if not self._started and msg.timestamp is not None:
            self._started = True
            self._start_time = self.last_timestamp = float(msg.timestamp)     # noqa: SLF001 - no public knob
            self._mdf.header.start_time = datetime.fromtimestamp(float(msg.timestamp), timezone.utc)
        super().on_message_received(msg)


class CanRecorder(can.Listener):
    """The CAN log files of a record directory (module docstring). `frames` counts the frames written,
    `start` is the first frame's timestamp, `error` the StorageError that ended the recording."""

    def __init__(self, directory: str | Path, *, canonical: bool = False, flush_every_s: float = 0.5,
                 channel: str = "bench", clock: Callable[[], float] | None = None,
                 formats=DEFAULT_FORMATS, epoch: float = 0.0):
        self.dir = Path(directory)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError.of(self.dir, exc) from None
        self.formats = check_formats(formats)
        self.blf_path = self.dir / "can.blf"
        self.log_path = self.dir / "can.log"
        self.files: list[PieceFile] = []
        self._blf = self._log = self._asc = self._mf4 = None
        try:
            self._open_writers(channel)
        except (OSError, StorageError) as exc:
            for f in self.files:
                f.abandon()
            raise StorageError.of(self.dir, exc) from None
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
        self.start: float | None = None
        self.error: StorageError | None = None
        self._closed = False

    def _open_writers(self, channel: str) -> None:
        def piece(name: str) -> PieceFile:
            f = PieceFile(self.dir / name)
            self.files.append(f)
            return f
        if "blf" in self.formats:
            self._blf = can.BLFWriter(piece("can.blf"), channel=1)
        if "log" in self.formats:
            self._log = can.CanutilsLogWriter(piece("can.log"), channel=channel)
        if "asc" in self.formats:
            self._asc = can.ASCWriter(piece("can.asc"), channel=1)
            self._asc.file.discard()          # its header says the date of the first frame (`_emit`)
        if "mf4" in self.formats:        # named when complete: a kill leaves none, not half a file
            self._mf4 = RunMF4Writer(NamedOnClose(self.dir / "can.mf4"))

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
        if self._closed:
            return
        if self.start is None:
            self.start = float(msg.timestamp)
            if self._asc is not None:
                _asc_header(self._asc, self.start)
        for w in self._writers:
            w.on_message_received(msg)
        self.frames += 1

    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_every_s:
            self._last_flush = now
            self.flush()

    def flush(self) -> None:
        """Append what was recorded since the last flush to every file; StorageError if it cannot be
        written (the files then end at the last flush, the recording is over)."""
        if self._closed:
            return
        self.write_deferred()
        try:
            if any(f.vanished() for f in self.files):
                self._vanished()
            if self._blf is not None:
                # BLFWriter keeps frames in memory until a container fills; write the container now.
                self._blf._flush()  # noqa: SLF001 - python-can has no public flush for BLF
            for f in self.files:
                f.commit()
            if self._blf is not None:
                _blf_header(self._blf)
        except StorageError as exc:
            self._fail(exc)
            raise

    def _vanished(self) -> None:
        """The record directory (or a file of it) was deleted while it was written: put the files back with
        what they held at the last flush and end the recording."""
        for f in self.files:
            f.discard()
            try:
                f.restore()
            except OSError:
                pass
        raise StorageError(self.dir, None, "deleted while the run wrote it (recreated with the CAN logs as "
                                           "written until then)")

    def _fail(self, exc: StorageError) -> None:
        self.error = exc
        self._closed = True
        for f in self.files:
            f.abandon()
        if self._mf4 is not None:          # MDF4 is written at the end only: not now (rebuild_mf4 can)
            try:
                self._mf4._mdf.close()      # noqa: SLF001 - drop its temporary data
                self._mf4.file.discard()
            except Exception:  # noqa: BLE001 - the recording is over anyway
                pass

    def close(self) -> None:
        """Write what is left and close every file; never raises (a storage error goes to `error`)."""
        if self._closed:
            return
        try:
            self.end_step()
            self.write_deferred()
            if self.files and any(f.vanished() for f in self.files):
                self._vanished()
            for w in self._writers:
                try:
                    w.stop()
                except StorageError:
                    raise
                except OSError as exc:
                    raise StorageError.of(self.dir / _NAMES[type(w)], exc) from None
        except StorageError as exc:
            self._fail(exc)
            return
        self._closed = True

    def stop(self) -> None:
        self.close()


_NAMES = {can.BLFWriter: "can.blf", can.CanutilsLogWriter: "can.log", can.ASCWriter: "can.asc",
          RunMF4Writer: "can.mf4"}


def _blf_header(w: can.BLFWriter) -> None:
    """Rewrite the BLF header in place (start time, size, counts), as BLFWriter.stop() does, so that a file
    cut off by a kill keeps its start time."""
    f = w.file
    size = f.size
    f.seek(0)
    w._write_header(size)  # noqa: SLF001 - the header is what BLFWriter.stop() writes
    f.seek(0, 2)


def _asc_header(w: can.ASCWriter, start: float) -> None:
    """The ASC file's header with the date of its first frame (ASCWriter writes the moment it was made)."""
    date = w._format_header_datetime(datetime.fromtimestamp(start))  # noqa: SLF001 - its own format
    w.file.write(f"date {date}\nbase hex  timestamps absolute\ninternal events logged\n")


def trim_torn_tail(directory: str | Path) -> list[str]:
    """Cut off what a write interrupted by a kill left half-written at the end of the CAN logs in
    `directory` (a partial candump/ASC line, a partial BLF object), so that python-can reads every file to
    its end; the names of the files cut."""
    d = Path(directory)
    out = [name for name in ("can.log", "can.asc") if _trim_text(d / name)]
    if _trim_blf(d / "can.blf"):
        out.append("can.blf")
    return out


def rebuild_mf4(directory: str | Path) -> str | None:
    """`can.mf4` made again from `can.log` (or `can.blf`) when it is missing or empty - MDF4 is written only
    when the recording closes, so a killed plant or a storage error leaves none; the source's name, or None
    if there was nothing to do. OSError if it cannot be written."""
    d = Path(directory)
    mf4 = d / "can.mf4"
    if mf4.exists() and mf4.stat().st_size > 0:
        return None
    src = next((d / n for n in ("can.log", "can.blf") if (d / n).exists() and (d / n).stat().st_size > 0), None)
    if src is None:
        return None
    w = RunMF4Writer(mf4)
    try:
        for msg in can.LogReader(str(src)):
            w.on_message_received(msg)
    finally:
        w.stop()
    return src.name


def _trim_text(path: Path) -> bool:
    """Cut a text log after its last whole line."""
    try:
        with open(path, "rb+") as f:
            size = end = f.seek(0, 2)
            keep = 0
            while end > 0:
                n = min(end, 65536)
                f.seek(end - n)
                i = f.read(n).rfind(b"\n")
                if i >= 0:
                    keep = end - n + i + 1
                    break
                end -= n
            if keep != size:
                f.truncate(keep)
                return True
    except OSError:
        pass
    return False


def _trim_blf(path: Path) -> bool:
    """Cut a BLF file after its last whole object (python-can cannot read a torn object header)."""
    try:
        with open(path, "rb+") as f:
            size = f.seek(0, 2)
            pos = 144                                   # the file header (can.io.blf FILE_HEADER_SIZE)
            while pos + 16 <= size:
                f.seek(pos)
                sig, _, _, obj_size, _ = struct.unpack("<4sHHLL", f.read(16))
                if sig != b"LOBJ" or obj_size < 16:
                    break
                end = pos + obj_size + obj_size % 4
                if end > size:
                    break
                pos = end
            if pos < size and size > 144:
                f.truncate(max(pos, 144))
                return True
    except OSError:
        pass
    return False


def _restamp(msg: can.Message, t: float) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                       dlc=msg.dlc, data=bytes(msg.data), is_fd=msg.is_fd, channel=None,
                       check=False)
