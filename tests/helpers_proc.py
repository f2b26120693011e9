"""Helpers for tests that run real OS processes (subprocess with sys.executable)."""
from __future__ import annotations

import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

PROCS = Path(__file__).parent / "procs"
ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_is_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


class Child:
    """A child Python process whose stdout JSON lines are read by a thread."""

    def __init__(self, args: list[str], env: dict | None = None):
        full_env = dict(os.environ)
        full_env["PYTHONPATH"] = str(ROOT) + os.pathsep + full_env.get("PYTHONPATH", "")
        full_env.update(env or {})
        self.proc = subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=full_env, cwd=ROOT)
        self.lines: "queue.Queue[str | None]" = queue.Queue()
        self.stderr: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()
        threading.Thread(target=self._pump_err, daemon=True).start()

    @classmethod
    def script(cls, name: str, *args, env: dict | None = None) -> "Child":
        return cls([str(PROCS / name), *map(str, args)], env=env)

    @classmethod
    def beips(cls, *args, env: dict | None = None) -> "Child":
        return cls(["-m", "rt.cli", *map(str, args)], env=env)

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def _pump_err(self) -> None:
        for line in self.proc.stderr:
            self.stderr.append(line)

    def line(self, timeout: float = 15.0) -> str:
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            raise AssertionError(f"child printed nothing for {timeout} s; stderr: {''.join(self.stderr)}")
        if line is None:
            self.proc.wait(5)
            raise AssertionError(f"child exited (rc={self.proc.returncode}); stderr: {''.join(self.stderr)}")
        return line

    def json(self, timeout: float = 15.0, key: str | None = None) -> dict:
        """Next JSON line (skipping non-JSON lines, and lines without `key` if given)."""
        deadline = time.monotonic() + timeout
        while True:
            line = self.line(max(0.01, deadline - time.monotonic()))
            try:
                obj = json.loads(line)
            except ValueError:
                continue
            if key is None or key in obj:
                return obj

    def wait(self, timeout: float = 10.0) -> int:
        return self.proc.wait(timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    def __enter__(self) -> "Child":
        return self

    def __exit__(self, *exc) -> None:
        self.kill()


def control_endpoint(proc: subprocess.Popen, lines: list[str]) -> str | None:
    """The endpoint of the `--bus-control` line a `beips run` prints once its control key is reachable,
    read from `proc`'s stdout (each line read is appended to `lines`); None if the process ends first.
    No wall-clock limit: on a loaded machine the line only comes later."""
    for line in proc.stdout:
        lines.append(line)
        if "--bus-control" in line:
            return line.split("--bus-control", 1)[1].split()[0]
    return None


def wait_for_log(path: Path, proc: subprocess.Popen, min_bytes: int = 20000) -> bool:
    """True once the log `path` holds more than `min_bytes` (the bench is stepping); False if `proc` ended
    first. No wall-clock limit, for the same reason."""
    while proc.poll() is None:
        if path.exists() and path.stat().st_size > min_bytes:
            return True
        time.sleep(0.2)
    return path.exists() and path.stat().st_size > min_bytes
