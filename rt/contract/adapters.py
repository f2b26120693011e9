"""The adapter: one pure controller of `controllers/` behind the bus, by its contract (rt/contract/wiring.py).

Each step the adapter turns the latest decoded input signals (message -> signal -> value, as the codec
decodes them) into the controller's input (`Contract.from_bus`), steps the controller and turns its output
into command signals (`Contract.command`); while an input is missing or implausible it gives the contract's
safe output instead (`safe`). A `ControllerNode` (rt/nodes/ctrl/node.py) runs one adapter on a bus;
rt/contract/registry.py builds the built-in ones:

    adapter = registry.by_node("DRV1_CTRL").make_adapter()              # DriveController(klitsa params)
    adapter = registry.by_node("DRV1_CTRL").make_adapter(controller=mine)   # a controller of your own
    adapter = Adapter(wiring.drive(1), mine)                            # the same, from the contract
"""
from __future__ import annotations

import math
from typing import Any


def choice_value(db, message: str, signal: str, label: str) -> int:
    """Numeric value of a VAL_ label in the DBC (e.g. Conv1_Status.Mode 'FAULT' -> 3)."""
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    for value, name in (sig.choices or {}).items():
        if str(name) == label:
            return int(value)
    raise ValueError(f"{message}.{signal} has no value label {label!r}")


class Adapter:
    """`contract` (rt/contract/wiring.py Contract) around `controller` (an object with step(dt, input) ->
    output); `params`: the parameter set of the safe output's set-points (default: the Klitsa set).
    `inputs`: the messages the node requires; `commands`: the messages it sends."""

    def __init__(self, contract, controller, params=None):
        self.contract = contract
        self.controller = controller
        self.node = contract.node
        self.inputs = tuple(contract.messages)
        self.commands = tuple(contract.commands)
        if params is None:
            from rt.base.params import resolve
            params = resolve(None)
        self._safe = contract.safe(params)
        self.last_valid: dict[str, dict[str, Any]] | None = None
        self.last_out = None

    def compute(self, dt: float, v: dict[str, dict[str, float]]) -> dict[str, dict[str, Any]]:
        """The commands of a valid step (every input fresh and plausible). ValueError for a non-finite one:
        the node then sends the safe output."""
        out = self.last_out = self.controller.step(dt, self.contract.from_bus(v))
        cmd = self.contract.command(out)
        for m, sig in cmd.items():
            if not all(math.isfinite(float(x)) for x in sig.values()):
                raise ValueError(f"{self.node}: non-finite {m} {sig}")
        self.last_valid = cmd
        return cmd

    def safe(self, dt: float, v: dict[str, dict[str, float]], invalid: list[str]) -> dict[str, dict[str, Any]]:
        """The safe output of a step with an input missing or implausible (`invalid` names them)."""
        c = self.contract
        if c.safe_input is not None:
            self.last_out = self.controller.step(dt, c.make_input(**c.safe_input))
        if c.hold_last and self.last_valid is not None:
            return self.last_valid
        return {m: dict(s) for m, s in self._safe.items()}
