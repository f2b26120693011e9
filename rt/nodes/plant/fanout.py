"""Frame sinks of the plant node: python-can `Listener`s fed from one `FrameFanout`, which the node hands
every frame it sends or receives, in that order (a re-sent lockstep burst excepted).

Listeners: the CAN recorder (rt/bus/recorder.py CanRecorder; sim-time stamped in lockstep), the log
stream (`LogStream`) and a test tap (`Tap`, callable(sim time, frame)). Alongside each frame the fan-out
keeps its moment: `sim_time()` (the node's clock) and `wall`, the arrival time of a received frame
(its timestamp) or the wall time a burst was sent.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable

import can


class FrameFanout:
    __slots__ = ("listeners", "sim_time", "wall")

    def __init__(self, sim_time: Callable[[], float]):
        self.listeners: list[can.Listener] = []
        self.sim_time = sim_time
        self.wall: float | None = None

    def add(self, listener: can.Listener, first: bool = False) -> can.Listener:
        if first:
            self.listeners.insert(0, listener)
        else:
            self.listeners.append(listener)
        return listener

    def remove(self, listener: can.Listener) -> None:
        self.listeners.remove(listener)

    def stop(self) -> None:
        for li in self.listeners:
            li.stop()

    def received(self, msg: can.Message) -> None:
        if self.listeners:
            self.wall = msg.timestamp
            for li in self.listeners:
                li.on_message_received(msg)

    def sent(self, msgs: Iterable[can.Message]) -> None:
        if self.listeners:
            self.wall = time.time()
            for m in msgs:
                for li in self.listeners:
                    li.on_message_received(m)


class Tap(can.Listener):
    """Calls fn(sim time, frame) for every frame of the fan-out."""

    def __init__(self, source: FrameFanout, fn: Callable[[float, can.Message], None]):
        self.source = source
        self.fn = fn

    def on_message_received(self, msg: can.Message) -> None:
        self.fn(self.source.sim_time(), msg)


class LogStream(can.Listener):
    """The node's log stream: every frame with its wall time, published with `publish(frames)` (the zenoh
    interface's `publish_log`, read by `stream="log"` buses such as the launcher's telemetry node) in
    batches of 128 frames or every 50 ms of wall time. A failing publish is counted (`errors`) and
    reported once to `on_error`; it never stops the node."""

    def __init__(self, source: FrameFanout, publish: Callable[[list], object],
                 on_error: Callable[[Exception], None] | None = None):
        self.source = source
        self._publish = publish
        self.on_error_cb = on_error
        self._buf: list = []
        self._last = time.monotonic()
        self.errors = 0

    def on_message_received(self, msg: can.Message) -> None:
        self._buf.append((msg, self.source.wall))

    def publish(self, force: bool = False) -> None:
        buf = self._buf
        if not buf or (not force and len(buf) < 128 and time.monotonic() - self._last < 0.05):
            return
        self._buf = []
        self._last = time.monotonic()
        try:
            self._publish(buf)
        except Exception as exc:  # noqa: BLE001 - the log stream must never stop the plant
            self.errors += 1
            if self.errors == 1 and self.on_error_cb is not None:
                self.on_error_cb(exc)

    def stop(self) -> None:
        self.publish(force=True)
