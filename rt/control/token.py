"""The per-run control token: who may send control requests to a plant on one machine.

The control key is reachable by every process that can connect to the plant's loopback endpoint - every
user of the machine. The plant therefore makes a random token when it starts answering (`write_token`)
and writes it, readable by its own user only (mode 0600), into its record directory as `control.token`
(without a record directory: into a private temporary directory, mode 0700, whose path it logs). Every
request must carry it; `beips fault/helm/param --token-file FILE` reads it (`read_token`). Who can read
the file can control the run: the user who started it (and root). docs/security.md.

    token, path = write_token(record_dir)      # the plant
    token = read_token(path)                   # a client: ConfigError if missing, unreadable, too open
"""
from __future__ import annotations

import atexit
import os
import secrets
import shutil
import stat
import tempfile
from pathlib import Path

from rt.base.check import ConfigError
from rt.base.files import read_text

TOKEN_FILE = "control.token"
TOKEN_BYTES = 16            # 128 random bits, as hex


def write_token(directory: str | Path | None) -> tuple[str, Path]:
    """A new token, written 0600 as `directory`/control.token (created atomically: never readable by
    others, not even for a moment); directory None: a new private temporary directory. Returns (token,
    path)."""
    if directory is None:
        d = Path(tempfile.mkdtemp(prefix="beips-control-"))
        atexit.register(shutil.rmtree, d, True)        # gone with the process, if not at its close
    else:
        d = Path(directory)
    token = secrets.token_hex(TOKEN_BYTES)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".control-", suffix=".tmp")     # mkstemp: mode 0600
    try:
        with os.fdopen(fd, "w") as f:
            f.write(token + "\n")
        os.replace(tmp, d / TOKEN_FILE)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return token, d / TOKEN_FILE


def read_token(path: str | Path, where: str = "--token-file") -> str:
    """The token in `path` (ConfigError, one line, if it is missing, not a token, or readable by other
    users - a token others can read controls nothing of theirs: refuse to use it, as ssh does a key)."""
    text = read_text(path, f"{where} {path}", max_bytes=256).strip()
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:      # pragma: no cover - read_text got it a moment ago
        raise ConfigError(f"{where} {path}: {exc.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"{where} {path}: readable by other users (mode {stat.S_IMODE(mode):04o}); "
                          f"`chmod 600 {path}`")
    if len(text) != 2 * TOKEN_BYTES or any(c not in "0123456789abcdef" for c in text):
        raise ConfigError(f"{where} {path}: not a control token (the plant writes {TOKEN_FILE})")
    return text
