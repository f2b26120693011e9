"""The plant's side of the lockstep protocol (rt/timing/lockstep.py, rt/timing/join.py) around a step's burst:
  * `Join`: who has joined (a Hello with the plant's protocol and DBC hash, or an acknowledge of the first
    step), who was refused and why; the Plant_Sync frame that tells them.
  * `AckWait`: wait for the acknowledges of the controllers due at the step, handling every frame that
    arrives meanwhile. A late controller (e.g. a restarted one) gets Plant_Sync (naming the missing
    acknowledges: one already sent is sent again) and the burst again every `resend_s`; at the first step
    the controllers get up to `join_timeout_s` to join, with a line naming whom the plant waits for; a
    step whose wait ended in an exception (LockstepTimeout, Ctrl-C) is resumed, not started again.
  * `Lanes`: the zenoh interface's lanes (rt/bus/zenoh/bus.py): the frames for the controllers that step
    less often than the plant (the charger, Chg_Cmd 100 ms) are republished in batches, two per period.
"""
from __future__ import annotations

import time
from collections.abc import Callable

import can

from rt.timing import join, lockstep
from rt.timing.meter import Meter

REPORT_S = 10.0             # while joining, the waiting list again this often (and at every change)


class Stopped(Exception):
    """The plant was asked to stop (SIGINT/SIGTERM, `PlantNode.stop`) while it waited: the step stays
    interrupted (a later `lockstep_step` resumes it)."""


class JoinRefused(lockstep.LockstepTimeout):
    """A controller announced another lockstep protocol or DBC: the run cannot start."""

    def __init__(self, refused: dict[str, str]):
        self.step, self.missing, self.timeout_s = 0, list(refused), 0.0
        self.refused = dict(refused)
        RuntimeError.__init__(self, "lockstep: " + "; ".join(f"{n} refused: {why}" for n, why in refused.items()))


class Join:
    """The join state of the plant: `joined` node -> how ("hello" or "ack"), `refused` node -> why,
    `info` node -> the Hello's protocol and software version."""

    def __init__(self, nodes: tuple[str, ...], codec, send: Callable[[list], None]):
        self.nodes = nodes
        self.codec = codec
        self.send = send            # frames to the bus (not to the frame sinks: join frames are not recorded)
        self.joined: dict[str, str] = {}
        self.refused: dict[str, str] = {}
        self.info: dict[str, dict] = {}
        self.ids = frozenset(codec.frame_id(m) for m in join.HELLO_NODE)
        self.syncs = 0

    def hello(self, msg: can.Message) -> str | None:
        """A <Node>_Hello arrived: join or refuse the node, and answer with Plant_Sync. Returns the node
        when it joined (None: refused, or not a valid Hello)."""
        d = self.codec.decode(msg)
        if d is None or not d.ok:
            return None
        node = join.HELLO_NODE[d.name]
        why = join.check_hello(d.signals)
        self.info[node] = {"protocol": int(d.signals["Protocol"]),
                           "software": f"{int(d.signals['SwMajor'])}.{int(d.signals['SwMinor'])}"}
        if why is not None:
            self.refused[node] = why
        else:
            self.joined.setdefault(node, "hello")
        self.sync()
        return None if why is not None else node

    def acked(self, nodes) -> None:
        for n in nodes:
            self.joined.setdefault(n, "ack")       # an ECU without Hello joins by acknowledging step 0

    def waiting(self) -> list[str]:
        return [n for n in self.nodes if n not in self.joined]

    def sync(self, missing=()) -> None:
        self.syncs += 1
        self.send([self.codec.encode(join.SYNC_MESSAGE, join.sync_signals(self.joined, self.refused, missing))])

    def report(self) -> dict:
        return {"protocol": join.PROTOCOL, "dbc_hash": f"0x{join.dbc_hash():08X}", "joined": dict(self.joined),
                "refused": dict(self.refused), "nodes": dict(self.info), "syncs": self.syncs}


class AckWait:
    def __init__(self, bus: can.BusABC, tracker: lockstep.AckTracker, cfg, *,
                 handle: Callable[[can.Message], None], resend: Callable[[], None], join_state: Join,
                 say: Callable[[str], None] = lambda text: None, stopped: Callable[[], bool] = lambda: False,
                 meter=None):
        self.bus = bus
        self.tracker = tracker
        self.cfg = cfg
        self.handle = handle        # every frame received while waiting
        self.resend = resend        # the step's burst again (not to the frame sinks)
        self.join = join_state
        self.say = say              # a progress line for the user (the waiting list)
        self.stopped = stopped      # true: leave the wait at once (Stopped)
        self.meter = meter if meter is not None else Meter()   # rt/timing/meter.py: receive / decode

    def interrupted(self, k: int) -> bool:
        """Did the wait of step k end in an exception before every acknowledge arrived?"""
        tr = self.tracker
        return tr.step is not None and tr.step == k and not tr.complete

    def resume(self) -> None:
        """Resume an interrupted step: the controllers that acknowledged it will not do it again, so
        waiting anew would time out naming them; re-send the burst for the missing ones with a fresh
        acknowledge timeout."""
        self.tracker._t_expect = time.monotonic()   # noqa: SLF001 - restart the ack timeout
        self.join.sync(self.tracker.missing())
        self.resend()

    def wait(self) -> None:
        """Until every controller due has acknowledged (LockstepTimeout past the tracker's timeout). A Hello
        refused meanwhile (a node that joined by its acknowledge, then told its other DBC) ends the run
        (JoinRefused) as at the join."""
        tr = self.tracker
        resend = time.monotonic() + self.cfg.resend_s
        to = self.meter.to
        while not tr.complete:
            to("receive")
            m = self.bus.recv(min(0.2, max(tr.remaining(), 1e-3)))
            to("decode")
            if m is not None:
                self.handle(m)
                if self.join.refused:
                    raise JoinRefused(self.join.refused)
            elif self.stopped():
                raise Stopped
            elif time.monotonic() >= resend and not tr.complete:
                self.join.sync(tr.missing())       # who acknowledged already sends it again
                self.resend()
                resend = time.monotonic() + self.cfg.resend_s
            tr.raise_if_expired()

    def startup(self) -> None:
        """First step, the join: controllers may still be starting. Answer their Hellos; re-send
        Plant_Sync and the burst every `resend_s` until every controller has acknowledged, up to
        `join_timeout_s` (LockstepTimeout naming who never joined); a refused node ends it (JoinRefused).
        The repeated bursts are not recorded: the log keeps the first burst and every frame received, so
        it does not depend on how long the controllers took to join."""
        tr, cfg, jn = self.tracker, self.cfg, self.join
        t_start = time.monotonic()
        resend = t_start + cfg.resend_s
        report, said = t_start + REPORT_S, None
        jn.sync(tr.missing())
        while not tr.complete:
            m = self.bus.recv(0.05)
            if m is not None:
                self.handle(m)
            if self.stopped():
                raise Stopped
            jn.acked(n for n in tr.expected if n not in tr.missing())
            if jn.refused:
                raise JoinRefused(jn.refused)
            now = time.monotonic()
            if now - t_start > cfg.join_timeout_s:
                tr.timeout_s = 0.0
                try:
                    tr.raise_if_expired()
                except lockstep.LockstepTimeout as exc:
                    never = [n for n in exc.missing if n not in jn.joined]
                    raise lockstep.LockstepTimeout(0, never or exc.missing, cfg.join_timeout_s,
                                                   joining=bool(never)) from None
            waiting = jn.waiting()
            if waiting and (waiting != said or now >= report):
                self.say(f"lockstep: waiting for {', '.join(waiting)} to join"
                         + (f" (joined: {', '.join(jn.joined)})" if jn.joined else "")
                         + f", {now - t_start:.0f} of {cfg.join_timeout_s:g} s")
                said, report = waiting, now + REPORT_S
            if now >= resend and not tr.complete:
                tr._t_expect = now   # noqa: SLF001 - restart the ack timeout
                jn.sync(tr.missing())
                self.resend()
                resend = now + cfg.resend_s
        jn.acked(tr.expected)
        if said:
            self.say(f"lockstep: every controller joined after {time.monotonic() - t_start:.1f} s")
        tr.timeout_s = cfg.ack_timeout_s


class Lanes:
    def __init__(self, bus: can.BusABC, periods: tuple[int, ...], dt_ms: float, note: Callable[[str], None]):
        self.bus = bus
        self.periods = periods      # lane periods [ms]
        self.dt_ms = dt_ms
        self.note = note            # a line for the fault log

    @classmethod
    def open(cls, bus: can.BusABC, controllers, dt_ms: float, note: Callable[[str], None]) -> "Lanes":
        """The lanes of the controllers slower than the plant, opened on buses that have lanes."""
        periods: tuple[int, ...] = ()
        if hasattr(bus, "open_lane"):
            periods = tuple(sorted({p for p in (lockstep.lane_period_ms(n, dt_ms) for n in controllers) if p}))
            for p in periods:
                bus.open_lane(p)
        return cls(bus, periods, dt_ms, note)

    def flush(self, k: int) -> None:
        """Flush a lane at the step before its nodes are due and at the due step itself: the slow node
        digests the plant's intermediate bursts while it is not due (off the critical path: it does not
        acknowledge that step) and has only the due step's burst to read when the plant waits for it."""
        for p in self.periods:
            if lockstep.due(k, self.dt_ms, p) or lockstep.due(k + 1, self.dt_ms, p):
                try:
                    self.bus.flush_lane(p)
                except can.CanError as exc:
                    self.note(f"lane {p} ms flush failed: {exc}")
