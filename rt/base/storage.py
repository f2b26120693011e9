"""Writing a run's record so that it survives a full disk, a file-size limit, a deleted directory and a kill:
storage errors as one line, files written in whole pieces, a summary with its room kept from the start, and
the record directory a run may use.

    raise StorageError.of(path, exc)              # "runs/x/can.log: No space left on device (errno 28)"
    f = PieceFile("runs/x/can.log")               # write() keeps, commit() appends it whole (or nothing)
    s = ReservedFile("runs/x/summary.json", {"exit": "running"})   # written now, with room for the end
    s.write_json(summary)                          # in place: needs no new space on a full disk
    prepare_record_dir("runs/x", overwrite=False)  # ConfigError if it holds a previous record

A piece that cannot be written whole is cut off again (the file ends where the last whole piece ended), so a
reader of the file never meets half a line or half a container. A file whose directory was deleted while it
was open is noticed (`vanished()`: no name left) and put back with what it holds (`restore()`).
"""
from __future__ import annotations

import errno
import io
import json
import os
import shutil
from pathlib import Path

from rt.base.check import ConfigError, shown

RESERVE_BYTES = 64 * 1024       # room a summary file keeps from the start (a summary is 5-30 kB)
EXIT_STORAGE = 4                # the exit status of a process whose record could not be written
# errors of writing that are the storage's, not the program's: a full disk or quota, a file-size limit, a
# read-only or failing file system, a file or directory deleted under the writer
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO, errno.ENOENT,
                            errno.ESTALE})

# the files a run writes into its record directory: one of them marks a directory as a record
RECORD_FILES = ("summary.json", "plant_summary.json", "can.log", "can.blf", "can.asc", "can.mf4",
                "can.events.jsonl", "telemetry.rrd", "pids.json", "run_config.toml")


class StorageError(Exception):
    """Writing the record failed: `path`, `errno` and the system's words; str() is one line naming both."""

    def __init__(self, path, err: int | None, text: str):
        self.path = str(path)
        self.errno = err
        self.text = text
        super().__init__(f"{self.path}: {text}" + (f" (errno {err})" if err else ""))

    @classmethod
    def of(cls, path, exc: BaseException) -> "StorageError":
        if isinstance(exc, StorageError):
            return exc
        err = getattr(exc, "errno", None)
        text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        return cls(path, err, text)


def _write_all(fd: int, data: bytes, offset: int) -> None:
    view = memoryview(data)
    done = 0
    while done < len(view):
        n = os.pwrite(fd, view[done:], offset + done)
        if n <= 0:                       # pragma: no cover - a regular file writes or raises
            raise OSError(errno.EIO, "short write")
        done += n


class PieceFile:
    """A record file written in whole pieces: what a writer (python-can's BLF, candump and ASC writers take a
    file object) hands to `write()` is kept until `commit()`, which appends it with one write; if that write
    fails the file is cut back to the end of the last piece and StorageError is raised. After `seek(0)`
    writes go in place at once (the BLF header). Text is written as UTF-8."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise StorageError.of(self.path, exc) from None
        self.size = 0                    # bytes committed
        self._parts: list[bytes] = []
        self._pending = 0
        self._at: int | None = None      # in-place position after seek()
        self.closed = False

    def write(self, data) -> int:
        b = data.encode("utf-8") if isinstance(data, str) else bytes(data)
        if self._at is not None:
            try:
                _write_all(self.fd, b, self._at)
            except OSError as exc:
                raise StorageError.of(self.path, exc) from None
            self._at += len(b)
        else:
            self._parts.append(b)
            self._pending += len(b)
        return len(data)

    def commit(self) -> None:
        """Append what was written since the last commit, whole, or raise StorageError with the file as it was."""
        if not self._parts or self.closed:
            return
        data = b"".join(self._parts)
        self._parts, self._pending = [], 0
        try:
            _write_all(self.fd, data, self.size)
        except OSError as exc:
            try:
                os.ftruncate(self.fd, self.size)
            except OSError:
                pass
            raise StorageError.of(self.path, exc) from None
        self.size += len(data)

    def discard(self) -> None:
        """Forget what was written since the last commit."""
        self._parts, self._pending = [], 0

    def tell(self) -> int:
        return self._at if self._at is not None else self.size + self._pending

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        self.commit()
        end = self.size
        pos = offset if whence == 0 else end + offset if whence == 2 else self.tell() + offset
        self._at = None if pos >= end else pos
        return pos

    def flush(self) -> None:
        """A writer's flush: nothing (pieces are written by `commit`)."""

    def vanished(self) -> bool:
        """True when the file has no name left (its directory or the file was deleted while open)."""
        try:
            return os.fstat(self.fd).st_nlink == 0
        except OSError:
            return True

    def restore(self) -> None:
        """Put a vanished file back under its name (the directory recreated) with what it holds."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        try:
            offset = 0
            while chunk := os.pread(self.fd, 1 << 20, offset):
                _write_all(fd, chunk, offset)
                offset += len(chunk)
        finally:
            os.close(fd)

    def close(self) -> None:
        """Commit what is left and close; StorageError if the last piece cannot be written (closed anyway)."""
        if self.closed:
            return
        try:
            self.commit()
        finally:
            self.closed = True
            os.close(self.fd)

    def abandon(self) -> None:
        """Close without writing what is pending (after a storage error)."""
        self.discard()
        if not self.closed:
            self.closed = True
            os.close(self.fd)


class ReservedFile:
    """A JSON file of the record written at the start with its room for the end: `placeholder` padded with
    blanks to `size` bytes (still valid JSON). `write_json` puts the final content in place, so that it needs
    no new space when it fits (a full disk); a file whose directory vanished is written anew under its name.
    StorageError when neither works."""

    def __init__(self, path, placeholder: dict, size: int = RESERVE_BYTES):
        self.path = Path(path)
        self.size = size
        raw = (json.dumps(placeholder, indent=2, default=str) + "\n").encode()
        raw += b" " * max(0, size - len(raw) - 1) + b"\n"
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise StorageError.of(self.path, exc) from None
        try:
            _write_all(self.fd, raw, 0)
        except OSError as exc:
            self.close()
            raise StorageError.of(self.path, exc) from None

    @classmethod
    def take(cls, path) -> "ReservedFile":
        """An existing reserved file (another process' placeholder), to be written in place."""
        self = cls.__new__(cls)
        self.path = Path(path)
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CLOEXEC)
            self.size = os.fstat(self.fd).st_size
        except OSError as exc:
            raise StorageError.of(self.path, exc) from None
        return self

    def write_json(self, data: dict) -> None:
        raw = (json.dumps(data, indent=2, default=str) + "\n").encode()
        if len(raw) > self.size:
            raw = (json.dumps(data, separators=(",", ":"), default=str) + "\n").encode()
        try:
            if self.fd is None or os.fstat(self.fd).st_nlink == 0:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.path.write_bytes(raw)
                return
            _write_all(self.fd, raw, 0)
            os.ftruncate(self.fd, len(raw))
        except OSError as exc:
            raise StorageError.of(self.path, exc) from None

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def open_unnamed(directory) -> int:
    """A file descriptor (read-write) of a new file without a name in `directory` (O_TMPFILE): it vanishes if
    the process dies before `link_unnamed` names it. OSError where the file system has no O_TMPFILE."""
    return os.open(directory, os.O_TMPFILE | os.O_RDWR | os.O_CLOEXEC, 0o644)


def link_unnamed(fd: int, path) -> None:
    """Give the unnamed file `fd` the name `path`, replacing what is there."""
    path = os.path.abspath(path)
    tmp = f"{path}.{os.getpid()}.new"
    fds = os.open("/proc/self/fd", os.O_RDONLY | os.O_CLOEXEC)
    try:      # linkat(fds, "N", AT_SYMLINK_FOLLOW) names the O_TMPFILE (os.link alone would call link())
        os.link(str(fd), tmp, src_dir_fd=fds, follow_symlinks=True)
    finally:
        os.close(fds)
    os.replace(tmp, path)


class NamedOnClose(io.BufferedRandom):
    """A binary file that appears as `path` only when closed: a writer killed before leaves no half file
    (an unnamed O_TMPFILE in the same directory; where the file system has none, `path` from the start)."""

    def __init__(self, path):
        self.final = Path(path)
        try:
            fd = open_unnamed(self.final.parent)
            self.unnamed = True
        except OSError:
            fd = os.open(self.final, os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
            self.unnamed = False
        super().__init__(io.FileIO(fd, "r+b", closefd=True))

    @property
    def name(self) -> str:          # the name it will have (a writer may ask, e.g. asammdf's save)
        return str(self.final)

    def close(self) -> None:
        if self.closed:
            return
        try:
            self.flush()
            if self.unnamed:
                link_unnamed(self.fileno(), self.final)
        finally:
            super().close()

    def discard(self) -> None:
        """Close without naming it."""
        self.unnamed = False
        if not self.closed:
            super().close()


def restore_vanished(fd: int, path) -> bool:
    """If the open file `fd` lost its name (its directory deleted while it was written), write what it holds
    under `path` again (the directory recreated), read through /proc/self/fd (Linux; the descriptor may be
    write-only). True if it did."""
    try:
        if os.fstat(fd).st_nlink != 0:
            return False
        with open(f"/proc/self/fd/{fd}", "rb") as src:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            with open(path, "wb") as dst:
                shutil.copyfileobj(src, dst)
        return True
    except OSError:
        return False


def restore_deleted(path) -> bool:
    """If this process holds `path` open but the file lost its name (its directory deleted while it was
    written, e.g. by a library's writer thread), write what it holds under `path` again. True if it did."""
    want = f"{os.path.abspath(path)} (deleted)"
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return False
    for fd in fds:
        try:
            if os.readlink(f"/proc/self/fd/{fd}") == want:
                return restore_vanished(int(fd), path)
        except (OSError, ValueError):
            continue
    return False


def write_json(path, data: dict) -> None:
    """`data` as JSON to `path` through a temporary file (the old file stays whole if writing fails);
    StorageError naming the file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
        tmp.replace(path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise StorageError.of(path, exc) from None


def prepare_record_dir(path, *, overwrite: bool, names=None, option: str = "--record") -> Path:
    """The record directory `path`, created if missing. If it already holds a record - any entry, or with
    `names` any of those files - ConfigError, unless `overwrite`: then those entries are removed first (only
    in a directory that holds one of RECORD_FILES: --overwrite never empties a directory that is not a
    record)."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        entries = sorted(p.iterdir())
    except OSError as exc:
        raise ConfigError(f"{option} {shown(str(p))}: cannot use it ({exc.strerror or exc})") from None
    held = [e for e in entries if names is None or e.name in names]
    if not held:
        return p
    listed = ", ".join(e.name for e in held[:4]) + (", ..." if len(held) > 4 else "")
    if not overwrite:
        raise ConfigError(f"{option} {shown(str(p))}: holds a previous record ({listed}); give --overwrite to "
                          f"clear it first, or a new directory")
    if not any(e.name in RECORD_FILES for e in entries):
        raise ConfigError(f"{option} {shown(str(p))}: not empty and not a record directory (no summary.json, "
                          f"can.log, ...): --overwrite clears only a record; give a new directory")
    try:
        for e in held:
            if e.is_dir() and not e.is_symlink():
                shutil.rmtree(e)
            else:
                e.unlink()
    except OSError as exc:
        raise ConfigError(f"{option} {shown(str(p))}: cannot clear it ({exc.strerror or exc})") from None
    return p
