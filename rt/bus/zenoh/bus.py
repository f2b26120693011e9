"""The `zenoh` python-can interface: `ZenohBus`, a BusABC over Eclipse Zenoh.

A thin bus delegating to `wire` (the frame format), `session` (Zenoh sessions), `keys` (the key layout)
and `receive` (samples to frames, receive timeouts). It holds the two receive paths ("channel": the
calling thread takes samples from a Zenoh channel; "callback": a subscriber callback fills a queue),
the log stream, lanes and peer tracking. The user manual, with every option: docs/zenoh.md.
"""
from __future__ import annotations

import collections
import logging
import os
import queue
import threading
import time
from typing import Any, Sequence

import can
from can import BusABC, BusState, CanOperationError, CanProtocol, Message

import zenoh

from rt.bus.urls import _CHANNEL_RE, ZENOH_MODES  # one definition of a valid channel name and mode
from rt.bus.zenoh import session as zsession
from rt.bus.zenoh.keys import KEY_PREFIX, as_list, channel_keys, lane_key, source_tag, timing_key
from rt.bus.zenoh.receive import Decoder, Waker, exact_ids
from rt.bus.zenoh.wire import decode_frame, encode_frame

log = logging.getLogger(__name__)

# the log-stream reader's queue (samples of ~128 frames): bounded, and when full the publisher waits
LOG_FIFO_SAMPLES = 256
_STOP = object()


def _checked(channel, mode: str, timestamp: str, rx_mode: str) -> str:
    """The channel name, once the bus's basic options are known good (ValueError naming the bad one)."""
    channel = "default" if channel is None else str(channel)
    if not _CHANNEL_RE.match(channel):
        raise ValueError(f"bad zenoh channel name {channel!r}: use letters, digits, '_', '-', '.'")
    if mode not in ZENOH_MODES:
        raise ValueError(f"bad zenoh mode {mode!r}: use one of {', '.join(ZENOH_MODES)}")
    if timestamp not in ("receive", "sender"):
        raise ValueError("timestamp must be 'receive' or 'sender'")
    if rx_mode not in ("channel", "callback"):
        raise ValueError(f"bad zenoh rx_mode {rx_mode!r}: use 'channel' or 'callback'")
    return channel


class ZenohBus(BusABC):
    """python-can bus over Zenoh (docs/zenoh.md: the model, the options, the receive modes).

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
    :param local: the local fast path (rt/bus/zenoh/local.py): a Unix socket path shared by the buses of one
        host - the bus that listens is the hub, the others connect; frames between them use the socket
    :param local_timeout: how long a connecting bus waits for the hub's socket (default 120 s)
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
        local: str | None = None,
        local_timeout: float = 120.0,
        **kwargs: Any,
    ) -> None:
        channel = _checked(channel, mode, timestamp, rx_mode)
        if stream == "log":
            timestamp = "sender"
        self.channel = channel
        self.key_prefix = key_prefix.rstrip("/")
        k = channel_keys(self.key_prefix, channel, tag, accept_from, stream, lane)
        self.tag, self.accept_from, self.stream, self.lane = k.tag, k.accept_from, k.stream, k.lane
        self.key, self.log_key, self._members_key, self._rx_keys = k.publish, k.log, k.members, list(k.receive)
        self.receive_own_messages = bool(receive_own_messages)
        self._rx_queue_size = int(rx_queue_size)
        self._sender_ts = timestamp == "sender"
        self._can_protocol = CanProtocol.CAN_FD if fd else CanProtocol.CAN_20
        self._init_state()
        # channel mode needs exactly one subscriber and no local loopback of own frames; the local fast path
        # queues Zenoh's frames (other hosts, peers without `local`) from the callback
        self.rx_mode = ("channel" if (rx_mode == "channel" or stream == "log") and len(self._rx_keys) == 1
                        and not self.receive_own_messages and not local else "callback")
        if local:
            self.stats.update(local_sent=0, local_received=0, local_dropped=0)
        sec = zsession.security({"tls_root_ca": tls_root_ca, "tls_cert": tls_cert, "tls_key": tls_key,
                                 "tls_mtls": tls_mtls or None, "auth_user": auth_user,
                                 "auth_password_file": auth_password_file,
                                 "auth_dictionary_file": auth_dictionary_file})
        self._open(mode, connect, listen, sec, express, local, float(local_timeout))
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def _init_state(self) -> None:
        """The bus's own state before anything is opened: ids, counters, queues, locks."""
        self._lanes: dict[int, list[bytes]] = {}       # sender side: period -> payloads since last flush
        self._lane_pubs: dict[int, Any] = {}
        self._timing_pubs: dict[str, Any] = {}     # node -> its timing reports' publisher
        self._timing_subs: list = []
        self._log_pub = None
        self._log_seq = 0
        self._log_sender = int.from_bytes(os.urandom(8), "little") or 1
        self.sender_id = int.from_bytes(os.urandom(8), "little") or 1
        self.stats = {"sent": 0, "received": 0, "malformed": 0, "lost": 0, "overflow": 0, "filtered": 0}
        self._rx = Decoder(self.sender_id, self.channel, self.stats, self._sender_ts)
        self._seq = 0
        self._tx_lock = threading.Lock()
        self._rxq: "queue.SimpleQueue[Any]" = queue.SimpleQueue()
        self._closed = False
        self._members: set[int] = set()
        self._members_cond = threading.Condition()
        self._pending: collections.deque = collections.deque()   # channel mode: frames of the last sample
        self._waker: Waker | None = None
        self._local = None                      # the local fast path (rt/bus/zenoh/local.py), if any
        self._hub_tag = None                    # a local client: its hub's tag
        self._zenoh_out = True                  # this bus's frames go on Zenoh too (local: only with subscribers)

    def _open(self, mode, connect, listen, sec, express: bool, local, local_timeout: float) -> None:
        """The Zenoh session (shared with the process's other buses of the same configuration), the local
        fast path if asked for, and the bus's Zenoh entities; everything undone if one of them fails."""
        self._shared = zsession.open_session(mode, as_list(connect), as_list(listen), sec)
        try:
            if local:
                self._open_local(str(local), bool(listen), local_timeout)
            self._declare(express)
        except Exception:
            if self._local is not None:
                self._local.close()
            zsession.release_session(self._shared)
            raise
        self.channel_info = (f"zenoh channel {self.channel!r} ({self._shared.role}; "
                             f"connect={self._shared.connect}, listen={self._shared.listen})")
        zsession.track(self)

    def _open_local(self, path: str, hub: bool, timeout: float) -> None:
        """The local fast path: the hub (the bus that listens) or a client connected to it."""
        from rt.bus.zenoh.local import LocalClient, LocalHub
        if hub:
            self._local = LocalHub(path, self.tag, self.stats)
            return
        self._local = c = LocalClient(path, tag=self.tag, accept_from=self.accept_from, lane=self.lane,
                                      sender=self.sender_id, stats=self.stats, timeout=timeout)
        self._zenoh_out = False             # a client's frames reach the hub only (docs/zenoh.md)
        self._hub_tag = c.hub_tag           # the hub's frames come over the socket, never twice
        if self.lane:                       # the hub's lane comes over the socket only
            self._rx_keys = []
        elif self.accept_from and c.hub_tag in self.accept_from:
            rest = [a for a in self.accept_from if a != c.hub_tag]
            self._rx_keys = list(channel_keys(self.key_prefix, self.channel, self.tag, rest or None,
                                              self.stream, self.lane).receive) if rest else []

    def _declare(self, express: bool) -> None:
        """Declare the subscriber(s), the publisher and the liveliness token on the session."""
        sess = self._shared.session
        if self.rx_mode == "channel":
            # the log stream is lossless: a bounded FIFO that, when full, holds up the publisher (the
            # plant) instead of dropping the oldest samples as the frame stream's ring does
            handler = (zenoh.handlers.FifoChannel(LOG_FIFO_SAMPLES) if self.stream == "log"
                       else zenoh.handlers.RingChannel(max(16, self._rx_queue_size)))
            self._subs = [sess.declare_subscriber(self._rx_keys[0], handler)]
            self._waker = Waker(sess, self._rx_keys[0].replace("**", "_wake"), f"zenoh-{self.channel}-waker")
        else:
            self._subs = [sess.declare_subscriber(k, self._on_sample) for k in self._rx_keys]
        # the local hub's frames reach the buses of its own process over the socket too: on Zenoh they go
        # only to other processes (and only while one subscribes)
        where = zenoh.Locality.REMOTE if self._local is not None else None
        self._pub = sess.declare_publisher(self.key, congestion_control=zenoh.CongestionControl.BLOCK,
                                           reliability=zenoh.Reliability.RELIABLE, express=bool(express),
                                           allowed_destination=where)
        if self._local is not None and self._zenoh_out:     # the hub: on Zenoh only while someone subscribes
            self._zenoh_out = bool(self._pub.matching_status.matching)
            self._matching = self._pub.declare_matching_listener(self._on_matching)
        members = self._members_key
        self._live_sub = sess.liveliness().declare_subscriber(f"{members}/*", self._on_member, history=True)
        self._token = sess.liveliness().declare_token(f"{members}/{self.sender_id:016x}")

    # ----------------------------------------------------------------- zenoh callbacks (never block)
    def _apply_filters(self, filters) -> None:
        """python-can hook: when every filter is an exact standard-ID match, drop other frames already in
        the decoder (before building a Message), which saves most of the receive cost of a node that
        listens to a few of the bus's messages. Other filters are applied by BusABC as usual."""
        self._rx.whitelist = exact_ids(filters)

    def _on_sample(self, sample: "zenoh.Sample") -> None:
        """Callback mode: decode and queue (runs in zenoh-python's callback thread; never blocks)."""
        queued = False
        src = source_tag(str(sample.key_expr))
        if self._local is not None and src is not None and src == self._hub_tag:
            return                              # the hub's frames come over the local socket
        for msg in self._rx.frames(sample.payload.to_bytes(), src):
            if self._rxq.qsize() >= self._rx_queue_size:
                self.stats["overflow"] += 1
                continue
            self.stats["received"] += 1
            self._rxq.put(msg)
            queued = True
        if queued and self._local is not None:
            self._local.wake()

    def _on_matching(self, status) -> None:
        self._zenoh_out = bool(status.matching)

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
        if self._local is not None:
            return self._recv_local(timeout), self._rx.whitelist is not None
        if self.rx_mode == "channel":
            return self._recv_channel(timeout), self._rx.whitelist is not None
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
        return item, self._rx.whitelist is not None

    def _recv_local(self, timeout: float | None) -> Message | None:
        """The local fast path: frames of the socket(s), then those Zenoh queued (other peers), in order of
        arrival per source; waits in one poll, which a Zenoh frame or a shutdown interrupts."""
        pend = self._pending
        if pend:
            return pend.popleft()
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        local, rx, q = self._local, self._rx, self._rxq
        while True:
            while not q.empty():
                item = q.get_nowait()
                if item is _STOP:
                    q.put(_STOP)
                    raise CanOperationError("zenoh bus is shut down")
                pend.append(item)
            if pend:
                return pend.popleft()
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                got = local.poll(1.0 if left is None else min(left, 1.0))   # Ctrl-C is seen within a second
            except ConnectionResetError:
                got = ()                         # the hub is gone: nothing more will come this way
                self._local_gone()
            if self._closed:
                raise CanOperationError("zenoh bus is shut down")
            for payload, src in got:
                frames = rx.frames(payload, src)
                self.stats["local_received"] += len(frames)
                pend.extend(frames)
            if pend:
                return pend.popleft()
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def _local_gone(self) -> None:
        """The hub closed (its process ended): the client's receives wait out their timeouts from now on."""
        loc = self._local
        try:
            loc.poller.unregister(loc.sock.fileno())
        except (KeyError, ValueError, OSError):
            pass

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
                    self._waker.arm(now + 1.0 if deadline is None else min(deadline, now + 1.0))
                    try:
                        smp = sub.recv()
                    finally:
                        self._waker.disarm()
            except Exception as exc:            # the subscriber was undeclared (shutdown) or the session broke
                if self._closed:
                    raise CanOperationError("zenoh bus is shut down") from None
                if isinstance(exc, zenoh.ZError):
                    raise CanOperationError(f"zenoh receive failed: {exc}") from exc
                raise                                   # e.g. KeyboardInterrupt from a signal handler
            if self._closed:
                raise CanOperationError("zenoh bus is shut down")
            frames = self._rx.frames(smp.payload.to_bytes(), source_tag(str(smp.key_expr)))   # a wake-up has none
            self.stats["received"] += len(frames)
            pend.extend(frames)
            if pend:
                return pend.popleft()
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def send(self, msg: Message, timeout: float | None = None) -> None:
        """python-can send: one frame (the `timeout` is not used; a send blocks only while Zenoh's
        transmit queue is full)."""
        self.send_many((msg,))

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
            if self._local is not None:
                self._local.send(payload)
                self.stats["local_sent"] += len(parts)
            if self._zenoh_out:
                self._put(self._pub, payload)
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

    @staticmethod
    def _put(pub, payload: bytes) -> None:
        try:
            pub.put(payload)
        except zenoh.ZError as exc:
            raise CanOperationError(f"zenoh put failed: {exc}") from exc

    def _declare_publisher(self, key: str):
        return self._shared.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                                      reliability=zenoh.Reliability.RELIABLE)

    # ----------------------------------------------------------------- log stream
    def publish_log(self, frames) -> int:
        """Republish frames seen on this segment on the log stream (docs/zenoh.md), as one sample:
        `frames` is a sequence of (Message, wall time) pairs. Returns the number published (0 while no
        `stream="log"` bus subscribes - nothing is encoded then)."""
        if self._closed:
            raise CanOperationError("zenoh bus is shut down: cannot publish")
        if not frames or not self._log_publisher().matching_status.matching:
            return 0
        seq, sender = self._log_seq, self._log_sender
        payload = b"".join(encode_frame(m, sender, seq + i, ts) for i, (m, ts) in enumerate(frames))
        self._put(self._log_pub, payload)
        self._log_seq = (seq + len(frames)) & 0xFFFFFFFF
        return len(frames)

    def _log_publisher(self):
        if self._log_pub is None:
            self._log_pub = self._declare_publisher(self.log_key)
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

    # ----------------------------------------------------------------- lanes
    def lane_key(self, period_ms: int) -> str:
        return lane_key(self.key_prefix, self.channel, period_ms)

    def open_lane(self, period_ms: int) -> None:
        """Sender side: from now on keep a copy of every frame sent, for `flush_lane(period_ms)`."""
        p = int(period_ms)
        if p <= 0:
            raise ValueError(f"lane period must be a positive number of ms, got {period_ms!r}")
        if self._closed:
            raise CanOperationError("zenoh bus is shut down")
        with self._tx_lock:
            if p not in self._lanes:
                self._lane_pubs[p] = self._declare_publisher(self.lane_key(p))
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
            if self._local is not None and hasattr(self._local, "flush_lane"):
                self._local.flush_lane(p)
            if not buf or self._closed:
                return 0
            self._lanes[p] = []
            pub = self._lane_pubs[p]
            if not pub.matching_status.matching:
                return 0
            self._put(pub, b"".join(buf))
            return len(buf)

    # ----------------------------------------------------------------- timing reports
    def publish_timing(self, node: str, payload: bytes) -> bool:
        """Publish one timing report of node `node` (rt/timing/meter.py: JSON) on the channel's timing key,
        outside the frame stream; never blocks (dropped under congestion). False while nobody subscribes."""
        if self._closed:
            return False
        pub = self._timing_pubs.get(node)
        if pub is None:
            pub = self._timing_pubs[node] = self._shared.session.declare_publisher(
                timing_key(self.key_prefix, self.channel, node), congestion_control=zenoh.CongestionControl.DROP)
        if not pub.matching_status.matching:
            return False
        pub.put(payload)
        return True

    def subscribe_timing(self, callback) -> None:
        """Call `callback(node, payload bytes)` for every timing report on this channel (from Zenoh's
        thread: the callback must not block). Undeclared at shutdown."""
        if self._closed:
            raise CanOperationError("zenoh bus is shut down")

        def on_sample(sample):
            callback(str(sample.key_expr).rpartition("/")[2], sample.payload.to_bytes())
        self._timing_subs.append(self._shared.session.declare_subscriber(
            timing_key(self.key_prefix, self.channel), on_sample))

    # ----------------------------------------------------------------- peers, state, shutdown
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
        waker = getattr(self, "_waker", None)
        if waker is not None:
            waker.close()                       # its thread exits
            waker.wake()                        # a receiver blocked in recv() wakes and sees closed
        loc = getattr(self, "_local", None)
        if loc is not None:
            loc.wake()                          # a receiver blocked in its poll wakes and sees closed
        entities = [("_token", getattr(self, "_token", None)), ("_live_sub", getattr(self, "_live_sub", None))]
        entities += [("_sub", o) for o in getattr(self, "_subs", ())]
        entities += [("_pub", getattr(self, "_pub", None)), ("_log_pub", getattr(self, "_log_pub", None))]
        entities += [("_lane_pub", o) for o in getattr(self, "_lane_pubs", {}).values()]
        entities += [("_timing_pub", o) for o in getattr(self, "_timing_pubs", {}).values()]
        entities += [("_timing_sub", o) for o in getattr(self, "_timing_subs", ())]
        entities += [("_matching", getattr(self, "_matching", None))]
        for ent, obj in entities:
            if obj is not None:
                try:
                    obj.undeclare()
                except Exception:
                    log.debug("undeclare %s failed", ent, exc_info=True)
        zsession.untrack(self)
        zsession.release_session(self._shared)
        self._rxq.put(_STOP)
        if loc is not None:
            loc.close()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        """Channels with at least one bus open, found through the zero-config rendezvous."""
        return [{"interface": "zenoh", "channel": c} for c in zsession.list_channels(KEY_PREFIX)]
