"""The plant node behind FMI-style variables, without a bus: what the exported plant FMU runs
(`beips fmu export`, rt/fmi/export.py), so the plant can run inside another tool's co-simulation.

    core = PlantCore(profile="LP1", soc0=0.9)
    core.outputs["Batt_Status.SOC"]              # the status signals, as the plant last sent them
    core.set("Drv1_Cmd.IqRef", 350.0)            # the command signals the controllers would send
    core.advance(0.01)                           # one plant step (a multiple of its 10 ms step)
    core.receive(frames)                         # command frames as they came (an LS-BUS terminal)
    core.take_tx()                               # the frames the plant sent since the last call

Inputs are the signals of the controllers' command messages (`Conv_Cmd`, `Chg_Cmd`, `Drv1_Cmd`,
`Drv2_Cmd`, as "Message.Signal"); a message whose inputs were never set is not sent (the plant then
behaves as before a controller's first command). Outputs are the signals of every message the plant
sends (its status, the built-in HELM's set-points, the DAQ rest-bus), each refreshed when its DBC cycle
is due - exactly what the controllers would receive - plus the run's energies (`Energy.*_kWh`).
Each step is the lockstep plant step of the bench: the commands are encoded with counter and CRC and
handed to the plant node, which supervises them, applies them, steps the physics and builds the burst.
Frames given to `receive` reach the plant node as they are (their counters and CRCs checked as on the
bus) before the next step's commands are applied; with `collect_tx` the bursts are kept for `take_tx`.
"""
from __future__ import annotations

import itertools

import can

from rt.frames import database
from rt.frames.codec import Codec
from rt.summary.accounting import J_PER_KWH, PHASES
from rt.nodes.plant.node import PlantNode
from rt.config.processes import PlantNodeConfig
from rt.timing import lockstep

_n = itertools.count()
ENERGIES = (*(f"Energy.{p}_kWh" for p in PHASES), "Energy.charge_kWh", "Energy.battery_out_kWh")


def _user_signals(m) -> list[str]:
    return [s.name for s in m.signals if not (database.is_counter_signal(s.name) or database.is_crc_signal(s.name))]


class PlantCore:
    def __init__(self, profile: str = "LP1", soc0: float = 1.0, params: str | None = None, collect_tx: bool = False):
        self._bus = can.Bus(interface="virtual", channel=f"beips-plant-fmu-{next(_n)}", receive_own_messages=False)
        self.node = PlantNode(self._bus, PlantNodeConfig(profile=profile, soc0=soc0, params=params, mode="lockstep",
                                                         progress=False, control=False, print_summary=False))
        db = self.node.codec.db
        self.dt = self.node.dt
        self._tx_codec, self._rx_codec = Codec(), Codec()
        self._clock_id = db.get_message_by_name(lockstep.CLOCK_MESSAGE).frame_id
        self.commands = {name: {s: 0.0 for s in _user_signals(db.get_message_by_name(name))}
                         for ms in lockstep.COMMAND_MESSAGES.values() for name in ms}
        self._given: set[str] = set()
        sent = [m for m in db.messages if m.senders and m.senders[0] in self.node.senders
                and m.name != lockstep.CLOCK_MESSAGE]
        self.outputs: dict[str, float] = {f"{m.name}.{s.name}": 0.0 for m in sent for s in m.signals}
        self.outputs.update({e: 0.0 for e in ENERGIES})
        self.inputs = tuple(f"{m}.{s}" for m, sig in self.commands.items() for s in sig)
        self.collect_tx = collect_tx
        self._rx: list[can.Message] = []
        self._tx: list[can.Message] = []
        self._publish()

    def set(self, name: str, value: float) -> None:
        msg, _, sig = name.partition(".")
        self.commands[msg][sig] = float(value)
        self._given.add(msg)

    def advance(self, h: float) -> None:
        """Plant steps for a communication step of `h` seconds (a whole number of plant steps)."""
        n = round(h / self.dt)
        if n < 1 or abs(n * self.dt - h) > 1e-9 * max(1.0, h):
            raise ValueError(f"communication step {h:g} s is not a multiple of the plant step {self.dt:g} s")
        node = self.node
        for _ in range(n):
            for msg in self._given:
                node.handle(self._tx_codec.encode(msg, self.commands[msg], clamp=True, timestamp=node.t))
            rx, self._rx = self._rx, []
            for frame in rx:
                frame.timestamp = node.t
                node.handle(frame)
            node.apply_commands()
            node.physics_step()
            self._publish()

    def _publish(self) -> None:
        """The burst of the step now (rt.nodes.plant.node.PlantNode.send_due), decoded as a controller would."""
        node = self.node
        node.send_due(node.k)
        if self.collect_tx:
            self._tx.extend(f for f in node._burst if f.arbitration_id != self._clock_id)   # noqa: SLF001
        for frame in node._burst:                   # noqa: SLF001 - the frames just built
            d = self._rx_codec.decode(frame)
            if d is not None and d.name != lockstep.CLOCK_MESSAGE:
                for s, v in d.signals.items():
                    self.outputs[f"{d.name}.{s}"] = float(v)
        a = node.acc
        for p in PHASES:
            self.outputs[f"Energy.{p}_kWh"] = sum(a.motor_shaft[p]) / J_PER_KWH
        self.outputs["Energy.charge_kWh"] = a.charge_in / J_PER_KWH
        self.outputs["Energy.battery_out_kWh"] = sum(a.battery_out.values()) / J_PER_KWH

    def receive(self, frames) -> None:
        """Frames for the plant (commands as a controller sent them), handled at the next step."""
        self._rx.extend(frames)

    def take_tx(self) -> list:
        """The frames the plant sent since the last call (with `collect_tx`), SimClock left out."""
        out, self._tx = self._tx, []
        return out

    @property
    def t(self) -> float:
        return self.node.t

    def close(self) -> None:
        self.node.close()
        self._bus.shutdown()
