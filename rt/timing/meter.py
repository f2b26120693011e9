"""Where a node's time goes: the wall and CPU time of its main thread, per kind of work, for the per-node
timing table of a run (summary.json `timing.nodes`, the summary's table, the telemetry's `/timing/...`).

    meter = Meter()
    meter.to("decode")        # from now on the thread decodes ... (the span before goes to its own kind)
    meter.to("compute")
    meter.step()              # one step done (the plant's, or a controller's on a clock)
    meter.report(sim_s)       # {"kinds": {kind: {"wall_s", "cpu_s", "share", "cpu_s_per_sim_min"}}, ...}

Kinds (KINDS): compute (the physics or the control law), encode, decode, send (handing frames to the
transport), receive (the transport's receive work), wait (for the clock, for acknowledges: time in a
blocking receive that was not its CPU), record (the CAN log, the log stream), other. The node switches
kind where its work changes; every span goes to exactly one kind, so the kinds add up to the thread's
life. Wall time is taken at every switch (perf_counter), CPU time (thread_time, a system call) on one
step in `every`: its figures are those steps' scaled to all steps. The CPU of the transport's own threads
(Zenoh's) is the process's CPU minus the main thread's: `threads_cpu_s`.
"""
from __future__ import annotations

import json
import threading
import time

KINDS = ("compute", "encode", "decode", "send", "receive", "wait", "record", "other")
_perf = time.perf_counter
_cpu = time.thread_time


class Meter:
    __slots__ = ("wall", "cpu", "kind", "steps", "every", "_t", "_c", "_on", "_t0", "_p0", "_cpu_steps",
                 "_wait_wall", "_tid")

    def __init__(self, every: int = 4):
        self.wall = dict.fromkeys(KINDS, 0.0)
        self.cpu = dict.fromkeys(KINDS, 0.0)
        self.kind = "other"
        self.steps = 0
        self.every = max(1, int(every))
        self._on = True                   # CPU time taken this step
        self._cpu_steps = 0
        self._wait_wall = 0.0             # wall time of the blocking receives on CPU-timed steps
        self._t0 = self._t = _perf()
        self._c = _cpu()
        self._p0 = time.process_time()
        self._tid = threading.get_ident()      # the thread measured (thread_time is per thread)

    def restart(self) -> None:
        """Measure from now on, in the calling thread (a node created in one thread and run in another):
        the time before is not counted."""
        self._t = _perf()
        self._c = _cpu()
        self._tid = threading.get_ident()

    def to(self, kind: str) -> str:
        """End the current span (into its kind) and start one of `kind`; returns the kind left."""
        t = _perf()
        k = self.kind
        self.wall[k] += t - self._t
        self._t = t
        if self._on:
            c = _cpu()
            self.cpu[k] += c - self._c
            self._c = c
        self.kind = kind
        return k

    def step(self) -> None:
        """One step done: the next one is CPU-timed if it is the `every`-th."""
        self.steps += 1
        if self._on:
            self._cpu_steps += 1
        on = self.steps % self.every == 0
        if on and not self._on:
            self._c = _cpu()
        self._on = on

    def report(self, sim_s: float) -> dict:
        """The table of this node: per kind wall and CPU seconds, share of wall time, CPU seconds per
        simulated minute; the process's CPU and its other threads'. A blocking receive counts as `receive`
        for its CPU and as `wait` for the rest of its wall time. Asked from another thread (the telemetry
        node's final report), the open span is left out: that thread's CPU clock is not the measured one's."""
        if threading.get_ident() == self._tid:
            self.to(self.kind)
        scale = self.steps / self._cpu_steps if self._cpu_steps else 1.0
        cpu = {k: v * scale for k, v in self.cpu.items()}
        wall = dict(self.wall)
        recv_wall = wall.get("receive", 0.0)
        wall["receive"] = min(recv_wall, cpu["receive"])
        wall["wait"] += recv_wall - wall["receive"]
        total = sum(wall.values()) or 1e-12
        minutes = sim_s / 60.0 if sim_s > 0 else float("nan")
        proc = time.process_time() - self._p0
        main = sum(cpu.values())
        return {"steps": self.steps, "wall_s": round(total, 3), "sim_s": round(sim_s, 3),
                "process_cpu_s": round(proc, 3), "main_thread_cpu_s": round(main, 3),
                "threads_cpu_s": round(max(proc - main, 0.0), 3),
                "cpu_s_per_sim_min": round(proc / minutes, 4) if minutes == minutes else None,
                "kinds": {k: {"wall_s": round(wall[k], 4), "cpu_s": round(cpu[k], 4),
                              "share": round(wall[k] / total, 4),
                              "cpu_s_per_sim_min": round(cpu[k] / minutes, 4) if minutes == minutes else None}
                          for k in KINDS}}


def brief(report: dict) -> dict:
    """The figures of a report (`Meter.report`) that a timing stream carries: sim and wall time, CPU
    seconds per simulated minute (the process's), and per kind the share of wall time and its CPU seconds
    per simulated minute."""
    kinds = report["kinds"]
    return {"sim_s": report["sim_s"], "wall_s": report["wall_s"], "cpu_s_per_sim_min": report["cpu_s_per_sim_min"],
            "share": {k: kinds[k]["share"] for k in KINDS},
            "cpu": {k: kinds[k]["cpu_s_per_sim_min"] for k in KINDS}}


class TimingReporter:
    """Publishes node `node`'s meter about once per `period_s` of wall time where the bus can
    (`bus.publish_timing`: the zenoh interface, outside the frame stream; the telemetry shows it under
    /timing/<node>/...). On other buses it does nothing. `tick(sim_s)` once per step: the clock is looked
    at every `CHECK_EVERY` steps; the first report goes out at the first look, `final(sim_s)` sends one
    at the end."""
    __slots__ = ("node", "meter", "period_s", "_pub", "_next", "_n", "sent")
    CHECK_EVERY = 16

    def __init__(self, bus, node: str, meter: Meter, period_s: float = 1.0):
        self.node, self.meter, self.period_s = node, meter, float(period_s)
        self._pub = getattr(bus, "publish_timing", None)
        self._next = 0.0
        self._n = 0
        self.sent = 0

    def tick(self, sim_s: float) -> None:
        if self._pub is None:
            return
        self._n += 1
        if self._n < self.CHECK_EVERY:
            return
        self._n = 0
        now = _perf()
        if now < self._next:
            return
        self._next = now + self.period_s
        self.final(sim_s)

    def final(self, sim_s: float) -> None:
        """Send a report now (the node's last)."""
        if self._pub is None:
            return
        try:
            if self._pub(self.node, json.dumps(brief(self.meter.report(sim_s))).encode()):
                self.sent += 1
        except Exception:  # noqa: BLE001 - a report that cannot go out never stops the node
            self._pub = None


def table(nodes: dict[str, dict]) -> list[str]:
    """The per-node timing table of a run summary (lines): for each node the share of its wall time per
    kind and its CPU seconds per simulated minute (all threads), the node that waits least first."""
    short = {"compute": "comp", "encode": "enc", "decode": "dec", "send": "send", "receive": "recv",
             "wait": "wait", "record": "rec", "other": "oth"}
    head = f"  {'node':<11}" + "".join(f"{short[k]:>6}" for k in KINDS) + f"{'CPU s/sim-min':>15}{'threads':>9}"
    rows = [head]
    order = sorted(nodes, key=lambda n: nodes[n]["kinds"]["wait"]["share"])
    for n in order:
        r = nodes[n]
        rows.append(f"  {n:<11}" + "".join(f"{100 * r['kinds'][k]['share']:>5.0f}%" for k in KINDS)
                    + f"{r['cpu_s_per_sim_min'] or 0:>15.2f}{r['threads_cpu_s']:>8.1f}s")
    return rows
