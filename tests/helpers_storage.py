"""Storage faults for tests, without touching the real disk: a small tmpfs mounted on a test's own directory
(in memory; needs root or CAP_SYS_ADMIN, the test is skipped without), filled or not; a file-size limit is
given to a child process with `preexec_fn=file_size_limit(n)`.

    with small_disk(tmp_path / "disk", kb=512) as d:    # d is a directory on a 512 kB file system
        ...
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import resource
from pathlib import Path

import pytest

_MNT_DETACH = 2


def _libc():
    return ctypes.CDLL(None, use_errno=True)


@contextlib.contextmanager
def small_disk(path: Path, kb: int):
    """A tmpfs of `kb` kilobytes mounted on `path` (created) for the block; unmounted after it."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    libc = _libc()
    if libc.mount(b"tmpfs", str(path).encode(), b"tmpfs", 0, f"size={int(kb)}k".encode()) != 0:
        err = ctypes.get_errno()
        pytest.skip(f"cannot mount a small tmpfs here ({os.strerror(err)}): storage-fault test needs root")
    try:
        yield path
    finally:
        libc.umount2(str(path).encode(), _MNT_DETACH)


def fill(directory: Path, leave: int = 0) -> None:
    """Fill the file system of `directory` (a small_disk) up to `leave` bytes with a file `filler`."""
    with open(Path(directory) / "filler", "wb", buffering=0) as f:
        chunk = b"\0" * 4096
        try:
            while f.write(chunk):
                pass
        except OSError:
            pass
    if leave:
        size = os.path.getsize(Path(directory) / "filler")
        os.truncate(Path(directory) / "filler", max(0, size - leave))


def file_size_limit(nbytes: int):
    """A preexec_fn giving the child (and its children) RLIMIT_FSIZE = nbytes (`ulimit -f`)."""
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return apply
