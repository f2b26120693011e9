"""The local fast path of the `zenoh` interface: the frames between the buses of one host that name the same
Unix socket (`local=PATH`) travel over it - one `send` and one `poll` per burst, no transport threads -
instead of through Zenoh. Everything else (the log stream, lanes' Zenoh keys, the control plane,
liveliness, peers on other hosts or without `local`) stays on Zenoh. docs/zenoh.md "The local fast path".

One bus is the hub (`LocalHub`, the bus that listens on Zenoh as well: the plant); the others are its clients
(`LocalClient`: the controllers). A client announces itself with a hello packet (its tag, the tags it
accepts frames from, its lane, its Zenoh sender id) and waits for the hub's (its tag), which the hub's
accept thread answers at once, whatever the hub's own thread is doing; from then on the hub stamps every
frame of that connection with the client's tag, sends its own frames to the clients that accept its tag (a lane client: in batches, at
`flush_lane`), and never forwards a client's frames to another client. Packets are SOCK_SEQPACKET messages:
a data packet is a wire payload (rt/bus/zenoh/wire.py, one or more frames), a hello packet starts with
HELLO_MAGIC. A client that does not read (a stopped process) is sent to without blocking: what its socket
cannot take waits in a bounded backlog (`BACKLOG_PACKETS`; beyond it the oldest packet is dropped and
counted in `stats["local_dropped"]`).

The socket's directory should be private to the user (the launcher makes one, mode 0700): every process
that can open the path can join the bus, as every process of the host can reach a loopback Zenoh endpoint.
"""
from __future__ import annotations

import errno
import json
import os
import select
import socket
import threading
import time
from collections import deque

HELLO_MAGIC = b"\xfdBEIPS-LOCAL\x01"
MAX_PACKET = 1 << 20           # bytes: the largest packet read (a lane batch of many bursts fits)
BACKLOG_PACKETS = 4096          # packets kept for a client that does not read, before the oldest is dropped
_POLL_IN = select.POLLIN | select.POLLPRI
_POLL_ERR = select.POLLERR | select.POLLHUP | select.POLLNVAL


def _seqpacket() -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
        try:
            s.setsockopt(socket.SOL_SOCKET, opt, MAX_PACKET)
        except OSError:
            pass
    return s


class _Peer:
    __slots__ = ("sock", "tag", "accept", "lane", "sender", "backlog", "buf", "hello")

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.tag: str | None = None
        self.accept: frozenset | None = None       # None: every tag
        self.lane: int | None = None
        self.sender: int | None = None
        self.backlog: deque = deque()
        self.buf: list[bytes] = []                  # lane: payloads since the last flush
        self.hello = False


class _Link:
    """What hub and client share: the poll set, a wake-up pair (frames that came over Zenoh), sends that
    never block."""

    def __init__(self, stats: dict):
        self.stats = stats
        self.poller = select.poll()
        self.wake_r, self.wake_w = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.wake_r.setblocking(False)
        self.wake_w.setblocking(False)
        self.poller.register(self.wake_r.fileno(), _POLL_IN)
        self._woken = False
        self.closed = False

    def wake(self) -> None:
        """Make a blocked poll return (from another thread: a frame arrived over Zenoh, or a shutdown)."""
        if not self._woken:
            self._woken = True
            try:
                self.wake_w.send(b"w")
            except OSError:
                pass

    def _drain_wake(self) -> None:
        """Empty the wake-up pair, then allow the next wake-up. In this order: a wake() between the two sends
        nothing, and its frame is already queued for the caller, which looks at the queue after this; the
        other order lost every wake-up after such a race (each Zenoh frame then waited out a poll timeout)."""
        try:
            while self.wake_r.recv(64):
                pass
        except OSError:
            pass
        self._woken = False

    def _send(self, peer: _Peer, payload: bytes) -> None:
        if peer.backlog:
            self._queue(peer, payload)
            self._flush_backlog(peer)
            return
        try:
            peer.sock.send(payload, socket.MSG_DONTWAIT)
        except BlockingIOError:
            self._queue(peer, payload)
        except OSError as exc:
            if exc.errno in (errno.EPIPE, errno.ECONNRESET, errno.ENOTCONN):
                self.stats["local_dropped"] += 1
            else:
                raise

    def _queue(self, peer: _Peer, payload: bytes) -> None:
        if len(peer.backlog) >= BACKLOG_PACKETS:
            peer.backlog.popleft()
            self.stats["local_dropped"] += 1
        peer.backlog.append(payload)
        self.poller.modify(peer.sock.fileno(), _POLL_IN | select.POLLOUT)

    def _flush_backlog(self, peer: _Peer) -> None:
        while peer.backlog:
            try:
                peer.sock.send(peer.backlog[0], socket.MSG_DONTWAIT)
            except BlockingIOError:
                return
            except OSError:
                self.stats["local_dropped"] += len(peer.backlog)
                peer.backlog.clear()
                break
            peer.backlog.popleft()
        try:
            self.poller.modify(peer.sock.fileno(), _POLL_IN)
        except (OSError, ValueError):
            pass

    def close(self) -> None:
        self.closed = True
        for s in (self.wake_r, self.wake_w):
            try:
                s.close()
            except OSError:
                pass


class LocalHub(_Link):
    """The listening end (module docstring). `poll(timeout)` -> [(payload, source tag)] of what arrived."""

    def __init__(self, path: str, tag: str | None, stats: dict):
        super().__init__(stats)
        self.path = str(path)
        self.tag = tag
        try:
            os.unlink(self.path)                    # a stale socket of an earlier run
        except FileNotFoundError:
            pass
        self.sock = _seqpacket()
        self.sock.bind(self.path)
        os.chmod(self.path, 0o600)
        self.sock.listen(64)
        self.peers: dict[int, _Peer] = {}           # replaced, never changed in place (read without a lock)
        self.senders: frozenset = frozenset()        # the Zenoh sender ids of the connected clients
        self._lock = threading.Lock()
        self._new: list[_Peer] = []                  # joined by the accept thread, not yet polled
        self._accepter = threading.Thread(target=self._accept_loop, name="zenoh-local-accept", daemon=True)
        self._accepter.start()

    def send(self, payload: bytes) -> None:
        """The hub's own frames to every client that accepts its tag (lane clients: into their batch)."""
        for p in self.peers.values():
            if p.accept is not None and self.tag not in p.accept:
                continue
            if p.lane is not None:
                p.buf.append(payload)
            else:
                self._send(p, payload)

    def flush_lane(self, period_ms: int) -> int:
        """Send each client of this lane its batch since the last flush; the number of payloads sent."""
        n = 0
        for p in self.peers.values():
            if p.lane == period_ms and p.buf:
                batch, p.buf = b"".join(p.buf), []
                n += 1
                self._send(p, batch)
        return n

    def poll(self, timeout: float | None) -> list[tuple[bytes, str | None]]:
        out: list[tuple[bytes, str | None]] = []
        if self._new:
            self._register_new()
        ms = None if timeout is None else max(0, int(timeout * 1000 + 0.999))
        for fd, ev in self.poller.poll(ms):
            if fd == self.wake_r.fileno():
                self._drain_wake()
                if self._new:
                    self._register_new()
                continue
            peer = self.peers.get(fd)
            if peer is not None:
                self._serve(fd, peer, ev, out)
        return out

    # -- joining: the accept thread ----------------------------------------------------------------------
    def _accept_loop(self) -> None:
        while not self.closed:
            try:
                s, _ = self.sock.accept()
            except OSError:
                if self.closed:
                    return
                time.sleep(0.05)
                continue
            try:
                self._join(s)
            except (OSError, ValueError, TypeError, KeyError, UnicodeDecodeError):
                self.stats["malformed"] += 1
                s.close()

    def _join(self, s: socket.socket) -> None:
        """Read the client's hello (within 5 s), answer with the hub's, and make it a peer."""
        s.settimeout(5.0)
        data = s.recv(MAX_PACKET)
        if not data.startswith(HELLO_MAGIC):
            raise ValueError("no hello")
        h = json.loads(data[len(HELLO_MAGIC):].decode())
        peer = _Peer(s)
        peer.tag = h.get("tag")
        acc = h.get("accept_from")
        peer.accept = frozenset(acc) if acc else None
        peer.lane = int(h["lane"]) if h.get("lane") else None
        peer.sender = int(h.get("sender") or 0) or None
        peer.hello = True
        s.send(HELLO_MAGIC + json.dumps({"tag": self.tag}).encode())
        s.setblocking(False)
        with self._lock:
            self.peers = {**self.peers, s.fileno(): peer}
            self.senders = frozenset(p.sender for p in self.peers.values() if p.sender)
            self._new.append(peer)
        self.wake()

    def _register_new(self) -> None:
        with self._lock:
            new, self._new = self._new, []
        for p in new:
            self.poller.register(p.sock.fileno(), _POLL_IN | (select.POLLOUT if p.backlog else 0))

    # -- serving a client ----------------------------------------------------------------------------------
    def _serve(self, fd: int, peer: _Peer, ev: int, out: list) -> None:
        if ev & select.POLLOUT:
            self._flush_backlog(peer)
        if ev & _POLL_IN:
            while True:
                try:
                    data = peer.sock.recv(MAX_PACKET)
                except BlockingIOError:
                    break
                except OSError:
                    data = b""
                if not data:
                    self._drop(fd, peer)
                    return
                if not data.startswith(HELLO_MAGIC):
                    out.append((data, peer.tag))
        elif ev & _POLL_ERR:
            self._drop(fd, peer)

    def _drop(self, fd: int, peer: _Peer) -> None:
        try:
            self.poller.unregister(fd)
        except (KeyError, ValueError):
            pass
        with self._lock:
            self.peers = {k: v for k, v in self.peers.items() if k != fd}
            self.senders = frozenset(p.sender for p in self.peers.values() if p.sender)
        try:
            peer.sock.close()
        except OSError:
            pass

    def close(self) -> None:
        self.closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        try:
            self.sock.close()
        except OSError:
            pass
        for fd, p in list(self.peers.items()):
            self._drop(fd, p)
        try:
            os.unlink(self.path)
        except OSError:
            pass
        super().close()


class LocalClient(_Link):
    """The connecting end (module docstring): waits up to `timeout` s for the hub's socket to appear."""

    def __init__(self, path: str, *, tag: str | None, accept_from, lane: int | None, sender: int,
                 stats: dict, timeout: float = 120.0):
        super().__init__(stats)
        self.path = str(path)
        self.hub_tag: str | None = None
        deadline = time.monotonic() + timeout
        while True:
            s = _seqpacket()
            try:
                s.connect(self.path)
                break
            except (FileNotFoundError, ConnectionRefusedError) as exc:
                s.close()
                if time.monotonic() >= deadline:
                    raise ConnectionError(f"no local hub at {self.path} after {timeout:g} s ({exc.strerror})") from None
                time.sleep(0.05)
        hello = {"tag": tag, "accept_from": list(accept_from) if accept_from else None, "lane": lane,
                 "sender": sender}
        s.settimeout(max(1.0, deadline - time.monotonic()))
        try:
            s.send(HELLO_MAGIC + json.dumps(hello).encode())
            reply = s.recv(MAX_PACKET)
            if not reply.startswith(HELLO_MAGIC):
                raise OSError("not a hub's hello")
            self.hub_tag = json.loads(reply[len(HELLO_MAGIC):].decode()).get("tag")
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            s.close()
            raise ConnectionError(f"the local hub at {self.path} did not answer ({exc})") from None
        s.setblocking(False)
        self.sock = s
        self.peer = _Peer(s)
        self.peer.hello = True
        self.poller.register(s.fileno(), _POLL_IN)

    def send(self, payload: bytes) -> None:
        self._send(self.peer, payload)

    def poll(self, timeout: float | None) -> list[tuple[bytes, str | None]]:
        out: list[tuple[bytes, str | None]] = []
        ms = None if timeout is None else max(0, int(timeout * 1000 + 0.999))
        for fd, ev in self.poller.poll(ms):
            if fd == self.wake_r.fileno():
                self._drain_wake()
                continue
            if ev & select.POLLOUT:
                self._flush_backlog(self.peer)
            if ev & (_POLL_IN | _POLL_ERR):
                self._read(out)
        return out

    def _read(self, out: list) -> None:
        while True:
            try:
                data = self.sock.recv(MAX_PACKET)
            except BlockingIOError:
                return
            except OSError:
                data = b""
            if not data:
                raise ConnectionResetError(f"the local hub at {self.path} closed the connection")
            out.append((data, self.hub_tag))

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
        super().close()
