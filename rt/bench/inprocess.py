"""An in-process, synchronous bench: the PlantNode and the four built-in ControllerNodes on one
python-can `virtual:` bus, stepped in the lockstep order (status burst + SimClock, controllers answer,
plant applies the commands and advances) without threads or processes - fast and deterministic, for fault
and plausibility tests and long soak runs. The process bench is rt.bench.testbench.Bench.

    rig = InProcessBench(profile="LP1", soc0=0.8)
    rig.inj.add("stuck", message="Batt_Status", signal="SOC", value=0.5)
    rig.run(10.0)                     # sim seconds
    rig.out.battery.soc, rig.status("Batt_Status")
    rig.close()
"""
from __future__ import annotations

import itertools

import can

from rt.contract import registry
from rt.nodes.ctrl.node import ControllerNode
from rt.nodes.plant.node import PlantNode
from rt.config.processes import PlantNodeConfig
from rt.timing import lockstep

_n = itertools.count()


class InProcessBench:
    def __init__(self, profile: str = "LP1", soc0: float = 0.8, controllers=True, **cfg):
        self.channel = f"faultrig{next(_n)}"
        self.bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        cfg.setdefault("progress", False)
        cfg.setdefault("control", False)
        self.node = PlantNode(self.bus, PlantNodeConfig(profile=profile, soc0=soc0, mode="lockstep", **cfg))
        self.inj = self.node.fault_injector()
        self.ctrls: dict[str, tuple[ControllerNode, can.BusABC]] = {}
        self.alive: dict[str, bool] = {}
        if controllers:
            for spec in registry.builtin():
                name = spec.node
                b = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
                self.ctrls[name] = (ControllerNode(spec.make_adapter(), b), b)
                # python-can's recv(0) returns None after a filtered-out frame even with more queued:
                # take every frame (ControllerNode.handle ignores what it does not read)
                b.set_filters(None)
                self.alive[name] = True
        self.history: list[dict] = []

    def step(self) -> None:
        n = self.node
        n.drain()
        n.tracker.expect(n.k, lockstep.nodes_due(n.k, n.dt_ms, tuple(self.ctrls)))
        n.send_due(n.k)
        for name, (cn, b) in self.ctrls.items():
            while True:
                m = b.recv(0.0)
                if m is None:
                    break
                out = cn.handle(m)
                if out and self.alive[name]:
                    cn._send(out)       # noqa: SLF001
        n.drain()
        for node, f in n.tracker.faults.items():
            if f:
                n.ctrl_fault_acks[node] = n.ctrl_fault_acks.get(node, 0) + 1
        n.apply_commands()
        n.physics_step()

    def run(self, seconds: float, record=None) -> None:
        for _ in range(int(round(seconds / self.node.dt))):
            self.step()
            if record is not None:
                self.history.append(record(self))

    def run_to(self, t: float, record=None) -> None:
        self.run(t - self.node.t, record)

    @property
    def out(self):
        return self.node.plant.out

    def status(self, name: str) -> dict:
        """The signals of a plant status message as the plant would send them now, decoded."""
        from rt.frames.codec import Codec
        cc = Codec()
        return cc.decode(cc.encode(name, self.node._signals(name), clamp=True)).signals  # noqa: SLF001

    def close(self) -> None:
        for _, b in self.ctrls.values():
            b.shutdown()
        self.bus.shutdown()
        self.node.close()
