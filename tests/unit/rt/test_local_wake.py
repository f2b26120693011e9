"""The local fast path's wake-up pair (rt/bus/zenoh/local.py `_Link`): a frame that arrives over Zenoh wakes
the hub's blocked poll - also after a wake-up that landed while the previous one was being drained (the
race that made each of an external ECU's frames wait out a poll timeout)."""
from __future__ import annotations

import select

from rt.bus.zenoh.local import _Link


class _DuringRecv:
    """The wake-up socket, with `during` run in the middle of the first drain (another thread's wake())."""

    def __init__(self, sock, during):
        self._sock, self._during = sock, during

    def recv(self, n):
        if self._during is not None:
            during, self._during = self._during, None
            during()
        return self._sock.recv(n)

    def fileno(self):
        return self._sock.fileno()


def _woken(link: _Link) -> bool:
    return any(fd == link.wake_r.fileno() and ev & select.POLLIN for fd, ev in link.poller.poll(0))


def test_a_wake_up_after_a_raced_drain_still_wakes_the_poll():
    link = _Link({})
    try:
        link.wake()                                # frame 1
        assert _woken(link)
        real = link.wake_r
        link.wake_r = _DuringRecv(real, link.wake)  # frame 2 arrives while frame 1's wake-up is drained
        link._drain_wake()
        link.wake_r = real
        # frame 2 is in the queue the caller reads after draining; frame 3 must wake the poll
        link.wake()
        assert _woken(link), "a wake-up was lost: the poll would wait out its timeout"
        link._drain_wake()
        assert not _woken(link)
        link.wake()
        assert _woken(link)
    finally:
        link.close()


def test_wake_ups_coalesce_into_one_byte_until_drained():
    link = _Link({})
    try:
        for _ in range(100):
            link.wake()
        assert link.wake_r.recv(64) == b"w"       # one byte, however many frames arrived meanwhile
        link._woken = False
    finally:
        link.close()
