"""The `zenoh` python-can interface: CAN frames over Eclipse Zenoh (registered as the `can.interface`
entry point `zenoh`). Modules: `bus` (ZenohBus), `wire` (frame format), `session` (Zenoh sessions), `keys`
(key layout), `receive` (samples to frames, receive timeouts). User manual: docs/zenoh.md."""
from rt.bus.zenoh.bus import ZenohBus

__all__ = ["ZenohBus"]
