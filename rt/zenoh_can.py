"""A python-can interface that carries CAN frames over Zenoh: `can.Bus(interface="zenoh", channel="X")`.

Registered through the `can.interface` entry point (`zenoh = "rt.zenoh_can:ZenohBus"`), so every tool
built on python-can (Notifier, send_periodic, can.logger, the gateway) works on it unchanged.

Model
-----
A *channel* is one virtual CAN segment. Every frame sent on channel X is published on the Zenoh key
``beips/can/X/frames`` (or ``beips/can/X/frames/<tag>``, see *source tags*) and received by every other
bus open on X, in this or any other process
(own frames come back only with ``receive_own_messages=True``, as with SocketCAN). Frames from one
sender keep their order: the publisher is RELIABLE with BLOCK congestion control, so a slow receiver
slows the sender down instead of losing frames. Each bus also holds a liveliness token
``beips/can/X/members/<sender id>`` so peers can wait for each other (`wait_for_peers`) and
`can.detect_available_configs("zenoh")` can list channels in use.

Wire format (version 1), little-endian, header `<BBBBQIId` (28 bytes) followed by the data bytes:
    version u8 | flags u8 | dlc u8 | len(data) u8 | sender id u64 | sequence u32 | arbitration id u32 |
    sender timestamp f64 (time.time() at send) | data[len]
flags: bit0 extended id, bit1 remote, bit2 error frame, bit3 CAN FD, bit4 bitrate switch, bit5 ESI.
The sender id is random per bus; the sequence number counts frames per sender (gaps are counted in
`stats["lost"]`). Payloads that do not decode are counted in `stats["malformed"]` and dropped.

Configuration (keyword arguments, or `zenoh:X?connect=...&listen=...&mode=...` bus URLs)
------------------------------------------------------------------------------------------
Multicast scouting is always off (it would send on the real network); gossip scouting is on so peers
mesh with each other. Endpoints default to loopback:

* nothing given, peer mode (the default) - *zero-config rendezvous*: the bus tries to listen on the
  well-known ``tcp/127.0.0.1:7447`` (override with env ``BEIPS_ZENOH_RENDEZVOUS``). If that port is
  taken, it connects to it instead and listens on an ephemeral loopback port, so later peers mesh with
  it through gossip. Two processes that just open ``can.Bus(interface="zenoh", channel="X")`` find
  each other.
  When the process holding 7447 exits: peers already meshed keep talking to each other directly (gossip
  gave them each other's ephemeral endpoints), but frames to/from the hub itself stop. The peers keep
  retrying to connect to 7447 (every <= 2 s); the next process that opens a zero-config bus finds the
  port free, becomes the new hub, and the surviving peers reconnect to it. A peer that started when the
  hub was gone and saw the port free becomes the hub itself. If something that is not Zenoh holds 7447,
  zero-config buses are isolated (a warning is logged): give explicit endpoints.
* ``connect=[...]`` and/or ``listen=[...]`` given: exactly those (a peer given only ``connect``
  also listens on an ephemeral loopback port for gossip meshing). No fallback.
* ``mode="router"``: a Python session acting as Zenoh router (there is no zenohd here); default listen
  ``tcp/127.0.0.1:7447``. ``mode="client"``: default connect ``tcp/127.0.0.1:7447``, no listen.

Security (TLS, user/password) for a bench spread over machines: ``tls_root_ca=``, ``tls_cert=``,
``tls_key=`` (PEM files; the certificate serves both listening on and connecting to ``tls/host:port``
endpoints, its SAN must name the host or IP the peers use), ``tls_mtls=true`` (peers must present a
certificate too), ``auth_user=`` + ``auth_password_file=`` (Zenoh usrpwd authentication; the password is
read from the file, so it never shows in a bus URL, argv or log) and ``auth_dictionary_file=``
(``user:password`` lines accepted from peers). Mapped onto the zenoh 1.x keys ``transport/link/tls/*``
and ``transport/auth/usrpwd/*``; tests/test_zenoh_tls.py runs it across processes.

Buses with identical configuration in one process share one Zenoh session (reference counted), which
keeps socket counts low; they still see each other's frames (filtered by sender id, not session).

Source tags (``tag=``, ``accept_from=``): a bus given ``tag="PLANT"`` publishes under
``beips/can/X/frames/PLANT``; a bus given ``accept_from=["PLANT"]`` subscribes to exactly those tags
instead of ``beips/can/X/frames/**`` (everything, the default, which includes untagged and tagged
senders). Zenoh routes by key on the *sending* side, so frames from other sources never reach such a bus
at all - unlike `set_filters`, which still pays the transport's receive cost (~50 us of Rust plus ~50 us
of Python per sample on a 2-core VM) for every frame it then discards. The lockstep SIL uses it so that
each controller receives the plant's frames but not the other controllers' (rt/launcher.py `bus_urls`).
A tag is a bus property, like a CAN node's transmit wiring: a bus that accepts only "PLANT" does not see
a frame that some other, differently tagged bus sends, even with a matching ID.

Log stream (``stream="log"``): a process that sees every frame of the segment (the plant node, which
receives everything and records the CAN log) can republish them in batches with `publish_log(frames)`
on ``beips/can/X/log``, each frame with the wall time at which that process sent or received it. A bus
opened with ``stream="log"`` is receive-only and reads that stream instead of the segment: the same
frames in the same order, timestamps = the publisher's (not the arrival time), ~100 frames per Zenoh
sample instead of ~4. It is lossless: the reader's queue is a bounded FIFO (`LOG_FIFO_SAMPLES` samples,
~30 000 frames) and a reader that falls that far behind holds up the publisher (the RELIABLE/BLOCK
publisher's put waits) - the lockstep run then goes at the reader's pace - instead of losing frames
(a reader stalled for good is dropped by Zenoh after its congestion-control timeout, and the run goes on). The launcher's telemetry node uses it (rt/launcher.py): at ~100-150 us of CPU per
received Zenoh sample on a 2-core VM, sniffing the lockstep segment directly cost the telemetry node
about 1 ms per plant step. `publish_log` is a no-op (no encoding) while nobody subscribes.

Lanes (``lane=<period ms>``, lockstep only): in lockstep a controller of period P acts only on every
(P / plant step)-th SimClock, yet a segment subscriber is woken for every plant burst (~150 us of CPU per
Zenoh sample here). A sender that opened a lane (`open_lane(P)`) keeps a copy of every payload it sends
and `flush_lane(P)` republishes them, unchanged (same sender id and sequence numbers) and in order, as
one sample on ``beips/can/X/lane/<P>``; the plant flushes a lane right after the SimClock at which
P-period nodes are due. A bus opened with ``lane=P`` subscribes to that key instead of the frame stream:
it receives exactly the frames a segment subscriber receives from that sender, in the same order, only
batched up to the step where it has to act (rt/plant_node.py, rt/launcher.py `controller_url`). The lane
key is outside ``frames/``, so no segment subscriber sees the frames twice. In real time a lane would
delay frames, so it is not used there.

Receive path (``rx_mode``): by default ("channel") the bus's one subscriber delivers into a Zenoh ring
channel and `recv` takes samples from it in the calling thread, so a received sample wakes one thread
(the receiver) instead of two (zenoh-python runs Python callbacks in a dispatch thread, which would then
hand each frame to the receiving thread through a queue): measured ~20 % less CPU per sample and ~60 us
less round-trip latency on this 2-core VM. The ring holds `rx_queue_size` samples; a receiver that falls
that far behind loses the oldest ones (counted in `stats["lost"]` from the sequence numbers when it reads
again) and never stalls the session. Zenoh channels have no receive timeout, so a `recv(timeout)` that
has to wait arms a per-bus waker thread, which at the deadline puts a wake-up sample to this session
only (``Locality.SESSION_LOCAL``, never on the network). It carries no frames: a receiver that gets one
(its own, or another bus's of the session) just checks its own deadline and waits on if it has not passed. The waker
sleeps toward the earliest deadline, so a run of `recv` calls that get their frames in time costs it no
wake-ups. One thread should read a channel-mode bus (as with python-can's Notifier); several concurrent
readers get their frames but may overrun their timeouts. ``rx_mode="callback"`` (used automatically with several `accept_from` tags or
``receive_own_messages``): the subscriber callback decodes and pushes into a `queue.SimpleQueue` (never
blocks), `_recv_internal` pops; bounded by `rx_queue_size` frames, overflow drops the newest frame and
counts `stats["overflow"]`, like a CAN controller's rx FIFO.
Timestamps of received messages are the local arrival time (like a CAN controller); pass
``timestamp="sender"`` to get the sender's send time instead. `send(timeout=...)` ignores the timeout:
a put blocks only while Zenoh's transmit queue is full.
"""
from __future__ import annotations

import atexit
import collections
import json
import logging
import os
import queue
import re
import socket
import struct
import threading
import time
import weakref
from typing import Any, Sequence

import can
from can import BusABC, BusState, CanOperationError, CanProtocol, Message

import zenoh

log = logging.getLogger(__name__)

WIRE_VERSION = 1
HEADER = struct.Struct("<BBBBQIId")
KEY_PREFIX = "beips/can"
DEFAULT_RENDEZVOUS = "tcp/127.0.0.1:7447"
RENDEZVOUS_ENV = "BEIPS_ZENOH_RENDEZVOUS"
MODES = ("peer", "router", "client")
_TAG_RE = re.compile(r"^[A-Za-z0-9_.-]+$")

F_EXT, F_RTR, F_ERR, F_FD, F_BRS, F_ESI = 1, 2, 4, 8, 16, 32
_WAKE_MAGIC = b"\xfe"      # a wake-up sample (never a wire version); the receiver checks its own deadline
_KNOWN_FLAGS = F_EXT | F_RTR | F_ERR | F_FD | F_BRS | F_ESI


# the log-stream reader's queue (samples of ~128 frames): bounded, and when full the publisher waits
LOG_FIFO_SAMPLES = 256


class MalformedFrame(ValueError):
    """A Zenoh payload that is not a version-1 CAN frame."""


def rendezvous_endpoint() -> str:
    return os.environ.get(RENDEZVOUS_ENV, "").strip() or DEFAULT_RENDEZVOUS


def encode_frame(msg: Message, sender: int, seq: int, timestamp: float | None = None) -> bytes:
    """Encode a python-can Message into the version-1 wire format."""
    data = bytes(msg.data or b"")
    if len(data) > 64:
        raise ValueError(f"CAN frame data too long: {len(data)} bytes (max 64)")
    aid = int(msg.arbitration_id)
    limit = 0x1FFFFFFF if msg.is_extended_id else 0x7FF
    if not 0 <= aid <= limit:
        raise ValueError(f"arbitration id 0x{aid:X} out of range for "
                         f"{'extended' if msg.is_extended_id else 'standard'} frame")
    flags = ((F_EXT if msg.is_extended_id else 0) | (F_RTR if msg.is_remote_frame else 0)
             | (F_ERR if msg.is_error_frame else 0) | (F_FD if msg.is_fd else 0)
             | (F_BRS if msg.bitrate_switch else 0) | (F_ESI if msg.error_state_indicator else 0))
    dlc = int(msg.dlc) if msg.dlc is not None else len(data)
    if not 0 <= dlc <= 64:
        raise ValueError(f"bad dlc {dlc}")
    ts = time.time() if timestamp is None else float(timestamp)
    return HEADER.pack(WIRE_VERSION, flags, dlc, len(data), sender & 0xFFFFFFFFFFFFFFFF,
                       seq & 0xFFFFFFFF, aid, ts) + data


def split_frames(payload: bytes) -> list[bytes]:
    """Split a payload carrying one or more concatenated frames (`ZenohBus.send_many`) into single-frame
    payloads. Raises MalformedFrame if the lengths do not add up."""
    out = []
    off, total = 0, len(payload)
    while off < total:
        if total - off < HEADER.size:
            raise MalformedFrame(f"truncated frame header at byte {off}")
        n = payload[off + 3]
        end = off + HEADER.size + n
        if end > total:
            raise MalformedFrame(f"frame at byte {off} runs past the payload ({end} > {total})")
        out.append(payload[off:end])
        off = end
    if not out:
        raise MalformedFrame("empty payload")
    return out


def decode_frame(payload: bytes) -> tuple[int, int, float, Message]:
    """Decode a wire payload -> (sender, seq, sender_timestamp, Message). Raises MalformedFrame."""
    if len(payload) < HEADER.size:
        raise MalformedFrame(f"payload too short ({len(payload)} bytes)")
    version, flags, dlc, n, sender, seq, aid, ts = HEADER.unpack_from(payload)
    if version != WIRE_VERSION:
        raise MalformedFrame(f"unknown wire version {version}")
    if flags & ~_KNOWN_FLAGS:
        raise MalformedFrame(f"unknown flags 0x{flags:02X}")
    if len(payload) != HEADER.size + n or n > 64 or dlc > 64:
        raise MalformedFrame(f"length mismatch: header says {n} data bytes, got {len(payload) - HEADER.size}")
    if aid > (0x1FFFFFFF if flags & F_EXT else 0x7FF):
        raise MalformedFrame(f"arbitration id 0x{aid:X} out of range")
    if ts != ts:  # NaN
        raise MalformedFrame("NaN timestamp")
    msg = Message(
        timestamp=ts, arbitration_id=aid, is_extended_id=bool(flags & F_EXT),
        is_remote_frame=bool(flags & F_RTR), is_error_frame=bool(flags & F_ERR),
        is_fd=bool(flags & F_FD), bitrate_switch=bool(flags & F_BRS),
        error_state_indicator=bool(flags & F_ESI), dlc=dlc, data=payload[HEADER.size:],
        check=False,
    )
    return sender, seq, ts, msg


# --------------------------------------------------------------------------- sessions

def _as_list(v: Any) -> list[str]:
    if v is None:
        return []
    if isinstance(v, str):
        return [e.strip() for e in v.split(",") if e.strip()]
    return [str(e) for e in v]


def _base_config(mode: str) -> "zenoh.Config":
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "true")
    # reconnect quickly to configured connect endpoints (e.g. a restarted rendezvous hub)
    cfg.insert_json5("connect/retry", json.dumps(
        {"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}))
    return cfg


# security options of the bus (kwargs / URL options) -> zenoh 1.x config keys
_SECURITY_KEYS = {
    "tls_root_ca": "transport/link/tls/root_ca_certificate",
    "tls_cert": ("transport/link/tls/listen_certificate", "transport/link/tls/connect_certificate"),
    "tls_key": ("transport/link/tls/listen_private_key", "transport/link/tls/connect_private_key"),
    "tls_mtls": "transport/link/tls/enable_mtls",
    "auth_user": "transport/auth/usrpwd/user",
    "auth_password_file": "transport/auth/usrpwd/password",
    "auth_dictionary_file": "transport/auth/usrpwd/dictionary_file",
}
_SECURITY_FILES = ("tls_root_ca", "tls_cert", "tls_key", "auth_password_file", "auth_dictionary_file")


def _security(opts: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    """Validate the security options; returns them as a hashable, sorted tuple (part of the session key).
    Files must exist (a clear error naming the option now, not a TLS handshake failure later)."""
    out = []
    for k, v in opts.items():
        if v is None or v == "":
            continue
        if k not in _SECURITY_KEYS:
            raise ValueError(f"unknown zenoh security option {k!r}; known: {', '.join(_SECURITY_KEYS)}")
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


def _apply_security(cfg: "zenoh.Config", security: tuple[tuple[str, Any], ...]) -> None:
    for k, v in security:
        if k == "auth_password_file":
            with open(v, encoding="utf-8") as f:
                v = f.read().strip()            # the password itself never appears in a URL or argv
        keys = _SECURITY_KEYS[k]
        for key in (keys if isinstance(keys, tuple) else (keys,)):
            cfg.insert_json5(key, json.dumps(v))


def _config(mode: str, connect: list[str], listen: list[str], listen_strict: bool,
            security: tuple[tuple[str, Any], ...] = ()) -> "zenoh.Config":
    cfg = _base_config(mode)
    _apply_security(cfg, security)
    cfg.insert_json5("connect/endpoints", json.dumps(connect))
    cfg.insert_json5("connect/exit_on_failure", "false")
    # -1: keep retrying the connect endpoints in the background (0 would try once at open and give up,
    # so a node started before the plant's listener came up would never connect)
    cfg.insert_json5("connect/timeout_ms", "-1")
    cfg.insert_json5("listen/endpoints", json.dumps(listen))
    cfg.insert_json5("listen/exit_on_failure", "true" if listen_strict else "false")
    return cfg


class _SharedSession:
    def __init__(self, session: "zenoh.Session", key: tuple, role: str, connect: list[str], listen: list[str]):
        self.session = session
        self.key = key
        self.role = role  # "hub", "peer", "router", "client", "explicit"
        self.connect = connect
        self.listen = listen
        self.refs = 0


_sessions: dict[tuple, _SharedSession] = {}
_sessions_lock = threading.Lock()
_live_buses: "weakref.WeakSet[ZenohBus]" = weakref.WeakSet()


def _open_session(mode: str, connect: list[str], listen: list[str],
                  security: tuple[tuple[str, Any], ...] = ()) -> _SharedSession:
    """Open (or share) the Zenoh session for a configuration; see the module docstring."""
    zero_config = mode == "peer" and not connect and not listen
    if zero_config and security:
        raise ValueError("zenoh TLS/authentication options need explicit connect=/listen= endpoints "
                         "(e.g. listen=tls/127.0.0.1:7448), not the zero-config rendezvous")
    key = (mode, tuple(connect), tuple(listen), rendezvous_endpoint() if zero_config else None, security)
    with _sessions_lock:
        shared = _sessions.get(key)
        if shared is not None and not shared.session.is_closed():
            shared.refs += 1
            return shared
        if zero_config:
            rv = rendezvous_endpoint()
            try:
                sess = zenoh.open(_config("peer", [], [rv], listen_strict=True))
                shared = _SharedSession(sess, key, "hub", [], [rv])
            except zenoh.ZError as exc:
                log.debug("rendezvous %s taken (%s): connecting to it", rv, exc)
                eph = [_ephemeral_like(rv)]
                sess = zenoh.open(_config("peer", [rv], eph, listen_strict=False))
                shared = _SharedSession(sess, key, "peer", [rv], eph)
                if not _tcp_reachable(rv):
                    log.warning("zenoh rendezvous %s is taken but not reachable; this bus is isolated "
                                "until it comes back (give explicit connect=/listen= endpoints)", rv)
        else:
            if mode == "router" and not listen:
                listen = [DEFAULT_RENDEZVOUS]
            if mode == "client" and not connect:
                connect = [rendezvous_endpoint()]
            if mode == "peer" and not listen:
                listen = [_ephemeral_like(connect[0]) if connect else "tcp/127.0.0.1:0"]
            if mode == "client":
                listen = []
            try:
                sess = zenoh.open(_config(mode, connect, listen, listen_strict=True, security=security))
            except zenoh.ZError as exc:
                raise can.CanInitializationError(
                    f"cannot open zenoh session (mode={mode}, connect={connect}, listen={listen}): {exc}"
                ) from exc
            shared = _SharedSession(sess, key, mode, connect, listen)
        shared.refs = 1
        _sessions[key] = shared
        return shared


def _release_session(shared: _SharedSession) -> None:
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


def _tcp_reachable(endpoint: str, timeout: float = 0.3) -> bool:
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


# --------------------------------------------------------------------------- the bus

_STOP = object()


class ZenohBus(BusABC):
    """python-can bus over Zenoh (see the module docstring for the model and the options).

    :param channel: channel name (a Zenoh key chunk: letters, digits, ``_-.``, optionally ``/``-separated)
    :param connect: endpoint(s) to connect to, e.g. ``"tcp/127.0.0.1:7447"`` (list or comma string)
    :param listen: endpoint(s) to listen on
    :param mode: ``"peer"`` (default), ``"router"`` or ``"client"``
    :param receive_own_messages: also receive the frames this bus sends (``is_rx=False``)
    :param rx_queue_size: receive buffer bound (samples in channel mode, frames in callback mode)
    :param rx_mode: ``"channel"`` (default: receive in the calling thread) or ``"callback"``
    :param timestamp: ``"receive"`` (arrival time, default) or ``"sender"`` (sender's send time)
    :param express: send each frame immediately instead of letting Zenoh batch under back-pressure
    :param key_prefix: Zenoh key prefix (default ``beips/can``)
    :param tag: source tag this bus publishes under (a key chunk: letters, digits, ``_-.``); default none
    :param accept_from: receive only from buses with these tags (list or comma string); default: all
    :param stream: ``"frames"`` (the segment, default) or ``"log"`` (receive-only: the batched log stream
        republished by `publish_log`)
    :param lane: receive a sender's lane of this period in ms (`flush_lane`) instead of the frame stream
    :param tls_root_ca: CA certificate (PEM file) that signed the TLS peers' certificates (``tls/`` endpoints)
    :param tls_cert: this bus's certificate (PEM), used when listening on and connecting to ``tls/``
    :param tls_key: its private key (PEM)
    :param tls_mtls: mutual TLS: also require a certificate from connecting peers
    :param auth_user: Zenoh user/password authentication: this session's user name
    :param auth_password_file: a file holding its password (never the password itself in a URL)
    :param auth_dictionary_file: ``user:password`` lines accepted from connecting peers
    """

    def __init__(
        self,
        channel: Any = "default",
        can_filters: can.typechecking.CanFilters | None = None,
        receive_own_messages: bool = False,
        connect: str | Sequence[str] | None = None,
        listen: str | Sequence[str] | None = None,
        mode: str = "peer",
        rx_queue_size: int = 100_000,
        rx_mode: str = "channel",
        timestamp: str = "receive",
        express: bool = False,
        key_prefix: str = KEY_PREFIX,
        fd: bool = False,
        tag: str | None = None,
        accept_from: str | Sequence[str] | None = None,
        stream: str = "frames",
        lane: int | None = None,
        tls_root_ca: str | None = None,
        tls_cert: str | None = None,
        tls_key: str | None = None,
        tls_mtls: bool = False,
        auth_user: str | None = None,
        auth_password_file: str | None = None,
        auth_dictionary_file: str | None = None,
        **kwargs: Any,
    ) -> None:
        channel = "default" if channel is None else str(channel)
        from rt.busurl import _CHANNEL_RE  # one definition of a valid channel name

        if not _CHANNEL_RE.match(channel):
            raise ValueError(f"bad zenoh channel name {channel!r}: use letters, digits, '_', '-', '.'")
        if mode not in MODES:
            raise ValueError(f"bad zenoh mode {mode!r}: use one of {', '.join(MODES)}")
        if timestamp not in ("receive", "sender"):
            raise ValueError("timestamp must be 'receive' or 'sender'")
        if stream == "log":
            timestamp = "sender"
        self.channel = channel
        self.key_prefix = key_prefix.rstrip("/")
        frames_key = f"{self.key_prefix}/{channel}/frames"
        self.tag = None if tag in (None, "") else str(tag)
        self.accept_from = tuple(_as_list(accept_from)) or None
        for t in ((self.tag,) if self.tag else ()) + (self.accept_from or ()):
            if not _TAG_RE.match(t):
                raise ValueError(f"bad zenoh source tag {t!r}: use letters, digits, '_', '-', '.'")
        self.key = f"{frames_key}/{self.tag}" if self.tag else frames_key
        self._rx_keys = ([f"{frames_key}/{t}" for t in self.accept_from] if self.accept_from
                         else [f"{frames_key}/**"])       # '**' also matches the untagged key itself
        if stream not in ("frames", "log"):
            raise ValueError(f"bad zenoh stream {stream!r}: use 'frames' or 'log'")
        self.stream = stream
        self.log_key = f"{self.key_prefix}/{channel}/log"
        if stream == "log":
            if self.accept_from or self.tag:
                raise ValueError("a stream='log' bus is receive-only: no tag/accept_from")
            self._rx_keys = [self.log_key]
        self.lane = None
        if lane not in (None, ""):
            try:
                self.lane = int(lane)
            except (TypeError, ValueError):
                raise ValueError(f"bad zenoh lane {lane!r}: a period in ms (a positive integer)") from None
            if self.lane <= 0 or str(lane).strip() != str(self.lane):
                raise ValueError(f"bad zenoh lane {lane!r}: a period in ms (a positive integer)")
            if self.accept_from or stream == "log":
                raise ValueError("a zenoh lane= bus receives one sender's lane: no accept_from/stream=log")
            self._rx_keys = [self.lane_key(self.lane)]
        self._lanes: dict[int, list[bytes]] = {}       # sender side: period -> payloads since last flush
        self._lane_pubs: dict[int, Any] = {}
        self._log_pub = None
        self._log_seq = 0
        self._log_sender = int.from_bytes(os.urandom(8), "little") or 1
        self.receive_own_messages = bool(receive_own_messages)
        self._rx_queue_size = int(rx_queue_size)
        self._sender_ts = timestamp == "sender"
        self._can_protocol = CanProtocol.CAN_FD if fd else CanProtocol.CAN_20
        self.sender_id = int.from_bytes(os.urandom(8), "little") or 1
        self.stats = {"sent": 0, "received": 0, "malformed": 0, "lost": 0, "overflow": 0, "filtered": 0}
        self._id_whitelist: frozenset | None = None   # exact 11-bit filters, applied in the callback
        self._last_seq: dict[int, int] = {}
        self._seq = 0
        self._tx_lock = threading.Lock()
        self._rxq: "queue.SimpleQueue[Any]" = queue.SimpleQueue()
        self._closed = False
        self._members: set[int] = set()
        self._members_cond = threading.Condition()
        if rx_mode not in ("channel", "callback"):
            raise ValueError(f"bad zenoh rx_mode {rx_mode!r}: use 'channel' or 'callback'")
        # channel mode needs exactly one subscriber and no local loopback of own frames
        self.rx_mode = ("channel" if (rx_mode == "channel" or stream == "log") and len(self._rx_keys) == 1
                        and not self.receive_own_messages else "callback")     # (the log stream: lossless FIFO)
        self._pending: collections.deque = collections.deque()   # channel mode: frames of the last sample
        self._wcond = threading.Condition()
        self._deadline: float | None = None      # armed receive deadline (time.monotonic)
        self._waker_target: float | None = None  # the deadline the waker thread sleeps toward
        self._waker: threading.Thread | None = None
        self._wake_key = self._rx_keys[0].replace("**", "_wake")

        security = _security({"tls_root_ca": tls_root_ca, "tls_cert": tls_cert, "tls_key": tls_key,
                              "tls_mtls": tls_mtls or None, "auth_user": auth_user,
                              "auth_password_file": auth_password_file,
                              "auth_dictionary_file": auth_dictionary_file})
        self._shared = _open_session(mode, _as_list(connect), _as_list(listen), security)
        sess = self._shared.session
        try:
            if self.rx_mode == "channel":
                # the log stream is lossless: a bounded FIFO that, when full, holds up the publisher (the
                # plant) instead of dropping the oldest samples as the frame stream's ring does
                handler = (zenoh.handlers.FifoChannel(LOG_FIFO_SAMPLES) if stream == "log"
                           else zenoh.handlers.RingChannel(max(16, self._rx_queue_size)))
                self._subs = [sess.declare_subscriber(self._rx_keys[0], handler)]
            else:
                self._subs = [sess.declare_subscriber(k, self._on_sample) for k in self._rx_keys]
            self._pub = sess.declare_publisher(
                self.key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                express=bool(express),
            )
            members = f"{self.key_prefix}/{channel}/members"
            self._live_sub = sess.liveliness().declare_subscriber(
                f"{members}/*", self._on_member, history=True)
            self._token = sess.liveliness().declare_token(f"{members}/{self.sender_id:016x}")
        except Exception:
            _release_session(self._shared)
            raise
        self.channel_info = (f"zenoh channel {channel!r} ({self._shared.role}; "
                             f"connect={self._shared.connect}, listen={self._shared.listen})")
        _live_buses.add(self)
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # ----------------------------------------------------------------- zenoh callbacks (never block)
    def _apply_filters(self, filters) -> None:
        """python-can hook: when every filter is an exact standard-ID match, drop other frames already in
        the zenoh callback (before building a Message), which saves most of the receive cost of a node
        that listens to a few of the bus's messages. Other filters are applied by BusABC as usual."""
        ids = set()
        for f in filters or ():
            if f.get("can_mask") == 0x7FF and not f.get("extended", False) and 0 <= f.get("can_id", -1) <= 0x7FF:
                ids.add(int(f["can_id"]))
            else:
                self._id_whitelist = None
                return
        self._id_whitelist = frozenset(ids) if ids else None

    def _parts(self, payload: bytes):
        """The single-frame payloads of a sample, () for a wake-up sample, None if malformed (counted)."""
        try:
            if payload[:1] == _WAKE_MAGIC:
                return ()
            if len(payload) > HEADER.size and len(payload) != HEADER.size + payload[3]:
                return split_frames(payload)      # several frames in one sample (send_many)
            return (payload,)
        except Exception as exc:  # malformed: count, never raise into zenoh or out of recv
            self._malformed(exc)
            return None

    def _malformed(self, exc) -> None:
        self.stats["malformed"] += 1
        if self.stats["malformed"] == 1:
            log.warning("zenoh channel %s: dropping malformed payload (%s); further ones counted "
                        "in stats['malformed']", self.channel, exc)

    def _on_sample(self, sample: "zenoh.Sample") -> None:
        """Callback mode: decode and queue (runs in zenoh-python's callback thread; never blocks)."""
        parts = self._parts(sample.payload.to_bytes())
        for p in parts or ():
            msg = self._frame(p)
            if msg is None:
                continue
            if self._rxq.qsize() >= self._rx_queue_size:
                self.stats["overflow"] += 1
                continue
            self.stats["received"] += 1
            self._rxq.put(msg)

    def _frame(self, payload: bytes) -> Message | None:
        """Decode one frame payload: None if filtered out, own, or malformed (each counted)."""
        wl = self._id_whitelist
        try:
            if wl is not None and len(payload) >= HEADER.size:
                h = HEADER.unpack_from(payload)
                if h[0] == WIRE_VERSION and (h[1] & F_EXT or h[6] not in wl) and h[4] != self.sender_id:
                    last = self._last_seq.get(h[4])
                    if last is not None:
                        gap = (h[5] - last - 1) & 0xFFFFFFFF
                        if gap and gap < 0x80000000:
                            self.stats["lost"] += gap
                    self._last_seq[h[4]] = h[5]
                    self.stats["filtered"] += 1
                    return None
            sender, seq, ts, msg = decode_frame(payload)
        except Exception as exc:  # malformed: count, never raise into zenoh or out of recv
            self._malformed(exc)
            return None
        if sender == self.sender_id:
            return None  # own frame: looped back locally in send() when receive_own_messages
        last = self._last_seq.get(sender)
        if last is not None:
            gap = (seq - last - 1) & 0xFFFFFFFF
            if gap and gap < 0x80000000:
                self.stats["lost"] += gap
        self._last_seq[sender] = seq
        if not self._sender_ts:
            msg.timestamp = time.time()
        msg.channel = self.channel
        return msg

    def _take(self, sample) -> None:
        """Channel mode: decode a sample into the pending frames (a wake-up sample carries none)."""
        pend = self._pending
        for p in self._parts(sample.payload.to_bytes()) or ():
            msg = self._frame(p)
            if msg is not None:
                self.stats["received"] += 1
                pend.append(msg)

    # ----------------------------------------------------------------- channel-mode receive timeouts
    def _arm(self, deadline: float) -> None:
        with self._wcond:
            self._deadline = deadline
            if self._waker is None:
                self._waker = threading.Thread(target=self._waker_loop, name=f"zenoh-{self.channel}-waker",
                                               daemon=True)
                self._waker.start()
            elif self._waker_target is None or deadline < self._waker_target:
                self._wcond.notify()

    def _waker_loop(self) -> None:
        cond = self._wcond
        while True:
            with cond:
                while True:
                    if self._closed:
                        return
                    d = self._deadline
                    if d is None:
                        self._waker_target = None
                        cond.wait()
                        continue
                    now = time.monotonic()
                    if now < d:
                        self._waker_target = d
                        cond.wait(d - now)
                        continue
                    self._deadline = self._waker_target = None
                    break
            self._put_wake()

    def _put_wake(self) -> None:
        try:
            self._shared.session.put(self._wake_key, _WAKE_MAGIC,
                                     allowed_destination=zenoh.Locality.SESSION_LOCAL)
        except Exception:       # session closing: the receiver is being woken by the shutdown anyway
            log.debug("zenoh wake-up put failed", exc_info=True)

    def _on_member(self, sample: "zenoh.Sample") -> None:
        try:
            sid = int(str(sample.key_expr).rsplit("/", 1)[1], 16)
        except ValueError:
            return
        with self._members_cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._members.add(sid)
            else:
                self._members.discard(sid)
            self._members_cond.notify_all()

    # ----------------------------------------------------------------- python-can API
    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if self._closed:
            raise CanOperationError("zenoh bus is shut down")
        if self.rx_mode == "channel":
            return self._recv_channel(timeout), self._id_whitelist is not None
        try:
            item = self._rxq.get(timeout=timeout) if timeout is None or timeout > 0 \
                else self._rxq.get_nowait()
        except queue.Empty:
            return None, False
        if item is _STOP:
            self._rxq.put(_STOP)  # wake any other waiting thread too
            raise CanOperationError("zenoh bus is shut down")
        # with an exact-ID whitelist the callback already dropped every other frame (BusABC would only
        # repeat the check per frame)
        return item, self._id_whitelist is not None

    def _recv_channel(self, timeout: float | None) -> Message | None:
        pend = self._pending
        if pend:
            return pend.popleft()
        sub = self._subs[0]
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        while True:
            try:
                smp = sub.try_recv()
                if smp is None:
                    now = time.monotonic()
                    if deadline is not None and now >= deadline:
                        return None
                    # recv() cannot be interrupted: wait at most 1 s at a time, so that signal handlers
                    # (Ctrl-C) run during an endless recv(None) too
                    self._arm(now + 1.0 if deadline is None else min(deadline, now + 1.0))
                    try:
                        smp = sub.recv()
                    finally:
                        self._deadline = None           # disarm (a late wake-up just adds no frames)
            except Exception as exc:            # the subscriber was undeclared (shutdown) or the session broke
                if self._closed:
                    raise CanOperationError("zenoh bus is shut down") from None
                if isinstance(exc, zenoh.ZError):
                    raise CanOperationError(f"zenoh receive failed: {exc}") from exc
                raise                                   # e.g. KeyboardInterrupt from a signal handler
            if self._closed:
                raise CanOperationError("zenoh bus is shut down")
            self._take(smp)                  # frames into `pend`; a wake-up (ours or another bus's) adds none
            if pend:
                return pend.popleft()
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def send(self, msg: Message, timeout: float | None = None) -> None:
        """python-can send: one frame (the `timeout` is not used; a send blocks only while Zenoh's
        transmit queue is full)."""
        self.send_many((msg,))

    def publish_log(self, frames) -> int:
        """Republish frames seen on this segment on the log stream (see the module docstring), as one
        sample: `frames` is a sequence of (Message, wall time) pairs. Returns the number published (0 while
        no `stream="log"` bus subscribes - nothing is encoded then)."""
        if self._closed:
            raise CanOperationError("zenoh bus is shut down: cannot publish")
        if not frames or not self._log_publisher().matching_status.matching:
            return 0
        seq, sender = self._log_seq, self._log_sender
        payload = b"".join(encode_frame(m, sender, seq + i, ts) for i, (m, ts) in enumerate(frames))
        try:
            self._log_pub.put(payload)
        except zenoh.ZError as exc:
            raise CanOperationError(f"zenoh put failed: {exc}") from exc
        self._log_seq = (seq + len(frames)) & 0xFFFFFFFF
        return len(frames)

    def _log_publisher(self):
        if self._log_pub is None:
            self._log_pub = self._shared.session.declare_publisher(
                self.log_key, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE)
        return self._log_pub

    def wait_log_subscriber(self, timeout: float = 10.0) -> bool:
        """Block until a `stream="log"` bus subscribes to this segment's log stream (publish_log publishes
        nothing before that); True if one did within `timeout` s."""
        if self._closed:
            raise CanOperationError("zenoh bus is shut down")
        pub = self._log_publisher()
        deadline = time.monotonic() + timeout
        while not pub.matching_status.matching:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def send_many(self, msgs) -> None:
        """Send several frames in one Zenoh sample (one network message, one callback on each receiver),
        in order. Receivers see them as separate frames, exactly as if sent one by one: the lockstep
        plant sends each step's burst this way."""
        msgs = list(msgs)
        if not msgs:
            return
        if self._closed:
            raise CanOperationError("zenoh bus is shut down: cannot send")
        if self.stream == "log":
            raise CanOperationError("a stream='log' zenoh bus is receive-only")
        with self._tx_lock:
            seq = self._seq
            parts = []
            try:
                for i, m in enumerate(msgs):
                    parts.append(encode_frame(m, self.sender_id, seq + i))
            except ValueError as exc:
                raise CanOperationError(f"cannot send {m}: {exc}") from exc
            payload = b"".join(parts)
            try:
                self._pub.put(payload)
            except zenoh.ZError as exc:
                raise CanOperationError(f"zenoh put failed: {exc}") from exc
            self._seq = (seq + len(parts)) & 0xFFFFFFFF
            self.stats["sent"] += len(parts)
            for buf in self._lanes.values():
                buf.append(payload)
        if self.receive_own_messages:
            for p in parts:
                own = decode_frame(p)[3]
                own.is_rx = False
                own.channel = self.channel
                if not self._sender_ts:
                    own.timestamp = time.time()
                if self._matches_filters(own):
                    self._rxq.put(own)

    def lane_key(self, period_ms: int) -> str:
        return f"{self.key_prefix}/{self.channel}/lane/{int(period_ms)}"

    def open_lane(self, period_ms: int) -> None:
        """Sender side: from now on keep a copy of every frame sent, for `flush_lane(period_ms)`."""
        p = int(period_ms)
        if p <= 0:
            raise ValueError(f"lane period must be a positive number of ms, got {period_ms!r}")
        if self._closed:
            raise CanOperationError("zenoh bus is shut down")
        with self._tx_lock:
            if p not in self._lanes:
                self._lane_pubs[p] = self._shared.session.declare_publisher(
                    self.lane_key(p), congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE)
                self._lanes[p] = []

    def flush_lane(self, period_ms: int) -> int:
        """Republish every frame sent since the last flush of this lane, unchanged and in order, as one
        sample on its lane key (nothing while no lane bus subscribes). Returns the number of payloads
        (Zenoh samples of the frame stream) it carried."""
        p = int(period_ms)
        with self._tx_lock:
            buf = self._lanes.get(p)
            if buf is None:
                raise ValueError(f"lane {period_ms} ms was not opened (open_lane)")
            if not buf or self._closed:
                return 0
            self._lanes[p] = []
            pub = self._lane_pubs[p]
            if not pub.matching_status.matching:
                return 0
            try:
                pub.put(b"".join(buf))
            except zenoh.ZError as exc:
                raise CanOperationError(f"zenoh put failed: {exc}") from exc
            return len(buf)

    def wait_for_peers(self, count: int = 1, timeout: float | None = 10.0) -> bool:
        """Block until at least `count` other buses are open on this channel; True if they are."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._members_cond:
            while len(self._members - {self.sender_id}) < count:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._members_cond.wait(left if left is None else min(left, 0.5))
            return True

    @property
    def peers(self) -> int:
        """Number of other buses currently open on this channel."""
        with self._members_cond:
            return len(self._members - {self.sender_id})

    @property
    def state(self) -> BusState:
        return BusState.ERROR if self._closed else BusState.ACTIVE

    @state.setter
    def state(self, new_state: BusState) -> None:
        raise NotImplementedError("the zenoh bus has no controller state to set")

    def flush_tx_buffer(self) -> None:
        pass  # nothing is buffered on our side: put() hands frames to zenoh immediately

    def shutdown(self) -> None:
        if self._is_shutdown and self._closed:
            return
        super().shutdown()  # stops periodic tasks first, so they cannot send into a closed bus
        if self._closed:
            return
        with self._tx_lock:
            self._closed = True
        if getattr(self, "rx_mode", None) == "channel":
            self._put_wake()                  # a receiver blocked in recv() wakes and sees closed
        entities = [("_token", getattr(self, "_token", None)), ("_live_sub", getattr(self, "_live_sub", None))]
        entities += [("_sub", o) for o in getattr(self, "_subs", ())] + [("_pub", getattr(self, "_pub", None)),
                                                                         ("_log_pub", getattr(self, "_log_pub", None))]
        entities += [("_lane_pub", o) for o in getattr(self, "_lane_pubs", {}).values()]
        for ent, obj in entities:
            if obj is not None:
                try:
                    obj.undeclare()
                except Exception:
                    log.debug("undeclare %s failed", ent, exc_info=True)
        wcond = getattr(self, "_wcond", None)
        if wcond is not None:
            with wcond:
                wcond.notify_all()                      # the waker thread exits
        _live_buses.discard(self)
        _release_session(self._shared)
        self._rxq.put(_STOP)

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        """Channels with at least one bus open, found through the zero-config rendezvous."""
        rv = rendezvous_endpoint()
        if not _tcp_reachable(rv, timeout=0.2):
            return []
        channels: set[str] = set()
        try:
            cfg = _config("peer", [rv], [], listen_strict=False)
            with zenoh.open(cfg) as sess:
                for reply in sess.liveliness().get(f"{KEY_PREFIX}/**", timeout=1.0):
                    if reply.ok is None:
                        continue
                    head, sep, _ = str(reply.ok.key_expr).rpartition("/members/")
                    if sep and head.startswith(KEY_PREFIX + "/"):
                        channels.add(head[len(KEY_PREFIX) + 1:])
        except Exception:
            log.debug("zenoh detection failed", exc_info=True)
            return []
        return [{"interface": "zenoh", "channel": c} for c in sorted(channels)]

