"""Where each node's time goes, in the recording: the timing reports the plant and the controllers publish
about once a second (rt/timing/meter.py `TimingReporter`, on the zenoh interface's timing key) and the
telemetry node's own, as scalars at their sim time:

    /timing/<node>/share/<kind>         share of the node's wall time spent on <kind> (0..1)
    /timing/<node>/cpu/<kind>           CPU seconds per simulated minute spent on <kind> (its main thread)
    /timing/<node>/cpu_s_per_sim_min    CPU seconds per simulated minute of the whole process

Kinds: rt/timing/meter.py KINDS. The node whose `wait` share is smallest holds the bench back. Reports
arrive on Zenoh's thread (`offer`, never blocking: a bounded queue, the oldest dropped) and are written
at the node's flush (`emit`); a report that is not one (too large, not JSON, wrong shape, a bad node name)
is counted in `bad` and dropped.
"""
from __future__ import annotations

import json
import math
import re
import time
from collections import deque

from rt.timing.meter import KINDS, Meter, brief

MAX_REPORT_BYTES = 16384
_NODE_RE = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")
OWN_NAME = "TELEMETRY"


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class TimingFeed:
    """The timing reports of the bench's nodes and of this telemetry node (`meter`) into a logger."""

    def __init__(self, bus, period_s: float = 1.0):
        self.meter = Meter(every=8)
        self._q: deque = deque(maxlen=512)
        self.period_s = float(period_s)
        self._next_own = time.monotonic() + self.period_s
        self.received = 0
        self.bad = 0
        sub = getattr(bus, "subscribe_timing", None)
        self.subscribed = False
        if sub is not None:
            try:
                sub(self.offer)
                self.subscribed = True
            except Exception:  # noqa: BLE001 - telemetry goes on without the nodes' timing
                self.subscribed = False

    def offer(self, node: str, payload: bytes) -> None:
        """A report arrived (any thread; never blocks)."""
        self._q.append((node, payload))

    def emit(self, lg) -> int:
        """Write the reports that arrived, and this node's own once per period, into logger `lg`."""
        n = 0
        wall = lg.now_on_frame_clock()
        while self._q:
            node, payload = self._q.popleft()
            rep = self._parse(node, payload)
            if rep is None:
                self.bad += 1
                continue
            self.received += 1
            n += self._write(lg, node, rep, wall)
        now = time.monotonic()
        if now >= self._next_own and lg.sim == lg.sim:
            self._next_own = now + self.period_s
            n += self._write(lg, OWN_NAME, brief(self.meter.report(max(lg.sim, 0.0))), wall)
        return n

    @staticmethod
    def _parse(node: str, payload: bytes) -> dict | None:
        if not _NODE_RE.match(node) or len(payload) > MAX_REPORT_BYTES:
            return None
        try:
            rep = json.loads(payload)
        except (ValueError, RecursionError):
            return None
        if not isinstance(rep, dict) or not _number(rep.get("sim_s")):
            return None
        for part in ("share", "cpu"):
            if not isinstance(rep.get(part), dict):
                return None
        return rep

    @staticmethod
    def _write(lg, node: str, rep: dict, wall: float) -> int:
        sim = float(rep["sim_s"])
        n = 0
        for part in ("share", "cpu"):
            for k in KINDS:
                v = rep[part].get(k)
                if _number(v):
                    lg.emit_at(f"/timing/{node}/{part}/{k}", sim, wall, float(v))
                    n += 1
        v = rep.get("cpu_s_per_sim_min")
        if _number(v):
            lg.emit_at(f"/timing/{node}/cpu_s_per_sim_min", sim, wall, float(v))
            n += 1
        return n
