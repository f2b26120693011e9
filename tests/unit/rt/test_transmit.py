"""A burst goes out whole and in order although the bus refuses frames for want of buffer space for a
while (SocketCAN's ENOBUFS under load); other errors are reported, not retried."""
from __future__ import annotations

import errno

import can
from can.interfaces.virtual import VirtualBus

from rt.bus.transmit import send_all


class _FullQueue(VirtualBus):
    """A python-can virtual bus whose transmit queue is full for the first `refusals` sends."""

    def __init__(self, channel, refusals: int, err=errno.ENOBUFS):
        super().__init__(channel=channel)
        self.refusals, self.err = refusals, err

    def send(self, msg, timeout=None):
        if self.refusals > 0:
            self.refusals -= 1
            raise can.CanOperationError("Failed to transmit: No buffer space available" if self.err == errno.ENOBUFS
                                        else "Failed to transmit: Network is down", self.err)
        super().send(msg, timeout)


def _burst(n=5):
    return [can.Message(arbitration_id=0x40 + i, data=bytes([i]), is_extended_id=False) for i in range(n)]


def test_a_full_queue_is_waited_out_and_the_burst_stays_in_order():
    tx, rx = _FullQueue("tx-full", refusals=7), VirtualBus(channel="tx-full")
    try:
        assert send_all(tx, _burst()) == []
        got = [rx.recv(1.0).arbitration_id for _ in range(5)]
        assert got == [0x40, 0x41, 0x42, 0x43, 0x44]
    finally:
        tx.shutdown()
        rx.shutdown()


def test_another_error_is_reported_not_retried():
    tx = _FullQueue("tx-down", refusals=1, err=errno.ENETDOWN)
    try:
        failed = send_all(tx, _burst(3))
        assert [m.arbitration_id for m, _ in failed] == [0x40] and "Network is down" in failed[0][1]
    finally:
        tx.shutdown()


def test_a_queue_that_stays_full_gives_up_after_the_patience():
    tx = _FullQueue("tx-stuck", refusals=10**9)
    try:
        failed = send_all(tx, _burst(2), patience_s=0.05)
        assert len(failed) == 2
    finally:
        tx.shutdown()
