"""The built-in controller nodes: one table, read by everything that starts or lists them (`beips ctrl`,
the launcher, the test bench, the in-process bench, tools/bench.py).

    from rt.contract import registry
    for spec in registry.builtin():                  # CONV_CTRL, CHG_CTRL, DRV1_CTRL, DRV2_CTRL, checked
        spec.node, spec.kind, spec.drive             #   against the DBC's controller nodes
    spec = registry.lookup("drive", 2)               # `beips ctrl drive --drive 2`; ValueError if unknown
    spec.contract                                    # its table of rt/contract/wiring.py
    adapter = spec.make_adapter()                    # DriveController(klitsa params) behind its contract
    adapter = spec.make_adapter(controller=mine)     # a controller object of your own behind the adapter
    CtrlConfig.for_spec(spec, bus=url, mode="lockstep").to_argv()   # rt/config/processes.py: `beips ctrl ...`

A node is named as in the DBC (its acknowledge message's sender); which nodes take part in lockstep is the
DBC's word (rt.timing.lockstep.CONTROLLER_NODES), and `builtin()` refuses a table that disagrees with it.
Importing this module is cheap (no DBC, no controller): `beips --help` reads KINDS.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable



def _load_sharing(params):
    from controllers.load_sharing import LoadSharingController
    return LoadSharingController(params.ctrl_converter)


def _charge(params):
    from controllers.charge import ChargeController
    return ChargeController(params.ctrl_charge, params.battery)


def _drive(params):
    from controllers.drive import DriveController
    return DriveController(params.ctrl_drive)


@dataclass(frozen=True, slots=True)
class ControllerSpec:
    """One built-in controller node."""

    node: str                                  # DBC node name
    kind: str                                  # `beips ctrl KIND`
    drive: int | None                          # drive number (kind drive; `--drive N`), else None
    controller: Callable[[object], object]     # parameter set (plant.params) -> the pure controller

    @property
    def contract(self):
        """Its table of rt/contract/wiring.py."""
        from rt.contract.wiring import CONTRACTS
        return CONTRACTS[self.node]

    def make_adapter(self, params=None, controller=None):
        """The adapter (rt/contract/adapters.py) of this node around `controller`, or around a new pure
        controller built from the parameter set `params` (a ParameterSet, a name or an overlay file;
        default the Klitsa set), whose set-points its safe output uses too."""
        from rt.base.params import resolve
        from rt.contract.adapters import Adapter
        params = resolve(params)
        return Adapter(self.contract, self.controller(params) if controller is None else controller, params)


CONTROLLERS: tuple[ControllerSpec, ...] = (
    ControllerSpec("CONV_CTRL", "converter", None, _load_sharing),
    ControllerSpec("CHG_CTRL", "charger", None, _charge),
    ControllerSpec("DRV1_CTRL", "drive", 1, _drive),
    ControllerSpec("DRV2_CTRL", "drive", 2, _drive),
)
BY_NODE: dict[str, ControllerSpec] = {s.node: s for s in CONTROLLERS}
KINDS: tuple[str, ...] = tuple(dict.fromkeys(s.kind for s in CONTROLLERS))     # converter, charger, drive
DRIVES: tuple[int, ...] = tuple(s.drive for s in CONTROLLERS if s.drive is not None)   # 1, 2


def lookup(kind: str, drive: int = 1) -> ControllerSpec:
    """The node `beips ctrl KIND [--drive N]` runs; ValueError (one line) for an unknown kind or drive."""
    if kind not in KINDS:
        raise ValueError(f"unknown controller kind {kind!r}; use one of {', '.join(KINDS)}")
    for s in CONTROLLERS:
        if s.kind == kind and s.drive in (None, drive):
            return s
    raise ValueError(f"--drive must be {' or '.join(map(str, DRIVES))}, got {drive!r}")


def by_node(node: str) -> ControllerSpec:
    """The built-in controller of a DBC node name; ValueError (one line) naming the known ones."""
    try:
        return BY_NODE[node]
    except KeyError:
        raise ValueError(f"unknown node {node!r}; controller nodes: {', '.join(sorted(BY_NODE))}") from None


@functools.cache
def builtin() -> tuple[ControllerSpec, ...]:
    """The table, once checked against the DBC: its nodes are the lockstep controller nodes (the senders of
    the *_Ack messages). RuntimeError if not."""
    from rt.timing.lockstep import CONTROLLER_NODES
    if set(BY_NODE) != set(CONTROLLER_NODES):
        raise RuntimeError(f"rt/contract/registry.py lists {sorted(BY_NODE)} but the DBC's controller nodes are "
                           f"{sorted(CONTROLLER_NODES)}")
    return CONTROLLERS
