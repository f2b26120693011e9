"""rt.nodes.plant.fanout: one fan-out hands every frame to each listener in order, with the frame's moment (sim
time from the node's clock; wall time = a received frame's timestamp, the send time of a burst); the log
stream batches (frame, wall time) pairs and survives a failing publish."""
from __future__ import annotations

import time

import can

from rt.nodes.plant.fanout import FrameFanout, LogStream, Tap


def _msg(aid: int, ts: float = 0.0) -> can.Message:
    return can.Message(arbitration_id=aid, data=b"\x00", is_extended_id=False, timestamp=ts)


class _Collect(can.Listener):
    def __init__(self):
        self.got = []
        self.stopped = False

    def on_message_received(self, msg):
        self.got.append(msg.arbitration_id)

    def stop(self):
        self.stopped = True


def test_fanout_feeds_every_listener_in_order_with_the_sim_time():
    clock = {"t": 1.5}
    fan = FrameFanout(lambda: clock["t"])
    a, b = fan.add(_Collect()), fan.add(_Collect())
    seen = []
    tap = fan.add(Tap(fan, lambda t, m: seen.append((t, m.arbitration_id))), first=True)
    fan.received(_msg(0x10, ts=123.0))
    clock["t"] = 1.51
    fan.sent([_msg(0x20), _msg(0x21)])
    assert a.got == b.got == [0x10, 0x20, 0x21]
    assert seen == [(1.5, 0x10), (1.51, 0x20), (1.51, 0x21)]
    assert fan.listeners[0] is tap
    fan.remove(tap)
    fan.received(_msg(0x11))
    assert len(seen) == 3 and a.got[-1] == 0x11
    fan.stop()
    assert a.stopped and b.stopped


def test_log_stream_wall_times_and_batches():
    fan = FrameFanout(lambda: 0.0)
    batches = []
    log = fan.add(LogStream(fan, batches.append))
    fan.received(_msg(0x10, ts=100.0))            # a received frame: its arrival time
    w0 = time.time()
    fan.sent([_msg(0x20, ts=0.0), _msg(0x21, ts=0.0)])   # sent frames: the wall time of the burst
    log.publish()                                 # fewer than 128 frames and within 50 ms: kept
    assert batches == [] or len(batches[0]) == 3
    log.stop()                                    # the last batch is published on stop
    frames = [f for b in batches for f in b]
    assert [m.arbitration_id for m, _ in frames] == [0x10, 0x20, 0x21]
    assert frames[0][1] == 100.0
    assert frames[1][1] == frames[2][1] and frames[1][1] >= w0
    fan.sent([_msg(0x30)] * 128)                 # a full batch goes at once
    log.publish()
    assert len(batches[-1]) == 128


def test_log_stream_failing_publish_is_counted_and_reported_once():
    fan = FrameFanout(lambda: 0.0)
    errors = []

    def fail(_):
        raise RuntimeError("no route")
    log = fan.add(LogStream(fan, fail, on_error=errors.append))
    for _ in range(3):
        fan.received(_msg(0x10))
        log.publish(force=True)
    assert log.errors == 3 and len(errors) == 1 and "no route" in str(errors[0])
