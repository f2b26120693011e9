"""Rerun processes and sinks of the telemetry node: the recording stream, where it goes (a .rrd file, a
desktop viewer, a web viewer and gRPC server on 127.0.0.1, a running viewer), and compacting the .rrd
afterwards (`rerun rrd optimize`).

    rec = new_recording()                                # a non-global RecordingStream
    sinks = open_sinks(rec, save="telemetry.rrd", serve=True)
    ...                                                  # log (TelemetryNode / TelemetryLogger)
    rec.flush(); rec.disconnect(); sinks.close()
    optimize_rrd("telemetry.rrd")                        # compact, add the footer

Every Rerun child process gets analytics off (analytics_off_env) and binds 127.0.0.1 only.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

APP_ID = "beips"


def analytics_off_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for Rerun processes with analytics off.

    Rerun's analytics (re_analytics) are disabled when it detects CI (env ``CI`` set) unless
    ``FORCE_RERUN_ANALYTICS`` is set; there is no dedicated opt-out variable, and the persistent opt-out
    (``rerun analytics disable``) writes to HOME, which we never do. Set ``BEIPS_RERUN_ANALYTICS=1`` to
    leave Rerun's own default alone.
    """
    env = dict(os.environ if env is None else env)
    if env.get("BEIPS_RERUN_ANALYTICS") != "1":
        env.setdefault("CI", "true")
        env.pop("FORCE_RERUN_ANALYTICS", None)
    return env


def new_recording(application_id: str = APP_ID, recording_id: str | None = None):
    """A non-global RecordingStream (several can live in one process)."""
    import uuid

    import rerun as rr
    return rr.RecordingStream(application_id, recording_id=recording_id or str(uuid.uuid4()),
                              make_default=False, make_thread_default=False)


def rerun_executable() -> str:
    """Path of the `rerun` binary shipped with rerun-sdk (the `rerun_cli` package).

    Not the `.venv/bin/rerun` entry-point script: that is a Python wrapper running the binary as its
    child, so terminating it would orphan the real server (and its listening sockets)."""
    import shutil
    from pathlib import Path
    env = os.environ.get("RERUN_CLI_PATH")
    if env and Path(env).exists():
        return env
    try:
        import rerun_cli
        p = Path(rerun_cli.__file__).with_name("rerun")
        if p.exists():
            return str(p)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun CLI was not found (install rerun-sdk in this environment)")
    return found


# time allowed for `rerun rrd optimize`: it takes about 0.1 s per MB of .rrd; the budget is about three
# times that (a loaded machine), and at least a minute
OPTIMIZE_S_PER_MB = 0.25
OPTIMIZE_MIN_S = 60.0


def optimize_budget_s(path: str) -> float:
    """Seconds to allow `optimize_rrd(path)` (from the file's size now)."""
    try:
        mb = os.path.getsize(path) / 1e6
    except OSError:
        mb = 0.0
    return max(OPTIMIZE_MIN_S, OPTIMIZE_S_PER_MB * mb)


def optimize_rrd(path: str, timeout: float | None = None) -> None:
    """`rerun rrd optimize` in place: compact chunks and write a footer (manifest) for random access.
    The compactor writes to its standard output, an unnamed file in the same directory (O_TMPFILE) that gets
    its name only when complete: a failure, a timeout (default optimize_budget_s), an interruption
    (KeyboardInterrupt, SystemExit) or a kill of this process leaves no partial file and `path` as it was;
    the compactor dies with this process (PR_SET_PDEATHSIG)."""
    import subprocess
    timeout = optimize_budget_s(path) if timeout is None else timeout
    out = _CompactOutput(path)
    try:
        p = subprocess.Popen([rerun_executable(), "rrd", "optimize", str(path)], env=analytics_off_env(),
                             stdin=subprocess.DEVNULL, stdout=out.fd, stderr=subprocess.PIPE, text=True,
                             preexec_fn=_die_with_parent)
        try:
            _, err = p.communicate(timeout=timeout)
            if p.returncode != 0:
                raise RuntimeError(f"rerun rrd optimize failed ({p.returncode}): {err.strip()[-500:]}")
        except BaseException:
            p.kill()
            p.wait()
            raise
        finally:
            p.stderr.close()
        out.install()
    finally:
        out.close()


class _CompactOutput:
    """Where the compactor writes: an O_TMPFILE in the file's directory, linked over the file when complete
    (where the file system has no O_TMPFILE: `<path>.optimizing`, removed unless installed)."""

    def __init__(self, path: str):
        from rt.base.storage import open_unnamed
        self.path = os.path.abspath(path)
        self.named = None
        try:
            self.fd = open_unnamed(os.path.dirname(self.path))
        except (OSError, AttributeError):
            self.named = f"{self.path}.optimizing"
            self.fd = os.open(self.named, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)

    def install(self) -> None:
        from rt.base.storage import link_unnamed
        if self.named is None:
            link_unnamed(self.fd, self.path)
        else:
            os.replace(self.named, self.path)
            self.named = None

    def close(self) -> None:
        os.close(self.fd)
        if self.named is not None:
            try:
                os.unlink(self.named)
            except OSError:
                pass


def _die_with_parent() -> None:  # runs in the rerun child between fork and exec
    """PR_SET_PDEATHSIG(SIGTERM): a SIGKILLed node leaves no `rerun --serve-web` behind."""
    try:
        import ctypes
        import signal
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except Exception:  # noqa: BLE001 - best effort (non-Linux)
        pass


def has_display(env: dict | None = None) -> bool:
    env = os.environ if env is None else env
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def wait_port(port: int, proc=None, timeout: float = 15.0) -> None:
    """Wait until something listens on 127.0.0.1:`port`; RuntimeError if `proc` (a Popen) exits first,
    TimeoutError after `timeout` seconds."""
    import socket
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"rerun exited with status {proc.returncode} before listening on {port}")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout:g} s")


@dataclass
class Sinks:
    """What open_sinks() set up: URLs to print, child processes and servers to stop at the end."""
    save: str | None = None
    grpc_url: str | None = None       # where the recording is streamed (spawned viewer / server / --connect)
    web_url: str | None = None        # served web viewer, with ?url= pointing at the gRPC server
    procs: list = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    servers: list = field(default_factory=list)     # the loopback web viewer (rt/telemetry/webview.py)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the web viewer's server and the `rerun --serve-web` child (a spawned desktop viewer is left to
        the user)."""
        for srv in self.servers:
            srv.close()
        self.servers.clear()
        for p, keep in self.procs:
            if keep or p.poll() is not None:
                continue
            p.terminate()
            try:
                p.wait(timeout)
            except Exception:  # noqa: BLE001
                p.kill()
                p.wait(timeout)


def open_sinks(rec, *, save: str | None = None, spawn: bool = False, connect: str | None = None,
               serve: bool = False, web_port: int = 9090, grpc_port: int = 9876, viewer_port: int = 9876,
               server_memory_limit: str = "1GiB", write_footer: bool = False, log_dir: str | None = None) -> Sinks:
    """Attach the requested sinks to `rec` (set_sinks replaces any previous sink).

    save:    FileSink (.rrd; valid after rec.flush() + rec.disconnect()). write_footer=False by default:
             the SDK keeps one manifest entry per chunk in memory until the footer is written, and the
             node writes ~flush_hz x (number of entities) chunks per second (hundreds, ~1 kB each:
             tens of MB per minute), so a footer costs memory without bound on long runs. A footerless .rrd
             is valid (`rerun rrd verify --check-footers false`, the viewer, RrdReader.stream()), a killed
             writer's too; optimize_rrd() compacts the chunks and adds the footer afterwards.
    connect: GrpcSink to a running viewer/server (``rerun+http://127.0.0.1:9876/proxy``).
    spawn:   start the desktop viewer (``rerun --bind 127.0.0.1 --port viewer_port``) if a display exists,
             else a clear message in Sinks.messages and no viewer.
    serve:   the web viewer on web_port and a gRPC server on grpc_port, both on 127.0.0.1 only (`_serve`), and
             stream to it over gRPC.
    """
    import rerun as rr
    out = Sinks()
    sinks = []
    env = analytics_off_env()
    if save:
        from pathlib import Path
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save), write_footer=write_footer))
        out.save = str(save)
    urls = [connect] if connect else []
    if log_dir:
        from pathlib import Path
        Path(log_dir).mkdir(parents=True, exist_ok=True)
    if serve:
        urls.append(_serve(out, env, web_port, grpc_port, server_memory_limit, log_dir))
    if spawn:
        url = _spawn(out, env, viewer_port)
        if url:
            urls.append(url)
    for u in urls:
        sinks.append(rr.GrpcSink(u))
    out.grpc_url = urls[-1] if urls else None
    if sinks:
        rec.set_sinks(*sinks)
    return out


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(out: Sinks, env: dict, web_port: int, grpc_port: int, memory_limit: str, log_dir: str | None) -> str:
    """``rerun --serve-web --bind 127.0.0.1`` (its web server on a private port, gRPC on grpc_port - the SDK's
    in-process serve_web_viewer() binds 0.0.0.0 and has no bind argument in 0.41), and in front of it the
    loopback viewer server on web_port (rt/telemetry/webview.py: the page makes no request off the machine).
    Returns the gRPC URL to stream to."""
    import subprocess
    from urllib.parse import quote

    from rt.telemetry.webview import LoopbackViewer
    upstream = _free_port()
    argv = [rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(upstream),
            "--port", str(grpc_port), "--server-memory-limit", memory_limit]
    log = open(os.path.join(log_dir, "rerun-serve.log"), "ab") if log_dir else subprocess.DEVNULL
    p = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                         start_new_session=True, preexec_fn=_die_with_parent)
    out.procs.append((p, False))
    wait_port(grpc_port, p)
    wait_port(upstream, p)
    out.servers.append(LoopbackViewer(web_port, upstream, grpc_port).start())
    g = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    out.web_url = f"http://127.0.0.1:{web_port}/?url={quote(g, safe='')}"
    out.messages.append(f"web viewer: {out.web_url}  (gRPC {g}; both on 127.0.0.1 only; the page asks nothing "
                        f"of other machines)")
    return g


def _spawn(out: Sinks, env: dict, viewer_port: int) -> str | None:
    """The desktop viewer, if a display exists (its gRPC URL), else a message and None."""
    import subprocess
    if not has_display(env):
        out.messages.append("no display (DISPLAY/WAYLAND_DISPLAY unset): not spawning the desktop viewer; "
                            "use --serve for the web viewer on 127.0.0.1, --save FILE.rrd, or "
                            "--connect URL to a viewer running elsewhere")
        return None
    argv = [rerun_executable(), "--bind", "127.0.0.1", "--port", str(viewer_port),
            "--expect-data-soon", "--hide-welcome-screen"]
    p = subprocess.Popen(argv, env={**env, "RERUN_APP_ONLY": "true"}, stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    out.procs.append((p, True))
    wait_port(viewer_port, p)
    out.messages.append(f"spawned the Rerun viewer (pid {p.pid}) on 127.0.0.1:{viewer_port}")
    return f"rerun+http://127.0.0.1:{viewer_port}/proxy"
