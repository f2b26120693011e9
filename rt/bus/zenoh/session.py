"""Zenoh sessions of the `zenoh` interface: configuration, security options, sharing, the zero-config
rendezvous, and closing everything at interpreter exit.

Multicast scouting is always off, gossip scouting on. Buses with identical configuration in one process
share one session (reference counted). How endpoints, modes and the rendezvous behave for users:
docs/zenoh.md, "Configuration" and "Security".
"""
from __future__ import annotations

import atexit
import json
import logging
import os
import socket
import threading
import time
import weakref
from typing import Any

import can

import zenoh

log = logging.getLogger(__name__)

DEFAULT_RENDEZVOUS = "tcp/127.0.0.1:7447"
RENDEZVOUS_ENV = "BEIPS_ZENOH_RENDEZVOUS"

# security options of the bus (kwargs / URL options) -> zenoh 1.x config keys
SECURITY_KEYS = {
    "tls_root_ca": "transport/link/tls/root_ca_certificate",
    "tls_cert": ("transport/link/tls/listen_certificate", "transport/link/tls/connect_certificate"),
    "tls_key": ("transport/link/tls/listen_private_key", "transport/link/tls/connect_private_key"),
    "tls_mtls": "transport/link/tls/enable_mtls",
    "auth_user": "transport/auth/usrpwd/user",
    "auth_password_file": "transport/auth/usrpwd/password",
    "auth_dictionary_file": "transport/auth/usrpwd/dictionary_file",
}
_SECURITY_FILES = ("tls_root_ca", "tls_cert", "tls_key", "auth_password_file", "auth_dictionary_file")


def rendezvous_endpoint() -> str:
    return os.environ.get(RENDEZVOUS_ENV, "").strip() or DEFAULT_RENDEZVOUS


# --------------------------------------------------------------------------- configuration

def _base_config(mode: str) -> "zenoh.Config":
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "true")
    # reconnect quickly to configured connect endpoints (e.g. a restarted rendezvous hub)
    cfg.insert_json5("connect/retry", json.dumps(
        {"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}))
    return cfg


def security(opts: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    """Validate the security options; returns them as a hashable, sorted tuple (part of the session key).
    Files must exist (a clear error naming the option now, not a TLS handshake failure later)."""
    out = []
    for k, v in opts.items():
        if v is None or v == "":
            continue
        if k not in SECURITY_KEYS:
            raise ValueError(f"unknown zenoh security option {k!r}; known: {', '.join(SECURITY_KEYS)}")
        if k in _SECURITY_FILES:
            if not os.path.isfile(str(v)):
                raise ValueError(f"zenoh {k}: no such file {v!r}")
            v = os.path.abspath(str(v))
        elif k == "tls_mtls":
            v = v if isinstance(v, bool) else str(v).lower() in ("1", "true", "yes")
        else:
            v = str(v)
        out.append((k, v))
    d = dict(out)
    if ("auth_user" in d) != ("auth_password_file" in d):
        raise ValueError("zenoh user/password authentication needs both auth_user and auth_password_file")
    if ("tls_cert" in d) != ("tls_key" in d):
        raise ValueError("zenoh TLS needs both tls_cert and tls_key (or neither, for a connect-only client "
                         "that checks the server against tls_root_ca)")
    return tuple(sorted(out))


def _apply_security(cfg: "zenoh.Config", sec: tuple[tuple[str, Any], ...]) -> None:
    for k, v in sec:
        if k == "auth_password_file":
            with open(v, encoding="utf-8") as f:
                v = f.read().strip()            # the password itself never appears in a URL or argv
        keys = SECURITY_KEYS[k]
        for key in (keys if isinstance(keys, tuple) else (keys,)):
            cfg.insert_json5(key, json.dumps(v))


LEASE_MS = 30_000      # ms, the transport lease of every bus session (config)


def config(mode: str, connect: list[str], listen: list[str], listen_strict: bool,
           sec: tuple[tuple[str, Any], ...] = ()) -> "zenoh.Config":
    """The Zenoh configuration of a bus session: these endpoints exactly, security options applied."""
    cfg = _base_config(mode)
    _apply_security(cfg, sec)
    cfg.insert_json5("connect/endpoints", json.dumps(connect))
    cfg.insert_json5("connect/exit_on_failure", "false")
    # -1: keep retrying the connect endpoints in the background (0 would try once at open and give up,
    # so a node started before the plant's listener came up would never connect)
    cfg.insert_json5("connect/timeout_ms", "-1")
    cfg.insert_json5("listen/endpoints", json.dumps(listen))
    cfg.insert_json5("listen/exit_on_failure", "true" if listen_strict else "false")
    # a peer that stops answering (a stopped or descheduled process) keeps its link this long: Zenoh's
    # default, 10 s, closed the link of a controller stopped for 10 s, and the frames it had queued were
    # lost; lockstep gives a node as long as its acknowledge timeout (30 s) before it names it
    cfg.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    return cfg


# --------------------------------------------------------------------------- shared sessions

class SharedSession:
    """One open Zenoh session and the buses using it (`refs`)."""

    def __init__(self, session: "zenoh.Session", key: tuple, role: str, connect: list[str], listen: list[str]):
        self.session = session
        self.key = key
        self.role = role  # "hub", "peer", "router", "client", "explicit"
        self.connect = connect
        self.listen = listen
        self.refs = 0


_sessions: dict[tuple, SharedSession] = {}
_sessions_lock = threading.Lock()
_live_buses: "weakref.WeakSet[Any]" = weakref.WeakSet()


def open_session(mode: str, connect: list[str], listen: list[str],
                 sec: tuple[tuple[str, Any], ...] = ()) -> SharedSession:
    """Open (or share) the Zenoh session for a configuration; release it with `release_session`."""
    zero_config = mode == "peer" and not connect and not listen
    if zero_config and sec:
        raise ValueError("zenoh TLS/authentication options need explicit connect=/listen= endpoints "
                         "(e.g. listen=tls/127.0.0.1:7448), not the zero-config rendezvous")
    key = (mode, tuple(connect), tuple(listen), rendezvous_endpoint() if zero_config else None, sec)
    with _sessions_lock:
        shared = _sessions.get(key)
        if shared is not None and not shared.session.is_closed():
            shared.refs += 1
            return shared
        shared = _open_rendezvous(key) if zero_config else _open_explicit(key, mode, connect, listen, sec)
        shared.refs = 1
        _sessions[key] = shared
        return shared


def _open_rendezvous(key: tuple) -> SharedSession:
    """Zero-config: listen on the rendezvous endpoint (the hub), or connect to the hub holding it."""
    rv = rendezvous_endpoint()
    try:
        sess = zenoh.open(config("peer", [], [rv], listen_strict=True))
        return SharedSession(sess, key, "hub", [], [rv])
    except zenoh.ZError as exc:
        log.debug("rendezvous %s taken (%s): connecting to it", rv, exc)
    eph = [_ephemeral_like(rv)]
    sess = zenoh.open(config("peer", [rv], eph, listen_strict=False))
    shared = SharedSession(sess, key, "peer", [rv], eph)
    if not tcp_reachable(rv):
        log.warning("zenoh rendezvous %s is taken but not reachable; this bus is isolated "
                    "until it comes back (give explicit connect=/listen= endpoints)", rv)
    return shared


def _open_explicit(key: tuple, mode: str, connect: list[str], listen: list[str],
                   sec: tuple[tuple[str, Any], ...]) -> SharedSession:
    if mode == "router" and not listen:
        listen = [DEFAULT_RENDEZVOUS]
    if mode == "client" and not connect:
        connect = [rendezvous_endpoint()]
    if mode == "peer" and not listen:
        listen = [_ephemeral_like(connect[0]) if connect else "tcp/127.0.0.1:0"]
    if mode == "client":
        listen = []
        _check_admitted(connect, sec)
    try:
        sess = zenoh.open(config(mode, connect, listen, listen_strict=True, sec=sec))
    except zenoh.ZError as exc:
        raise can.CanInitializationError(
            f"cannot open zenoh session (mode={mode}, connect={connect}, listen={listen}): {exc}"
        ) from exc
    return SharedSession(sess, key, mode, connect, listen)


class ZenohAuthError(can.CanInitializationError, PermissionError):
    """The router at a client's endpoint refuses its session (credentials, certificate)."""


ADMIT_TRIES = 3               # refusals in a row, the endpoint reachable, before a client gives up


def _check_admitted(connect: list[str], sec: tuple[tuple[str, Any], ...]) -> None:
    """Before a client opens its session - which, with connect/timeout_ms -1, waits for its router as
    long as it takes - make sure the router admits it: once a tcp/ or tls/ endpoint accepts connections,
    one-shot sessions with the same credentials must open; ADMIT_TRIES refusals in a row (a wrong
    password, a user not in the router's dictionary, no or a foreign certificate) raise ZenohAuthError
    within seconds instead of retrying forever. A router not up yet is waited for, as before."""
    if not connect or any(ep.partition("/")[0] not in ("tcp", "tls") for ep in connect):
        return
    refused = 0
    while True:
        if not any(tcp_reachable(ep.replace("tls/", "tcp/", 1)) for ep in connect):
            refused = 0
            time.sleep(0.5)
            continue
        cfg = config("client", connect, [], listen_strict=True, sec=sec)
        cfg.insert_json5("connect/timeout_ms", "0")
        cfg.insert_json5("connect/exit_on_failure", "true")
        try:
            zenoh.open(cfg).close()
            return
        except zenoh.ZError:
            refused += 1
        if refused >= ADMIT_TRIES:
            user = dict(sec).get("auth_user")
            raise ZenohAuthError(
                f"zenoh: {', '.join(connect)} refused the session {ADMIT_TRIES} times"
                + (f" for user {user}: wrong password, or a user its router does not know" if user else
                   ": the router requires credentials (auth_user=, auth_password_file=)")
                + (" - or a certificate it does not accept" if any(ep.startswith("tls/") for ep in connect) else "")
                + "; the router's log says which (beips router --log warn,zenoh_transport=debug)")
        time.sleep(0.3)


def release_session(shared: SharedSession) -> None:
    """A bus no longer uses `shared`; the last one closes it."""
    with _sessions_lock:
        shared.refs -= 1
        if shared.refs > 0:
            return
        if _sessions.get(shared.key) is shared:
            del _sessions[shared.key]
    try:
        shared.session.close()
    except Exception:  # pragma: no cover - closing twice / at interpreter exit
        log.debug("zenoh session close failed", exc_info=True)


def _ephemeral_like(endpoint: str) -> str:
    """An ephemeral-port listen endpoint on the same host as `endpoint` (loopback by default)."""
    proto, _, addr = endpoint.partition("/")
    host = addr.rsplit(":", 1)[0] if ":" in addr else "127.0.0.1"
    if proto != "tcp" or not host:
        return "tcp/127.0.0.1:0"
    return f"tcp/{host}:0"


def tcp_reachable(endpoint: str, timeout: float = 0.3) -> bool:
    """Whether a TCP connection to a `tcp/host:port` endpoint succeeds (True for other protocols)."""
    proto, _, addr = endpoint.partition("/")
    if proto != "tcp" or ":" not in addr:
        return True  # cannot check; assume fine
    host, port = addr.rsplit(":", 1)
    host = host.strip("[]")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return True
    except OSError:
        return False


def list_channels(key_prefix: str) -> list[str]:
    """Channels with at least one bus open (liveliness tokens under `key_prefix`), found through the
    zero-config rendezvous; [] when it is not reachable."""
    rv = rendezvous_endpoint()
    if not tcp_reachable(rv, timeout=0.2):
        return []
    channels: set[str] = set()
    try:
        with zenoh.open(config("peer", [rv], [], listen_strict=False)) as sess:
            for reply in sess.liveliness().get(f"{key_prefix}/**", timeout=1.0):
                if reply.ok is None:
                    continue
                head, sep, _ = str(reply.ok.key_expr).rpartition("/members/")
                if sep and head.startswith(key_prefix + "/"):
                    channels.add(head[len(key_prefix) + 1:])
    except Exception:
        log.debug("zenoh detection failed", exc_info=True)
        return []
    return sorted(channels)


# --------------------------------------------------------------------------- interpreter exit

def track(bus: Any) -> None:
    """Shut `bus` down at interpreter exit if it is still open then."""
    _live_buses.add(bus)


def untrack(bus: Any) -> None:
    _live_buses.discard(bus)


def _close_everything() -> None:
    # zenoh-python runs Python callbacks in non-daemon threads that live as long as the subscriber:
    # an open bus would make interpreter shutdown wait forever in threading._shutdown(). So shut
    # every bus down first. threading._register_atexit hooks run *before* non-daemon threads are
    # joined (plain atexit hooks run after, too late); it is what concurrent.futures uses.
    for bus in list(_live_buses):
        try:
            bus.shutdown()
        except Exception:  # pragma: no cover
            pass
    with _sessions_lock:
        leftovers = list(_sessions.values())
        _sessions.clear()
    for s in leftovers:
        try:
            s.session.close()
        except Exception:  # pragma: no cover
            pass


try:
    threading._register_atexit(_close_everything)  # type: ignore[attr-defined]
except (AttributeError, RuntimeError):  # pragma: no cover - other Pythons / already shutting down
    atexit.register(_close_everything)
